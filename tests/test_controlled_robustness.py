"""The controllers on basin and MFPT (issue 19): one step-to-step law for every Python loop, the
energy-tracking controller FMU behind the walker's interface, one list of controllers.

At R = 0.3 m, l_T = 0.1 m the open loop's 1-period gait is stable and the energy controller
holds it (docs/robustness-of-gaits.md), so its cells and runs have a meaning to check: the
gait's own section point is a period-1 attractor reached at once, a point far off falls; on
level ground every run walks to the cap, on 5 cm steps every run falls within two strikes.
"""
from __future__ import annotations

import hashlib

import casadi as ca
import numpy as np
import pytest

from pvpdw_cosim.atlas import cells, fmu_copies, worker
from pvpdw_cosim.atlas.store import load
from pvpdw_cosim.cli import main
from pvpdw_cosim.errors import DataError, InputError
from pvpdw_cosim.model.controllers import step_control_law
from pvpdw_cosim.robustness.basin import reference, run_basin
from pvpdw_cosim.robustness.mfpt import dask_client, mfpt_study, monte_carlo
from pvpdw_cosim.robustness.walker import CONTROLLERS, Walker
from pvpdw_cosim.robustness.walkers import make_walker
from pvpdw_cosim.systems import early_return
from pvpdw_cosim.systems.stepcontrol import law_values, step_law

HELD = {"R": 0.3, "l_T": 0.1}   # the energy controller holds the 1-period gait here


def test_the_one_law_gives_the_dphi_the_three_loops_gave():
    """stepcontrol.step_law (the FMU's CasADi function) against the expression the basin cells
    and the walker evaluated before (step_control_law on CasADi DMs), bit for bit, inside and
    at the clip; the walker and early return's reference use that one function."""
    rng = np.random.default_rng(19)
    for _ in range(300):
        K, s_star, x = rng.normal(size=3) * 10, rng.normal(size=3), rng.normal(size=4)
        bound = float(abs(rng.normal()) * rng.choice([1e-3, 1.0]))
        s = [x[0], x[2], x[3]]
        before = float(step_control_law(ca.DM(s), ca.DM(s_star), ca.DM(K), bound)[0])
        assert step_law(law_values(K, s_star, bound))(s) == before
        w = Walker("stepcontrol", {}, (tuple(x),), 1, tuple(K), tuple(s_star), bound)
        assert w.dphi(x) == before
        assert abs(before) <= bound
    assert early_return.step_law is step_law
    assert Walker("none", {}, ((0.0,) * 4,), 1).dphi([0.1, -0.1, 1.0, 1.0]) == 0.0


@pytest.fixture(scope="module")
def energy_walker():
    return make_walker(HELD, "energy")


def test_energy_mfpt_walks_to_the_cap_on_level_ground_and_falls_at_once_on_big_steps(energy_walker):
    flat = monte_carlo(energy_walker, 0.0, runs=3, seed=1, max_steps=30, serial=True, progress=False)
    assert (flat["controller"], flat["censored"], flat["mfpt"], flat["lower_bound"]) == ("energy", 3, 30.0, True)
    rough = monte_carlo(energy_walker, 0.05, runs=6, seed=1, max_steps=30, serial=True, progress=False)
    assert rough["falls"] == 6 and rough["max_steps_seen"] <= 2



def test_ctrl_c_in_a_controlled_walk_reaches_the_caller(energy_walker):
    """The master keeps a Ctrl-C'd run and returns it; behind the Simulator's interface that
    would read as a short walk, and `pvpdw mfpt --controller energy` walked on through Ctrl-C.
    The system's run raises KeyboardInterrupt instead, and the system still walks after it."""
    def interrupt(steps):
        raise KeyboardInterrupt

    with energy_walker.session(energy_walker.fmus()) as sim:
        with pytest.raises(KeyboardInterrupt):
            sim.run(5, stop=interrupt)
        again = sim.run(2)
    assert len(again.steps) == 2 and not again.fell


def test_the_energy_walker_refuses_the_biped_alone(energy_walker, sim):
    """On a bare biped Simulator the walk would go without the controller: an error instead."""
    with pytest.raises(InputError, match="walks in its own session"):
        energy_walker.walk(sim, [0.0] * 3)
    with pytest.raises(InputError, match="walks in its own session"):
        energy_walker.step(sim, energy_walker.start, 0.0)


def _grids(point: dict) -> list[str]:
    """2 x 2 cells: the gait's own point (to 12 digits), and 0.15 rad, 1.2 rad/s off it."""
    return [f"alpha={point['alpha']:.12f},{point['alpha'] + 0.15:.12f}",
            f"dtheta1={point['dtheta1']:.12f},{point['dtheta1'] + 1.2:.12f}"]


@pytest.fixture(scope="module")
def energy_basin(tmp_path_factory):
    ref = reference(HELD, "energy")
    path = tmp_path_factory.mktemp("basin") / "serial"
    res = run_basin(_grids(ref.section), path, params=HELD, controller="energy", ref=ref, serial=True,
                    progress=False, report=lambda s: None)
    return ref, res, load(path)


