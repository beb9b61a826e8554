"""Property tests (Hypothesis) over what users pass: every outcome is a result or one clear error.

Random parameter names (real ones and made-up ones), values of every type (numbers in and out
of range, NaN, infinities, Booleans, strings, None, lists), step counts, states and inputs go
to the Python API and to the CLI. An outcome is either a result with no NaN where it claims a
gait, or a `PvpdwError` (one line from the CLI, status 2). Nothing else: no other exception,
no traceback, no hang (each case runs under an alarm).
"""
from __future__ import annotations

import contextlib
import io
import json
import math
import signal

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pvpdw_cosim.cli import main
from pvpdw_cosim.errors import PvpdwError
from pvpdw_cosim.model.variables import load

NAMES = [v.name for v in load().model_parameters]
LIMIT = 60   # seconds for one case

names = st.one_of(st.sampled_from(NAMES), st.text(min_size=0, max_size=6))
numbers = st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                    st.floats(min_value=-2, max_value=2), st.integers(-10**6, 10**6))
values = st.one_of(numbers, st.booleans(), st.none(), st.text(max_size=8),
                   st.lists(st.floats(), max_size=2), st.sampled_from(["true", "false", "nan", "1e-3"]))
plausible = st.dictionaries(st.sampled_from(["l_T", "R", "phi", "m_T", "psi", "tol", "pvpdw_on"]),
                            st.one_of(st.floats(-0.2, 0.5), st.sampled_from([1e-8, "false", True])),
                            max_size=3)   # mostly in range, so that runs happen too
param_dicts = st.one_of(st.dictionaries(names, values, max_size=3), plausible)
counts = st.one_of(st.integers(-2, 3), st.floats(-1, 3), st.text(max_size=2), st.none(), st.booleans())
states = st.one_of(st.none(), st.lists(numbers, min_size=0, max_size=5),
                   st.just((-0.2486345211, 0.2486345211, 0.6743433248, 0.6850429924)))
inputs = st.one_of(st.just((0.0, 0.0)), st.lists(numbers, min_size=0, max_size=3))
tols = st.one_of(st.none(), numbers, st.sampled_from([1e-8, 1e-4]))


@contextlib.contextmanager
def time_limit(seconds: int):
    def alarm(signum, frame):
        raise TimeoutError(f"a case took more than {seconds} s (a hang)")
    old = signal.signal(signal.SIGALRM, alarm)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


def _finite_steps(run) -> bool:
    return all(math.isfinite(v) for s in run.steps for k, v in s.items() if isinstance(v, float))


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(n=counts, params=param_dicts, state=states, u_ext=inputs, tol=tols)
def test_api_gives_a_result_or_one_clear_error(sim, n, params, state, u_ext, tol):
    with time_limit(LIMIT):
        try:
            run = sim.run_steps(n, params=params, state=state, u_ext=u_ext, tol=tol)
        except PvpdwError as e:
            assert str(e).strip() and "\n" not in str(e).strip()
            return
    assert isinstance(n, int) and n >= 0
    assert len(run.steps) <= n
    assert _finite_steps(run), "a step record holds NaN or infinity"
    if not run.fell:
        assert len(run.steps) == n and all(math.isfinite(x) for x in run.state)
    else:
        assert run.reason


def _assignment(name: str, value) -> str:
    return f"{name}={value}"


cli_params = st.lists(st.builds(_assignment, names, values), max_size=3)


def _run_cli(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err), time_limit(LIMIT):
        try:
            code = main(argv)
        except SystemExit as e:   # argparse's usage errors
            code = e.code
    return code, out.getvalue(), err.getvalue()


def _check_cli_outcome(code: int, out: str, err: str) -> dict | None:
    assert code in (0, 1, 2), (code, err)
    if code == 2:
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("pvpdw: error: "), err
        return None
    assert "Traceback" not in err
    return json.loads(out)   # --json: plain JSON, NaN refused by the parser below


def _no_nan(obj) -> bool:
    if isinstance(obj, float):
        return math.isfinite(obj)
    if isinstance(obj, dict):
        return all(_no_nan(v) for v in obj.values())
    if isinstance(obj, list):
        return all(_no_nan(v) for v in obj)
    return True


@settings(max_examples=40, deadline=None)
@given(items=cli_params, transient=st.sampled_from(["0", "3", "-1", "x", "1e3"]),
       tol=st.sampled_from([None, "1e-8", "0", "1", "nan", "inf", "abc"]))
def test_gait_command_gives_a_result_or_one_line(items, transient, tol):
    argv = ["gait", "--json", "--record", "4", "--transient", transient, "--max-transient", "10",
            "--approach", "never"]
    for item in items:
        argv += ["--param", item]
    if tol is not None:
        argv += ["--tol", tol]
    code, out, err = _run_cli(argv)
    g = _check_cli_outcome(code, out, err)
    if g is None:
        return
    assert json.loads(out, parse_constant=lambda c: pytest.fail(f"{c} in the JSON")) == g
    if not g["fell"] and not g["no_gait"] and g["period"]:
        assert _no_nan(g["steps"]) and math.isfinite(g["cycle_SR"])


@settings(max_examples=25, deadline=None)
@given(items=cli_params, period=st.sampled_from(["1", "2", "0", "3", "32", "-1", "x"]))
def test_periodic_command_gives_a_result_or_one_line(items, period):
    argv = ["periodic", "--json", "--period", period, "--elements", "12"]
    for item in items:
        argv += ["--param", item]
    code, out, err = _run_cli(argv)
    g = _check_cli_outcome(code, out, err)
    if g is not None:
        assert code == 0 and _no_nan(g["steps"]) and _no_nan(g["multipliers"])
        assert min(min(s["alpha"], s["alpha_prev"]) for s in g["steps"]) >= 1e-3
