"""Reliability of the FMI layer (issue 10): outputs finite at all times, value references
unique across types, one tolerance rule, zero-length steps refused, clear instantiation and
fall messages. Each test is named for the case it guards."""
from __future__ import annotations

import math
import subprocess
import sys
import zipfile
from ctypes import c_double

import fmpy
import numpy as np
import pytest
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Model, FMU2Slave

from pvpdw_cosim.fmi_logging import make_callbacks, release

START = {"theta1": -0.2486345211, "theta2": 0.2486345211, "dtheta1": 0.6743433248, "dtheta2": 0.6850429924}
STEP_REALS = ("t_impact_last", "alpha_prev_last", "alpha_last", "T_last", "dX_last", "v_last", "dE_last",
              "abs_work_last", "SR_last", "impulse_x_last", "impulse_y_last", "liftoff_speed_last",
              "E_loss_last", "theta1_plus", "theta2_plus", "dtheta1_plus", "dtheta2_plus")


@pytest.fixture(scope="module")
def md(fmu_path):
    return fmpy.read_model_description(str(fmu_path))


@pytest.fixture(scope="module")
def unzipped(fmu_path, tmp_path_factory):
    return fmpy.extract(str(fmu_path), str(tmp_path_factory.mktemp("fmu")))


class Raw:
    """A raw fmpy instance with its log messages (status, category, message) collected."""

    def __init__(self, md, unzipped, cls=FMU2Slave, logging=False):
        self.messages: list[tuple[int, str, str]] = []
        self.cb, self.key = make_callbacks(lambda s, c, m: self.messages.append((s, c, m)))
        self.fmu = cls(guid=md.guid, unzipDirectory=unzipped, modelIdentifier="pvpdw_biped", instanceName="r")
        self.fmu.instantiate(callbacks=self.cb, loggingOn=logging)
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.outputs = [v for v in md.modelVariables if v.causality == "output"]

    def texts(self, status: int | None = None) -> list[str]:
        return [m for s, _, m in self.messages if status is None or s == status]

    def tol(self) -> float:
        return self.fmu.getReal([self.vr["tol"]])[0]

    def all_outputs(self) -> dict[str, float]:
        reals = [v.name for v in self.outputs if v.type == "Real"]
        ints = [v.name for v in self.outputs if v.type == "Integer"]
        out = dict(zip(reals, self.fmu.getReal([self.vr[n] for n in reals])))
        out.update(zip(ints, self.fmu.getInteger([self.vr[n] for n in ints])))
        return out

    def init(self, **kw):
        self.fmu.setupExperiment(**kw)
        self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()

    def close(self):
        self.fmu.freeInstance()
        release(self.key)


@pytest.fixture
def raw(md, unzipped):
    made = []

    def make(**kw):
        r = Raw(md, unzipped, **kw)
        made.append(r)
        return r
    yield make
    for r in made:
        r.close()


# ---------------------------------------------------------------------------- 1. finite outputs
def test_per_step_outputs_are_finite_before_the_first_heel_strike(raw):
    """Before any heel strike every output is finite (OMSimulator treats NaN as an error):
    t_impact_last is the start time, alpha_last = alpha_prev_last = -theta1 of the start state,
    the *_plus outputs the start state, the step values 0, and step_count = 0 says so."""
    r = raw()
    r.fmu.setReal([r.vr["theta1"], r.vr["theta2"]], [-0.25, 0.25])
    r.fmu.setupExperiment(startTime=2.0)
    before = r.all_outputs()                              # instantiated, start values set
    assert all(math.isfinite(v) for v in before.values()), {k: v for k, v in before.items() if not math.isfinite(v)}
    r.fmu.enterInitializationMode()
    r.fmu.exitInitializationMode()
    out = r.all_outputs()
    assert all(math.isfinite(v) for v in out.values()), {k: v for k, v in out.items() if not math.isfinite(v)}
    assert out["step_count"] == 0
    assert out["t_impact_last"] == 2.0
    assert out["alpha_last"] == out["alpha_prev_last"] == 0.25
    assert (out["theta1_plus"], out["theta2_plus"]) == (-0.25, 0.25)
    for name in STEP_REALS[3:13]:
        assert out[name] == 0.0, name


@pytest.mark.parametrize("fmi_type", ["CoSimulation", "ModelExchange"])
def test_all_outputs_are_finite_at_every_communication_point(fmu_path, md, fmi_type):
    names = [v.name for v in md.modelVariables if v.causality == "output"]
    res = fmpy.simulate_fmu(str(fmu_path), fmi_type=fmi_type, stop_time=3.0, output_interval=0.01,
                            output=names, validate=False)
    assert res["step_count"][0] == 0 and res["step_count"][-1] == 2   # before and after strikes
    bad = [n for n in names if not np.all(np.isfinite(res[n]))]
    assert not bad, bad
    first = int(np.argmax(res["step_count"] > 0))
    assert np.all(res["t_impact_last"][:first] == 0.0)
    assert np.all(res["alpha_last"][:first] == -START["theta1"])
    assert np.all(res["T_last"][:first] == 0.0) and np.all(res["T_last"][first:] > 1.0)


