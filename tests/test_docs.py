"""The docs run: every ```sh and ```python block of README.md and docs/*.md, as written.

Each document runs in a fresh empty folder, its blocks top to bottom in that folder (a later
block may use what an earlier one wrote); sh blocks with `bash -e -o pipefail`, python blocks
with this interpreter, whose scripts (`pvpdw`) come first on PATH. Other fence languages
(text, console, toml, c, ...) are not run: they are output, or commands for another machine.

The one knob is N: a block whose full size is expensive writes `N=${N:-100}` and takes its
sizes from $N; here N = 2 (`N` in this module). MPLBACKEND is Agg and PVPDW_CACHE is this
session's, so the FMU is built once (the `fmu_path` fixture). A document passes when all its
blocks exit 0 and none of them changed a file of the repository (checked on file sizes and
mtimes, so it works in a clone without .git).
"""
from __future__ import annotations

import importlib.util
import os
import re
import signal
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCUMENTS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
N = 2
RUN = {"sh": ["bash", "-e", "-o", "pipefail", "-c"], "python": [sys.executable, "-c"]}
HANG = 1800   # s per block: only a guard against a hang, far above any block's run time
UNTRACKED = {".git", "__pycache__", ".pytest_cache", ".ruff_cache", ".hypothesis"}


def blocks(text: str) -> list[tuple[str, str]]:
    """(language, code) of each fenced block that starts in column 0, in order."""
    return re.findall(r"^```(\w*)\n(.*?)^```", text, re.M | re.S)


def snapshot(root: Path = ROOT) -> dict[str, tuple[int, int]]:
    """{path: (size, mtime_ns)} of the repository's files, caches left out."""
    out = {}
    for folder, dirs, files in os.walk(root):
        dirs[:] = [d for d in dirs if d not in UNTRACKED]
        for f in files:
            st = os.lstat(os.path.join(folder, f))   # a dangling link is a file too
            out[os.path.relpath(os.path.join(folder, f), root)] = (st.st_size, st.st_mtime_ns)
    return out


def _env() -> dict[str, str]:
    env = dict(os.environ, MPLBACKEND="Agg", N=str(N))
    env["PATH"] = os.pathsep.join([str(Path(sys.executable).parent), env.get("PATH", "")])
    return env


@pytest.mark.parametrize("doc", DOCUMENTS, ids=[d.name for d in DOCUMENTS])
def test_every_block_runs(doc, fmu_path, tmp_path):
    runnable = [(lang, code) for lang, code in blocks(doc.read_text()) if lang in RUN]
    before = snapshot()
    for lang, code in runnable:
        what = f"{doc.name}: the {lang} block starting {code.splitlines()[0]!r}"
        p = subprocess.Popen([*RUN[lang], code], cwd=tmp_path, env=_env(), text=True,
                             stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, start_new_session=True)
        try:
            out, err = p.communicate(timeout=HANG)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)   # the block and whatever it started
            p.communicate()
            pytest.fail(f"{what} was still running after {HANG} s", pytrace=False)
        if p.returncode:
            tail = "\n".join((err or out).splitlines()[-15:])
            pytest.fail(f"{what} exited {p.returncode}:\n{tail}", pytrace=False)
    after = snapshot()
    changed = sorted(p for p in before.keys() | after.keys() if before.get(p) != after.get(p))
    assert not changed, f"{doc.name}: its blocks wrote into the repository: {changed[:10]}"


def _tables():
    spec = importlib.util.spec_from_file_location("doc_tables", ROOT / "docs" / "tables.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_generated_numbers_are_those_of_their_files(reference):
    tables = _tables()
    results = tables.load()
    used = set()
    for doc in DOCUMENTS:
        text = doc.read_text()
        used |= {m.group(2) for m in tables.SPAN.finditer(text)}
        assert tables.render(text, results) == text, \
            f"{doc.name}: its generated numbers differ from docs/figures/*.json; run python docs/tables.py"
    assert used == set(tables.RENDER), "a rendering no page uses, or a page's key without one"
    # the files are the package's results: the 1-period gait is the independent reference's
    assert abs(results["periodic"]["cycle_SR"] - reference["SR"]) < 1e-9
    assert results["gait"]["period"] == 2 and results["sweeps"]["enlarged"]["step"] == 0.002


def test_a_sweeps_summary_reads_its_records():
    from pvpdw_cosim.plots.paper import sweep_summary
    recs = [{"value": v, "period": per, "fell": per == -1, "cycle_v": 1 - s * v, "cycle_SR": 0.01 + s * v,
             "cycle_T": 2.0, "cycle_steps": 1}
            for v, per, s in [(0.0, 1, 0.25), (0.1, 1, 0.25), (0.2, 1, 0.25), (0.3, None, 0.5),
                              (0.4, 2, 0.5), (0.5, 2, 0.5), (0.6, 2, 0.5), (0.7, -1, 0)]]
    meta = {"name": "s", "spec": {"fixed": {"R": 0.3}, "step": 0.1, "transient": 300, "record": 32}}
    s = sweep_summary((meta, recs))
    assert s["doubling"] == [0.2, 0.4] and s["fall"] == 0.7
    assert s["last_1_period"] == {"value": 0.2, "cycle_v": 0.95, "step_period": 2.0}
    assert abs(s["slopes"]["cycle_v_period_1"] + 0.25) < 1e-12 and abs(s["slopes"]["cycle_SR_period_2"] - 0.5) < 1e-12
    assert s["transitions"][-2:] == [(0.4, "period 2"), (0.7, "fell")]


def test_blocks_are_found():
    text = "a\n```sh\necho 1\n```\n```text\nout\n```\n  ```sh\nindented\n  ```\n```python\nx = 1\n```\n"
    assert blocks(text) == [("sh", "echo 1\n"), ("text", "out\n"), ("python", "x = 1\n")]
