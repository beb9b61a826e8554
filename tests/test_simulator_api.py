"""The Simulator's public stepping API (issue 18) over the one FMI binding, FMI 2.0 and 3.0:
the same heel strikes through either FMU, the per-step loop equal to run(schedule=) to the
bit, a fall told clearly, a closed Simulator refused."""
from __future__ import annotations

import zipfile

import pytest

from pvpdw_cosim.errors import DataError, InputError
from pvpdw_cosim.fmu.build import ensure_fmu
from pvpdw_cosim.params import STATES
from pvpdw_cosim.simulate import Simulator

FALLS = (-0.25, 0.25, 0.2, 0.2)   # a start the biped falls from before its first heel strike
SCHEDULE = [{"dh": 0.0}, {"dh": -0.001}, {"dh": 0.0005, "u2_ext": 0.01}, {"dh": -0.0005}, 0.0]


@pytest.fixture(scope="module")
def sims(fmu_path):
    """{2: Simulator on the FMI 2.0 FMU, 3: on the FMI 3.0 build of the same sources}."""
    out = {2: Simulator(fmu_path), 3: Simulator(ensure_fmu(fmi_version=3))}
    yield out
    for s in out.values():
        s.close()


def _strikes(sim: Simulator, n: int) -> list[dict]:
    sim.start(tol=1e-10)
    return [sim.step_to_strike() for _ in range(n)]


def test_fmi2_and_fmi3_give_the_same_heel_strikes(sims):
    assert (sims[2].fmi_version, sims[3].fmi_version) == (2, 3)
    assert sims[3].inst.early_return and not sims[2].inst.early_return
    two, three = _strikes(sims[2], 6), _strikes(sims[3], 6)
    assert [r["t_impact"] for r in two] == pytest.approx([r["t_impact"] for r in three], abs=1e-12, rel=0)
    assert two[-1]["state_plus"] == pytest.approx(three[-1]["state_plus"], abs=1e-12, rel=0)
    # FMI 3 returned at each strike: the Simulator's time is the last strike's
    assert sims[3].time == three[-1]["t_impact"] and sims[3].step_count == 6
    # a fixed stretch of time through heel strikes lands on the same state either way
    for s in sims.values():
        s.start(tol=1e-10)
        assert s.advance(2.7) and s.step_count == 2 and s.time == pytest.approx(2.7, abs=1e-12)
    assert sims[2].get(STATES) == pytest.approx(sims[3].get(STATES), abs=1e-10, rel=0)


@pytest.mark.parametrize("version", [2, 3])
def test_the_per_step_loop_is_run_with_a_schedule_to_the_bit(sims, version):
    sim = sims[version]
    n = 6
    sim.start()
    sim.set_inputs({"dh": 0.0})
    loop = [sim.step_to_strike(then=SCHEDULE[min(k + 1, len(SCHEDULE) - 1)]) for k in range(n)]
    end, state = sim.time, sim.get(STATES)
    run = sim.run(n_steps=n, schedule=SCHEDULE)
    assert loop == run.steps and (end, tuple(state)) == (run.end_time, run.state)
    # the schedule acted: the second strike lands 1 mm lower than without one
    plain = sim.run(n_steps=n)
    assert run.steps[0] == plain.steps[0] and run.steps[1]["t_impact"] != plain.steps[1]["t_impact"]


@pytest.mark.parametrize("version", [2, 3])
def test_a_fall_ends_the_stepping_clearly(sims, version):
    sim = sims[version]
    sim.start(state=FALLS)
    assert sim.step_to_strike() is None
    assert sim.fell and sim.step_count == 0
    assert sim.reason.startswith(f"the biped fell at t = {sim.time:.12g} s")
    assert sim.step_to_strike() is None and not sim.advance(1.0)   # the run stays ended
    sim.start()                                                     # and a new one starts
    assert not sim.fell and sim.step_to_strike()["T"] > 1.0


def test_bad_inputs_and_a_closed_simulator_raise_input_errors(fmu_path):
    sim = Simulator(fmu_path)
    sim.start()
    with pytest.raises(InputError, match="'dphix' is not an input given by name"):
        sim.set_inputs({"dphix": 0.1})
    with pytest.raises(InputError, match="input dh = nan is not finite"):
        sim.step_to_strike(then={"dh": float("nan")})
    sim.close()
    for call in (sim.step_to_strike, lambda: sim.set_inputs({"dh": 0.0}), lambda: sim.advance(0.1),
                 sim.record, lambda: sim.step_count):
        with pytest.raises(InputError, match="this Simulator is closed"):
            call()


def test_an_fmu_without_a_binary_for_this_platform_is_a_data_error(fmu_path, tmp_path):
    bare = tmp_path / "bare.fmu"
    with zipfile.ZipFile(fmu_path) as src, zipfile.ZipFile(bare, "w") as dst:
        for item in src.infolist():
            if not item.filename.startswith("binaries/"):
                dst.writestr(item, src.read(item))
    with pytest.raises(DataError, match=r"bare\.fmu has no loadable binary for this platform"):
        Simulator(bare)


@pytest.mark.parametrize("version", [2, 3])
def test_a_callable_schedule_is_asked_after_the_strike_it_follows(sims, version):
    """A feedback schedule reads the strike that ends step k - 1 when asked for step k: the
    post-impact state it sees is that strike's record's (a one-step lag would see the one
    before)."""
    from pvpdw_cosim.simulate import PLUS
    sim, seen = sims[version], {}

    def law(k: int) -> dict:
        if k > 0:
            seen[k] = tuple(sim.get(PLUS))
        return {"dphi": 0.0}
    r = sim.run(n_steps=4, schedule=law)
    assert sorted(seen) == [1, 2, 3, 4]
    for k in (1, 2, 3, 4):
        assert seen[k] == tuple(r.steps[k - 1]["state_plus"])
