"""The energy-tracking controller, the energy budget of a gait's steps, and the closed loop's
fitted multipliers (issue 19)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from pvpdw_cosim import params
from pvpdw_cosim.errors import InputError
from pvpdw_cosim.model import biped, controllers
from pvpdw_cosim.model.variables import load

STABLE = {"R": 0.3, "l_T": 0.1}     # a stable 1-period gait of the open loop


def law_params(over=None, E_star=3.0, k_E=0.02, dphi_max=0.01) -> np.ndarray:
    p = params.full(over)
    t = load(controllers.ENERGY_TRACK_TABLE)
    extra = {"E_star": E_star, "k_E": k_E, "dphi_max": dphi_max}
    return np.array([float(extra[n]) if n in extra else float(p[n]) for n in t.names("parameter")])


def reference(theta_h: np.ndarray, E_star: float, over=None) -> np.ndarray:
    p = params.full(over)
    M, l = params.total_mass(p), p["a"] + p["b"]
    return E_star + M * p["g"] * math.tan(p["phi"]) * (p["R"] * theta_h / 2 + (l - p["R"]) * np.sin(theta_h / 2))


def test_on_the_reference_the_law_commands_the_pvpdw_torque():
    f = controllers.energy_track_functions()["output"]
    pv = law_params()
    law = controllers.pvpdw_law_functions()["output"]
    pl = np.array([float(params.full()[n]) for n in load(controllers.PVPDW_LAW_TABLE).names("parameter")])
    for th in np.linspace(-0.6, 0.6, 13):
        dphi, err = np.asarray(f([th, reference(np.array(th), 3.0)], pv)).ravel()
        assert abs(err) < 1e-12 and abs(dphi) < 1e-12
        # the biped's law with this offset is the PVPDW law's torque (Eq. 20)
        P = biped.Params(**{k: float(v) for k, v in params.full().items() if k in biped.Params.__dataclass_fields__})
        u1, _ = biped.control(np.array([th, 0.0]), np.array([0.0, 0.0, dphi]), P)
        assert float(u1) == pytest.approx(float(np.asarray(law([th], pl))[0, 0]), rel=1e-13)


def test_the_torque_is_bounded_and_finite_over_a_walk_and_any_error(sim):
    """Over a simulated walk (thetaH, E every 10 ms), and with E off by up to 1e6 J, |dphi| <
    dphi_max, so u1 <= M g tan(phi + dphi_max) l: no division, no singularity."""
    run = sim.run(n_steps=4, params=STABLE, series_dt=0.01)
    th, E = run.series["thetaH"], run.series["E"]
    f = controllers.energy_track_functions()["output"]
    p = params.full(STABLE)
    bound = params.total_mass(p) * p["g"] * math.tan(p["phi"] + 0.01) * (p["a"] + p["b"])
    for shift in (0.0, -50.0, 50.0, -1e6, 1e6):
        y = np.asarray(f(np.vstack([th, E + shift]), law_params(STABLE, E_star=float(E[0]))))
        assert np.all(np.isfinite(y)) and np.all(np.abs(y[0]) <= 0.01)
        u1 = p["pvpdw_on"] * params.total_mass(p) * p["g"] * np.tan(p["phi"] + y[0]) * \
            (p["R"] + (p["a"] + p["b"] - p["R"]) * np.cos(th / 2))
        assert np.all(np.abs(u1) <= bound)
    # the error's sign sets the command's: energy missing -> a steeper virtual slope
    y = np.asarray(f(np.vstack([th, E - 1.0]), law_params(STABLE, E_star=float(E[0]))))
    assert np.all(y[0][y[1] > 0] > 0)


@pytest.fixture(scope="module")
def energy_walk():
    from pvpdw_cosim.robustness.closed_loop import energy_system
    from pvpdw_cosim.systems.master import Master
    system, info = energy_system(STABLE)
    system.component("biped").parameters["tol"] = 1e-12
    with Master(system) as m:
        run = m.run(0.01, steps=8, perturb=1e-2)
    return system, info, run


def test_the_closed_loop_balances_energy_at_every_step(energy_walk):
    """Input work - heel-strike loss = change of E between strikes (E from the model's energy
    function on the recorded post-impact states; work and loss from the FMU's records)."""
    from pvpdw_cosim.systems.energy_track import energies
    _, _, run = energy_walk
    p = params.vector(STABLE)
    assert not run.fell and len(run.steps) == 8
    E_prev = energies(run.start_state, p)[0]
    for s in run.steps:
        E = energies(s["state_plus"], p)[0]
        assert abs(s["dE"] - s["E_loss"] - (E - E_prev)) < 1e-9 * abs(E)
        assert abs(s["dphi"]) < 0.01
        E_prev = E
    assert max(abs(s["dphi"]) for s in run.steps) > 1e-4   # the controller acted


def test_the_reference_is_one_number_for_the_whole_gait():
    """E - M g tan(phi) Xhat is the same just after the impact and just before the next one
    on a PVPDW gait (Eq. 21: the step restores what the impact loses)."""
    from pvpdw_cosim.periodic import solve_periodic_gait
    from pvpdw_cosim.systems.energy_track import energies
    g = solve_periodic_gait(1, {})
    before = energies(g.steps[0]["state_minus"], g.p)[1]
    after = energies(g.state_plus, g.p)[1]
    assert before == pytest.approx(after, abs=1e-8)


def test_the_budget_sums_to_each_step_and_to_the_cycle_sr(sim):
    """Table I's 2-period gait: W+ + W- - loss = the change of E (energy function), W+ - W- =
    the FMU's absolute work of the same step, SR = tan(phi) + 2 sum|W-| / (M g sum dX)."""
    from pvpdw_cosim.periodic import solve_periodic_gait
    from pvpdw_cosim.robustness.energy import gait_budget
    g = solve_periodic_gait(2, {})
    b = gait_budget(g)
    run = sim.run_steps(2, state=g.state_plus, tol=1e-12)
    for s, r in zip(b["steps"], run.steps, strict=True):
        assert abs(s["balance"]) < 1e-7
        assert s["W_pos"] - s["W_neg"] == pytest.approx(r["abs_work"], abs=1e-6)
        assert s["W_pos"] + s["W_neg"] == pytest.approx(r["dE"], abs=1e-6)
        assert s["E_loss"] == pytest.approx(r["E_loss"], abs=1e-6)
    assert b["cycle_SR"] == pytest.approx(b["tan_phi"] + b["SR_excess"], rel=1e-9)
    strong, weak = sorted(b["steps"], key=lambda s: s["W_neg"])
    assert strong["retraction_before_strike"] > 0.1 and -strong["W_neg"] > 10 * -weak["W_neg"]


def test_crossing_types_and_the_range_end():
    from pvpdw_cosim.systems.closed_range import crossing_type, range_end, tail_ratio
    assert crossing_type(complex(-1.01, 0)) == "flip" and crossing_type(complex(1.01, 0)) == "fold"
    assert crossing_type(complex(0.6, 0.8)) == "Neimark-Sacker"
    rows = [{"l_T": 0.60, "max_abs_closed_loop_multiplier": 0.8, "leading": "flip"},
            {"l_T": 0.64, "max_abs_closed_loop_multiplier": 1.2, "leading": "flip"}]
    assert range_end(rows) == {"l_T": pytest.approx(0.62), "between": [0.60, 0.64], "type": "flip"}
    d = 1e-3 * (-0.9) ** np.arange(40)
    assert tail_ratio(0.2 + d, 0.2) == pytest.approx(-0.9)


def test_bad_gains_and_slopes_are_refused():
    from pvpdw_cosim.systems.energy_track import check_level, controller_values
    state = params.default_state()
    with pytest.raises(InputError, match="k_E"):
        controller_values({}, state, k_E=-1.0)
    with pytest.raises(InputError, match="dphi_max must be a finite number"):
        controller_values({}, state, dphi_max=float("nan"))
    with pytest.raises(InputError, match="level ground: gamma must be 0"):
        check_level({"gamma": 0.01})


@pytest.mark.parametrize("argv, message", [
    (["gsn", "--controller", "energy", "--param", "gamma=0.01"], "level ground: gamma must be 0"),
    (["energy-budget", "--from", "0.2", "--to", "0.2"], "the range's ends are equal"),
    (["closed-loop-range", "--lT", "0.3,500"], "l_T = 500.0 is outside its valid range"),
])
def test_the_commands_refuse_bad_input_in_one_line(argv, message, tmp_path, capsys):
    from pvpdw_cosim.cli import main
    out = ["--out", str(tmp_path)] if argv[0] != "gsn" else []
    assert main(argv + out) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("pvpdw: error: ") and message in err[0]
