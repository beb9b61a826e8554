"""The largest Lyapunov exponent (robustness.lyapunov) and the doubling cascade's ratios
(periodic.cascade): identities and two independent computations."""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from pvpdw_cosim import presets
from pvpdw_cosim.errors import GaitNotFound, InputError
from pvpdw_cosim.periodic.cascade import cascade
from pvpdw_cosim.robustness.lyapunov import largest_exponent


@pytest.fixture(scope="module")
def slope():
    """table1-slope: a stable 1-period gait whose largest multiplier is real (-0.5917, the
    next pair |0.43|), so the one-vector estimate converges geometrically."""
    from pvpdw_cosim.periodic import solve_periodic_gait
    p = presets.values("table1-slope")
    return p, solve_periodic_gait(1, p)


def test_on_a_stable_1_period_gait_it_is_log_of_the_largest_multiplier(sim, slope):
    p, gait = slope
    expected = float(np.log(np.max(np.abs(gait.multipliers))))
    r = largest_exponent(p, steps=15, discard=60, align=40, sim=sim)
    assert r.exponent < 0
    assert r.exponent == pytest.approx(expected, abs=1e-4)


def test_fmu_differences_and_collocation_jacobians_agree(sim, slope):
    p, _ = slope
    a = largest_exponent(p, steps=4, discard=3, align=0, sim=sim, method="fmu")
    b = largest_exponent(p, steps=4, discard=3, align=0, sim=sim, method="collocation")
    # the same orbit and start vector: the running estimates agree step by step
    np.testing.assert_allclose(a.running, b.running, rtol=0, atol=1e-6)
    assert a.end_state == pytest.approx(b.end_state, abs=1e-8)


def test_on_the_table_i_2_period_gait_it_is_half_the_log_of_its_largest_multiplier(sim):
    from pvpdw_cosim.periodic import solve_periodic_gait
    g = solve_periodic_gait(2, {})
    expected = 0.5 * float(np.log(np.max(np.abs(g.multipliers))))   # per step of a 2-step cycle
    r = largest_exponent({}, steps=40, discard=80, align=20, sim=sim)
    assert r.exponent == pytest.approx(expected, abs=0.05)   # a complex pair: O(1/n) wobble
    assert r.exponent < 0


def test_a_fall_and_bad_input_are_named(sim):
    with pytest.raises(GaitNotFound, match="falls in the transient"):
        largest_exponent({"l_T": 0.3474, "R": 0.3}, steps=2, discard=5, sim=sim)
    with pytest.raises(InputError, match="method must be one of fmu, collocation"):
        largest_exponent({}, method="qr", sim=sim)
    with pytest.raises(InputError, match="steps"):
        largest_exponent({}, steps=0, sim=sim)


def test_cascade_ratios_follow_the_definition():
    pts = [(1, 0.1), (2, 0.5), (4, 0.6), (8, 0.62), (2, 0.9), (16, 0.624)]
    out = cascade([{"type": "PD", "period": k, "param": v} for k, v in pts]
                  + [{"type": "fold", "period": 32, "param": 0.7}])
    assert [d["period"] for d in out["doublings"]] == [1, 2, 4, 8, 16]
    assert out["ratios"] == pytest.approx([0.4 / 0.1, 0.1 / 0.02, 0.02 / 0.004])
    assert out["accumulation"] == pytest.approx(0.624 + 0.004 / (5 - 1))


def test_the_command_prints_json_and_refuses_a_fall_in_one_line():
    ok = subprocess.run([sys.executable, "-m", "pvpdw_cosim.cli", "lyapunov", "--preset", "table1-slope",
                         "--steps", "3", "--discard", "5", "--align", "2", "--json"],
                        capture_output=True, text=True)
    assert ok.returncode == 0, ok.stderr
    out = json.loads(ok.stdout)
    assert out["steps"] == 3 and len(out["running"]) == 3 and np.isfinite(out["exponent"])
    bad = subprocess.run([sys.executable, "-m", "pvpdw_cosim.cli", "lyapunov", "--param", "l_T=0.3474",
                          "--param", "R=0.3", "--steps", "2", "--discard", "5"], capture_output=True, text=True)
    assert bad.returncode == 2
    assert bad.stderr.strip().splitlines()[-1].startswith("pvpdw: error: the walker falls in the transient")


def test_ctrl_c_in_a_sweep_keeps_the_values_so_far_and_a_single_value_is_pointed_to_param(
        tmp_path, monkeypatch, capsys):
    """Ctrl-C during the second value of `pvpdw lyapunov --grid`: status 130, lyapunov.json
    written with the first value and `interrupted`; one value in --grid names --param."""
    import pvpdw_cosim.robustness.lyapunov as lyap
    from pvpdw_cosim.cli import main
    calls = []
    real = lyap.largest_exponent

    def interrupt_second(*args, **kw):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(*args, **kw)

    monkeypatch.setattr(lyap, "largest_exponent", interrupt_second)
    code = main(["lyapunov", "--preset", "table1-slope", "--grid", "l_T=0.3,0.29,0.28", "--steps", "3",
                 "--discard", "5", "--align", "2", "--out", str(tmp_path)])
    assert code == 130 and "pvpdw: interrupted" in capsys.readouterr().err
    data = json.loads((tmp_path / "lyapunov.json").read_text())
    assert data["interrupted"] and [p["value"] for p in data["points"]] == [0.3]
    assert (tmp_path / "lyapunov.png").stat().st_size > 0
    assert main(["lyapunov", "--grid", "l_T=0.3", "--out", str(tmp_path / "one")]) == 2
    assert "give --param l_T=V" in capsys.readouterr().err
