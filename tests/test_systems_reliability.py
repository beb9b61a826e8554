"""Systems, SSP files and the masters under bad input: every outcome is a result or one line.

Findings of an adversarial round, each held here: communication steps that span heel strikes,
libcosim aborting the process (and leaving its folders), runs of unbounded size, Ctrl-C
losing the heel strikes computed, zip bombs, tampered archives, an archive overwritten by a
later `pvpdw system`. The archives are built without solving a gait (the biped's default
start state is the Table I gait; the controller's gains are zero), so they cost little.
"""
from __future__ import annotations

import contextlib
import io
import os
import re
import signal
import struct
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

import pytest
from test_properties import time_limit

from pvpdw_cosim.cli import main
from pvpdw_cosim.errors import DataError, InputError
from pvpdw_cosim.params import STATES, default_state
from pvpdw_cosim.systems import catalog, controllers, libcosim_run, master, ssp
from pvpdw_cosim.systems.master import Master

PVPDW = [sys.executable, "-m", "pvpdw_cosim.cli"]
BIPED = "resources/pvpdw_biped.fmu"


def _system() -> ssp.System:
    biped, sc = controllers.fmu_path("biped"), controllers.fmu_path("stepcontrol")
    comps = [ssp.Component("biped", biped, dict(zip(STATES, default_state(), strict=True)),
                           ssp.fmu_connectors(biped)),
             ssp.Component("stepcontrol", sc, {"dphi_max": 0.01}, ssp.fmu_connectors(sc))]
    conns = ([("biped", s, "stepcontrol", s) for s in catalog.STEP_SIGNALS]
             + [("stepcontrol", "dphi", "biped", "dphi")])
    return ssp.System("stabilized", comps, conns, "test system, zero gains")


@pytest.fixture(scope="module")
def archive(tmp_path_factory) -> Path:
    return ssp.write_ssp(_system(), tmp_path_factory.mktemp("ssp"))


@pytest.fixture
def tmp(tmp_path, monkeypatch) -> Path:
    """An empty temporary folder for this process and its children (to see leftovers)."""
    t = tmp_path / "tmp"
    t.mkdir()
    monkeypatch.setenv("TMPDIR", str(t))
    monkeypatch.setattr(tempfile, "tempdir", str(t))
    return t


def cli(*argv: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err), time_limit(120):
        try:
            code = main([str(a) for a in argv])
        except SystemExit as e:
            code = e.code
    return code, out.getvalue(), err.getvalue()


def one_line(code: int, err: str, *words: str) -> str:
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and lines[0].startswith("pvpdw: error: "), (code, err)
    for w in words:
        assert w in lines[0], (w, lines[0])
    return lines[0]


def tampered(src: Path, dst: Path, ssd=None, members: dict | None = None) -> Path:
    """A copy of an archive with its .ssd text edited and members replaced (None: dropped)."""
    members = members or {}
    with zipfile.ZipFile(src) as z, zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as out:
        for n in z.namelist():
            data = z.read(n)
            if n == ssp.SSD_NAME and ssd:
                data = ssd(data.decode()).encode()
            if n in members:
                if members[n] is None:
                    continue
                data = members[n](data)
            out.writestr(n, data)
    return dst


def fmu_edited(edits: dict):
    """A member editor for an FMU: its own members replaced (bytes) or dropped (None)."""
    def edit(data: bytes) -> bytes:
        out = io.BytesIO()
        with zipfile.ZipFile(io.BytesIO(data)) as z, zipfile.ZipFile(out, "w") as o:
            for n in z.namelist():
                if n in edits and edits[n] is None:
                    continue
                o.writestr(n, edits.get(n, z.read(n)))
            for n in set(edits) - set(z.namelist()):
                o.writestr(n, edits[n])
        return out.getvalue()
    return edit


def sub(pattern: str, repl: str):
    def edit(text: str) -> str:
        new = re.sub(pattern, repl, text, count=1)
        assert new != text, pattern
        return new
    return edit


