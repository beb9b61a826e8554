"""The gait sensitivity norm and the floor-step limits (issue 19) on Table I."""
from __future__ import annotations

import json

import numpy as np
import pytest

from pvpdw_cosim.cli import main
from pvpdw_cosim.robustness import fmu_gsn, linear_gsn, stable_gait
from pvpdw_cosim.robustness.gsn import _step_start, mf_params
from pvpdw_cosim.robustness.limits import survives


@pytest.fixture(scope="module")
def table1_gait():
    return stable_gait({})


def test_table1_stable_gait_is_the_two_period_one(table1_gait):
    """MODEL.md: Table I's 1-period gait is a flip (largest |multiplier| 1.577); the stable
    gait there is the 2-period one."""
    gait, tried = table1_gait
    assert tried[0]["period"] == 1 and not tried[0]["stable"]
    assert tried[0]["max_abs_multiplier"] == pytest.approx(1.577, abs=5e-4)
    assert gait.k == 2 and gait.stable


def test_linearized_and_fmu_gsn_agree(sim, table1_gait):
    """Two independent computations of the GSN: the collocation's step sensitivities and the
    FMU's central differences (h = 4e-6 m and 2e-6 m, extrapolated; tol 1e-13) agree to 1e-6
    for both phases of the 2-period gait; each indicator derivative to 1e-5 (the differences'
    noise, about 1.3e-6 where the derivative itself has decayed to 0, adds in squares)."""
    gait, _ = table1_gait
    for phase in (0, 1):
        lin, fd = linear_gsn(gait, phase=phase), fmu_gsn(sim, gait, phase=phase)
        assert fd["gsn"] == pytest.approx(lin["gsn"], abs=1e-6)
        assert np.allclose(fd["dT"], lin["dT"], rtol=0, atol=1e-5)
        assert np.allclose(fd["dalpha"], lin["dalpha"], rtol=0, atol=1e-5)
        assert abs(lin["dT"][-1]) < 1e-6 * abs(lin["dT"][1])   # the stable gait forgets the step


def test_cli_gsn_reports_the_unstable_gait_and_a_bisected_step_limit(sim, table1_gait, capsys):
    """`pvpdw gsn --json` on a small scan: the 1-period gait is reported unstable without a
    number; each limit survives while the first failure, at most the bisection's resolution
    (1e-8 m) further, falls."""
    assert main(["gsn", "--json", "--steps", "20", "--survive", "50", "--scan-step", "0.002",
                 "--scan-to", "0.006"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert "1-period gait is unstable" in out["unstable"][0]
    assert out["stable_gait"]["period"] == 2 and out["gsn"] > 0
    gait, _ = table1_gait
    phase = out["phases"][0]
    start = tuple(float(v) for v in _step_start(gait, 0))
    for key, sign in (("max_step_down", -1), ("max_step_up", 1)):
        edge = phase[key]
        assert edge is not None and 0 < edge < 0.006
        assert survives(sim, start, mf_params(gait), sign * edge)
        assert not survives(sim, start, mf_params(gait), sign * (edge + phase["resolution"]))


def test_cli_gsn_refuses_bad_input(capsys):
    with pytest.raises(SystemExit) as e:
        main(["gsn", "--steps", "0"])
    assert e.value.code == 2
    assert "pvpdw: error:" in capsys.readouterr().err
