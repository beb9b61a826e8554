"""The master's early-return mode (issue 18): the stabilized system with the FMI 3.0 biped
against the one-FMU closed loop, the mode's notice for an FMU that does not offer it, bad H,
and docs/systems.md's numbers against the study's file."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from pvpdw_cosim.cli import main
from pvpdw_cosim.errors import InputError
from pvpdw_cosim.systems.catalog import make_system
from pvpdw_cosim.systems.early_return import closed_loop, step_law
from pvpdw_cosim.systems.master import Master
from pvpdw_cosim.systems.ssp import write_ssp

N, EPS = 8, 1e-3


@pytest.fixture(scope="module")
def system3():
    return make_system("stabilized", fmi_version=3)[0]


@pytest.fixture(scope="module")
def system2():
    return make_system("stabilized")[0]


@pytest.fixture(scope="module")
def reference(system3):
    return closed_loop(system3, N, EPS)


def _err(run, ref, key: str) -> float:
    assert len(run.steps) == N and not run.fell
    return float(np.max(np.abs(np.array(run.column(key)) - np.array([s[key] for s in ref]))))


@pytest.mark.parametrize("h", [0.1, 0.01])
def test_early_return_gives_the_one_fmu_closed_loop_to_1e_9(system3, reference, h):
    with Master(system3, early_return=True) as m:
        on = m.run(h, steps=N, perturb=EPS)
        again = m.run(h, steps=N, perturb=EPS)   # the same master, run again: the same numbers
    assert on.early_return and on.notice is None
    assert _err(on, reference, "t_impact") < 1e-9
    assert _err(on, reference, "dphi") < 1e-9
    assert on.column("t_impact") == again.column("t_impact")
    # the controller acted: dphi is not the held gait's 0, and it is the law of the state
    law = step_law(system3.component("stepcontrol").parameters)
    s = on.steps[0]["state_plus"]
    assert on.steps[1]["dphi"] == pytest.approx(law([s[0], s[2], s[3]]), abs=1e-12)
    assert abs(on.steps[0]["dphi"]) > 1e-4


def test_without_early_return_the_error_is_larger_and_shrinks_with_h(system3, reference):
    err = {}
    for h in (0.1, 0.01):
        for mode in (True, False):
            with Master(system3, early_return=mode) as m:
                run = m.run(h, steps=N, perturb=EPS)
            assert run.early_return is mode
            err[h, mode] = _err(run, reference, "t_impact")
    for h in (0.1, 0.01):
        assert err[h, False] > 100 * err[h, True]
    assert err[0.1, False] > 3 * err[0.01, False]   # first order in H without early return


def test_an_fmu_without_early_return_runs_the_old_mode_with_a_notice(system2, tmp_path, capsys):
    with Master(system2, early_return=True) as m:
        asked = m.run(0.05, steps=3, perturb=EPS)
    with Master(system2) as m:
        old = m.run(0.05, steps=3, perturb=EPS)
    assert not asked.early_return and old.notice is None
    assert asked.notice == ("biped: pvpdw_biped.fmu is an FMI 2.0 FMU that does not return early from "
                            "a step: the run goes without early return, heel strikes seen at "
                            "communication points")
    assert asked.column("t_impact") == old.column("t_impact")
    path = write_ssp(system2, tmp_path)
    assert main(["cosim", str(path), "--step", "0.05", "--steps", "2", "--early-return"]) == 0
    err = capsys.readouterr().err
    assert err == f"pvpdw: notice: {asked.notice}\n"


def test_a_fall_ends_the_run_as_a_fall_in_both_modes(system2, system3):
    """A torque pulse of 200 N m on the swing leg from t = 0 throws the biped over within
    0.3 s: the run ends there (fell, the FMU's reason), with or without early return, FMI 3.0
    or 2.0, at the same time (started on the gait, the controller's dphi is 0 until a heel strike)."""
    def pulse(t):
        return {("biped", "u2_ext"): 200.0 if t < 0.3 - 1e-9 else 0.0}
    ends = []
    for system, mode in ((system3, True), (system3, False), (system2, None)):
        with Master(system, early_return=mode) as m:
            run = m.run(0.01, steps=3, schedule=pulse)
        assert run.fell and not run.steps and "fell" in run.reason and run.early_return is bool(mode)
        ends.append(run.end_time)
    assert min(ends) > 0.05 and max(ends) < 0.3 and max(ends) - min(ends) < 1e-6


@pytest.mark.parametrize("h, message", [
    (0.2, "the communication step H = 0.2 s is longer than 0.1 s"),
    (0.0, "the communication step H = 0.0: a step size is a finite number of seconds > 0"),
    (math.nan, "the communication step H = nan: a step size is a finite number of seconds > 0"),
])
def test_bad_h_is_refused_as_without_early_return(system3, h, message):
    for mode in (True, False):
        with Master(system3, early_return=mode) as m, pytest.raises(InputError, match=message):
            m.run(h, steps=2)


def test_bad_early_return_value_and_libcosim_with_early_return(system3, tmp_path, capsys):
    with pytest.raises(InputError, match="early_return must be None, True or False, not 'yes'"):
        Master(system3, early_return="yes")
    path = write_ssp(system3, tmp_path)
    assert main(["cosim", str(path), "--step", "0.1", "--steps", "2", "--ordering", "libcosim",
                 "--early-return"]) == 2
    assert capsys.readouterr().err == ("pvpdw: error: libcosim (--ordering libcosim) runs without early "
                                       "return; the package's master (jacobi, gauss-seidel) uses it\n")


def _sci(x: float) -> str:
    return f"{x:.1e}".replace("e-0", "e-").replace("e+0", "e+")


def test_docs_systems_md_quotes_the_early_return_study():
    """docs/systems.md's early-return numbers are docs/figures/early_return.json's (what
    `pvpdw system-study --part early-return --out docs/figures` wrote at full size)."""
    root = Path(__file__).resolve().parents[1]
    doc = " ".join((root / "docs" / "systems.md").read_text().split())
    d = json.loads((root / "docs" / "figures" / "early_return.json").read_text())
    e = d["errors"]
    want = ["| H [s] | " + " | ".join(f"{h:g}" for h in d["h"]) + " |"]
    want += [f"| {label} | " + " | ".join(_sci(x) for x in e[mode][q]) + " |"
             for mode, label0 in (("on", "early return"), ("off", "no early return"))
             for q, label in ((
                 "t_impact", f"{label0}, heel-strike times [s]"), ("dphi", f"{label0}, dphi [rad]"))]
    want += [f"tol = {t['tol']:.0e}: {_sci(t['t_impact'])} s".replace("e-0", "e-") for t in d["tolerance"]]
    want.append(f"The part took {d['seconds_total']:.0f} s on the 2-core machine at load average "
                f"{d['machine']['load_average_at_start'][0]:.1f}")
    missing = [w for w in want if w not in doc]
    assert not missing, missing