# ---------------------------------------------------------------------------- 1. the step
@pytest.mark.parametrize("ordering", ["jacobi", "libcosim"])
@pytest.mark.parametrize("h", ["1e6", "100", "1e300"])
def test_a_communication_step_longer_than_the_exchange_allows_is_refused(archive, tmp, h, ordering):
    code, out, err = cli("cosim", archive, "--step", h, "--steps", "5", "--ordering", ordering)
    one_line(code, err, f"H = {float(h):g} s", f"longer than {master.MAX_COMM_STEP:g} s")
    assert out == "" and not list(tmp.iterdir())


def test_a_step_that_holds_two_heel_strikes_ends_the_run_with_an_error(archive, tmp, monkeypatch):
    """Heel strikes at 1.27, 2.55, 3.82 s: the step 2 .. 4 s holds the 2nd and 3rd; both
    masters say so instead of recording one of them."""
    monkeypatch.setattr(master, "MAX_COMM_STEP", 5.0)
    with ssp.SspFile(archive) as f, Master(f.system) as m, pytest.raises(InputError, match="heel strikes 2 to 3"):
        m.run(2.0, steps=3)
    with pytest.raises(InputError, match="heel strikes 2 to 3"):
        libcosim_run.run_libcosim(archive, 2.0, steps=3)
    assert not list(tmp.iterdir())


# ---------------------------------------------------------------------------- 2. libcosim
def test_libcosim_failures_are_one_line_and_leave_nothing(archive, tmp, tmp_path):
    hip = tampered(archive, tmp_path / "hip.ssp", ssd=sub(
        r'(<ssv:Parameter name="theta1_start">)', r'<ssv:Parameter name="y_hip_min"><ssv:Real value="0.99" />'
                                            r'</ssv:Parameter>\1'))
    bound = tampered(archive, tmp_path / "bound.ssp", ssd=sub(   # both copies of the parameter set
        r'(<ssv:Parameter name="dphi_max">\s*<ssv:Real value=")0.01', r'\g<1>7'), members={
        "resources/stabilized.ssv": lambda d: sub(r'(name="stepcontrol.dphi_max">\s*<ssv:Real value=")0.01',
                                                  r'\g<1>7')(d.decode()).encode()})
    conn = tampered(archive, tmp_path / "conn.ssp", ssd=sub(r'endConnector="dphi"', 'endConnector="nosuch"'))
    cases = [((archive, "--perturb", "10"), "start state has already fallen"),
             ((hip,), "y_hip_min = 0.99"),
             ((bound,), "dphi_max = 7 is outside its valid range"),
             ((conn,), "stepcontrol.dphi -> biped.nosuch: no such connector")]
    for args, words in cases:
        code, _, err = cli("cosim", *args, "--step", "0.01", "--steps", "2", "--ordering", "libcosim")
        one_line(code, err, words)
        assert not list(tmp.iterdir()), args