def test_energy_basin_cell_at_the_gait_settles_to_period_1_and_a_far_one_falls(energy_basin):
    ref, res, ds = energy_basin
    assert ref.period == 1 and ref.controller["name"] == "energy"
    assert ds["attractor"].values.tolist() == [[1, -1], [-1, -1]]
    assert ds["steps_to_settle"].values[0, 0] == 0
    assert res["summary"]["classes"]["period 1"]["cells"] == 1


def test_on_dask_the_energy_mfpt_and_basin_are_the_serial_ones(energy_walker, energy_basin, tmp_path):
    """One LocalCluster of one worker: the controller FMU's bytes go with the biped's to the
    worker (the walker's FMUs for MFPT, the cell kind's companions for the basin)."""
    ref, _, ds = energy_basin
    kw = dict(runs=6, seed=0, max_steps=40, progress=False)
    serial = monte_carlo(energy_walker, 0.003, serial=True, **kw)
    assert serial["falls"] > 0 and serial["min_steps"] < serial["max_steps_seen"]   # runs that differ
    with dask_client(workers=1) as client:
        dask = monte_carlo(energy_walker, 0.003, client=client, **kw)
        run_basin(_grids(ref.section), tmp_path / "dask", params=HELD, controller="energy", ref=ref,
                  scheduler=client.scheduler.address, progress=False, report=lambda s: None)
    assert dask["where"].startswith("dask")
    for key in ("mfpt", "ci95", "censored", "min_steps", "max_steps_seen"):
        assert dask[key] == serial[key]
    other = load(tmp_path / "dask")
    for v in ("attractor", "steps_to_settle", "period", "steps_simulated"):
        assert np.array_equal(ds[v].values, other[v].values)


def test_a_shipped_controller_fmu_is_the_one_a_cell_runs():
    """A task's companion FMU (digest, bytes) is the file `companion` gives on the worker; a
    digest no copy and no local build has is a DataError."""
    from pvpdw_cosim.systems.controllers import fmu_path
    data = fmu_path("energytrack").read_bytes()
    key = hashlib.sha256(data).hexdigest()
    with fmu_copies._cache_lock:
        assert key not in fmu_copies._cache
    worker._companions([(key, data)])
    try:
        path = fmu_copies.companion("energytrack", key)
        assert path != fmu_path("energytrack") and path.read_bytes() == data
    finally:
        with fmu_copies._cache_lock:
            fmu_copies._cache.pop(key).close()
    assert fmu_copies.companion("energytrack", key) == fmu_path("energytrack")
    with pytest.raises(DataError, match="is not the one the basin was made with"):
        fmu_copies.companion("energytrack", "0" * 64)


@pytest.mark.parametrize("bad, message", [
    ({"name": "pid"}, "is None, the step-to-step law or the energy system"),
    ({"name": "energy", "values": {"k_E": 0.02, "nope": 1.0}, "step_size": 0.01,
      "fmu": {"model": "energytrack", "sha256": "0" * 64}}, "has no parameter 'nope'"),
    ({"name": "energy", "values": {"k_E": float("nan")}, "step_size": 0.01,
      "fmu": {"model": "energytrack", "sha256": "0" * 64}}, "k_E must be a finite number"),
    ({"name": "energy", "values": {"k_E": 0.02}, "step_size": 0.5,
      "fmu": {"model": "energytrack", "sha256": "0" * 64}}, "step_size is a number of s in"),
    ({"name": "energy", "values": {"k_E": 0.02}, "step_size": 0.01, "fmu": {"model": "energytrack"}},
     "fmu is {model: energytrack, sha256: its digest}"),
])
def test_a_bad_cell_controller_is_one_clear_error(bad, message):
    with pytest.raises(InputError, match=message.replace("(", r"\(").replace("{", r"\{")):
        cells.check_controller(bad)


def test_one_controller_list_and_one_error_for_the_three_commands(capsys, tmp_path):
    assert CONTROLLERS == ("none", "stepcontrol", "energy")
    line = "pvpdw: error: unknown controller 'pid'; controllers are: none, stepcontrol, energy"
    for argv in (["gsn", "--controller", "pid"],
                 ["basin", "--controller", "pid", "--grid", "alpha=0.2,0.3", "--grid", "dtheta1=1,2",
                  "--out", str(tmp_path / "b")],
                 ["mfpt", "--sigma", "0.001", "--controller", "none,pid"]):
        assert main(argv) == 2
        assert capsys.readouterr().err.strip() == line
    assert not (tmp_path / "b").exists()


def test_the_markov_chain_refuses_the_energy_controller(capsys):
    with pytest.raises(InputError, match="built for the open loop and stepcontrol only"):
        mfpt_study(HELD, [0.001], ["none", "energy"], "both")
    assert main(["mfpt", "--sigma", "0.001", "--controller", "energy", "--method", "markov"]) == 2
    assert "use --method montecarlo" in capsys.readouterr().err


def test_a_passive_preset_with_a_controller_is_told_why_not(capsys):
    """The controllers act through the PVPDW law, which a passive preset turns off: one line
    saying so, not a hint at an option the user did not give."""
    assert main(["gsn", "--preset", "simplest-walker", "--controller", "stepcontrol"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "sets pvpdw_on itself" in err[0] and "passive preset turns the law off" in err[0]