def test_fmi2_reset_restores_finite_start_step_outputs(raw):
    r = raw()
    r.init(startTime=0.0)
    t = 0.0
    for _ in range(20):
        r.fmu.doStep(t, 0.1)
        t += 0.1
    assert r.all_outputs()["step_count"] == 1
    r.fmu.reset()
    out = r.all_outputs()
    assert out["step_count"] == 0 and out["T_last"] == 0.0 and out["t_impact_last"] == 0.0
    assert all(math.isfinite(v) for v in out.values())


# ---------------------------------------------------------------------------- 2. value references
def test_value_references_are_unique_across_types(md):
    vrs = [v.valueReference for v in md.modelVariables]
    assert len(set(vrs)) == len(vrs), sorted(v for v in vrs if vrs.count(v) > 1)
    # assigned from the table: Reals 0 .. n-1, then the Integers, then the Booleans
    by_type = {t: sorted(v.valueReference for v in md.modelVariables if v.type == t)
               for t in ("Real", "Integer", "Boolean")}
    n_real, n_int = len(by_type["Real"]), len(by_type["Integer"])
    assert by_type["Real"] == list(range(n_real))
    assert by_type["Integer"] == list(range(n_real, n_real + n_int))
    assert by_type["Boolean"] == list(range(n_real + n_int, len(vrs)))


def test_reading_step_count_as_a_real_reads_step_count_not_another_variable(raw):
    """fmi2GetReal may read any variable: with unique value references the read is unambiguous
    and Integer values convert exactly (CasADi 3.8 reads Integer outputs this way)."""
    r = raw()
    r.init(startTime=0.0)
    t = 0.0
    for _ in range(30):
        r.fmu.doStep(t, 0.1)
        t += 0.1
    n = r.fmu.getInteger([r.vr["step_count"]])[0]
    assert n == 2
    assert r.fmu.getReal([r.vr["step_count"]])[0] == 2.0
    assert r.fmu.getReal([r.vr["pvpdw_on"]])[0] == 1.0
    assert r.fmu.getReal([r.vr["rhs_evaluations"]])[0] == r.fmu.getInteger([r.vr["rhs_evaluations"]])[0] > 100


@pytest.mark.parametrize("call,name,needle", [
    ("getInteger", "m", "m, a Real variable, not an Integer"),
    ("getBoolean", "step_count", "step_count, an Integer variable, not a Boolean"),
    ("setReal", "step_count", "step_count, an Integer variable, not a Real"),
    ("setBoolean", "tol", "tol, a Real variable, not a Boolean"),
    ("setInteger", "pvpdw_on", "pvpdw_on, a Boolean variable, not an Integer"),
])
def test_other_cross_type_access_is_refused_with_a_message(raw, call, name, needle):
    r = raw()
    args = {"getInteger": ([r.vr[name]],), "getBoolean": ([r.vr[name]],), "setReal": ([r.vr[name]], [1.0]),
            "setBoolean": ([r.vr[name]], [True]), "setInteger": ([r.vr[name]], [1])}[call]
    with pytest.raises(FMICallException) as e:
        getattr(r.fmu, call)(*args)
    assert e.value.status == 3
    assert any(needle in m for m in r.texts(3)), r.messages


def test_unknown_value_references_are_refused_by_every_getter(raw, md):
    r = raw()
    unknown = len(md.modelVariables)
    for call in ("getReal", "getInteger", "getBoolean"):
        r.messages.clear()
        with pytest.raises(FMICallException):
            getattr(r.fmu, call)([unknown])
        assert any(f"unknown value reference {unknown}" in m for m in r.texts(3)), (call, r.messages)


# ---------------------------------------------------------------------------- 3. tolerance rule
def test_tol_set_before_setup_experiment_wins_over_the_importers_tolerance(raw):
    r = raw(logging=True)
    r.fmu.setReal([r.vr["tol"]], [1e-12])
    r.fmu.setupExperiment(tolerance=1e-9, startTime=0.0)     # as fmipp does
    r.fmu.enterInitializationMode()
    r.fmu.exitInitializationMode()
    assert r.tol() == 1e-12
    assert any("tol = 1e-12 set by fmi2SetReal wins over the importer's tolerance 1e-09" in m
               for s, c, m in r.messages if c == "logEvents"), r.messages


