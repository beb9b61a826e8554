"""Robustness of the FMI layer: random sequences of FMI calls, run in a subprocess so that a
crash or a hang is a test failure and not a dead pytest; and the basics of conformance.

The fixed seed always runs; PVPDW_FUZZ_SEED=<n> adds a run with that seed.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest
from fmpy.validation import validate_fmu

from pvpdw_cosim.conformance.fuzz import DEFAULT_SEED, SEED_ENV

N_CALLS = 20000
SEEDS = [DEFAULT_SEED] + ([int(os.environ[SEED_ENV])] if os.environ.get(SEED_ENV) else [])


def run_fuzzer(fmu_path, seed, calls=N_CALLS, library=None, env=None) -> dict:
    cmd = [sys.executable, "-m", "pvpdw_cosim.cli", "fuzz", "--fmu", str(fmu_path), "--seed", str(seed),
           "--calls", str(calls)]
    if library:
        cmd += ["--library", str(library)]
    try:
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=env)
    except subprocess.TimeoutExpired:
        pytest.fail(f"the fuzzer (seed {seed}) hung: no result after 300 s")
    if r.returncode < 0:
        pytest.fail(f"the fuzzer (seed {seed}) crashed with signal {-r.returncode}:\n{r.stderr[-3000:]}")
    try:
        summary = json.loads(r.stdout)
    except json.JSONDecodeError:
        pytest.fail(f"the fuzzer (seed {seed}) ended with code {r.returncode} and no summary:\n{r.stderr[-3000:]}")
    assert r.returncode == (1 if summary["n_violations"] else 0)
    return summary


def check_summary(s: dict) -> None:
    assert s["n_violations"] == 0, "\n".join(s["violations"])
    assert s["calls"] >= 10_000
    assert s["functions_called"] == s["functions"] == 44
    st = s["statuses"]
    errors = sum(v.get("error", 0) for v in st.values())
    assert errors > 0.2 * s["calls"], "the fuzzer should reach the error paths often"
    # ... and the working paths too
    n = s["calls"] / 10_000
    assert st["fmi2DoStep"].get("ok", 0) > 100 * n
    assert st["fmi2GetDerivatives"].get("ok", 0) > 5 * n
    assert st["fmi2DeSerializeFMUstate"].get("ok", 0) > 10 * n
    assert st["fmi2DeSerializeFMUstate"].get("error", 0) > 10 * n
    assert s["slowest_call"]["seconds"] < 5.0


@pytest.mark.parametrize("seed", SEEDS)
def test_fuzz_fmi_calls(fmu_path, seed):
    check_summary(run_fuzzer(fmu_path, seed))


def test_fuzz_under_address_sanitizer(fmu_path):
    """The same calls against a build with AddressSanitizer + UBSan: no hidden invalid access."""
    if not sys.platform.startswith("linux"):
        pytest.skip("LD_PRELOAD of the sanitizer runtimes is Linux-only")
    from pvpdw_cosim.conformance.memcheck import sanitizer_runtime
    rt = [sanitizer_runtime(lib) for lib in ("libasan.so", "libubsan.so")]
    if not all(rt):
        pytest.skip("the compiler's sanitizer runtimes (libasan, libubsan) are not installed")
    from pvpdw_cosim.export.ctree import ensure_build
    lib = ensure_build("asan")["library"]
    env = dict(os.environ, LD_PRELOAD=":".join(rt), ASAN_OPTIONS="detect_leaks=0:halt_on_error=1",
               UBSAN_OPTIONS="halt_on_error=1:print_stacktrace=1")
    check_summary(run_fuzzer(fmu_path, DEFAULT_SEED + 1, library=lib, env=env))


def _self_test(fmu_path) -> dict:
    # in a subprocess: the fuzzer registers its logger with fmpy's process-global logger proxy
    r = subprocess.run([sys.executable, "-m", "pvpdw_cosim.cli", "fuzz", "--fmu", str(fmu_path), "--self-test"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    return json.loads(r.stdout)


def test_the_checker_can_fail(fmu_path):
    """An error whose message is lost, and a status that is no fmi2Status, are violations;
    the real call (an error with its message) is not."""
    out = _self_test(fmu_path)
    assert out["swallowed"] == 1 and out["invalid"] == 1
    real = out["real_error_with_message"]
    assert real["status"] == 3 and real["violations"] == 0 and real["messages"]


# ---------------------------------------------------------------------------- conformance basics
def test_model_description_passes_fmpy_validate(fmu_path):
    assert validate_fmu(str(fmu_path)) == []
    r = subprocess.run([sys.executable, "-m", "fmpy.cli", "validate", str(fmu_path)], capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr


def test_wrong_guid_returns_null_with_a_message(fmu_path):
    out = _self_test(fmu_path)
    assert out["wrong_guid"]["handle"] is None
    msgs = out["wrong_guid"]["messages"]
    assert any(st == 3 and "00000000-1111-2222-3333-444444444444" in m and out["guid"] in m for st, m in msgs), msgs
    assert out["right_guid"] is True