def test_a_failing_libcosim_child_is_one_line_and_its_folder_is_removed(tmp, tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    run = master.CosimRun("libcosim", 0.01)
    job = {"dir": str(empty), "step_ns": 10_000_000, "horizon_ns": 1e9, "steps": 1, "plant": "biped",
           "state": [], "values": [], "count": 0, "record": [], "inputs": []}
    end = libcosim_run._in_child(job, run, [], None)
    assert "cannot create the execution" in end["error"] and "\n" not in end["error"]
    end = libcosim_run._in_child({"dir": str(empty)}, run, [], None)   # the child raises
    assert end["error"] == "KeyError: 'step_ns'"
    assert not list(tmp.iterdir()) and run.steps == []


# ---------------------------------------------------------------------------- 3. size, Ctrl-C
@pytest.mark.parametrize("args, words", [
    (("--steps", "1000000000000", "--step", "0.01"), "steps = 1000000000000 must be from 0 to"),
    (("--stop", "1e300", "--step", "0.01"), "the stop time 1e+300 s must be > 0 and at most"),
    (("--step", "1e-9", "--steps", "1"), "more than 10000000"),
])
def test_work_of_unbounded_size_is_refused_up_front(archive, tmp, args, words):
    for ordering in ("jacobi", "libcosim"):
        code, out, err = cli("cosim", archive, *args, "--ordering", ordering)
        one_line(code, err, words)
        assert out == ""


@pytest.mark.parametrize("ordering", ["jacobi", "libcosim"])
def test_ctrl_c_keeps_the_heel_strikes_so_far(archive, tmp, ordering):
    p = subprocess.Popen(PVPDW + ["cosim", str(archive), "--step", "0.01", "--steps", "10000",
                                  "--ordering", ordering], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    lines = []
    for line in p.stdout:   # wait for the first heel strike's row
        lines.append(line)
        if re.match(r"^\s+1\s", line):
            break
    p.send_signal(signal.SIGINT)
    lines += p.stdout.read().splitlines()   # the rest, after what the loop's buffer holds
    err = p.stderr.read()
    p.wait(timeout=120)
    assert p.returncode == 130, err
    assert err.strip().splitlines()[-1] == "pvpdw: interrupted" and "Traceback" not in err
    rows = [ln for ln in lines if re.match(r"^\s+\d+\s+\d", ln)]
    summary = [ln for ln in lines if "heel strikes, t =" in ln]
    assert rows and summary and summary[0].startswith(f"{len(rows)} heel strikes") and "interrupted" in summary[0]
    assert len(rows) < 10000 and not list(tmp.iterdir())


# ---------------------------------------------------------------------------- 4. the archive
def _declare_size(path: Path, member: str, size: int) -> None:
    """Make the zip's headers declare `size` bytes for `member` (a bomb's header, no data)."""
    data = bytearray(path.read_bytes())
    name = member.encode()
    for sig, off in ((b"PK\x03\x04", 22), (b"PK\x01\x02", 24)):
        i = data.find(sig)
        while i >= 0:
            j = i + (30 if sig == b"PK\x03\x04" else 46)
            if data[j:j + len(name)] == name:
                data[i + off:i + off + 4] = struct.pack("<I", size)
            i = data.find(sig, i + 1)
    path.write_bytes(bytes(data))


def test_a_zip_bomb_is_refused_before_anything_is_extracted(archive, tmp, tmp_path):
    bomb = tmp_path / "bomb.ssp"
    with zipfile.ZipFile(archive) as z, zipfile.ZipFile(bomb, "w") as out:
        for n in z.namelist():
            out.writestr(n, z.read(n))
        out.writestr("resources/zeros.bin", b"0" * 16)
    _declare_size(bomb, "resources/zeros.bin", 4_000_000_000)
    with pytest.raises(DataError, match=r"unpacks to 3815 MiB \(its largest file, resources/zeros.bin"):
        ssp.SspFile(bomb)
    # one level down: an FMU in the archive that would unpack to 4 GB
    inner = tmp_path / "inner.fmu"
    with zipfile.ZipFile(archive) as z:
        inner.write_bytes(fmu_edited({"zeros.bin": b"0" * 16})(z.read(BIPED)))
    _declare_size(inner, "zeros.bin", 4_000_000_000)
    nested = tampered(archive, tmp_path / "nested.ssp", members={BIPED: lambda d: inner.read_bytes()})
    code, _, err = cli("cosim", nested, "--step", "0.01", "--steps", "1")
    one_line(code, err, f"component biped: {BIPED} unpacks to 3815 MiB")
    assert not list(tmp.iterdir())


def test_too_many_members_unsafe_names_and_hostile_xml_are_refused(archive, tmp, tmp_path, monkeypatch):
    with monkeypatch.context() as m:
        m.setattr(ssp, "MAX_MEMBERS", 2)
        with pytest.raises(DataError, match="4 files, more than an SSP archive may hold"):
            ssp.SspFile(archive)
    evil = tampered(archive, tmp_path / "evil.ssp")
    with zipfile.ZipFile(evil, "a") as z:
        z.writestr("../evil.txt", "x")
    laughs = ('<?xml version="1.0"?><!DOCTYPE l [<!ENTITY a "aaaaaaaaaa">'
              + "".join(f'<!ENTITY {c} "{("&" + p + ";") * 10}">' for p, c in zip("abcdefgh", "bcdefghi"))
              + ']><l>&i;</l>')
    xxe = '<?xml version="1.0"?><!DOCTYPE x [<!ENTITY e SYSTEM "file:///etc/passwd">]><x>&e;</x>'
    bad = [(evil, "unsafe member name '../evil.txt'")]
    for name, text in (("laughs", laughs), ("xxe", xxe)):
        bad.append((tampered(archive, tmp_path / f"{name}.ssp", ssd=lambda t, x=text: x),
                    "is not well-formed XML"))
    for path, words in bad:
        with pytest.raises(DataError, match=re.escape(words)):
            ssp.SspFile(path)
    ssd = tmp_path / "xxe.ssd"   # the schema check on its own does not read the file either
    ssd.write_text(xxe.replace("<x>&e;</x>", f'<ssd:SystemStructureDescription xmlns:ssd="{ssp.SSD}" '
                                             'version="1.0" name="&e;"/>'))
    with pytest.raises(DataError, match="external entity"):
        ssp.schema_problems(ssd)
    assert not list(tmp.iterdir())


# ---------------------------------------------------------------------------- 5. tampering
THETA1 = r'(<ssv:Parameter name="theta1_start">\s*<ssv:Real value=")[^"]+'


@pytest.mark.parametrize("case, words", [
    ("nan", "parameter theta1_start of biped: value 'nan' is not a finite number"),
    ("inf", "parameter theta1_start of biped: value 'inf' is not a finite number"),
    ("output", "biped.y_hip: a value is bound to an output variable"),
    ("base step", "osp:FixedStepAlgorithm has no baseStepSize"),
    ("guid", "fmi2Instantiate of pvpdw_biped.fmu failed: fmi2Instantiate: GUID"),
    ("binary", "pvpdw_biped.fmu has no loadable binary for this platform"),
    ("description", "pvpdw_biped.fmu is not a readable FMU"),
])
def test_a_tampered_archive_is_one_line_and_leaves_nothing(archive, tmp, tmp_path, case, words):
    edits = {
        "nan": dict(ssd=sub(THETA1, r"\g<1>nan")),
        "inf": dict(ssd=sub(THETA1, r"\g<1>inf")),
        "output": dict(ssd=sub(r'<ssv:Parameter name="theta1_start">', '<ssv:Parameter name="y_hip">')),
        "base step": dict(ssd=sub(r' baseStepSize="[^"]+"', "")),
        "guid": dict(members={BIPED: lambda d: fmu_edited({"modelDescription.xml": re.sub(
            rb'guid="\{.', b'guid="{X', zipfile.ZipFile(io.BytesIO(d)).read("modelDescription.xml"))})(d)}),
        "binary": dict(members={BIPED: fmu_edited({"binaries/linux64/pvpdw_biped.so": b"garbage" * 100})}),
        "description": dict(members={BIPED: fmu_edited({"modelDescription.xml": None})}),
    }[case]
    path = tampered(archive, tmp_path / "t.ssp", **edits)
    cwd = os.getcwd()
    code, out, err = cli("cosim", path, "--step", "0.01", "--steps", "2")
    one_line(code, err, words)
    assert str(tmp) not in err     # named by the archive, not by a temporary folder
    assert not list(tmp.iterdir()) and os.getcwd() == cwd


# ---------------------------------------------------------------------------- 6. first use
def test_an_existing_archive_is_not_replaced_without_force(tmp_path):
    (tmp_path / "stabilized.ssp").write_bytes(b"the l_T = 0.5 system")
    code, out, err = cli("system", "stabilized", "--out", tmp_path)   # refused before any solve
    one_line(code, err, "stabilized.ssp exists", "--force")
    assert (tmp_path / "stabilized.ssp").read_bytes() == b"the l_T = 0.5 system"
    with pytest.raises(InputError, match="exists"):
        ssp.write_ssp(_system(), tmp_path, replace=False)


def test_the_study_plan_is_what_its_parts_simulate(archive):
    """The progress bar's total per part is the heel strikes the part's runs report."""
    from pvpdw_cosim.systems import study
    size = study.StudySize(3)
    assert size.hs == [0.01, 0.005, 0.002] and len(size.lT) == 3 and size.lT[0] == -0.3
    assert study.StudySize().hs == list(study.FULL_HS) and study.StudySize().lT[1] == -0.28
    told = []
    with ssp.SspFile(archive) as f:
        r = study.hold(system=f.system, info={"controller": {"s_star": [0.0] * 3}, "cycle_SR": 1.0},
                       n_steps=5, window=(1, 5), tally=told.append)
    assert sum(told) == r["steps_closed"] + r["steps_open"] == 10
    for bad in (0, -1, 2.5, True, "3"):
        with pytest.raises(InputError, match="points"):
            study.StudySize(bad)


# ---------------------------------------------------------------------------- 7. the API
def test_api_arguments_are_checked_with_their_names(archive):
    bad_runs = [dict(h=float("nan"), steps=1), dict(h="0.01", steps=1), dict(h=0.01, steps=True),
                dict(h=0.01, steps=1.5), dict(h=0.01), dict(h=0.01, stop=float("inf")),
                dict(h=0.01, steps=1, perturb=float("nan")), dict(h=0.01, steps=1, perturb="x")]
    with ssp.SspFile(archive) as f, Master(f.system) as m:
        for kw in bad_runs:
            with pytest.raises(InputError):
                m.run(**kw)
        with pytest.raises(InputError, match="schedule"):
            m.run(0.01, steps=1, schedule=3)
        with pytest.raises(InputError, match="biped.u2_ext = 'x'"):
            m.run(0.01, steps=1, schedule=lambda t: {("biped", "u2_ext"): "x"})
        with pytest.raises(InputError, match="not .component, variable."):
            m.run(0.01, steps=1, schedule=lambda t: {"u2_ext": 1.0})
        for args, words in [((None,), "not NoneType"), ((f.system, "sideways"), "unknown ordering"),
                            ((f.system, "jacobi", ["biped"]), "not a permutation")]:
            with pytest.raises(InputError, match=words):
                Master(*args)
    with pytest.raises(InputError, match="SSP file is a path"):
        ssp.SspFile(3)
    for kw, words in [(dict(name=3), "unknown system"), (dict(name="pvpdw", overrides=[1]), "mapping"),
                      (dict(name="stabilized", dphi_max=float("nan")), "dphi_max"),
                      (dict(name="stabilized", dphi_max="a"), "dphi_max"),
                      (dict(name="pvpdw", step_size=1e300), "step_size"),
                      (dict(name="pvpdw", step_size=1e-12), "step_size"),
                      (dict(name="pvpdw", dphi_max=0.02), "has none")]:
        with pytest.raises(InputError, match=words):
            catalog.make_system(**kw)


def test_a_system_its_biped_would_refuse_is_not_made():
    """make_system ends with an initialization (catalog._starts): y_hip_min above the gait's
    hip height is refused when the archive would be written, not when it is run."""
    from pvpdw_cosim.errors import FMUError
    system = _system()
    system.components[0].parameters["y_hip_min"] = 0.99
    with pytest.raises(FMUError, match="start state has already fallen.*y_hip_min = 0.99"):
        catalog._starts(system)
    assert catalog._starts(_system()).name == "stabilized"