def test_tol_set_after_setup_experiment_wins_over_the_importers_tolerance(raw):
    r = raw()
    r.fmu.setupExperiment(tolerance=1e-9, startTime=0.0)
    r.fmu.enterInitializationMode()
    r.fmu.setReal([r.vr["tol"]], [1e-12])
    r.fmu.exitInitializationMode()
    assert r.tol() == 1e-12
    assert not r.messages   # the decision is logged only with logging on


def test_importers_tolerance_is_used_when_tol_was_not_set(raw):
    r = raw(logging=True)
    r.init(tolerance=1e-4, startTime=0.0)                   # OMSimulator's default
    assert r.tol() == 1e-4
    assert any("tol = 0.0001 (the importer's tolerance" in m for m in r.texts(0)), r.messages
    plain = raw(logging=True)
    plain.init(startTime=0.0)
    assert plain.tol() == 1e-10
    assert any("start value of tol" in m for m in plain.texts(0)), plain.messages


@pytest.mark.parametrize("given,used", [(0.5, 1e-2), (1e-20, 1e-14)])
def test_importers_tolerance_outside_the_valid_range_is_clamped_with_a_warning(raw, given, used):
    r = raw()                                                # warnings come also with logging off
    status = r.fmu.setupExperiment(tolerance=given, startTime=0.0)
    assert status == 1                                       # fmi2Warning
    assert any("clamped to" in m and "tolerance" in m for m in r.texts(1)), r.messages
    r.fmu.enterInitializationMode()
    r.fmu.exitInitializationMode()
    assert r.tol() == used


@pytest.mark.parametrize("given", [0.0, -1e-6, float("nan"), float("inf")])
def test_a_tolerance_that_is_no_tolerance_is_refused(raw, given):
    r = raw()
    with pytest.raises(FMICallException) as e:
        r.fmu.setupExperiment(tolerance=given, startTime=0.0)
    assert e.value.status == 3
    assert any("not a positive finite number" in m for m in r.texts(3)), r.messages


def test_fmi2_reset_clears_the_explicitly_set_tol(raw):
    r = raw()
    r.fmu.setReal([r.vr["tol"]], [1e-12])
    r.fmu.reset()
    r.init(tolerance=1e-7, startTime=0.0)
    assert r.tol() == 1e-7


def test_the_explicitly_set_flag_is_part_of_the_fmu_state(raw):
    r = raw()
    r.fmu.setReal([r.vr["tol"]], [1e-12])
    state = r.fmu.getFMUstate()
    blob = r.fmu.serializeFMUstate(state)
    r.fmu.reset()
    r.fmu.setFMUstate(r.fmu.deSerializeFMUstate(blob))
    r.init(tolerance=1e-7, startTime=0.0)
    assert r.tol() == 1e-12
    r.fmu.freeFMUstate(state)


def test_simulate_fmu_relative_tolerance_is_honoured_when_tol_was_not_set(fmu_path):
    kw = dict(fmi_type="CoSimulation", stop_time=2.0, output_interval=0.1, validate=False,
              output=["tol", "rhs_evaluations", "t_impact_last"])
    by_importer = fmpy.simulate_fmu(str(fmu_path), relative_tolerance=1e-6, **kw)
    by_tol = fmpy.simulate_fmu(str(fmu_path), start_values={"tol": 1e-6}, **kw)
    default = fmpy.simulate_fmu(str(fmu_path), **kw)
    both = fmpy.simulate_fmu(str(fmu_path), relative_tolerance=1e-6, start_values={"tol": 1e-11}, **kw)
    assert by_importer["tol"][-1] == 1e-6 and default["tol"][-1] == 1e-10 and both["tol"][-1] == 1e-11
    assert np.array_equal(by_importer["rhs_evaluations"], by_tol["rhs_evaluations"])
    assert by_importer["rhs_evaluations"][-1] < default["rhs_evaluations"][-1]


# ---------------------------------------------------------------------------- 4. zero-length step
def test_zero_length_do_step_is_an_error_naming_the_step_size(raw):
    r = raw()
    r.init(startTime=0.0)
    for h in (0.0, -0.1):
        r.messages.clear()
        with pytest.raises(FMICallException) as e:
            r.fmu.doStep(0.0, h)
        assert e.value.status == 3
        assert any("communicationStepSize" in m and "> 0" in m for m in r.texts(3)), r.messages
    r.fmu.doStep(0.0, 0.1)                                   # still usable


def test_simulate_fmu_with_output_interval_zero_ends_with_an_error(fmu_path):
    code = ("import fmpy, sys; fmpy.simulate_fmu(sys.argv[1], fmi_type='CoSimulation', stop_time=1, "
            "output_interval=0, validate=False)")
    try:
        out = subprocess.run([sys.executable, "-c", code, str(fmu_path)], capture_output=True, text=True,
                             timeout=60)
    except subprocess.TimeoutExpired:
        pytest.fail("fmpy.simulate_fmu(output_interval=0) did not end within 60 s")
    assert out.returncode != 0
    assert "communicationStepSize = 0" in out.stdout + out.stderr, out.stdout + out.stderr


# ---------------------------------------------------------------------------- 5. wrong GUID
def test_simulator_with_a_wrong_guid_names_both_guids(fmu_path, md, tmp_path):
    from pvpdw_cosim.simulate import Simulator
    bad = tmp_path / "wrong_guid.fmu"
    wrong = "{00000000-1111-2222-3333-444444444444}"
    with zipfile.ZipFile(fmu_path) as src, zipfile.ZipFile(bad, "w") as dst:
        for item in src.infolist():
            data = src.read(item)
            if item.filename == "modelDescription.xml":
                data = data.replace(md.guid.encode(), wrong.encode())
            dst.writestr(item, data)
    with pytest.raises(RuntimeError) as e:
        Simulator(bad)
    text = str(e.value)
    assert "fmi2Instantiate" in text and wrong in text and md.guid in text, text


# ---------------------------------------------------------------------------- 6. fall messages
def _fall(raw, **start):
    r = raw()
    r.fmu.setReal([r.vr[k] for k in start], list(start.values()))
    r.init(startTime=0.0)
    t = 0.0
    with pytest.raises(FMICallException) as e:
        while t < 20:
            r.fmu.doStep(t, 0.5)
            t += 0.5
    assert e.value.status == 2
    return r, [m for m in r.texts(2) if "fell" in m]


def test_fall_message_says_the_hip_fell_below_y_hip_min(raw):
    r, msgs = _fall(raw, dtheta1=0.1, dtheta2=0.1)            # too slow: falls back, hip drops
    assert len(msgs) == 1, r.messages
    assert "the hip is at y_hip = 0.5 m, not above y_hip_min = 0.5 m" in msgs[0], msgs
    assert "horizontal" not in msgs[0]


def test_fall_message_says_which_leg_passed_horizontal(raw):
    r, msgs = _fall(raw, dtheta1=0.1, dtheta2=0.1, y_hip_min=0.0)   # the hip stays above 0
    assert len(msgs) == 1, r.messages
    assert "leg is past horizontal" in msgs[0] and "= 1.5708 rad >= pi/2" in msgs[0], msgs
    assert ("the stance leg" in msgs[0]) != ("the swing leg" in msgs[0])
    assert "y_hip_min" not in msgs[0]


def test_a_leg_not_longer_than_y_hip_min_is_refused_at_initialization(raw):
    r = raw()
    r.fmu.setReal([r.vr["a"], r.vr["b"], r.vr["R"]], [0.2, 0.2, 0.1])   # l = 0.4 <= y_hip_min = 0.5
    r.fmu.setupExperiment(startTime=0.0)
    r.fmu.enterInitializationMode()
    with pytest.raises(FMICallException):
        r.fmu.exitInitializationMode()
    msg = r.texts(3)[-1]
    assert "leg length l = a + b = 0.4 m is not above y_hip_min = 0.5 m" in msg, msg
    assert "already fallen" not in msg


@pytest.mark.parametrize("start,needle", [
    ({"theta1": 1.4, "theta2": -1.4}, "the hip is at y_hip = 0.418"),
    ({"theta2": 1.7, "y_hip_min": 0.0}, "the swing leg is past horizontal (|theta2| = 1.7 rad"),
])
def test_a_fallen_start_state_says_which_condition(raw, start, needle):
    r = raw()
    r.fmu.setReal([r.vr[k] for k in start], list(start.values()))
    r.fmu.setupExperiment(startTime=0.0)
    r.fmu.enterInitializationMode()
    with pytest.raises(FMICallException):
        r.fmu.exitInitializationMode()
    msg = r.texts(3)[-1]
    assert "the start state has already fallen: " in msg and needle in msg, msg


def test_model_exchange_fall_message_says_which_condition(md, unzipped):
    r = Raw(md, unzipped, cls=FMU2Model)
    try:
        r.fmu.setReal([r.vr["dtheta1"], r.vr["dtheta2"]], [0.1, 0.1])
        r.init(startTime=0.0)
        r.fmu.newDiscreteStates()
        r.fmu.enterContinuousTimeMode()
        # a state below y_hip_min, as an importer's event location would reach it
        r.fmu.enterEventMode()
        xs = (c_double * 6)(-1.3, 1.0, -1.0, -1.0, 0.0, 0.0)
        r.fmu.setContinuousStates(xs, 6)
        info = r.fmu.newDiscreteStates()
        assert info[1]                                        # terminateSimulation
        msg = [m for m in r.texts(1) if "fell" in m]
        assert msg and "the hip is at y_hip = " in msg[0] and "not above y_hip_min = 0.5 m" in msg[0], r.messages
    finally:
        r.close()
