"""The FMI 3.0 biped FMU (issue 18) against the FMI 2.0 one: same heel strikes in co-simulation
and model exchange, early return at each strike, event mode, FMU state, derivatives, exports,
and bad calls answered with fmi3Error and a message."""
from __future__ import annotations

import re
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import fmpy
import numpy as np
import pytest
from fmpy.fmi1 import FMICallException
from fmpy.fmi3 import FMU3Model, FMU3Slave

from pvpdw_cosim.export.crosscheck import recorded_input
from pvpdw_cosim.fmu.build import ensure_fmu
from pvpdw_cosim.systems.controllers import MODELS

T_END = 2.7   # two heel strikes of the Table I gait (T = 1.274 s)
OUT = ["t_impact_last", "step_count", "theta1"]


@pytest.fixture(scope="module")
def fmu3() -> Path:
    return ensure_fmu(fmi_version=3)


@pytest.fixture(scope="module")
def strikes2(fmu_path) -> dict[str, np.ndarray]:
    """The FMI 2.0 FMU's heel-strike times, per interface."""
    return {kind: _strikes(fmpy.simulate_fmu(str(fmu_path), stop_time=T_END, output_interval=0.01,
                                             output=OUT, fmi_type=kind))
            for kind in ("CoSimulation", "ModelExchange")}


def _strikes(result) -> np.ndarray:
    idx = np.nonzero(np.diff(result["step_count"]))[0] + 1
    return result["t_impact_last"][idx]


class Log:
    """A logMessage callback that keeps (status, message)."""

    def __init__(self):
        self.messages: list[tuple[int, str]] = []

    def __call__(self, env, status, category, message):
        self.messages.append((status, message.decode()))

    def last(self) -> str:
        return self.messages[-1][1] if self.messages else ""


def _vrs(md) -> dict[str, int]:
    return {v.name: v.valueReference for v in md.modelVariables}


def _slave(fmu3: Path, log: Log, **kw) -> tuple[FMU3Slave, dict[str, int]]:
    md = fmpy.read_model_description(str(fmu3))
    unzipped = fmpy.extract(str(fmu3))
    s = FMU3Slave(guid=md.guid, unzipDirectory=unzipped, modelIdentifier=md.coSimulation.modelIdentifier,
                  instanceName="biped3")
    s.instantiate(logMessage=log, **kw)
    s._unzipped = unzipped
    return s, _vrs(md)


def _close(fmu) -> None:
    fmu.freeInstance()
    shutil.rmtree(fmu._unzipped, ignore_errors=True)


def test_model_description_and_validate(fmu3):
    out = subprocess.run([sys.executable, "-c", "import sys; from fmpy.cli import main; sys.exit(main())",
                          "validate", str(fmu3)], capture_output=True, text=True)
    assert out.returncode == 0 and "No problems found" in out.stdout, out.stdout + out.stderr
    root = ET.fromstring(zipfile.ZipFile(fmu3).read("modelDescription.xml"))
    assert root.get("fmiVersion") == "3.0"
    cs = root.find("CoSimulation")
    assert cs.get("hasEventMode") == "true" and cs.get("mightReturnEarlyFromDoStep") == "true"
    assert root.find("ModelExchange").get("providesAdjointDerivatives") == "true"
    assert {e.tag for e in root.find("ModelVariables")} == {"Float64", "Int32", "Boolean"}
    assert len(root.find("ModelStructure").findall("EventIndicator")) == 2
    binary = f"binaries/{fmpy.platform_tuple}/pvpdw_biped{fmpy.sharedLibraryExtension}"
    assert binary in zipfile.ZipFile(fmu3).namelist()


@pytest.fixture(scope="module")
def controllers3() -> dict[str, Path]:
    return {name: ensure_fmu(MODELS[name], fmi_version=3) for name in ("pvpdw_law", "stepcontrol")}


@pytest.mark.parametrize("which", ["biped", "pvpdw_law", "stepcontrol"])
def test_every_fmi3_function_fmpy_binds_is_exported_and_nothing_else(fmu3, controllers3, which, tmp_path):
    bound = set(re.findall(r"def (fmi3\w+)\(", Path(fmpy.fmi3.__file__).read_text()))
    with zipfile.ZipFile(fmu3 if which == "biped" else controllers3[which]) as z:
        member = next(n for n in z.namelist() if n.startswith("binaries/"))
        lib = tmp_path / "lib.so"
        lib.write_bytes(z.read(member))
    syms = subprocess.run(["nm", "-D", "--defined-only", str(lib)], capture_output=True, text=True,
                          check=True).stdout.split()
    exported = {s for s in syms if re.fullmatch(r"[A-Za-z_]\w*", s) and len(s) > 1}
    assert len(bound) >= 70 and bound <= exported, sorted(bound - exported)
    assert {s for s in exported if not s.startswith("fmi3")} == set()


@pytest.mark.parametrize("kind, options", [
    ("CoSimulation", {}),
    ("CoSimulation", {"early_return_allowed": True}),
    ("CoSimulation", {"early_return_allowed": True, "use_event_mode": True}),
    ("ModelExchange", {}),
])
def test_same_heel_strikes_as_fmi2(fmu3, strikes2, kind, options):
    r = fmpy.simulate_fmu(str(fmu3), stop_time=T_END, output_interval=0.01, output=OUT, fmi_type=kind,
                          **options)
    got, want = _strikes(r), strikes2[kind]
    assert len(want) == 2 and len(got) == len(want) and r["step_count"][-1] == 2
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)


def _run_early(fmu3, event_mode: bool) -> tuple[list[float], list[int], Log]:
    """Step with h = 0.05 to T_END, allowing early return; the times doStep returned early."""
    log = Log()
    s, vr = _slave(fmu3, log, eventModeUsed=event_mode, earlyReturnAllowed=True)
    early, counts = [], []
    try:
        s.enterInitializationMode(startTime=0.0)
        s.exitInitializationMode()
        if event_mode:   # after initialization the FMU is in event mode
            assert s.updateDiscreteStates()[:2] == (False, False)
            s.enterStepMode()
        t = 0.0
        while t < T_END - 1e-12:
            handle, terminate, returned_early, last = s.doStep(t, min(0.05, T_END - t))
            assert not terminate
            if returned_early:
                early.append(last)
                before = s.getInt32([vr["step_count"]])[0]
                if event_mode:   # the impact waits for event mode
                    assert handle
                    s.enterEventMode()
                    assert s.updateDiscreteStates()[3]   # valuesOfContinuousStatesChanged
                    s.enterStepMode()
                    assert s.getInt32([vr["step_count"]])[0] == before + 1
                else:
                    assert not handle
                assert s.getFloat64([vr["t_impact_last"]])[0] == last
                counts.append(s.getInt32([vr["step_count"]])[0])
            t = last
    finally:
        _close(s)
    return early, counts, log


@pytest.mark.parametrize("event_mode", [False, True])
def test_early_return_exactly_at_each_heel_strike(fmu3, strikes2, event_mode):
    early, counts, _ = _run_early(fmu3, event_mode)
    assert counts == [1, 2]
    np.testing.assert_allclose(early, strikes2["CoSimulation"], rtol=0, atol=1e-9)


def test_fmu_state_round_trips_through_serialization(fmu3):
    log = Log()
    s, vr = _slave(fmu3, log)
    probe = [vr[n] for n in ("theta1", "theta2", "dtheta1", "t_impact_last")]
    try:
        s.enterInitializationMode(startTime=0.0)
        s.exitInitializationMode()
        for k in range(10):
            s.doStep(0.1 * k, 0.1)

        def rest() -> list:
            assert s.getInt32([vr["step_count"]])[0] == 0
            t = 1.0
            while t < T_END - 1e-9:   # across the second heel strike
                s.doStep(t, 0.1)
                t += 0.1
            return s.getFloat64(probe) + [s.getInt32([vr["step_count"]])[0]]

        assert _round_trip(s, log, rest)[-1] == 2
    finally:
        _close(s)


def _round_trip(s, log: Log, rest) -> list:
    """Serialize the state, run `rest()`, restore the deserialized state and run it again: the
    same result. Changed bytes are refused with a message. Returns the result."""
    state = s.getFMUState()
    blob = s.serializeFMUState(state)
    s.freeFMUState(state)
    want = rest()   # the uninterrupted run
    restored = s.deserializeFMUState(blob)
    s.setFMUState(restored)
    s.freeFMUState(restored)
    assert rest() == want
    bad = bytearray(blob)
    bad[-3] ^= 0xFF
    with pytest.raises(FMICallException):
        s.deserializeFMUState(bytes(bad))
    assert "corrupted" in log.last()
    return want


def test_directional_and_adjoint_derivatives_match_finite_differences(fmu3):
    md = fmpy.read_model_description(str(fmu3))
    unzipped = fmpy.extract(str(fmu3))
    m = FMU3Model(guid=md.guid, unzipDirectory=unzipped, modelIdentifier=md.modelExchange.modelIdentifier,
                  instanceName="me3")
    m._unzipped = unzipped
    m.instantiate(logMessage=Log())
    try:
        m.enterInitializationMode(startTime=0.0)
        m.exitInitializationMode()
        m.updateDiscreteStates()
        m.enterContinuousTimeMode()
        ders = [d.variable.valueReference for d in md.derivatives]
        states = [d.variable.derivative.valueReference for d in md.derivatives]
        x0 = np.array(m.getFloat64(states))

        def f(x):   # the right-hand side at x (states set as fmi3SetContinuousStates would)
            m.setFloat64(states, list(x))
            return np.array(m.getFloat64(ders))

        h = 1e-6
        eye = np.eye(len(states))
        fd = np.column_stack([(f(x0 + h * e) - f(x0 - h * e)) / (2 * h) for e in eye])
        f(x0)
        J = np.column_stack([m.getDirectionalDerivative(ders, states, list(e)) for e in eye])
        np.testing.assert_allclose(J, fd, rtol=1e-5, atol=1e-6)
        seed = np.linspace(-1.0, 2.0, len(ders))
        adj = m.getAdjointDerivative(ders, states, list(seed))
        np.testing.assert_allclose(adj, J.T @ seed, rtol=1e-12, atol=1e-12)
    finally:
        _close(m)


def test_bad_calls_return_error_with_a_message(fmu3):
    log = Log()
    s, vr = _slave(fmu3, log)
    try:
        with pytest.raises(FMICallException):   # wrong order: no doStep before initialization
            s.doStep(0.0, 0.01)
        assert "fmi3DoStep: not allowed in the current state (instantiated)" in log.last()
        with pytest.raises(FMICallException):
            s.getFloat64([999999])
        assert "unknown value reference 999999" in log.last()
        with pytest.raises(FMICallException):
            s.setFloat64([vr["a"]], [-1.0])
        assert "fmi3SetFloat64: a = -1 is outside its valid range" in log.last()
        with pytest.raises(FMICallException):
            s.getInt32([vr["a"]])
        assert "is a, a Float64 variable (use fmi3GetFloat64)" in log.last()
        with pytest.raises(FMICallException):
            s.fmi3GetClock(s.component, (fmpy.fmi3.fmi3ValueReference * 1)(0), 1,
                           (fmpy.fmi3.fmi3Clock * 1)())
        assert "the model has no Clock variables" in log.last()
        with pytest.raises(FMICallException):
            s.fmi3ActivateModelPartition(s.component, 0, 0.0)
        assert "no scheduled execution" in log.last()
        with pytest.raises(FMICallException):
            s.enterEventMode()   # instantiated without eventModeUsed
        s.enterInitializationMode(startTime=0.0)
        s.exitInitializationMode()
        with pytest.raises(FMICallException):
            s.doStep(0.0, -0.1)
        assert "communicationStepSize = -0.1 must be a finite number > 0" in log.last()
        with pytest.raises(FMICallException):
            s.setFloat64([vr["a"]], [0.5])
        assert "a can only be set before initialization ends" in log.last()
        assert s.doStep(0.0, 0.01)[1] is False   # the instance still works
    finally:
        _close(s)
    assert all(status == fmpy.fmi3.fmi3Error for status, _ in log.messages)


@pytest.mark.parametrize("which", ["biped", "stepcontrol"])
def test_every_call_on_a_null_instance_is_an_error_not_a_crash(fmu3, controllers3, which):
    """Each status-returning fmi3* function, called with a null instance and null or zero
    arguments, returns fmi3Error."""
    import ctypes
    s, _ = _slave(fmu3 if which == "biped" else controllers3[which], Log())
    try:
        called = 0
        for name in sorted(set(re.findall(r"def (fmi3\w+)\(", Path(fmpy.fmi3.__file__).read_text()))):
            f = getattr(s.dll, name)
            if f.restype is not fmpy.fmi3.fmi3Status or not f.argtypes:
                continue   # fmi3GetVersion, the fmi3Instantiate* and fmi3FreeInstance
            args = [None if issubclass(t, (ctypes._Pointer, ctypes.c_void_p, ctypes.c_char_p))
                    or t.__name__.startswith("LP_") else t(0) for t in f.argtypes]
            assert f(*args) == fmpy.fmi3.fmi3Error, name
            called += 1
        assert called >= 70
        s.dll.fmi3FreeInstance(None)
    finally:
        _close(s)


def test_a_fall_ends_the_run_at_the_fmi2_fall_time(fmu3, fmu_path):
    """Too slow a start (dtheta1 = 0.1 rad/s) falls back: FMI 3.0 says terminateSimulation at
    the time FMI 2.0's fmi2DoStep was discarded at, and logs why."""
    from fmpy.fmi2 import FMU2Slave, fmi2LastSuccessfulTime
    md2 = fmpy.read_model_description(str(fmu_path))
    d2 = fmpy.extract(str(fmu_path))
    two = FMU2Slave(guid=md2.guid, unzipDirectory=d2, modelIdentifier="pvpdw_biped", instanceName="two")
    two._unzipped = d2
    two.instantiate()
    log3 = Log()
    three, vr = _slave(fmu3, log3, earlyReturnAllowed=True)
    try:
        two.setReal([vr["dtheta1"]], [0.1])
        three.setFloat64([vr["dtheta1"]], [0.1])
        two.setupExperiment(startTime=0.0)
        two.enterInitializationMode()
        two.exitInitializationMode()
        three.enterInitializationMode(startTime=0.0)
        three.exitInitializationMode()
        t = 0.0
        with pytest.raises(FMICallException):   # fmi2Discard
            for k in range(100):
                two.doStep(0.05 * k, 0.05)
        t2 = two.getRealStatus(fmi2LastSuccessfulTime)
        for _ in range(100):
            _, terminate, early, t = three.doStep(t, 0.05)
            if terminate:
                break
        assert terminate and early and 0.5 < t < 5
        assert abs(t - t2) < 1e-9
        assert log3.last().startswith(f"the biped fell at t = {t:.12g} s: the hip is at y_hip")
    finally:
        _close(three)
        two.freeInstance()
        shutil.rmtree(d2, ignore_errors=True)


# ---------------------------------------------------------------- the controllers as FMI 3.0
GAINS = {"K_theta1": 0.5, "K_dtheta1": -0.2, "K_dtheta2": 0.1, "theta1_star": -0.25,
         "dtheta1_star": 0.67, "dtheta2_star": 0.68}   # any gains: dphi then moves at each strike


@pytest.mark.parametrize("name, starts", [("pvpdw_law", {"phi": 0.02}), ("stepcontrol", GAINS)])
def test_controllers_give_the_fmi2_outputs_bit_for_bit(controllers3, name, starts):
    """Fed the biped's recorded outputs (Table I run, two heel strikes), the FMI 3.0 controller
    returns exactly the FMI 2.0 one's outputs at every communication point."""
    stimuli = recorded_input(name, {"StartTime": 0.0, "StopTime": T_END, "StepSize": 0.01, "RelTol": 1e-10})
    runs = [fmpy.simulate_fmu(str(p), stop_time=T_END, output_interval=0.01, input=stimuli, start_values=starts)
            for p in (ensure_fmu(MODELS[name]), controllers3[name])]
    names = runs[0].dtype.names[1:]
    assert names == runs[1].dtype.names[1:] and len(runs[0]) == len(runs[1]) == len(stimuli)
    for n in names:
        assert np.array_equal(runs[0][n], runs[1][n]), n
    out = runs[1][names[0]]
    assert len(np.unique(out)) > 2   # the output follows its input (not a constant)
    if name == "stepcontrol":
        assert runs[1]["updates"][-1] == 3   # the start, then one update per heel strike


def test_controller_state_round_trips_through_serialization(controllers3):
    fmu = controllers3["stepcontrol"]
    log = Log()
    s, vr = _slave(fmu, log)
    ins = [vr[n] for n in ("theta1_plus", "dtheta1_plus", "dtheta2_plus")]

    def steps(k0: int, k1: int) -> list[float]:
        for k in range(k0, k1):
            s.setInt32([vr["step_count"]], [k // 3])   # a "heel strike" every third step
            s.setFloat64(ins, [-0.25 + 0.01 * k, 0.6, 0.7])
            s.doStep(0.1 * k, 0.1)
        return s.getFloat64([vr["dphi"], vr["dphi_raw"]]) + s.getInt32([vr["updates"]])

    try:
        s.setFloat64([vr[n] for n in GAINS], list(GAINS.values()))
        s.enterInitializationMode(startTime=0.0)
        s.exitInitializationMode()
        steps(0, 4)
        assert _round_trip(s, log, lambda: steps(4, 10))[-1] == 4
    finally:
        _close(s)


def test_controller_calls_that_do_not_apply_return_error_with_a_message(controllers3):
    log = Log()
    s, vr = _slave(controllers3["pvpdw_law"], log)
    try:
        with pytest.raises(FMICallException):
            s.enterEventMode()
        assert "has no event mode" in log.last()
        with pytest.raises(FMICallException):
            s.setFloat64([vr["u1"]], [1.0])
        assert "u1 is an output and cannot be set" in log.last()
        s.enterInitializationMode(startTime=0.0)
        s.exitInitializationMode()
        with pytest.raises(FMICallException):
            s.setFloat64([vr["phi"]], [0.02])
        assert "can only be set before initialization ends" in log.last()
    finally:
        _close(s)


def test_the_fmi3_c_driver_walks_the_binary_as_fmpy_does(fmu3, controllers3, tmp_path):
    """fmu_build/fmi3_driver.c (the FMI 3.0 driver for binaries of other platforms under qemu or
    wine) run natively: the heel-strike times fmpy gives, to the last bit; a controller steps."""
    from importlib import resources
    exe = tmp_path / "fmi3_driver"
    subprocess.run(["cc", "-O2", "-std=c99", "-Wall", "-Werror", "-I", str(Path(fmpy.__file__).parent / "c-code"),
                    str(resources.files("pvpdw_cosim.fmu_build") / "fmi3_driver.c"), "-o", str(exe), "-ldl"],
                   check=True)
    for fmu in (fmu3, controllers3["pvpdw_law"]):
        md = fmpy.read_model_description(str(fmu))
        member = f"binaries/x86_64-linux/{md.coSimulation.modelIdentifier}.so"
        lib = tmp_path / Path(member).name
        lib.write_bytes(zipfile.ZipFile(fmu).read(member))
        vr = _vrs(md)
        biped = fmu == fmu3
        args = [str(vr["step_count"]), str(vr["t_impact_last"]), "2"] if biped else []
        out = subprocess.run([str(exe), str(lib), md.guid, *args], capture_output=True, text=True, timeout=120)
        assert out.returncode == 0, out.stdout + out.stderr
        lines = out.stdout.splitlines()
        assert lines[0] == "platform fmi3 3.0"
        if biped:
            r = fmpy.simulate_fmu(str(fmu), stop_time=T_END, output_interval=0.05, output=OUT)
            assert [float(x.split()[2]) for x in lines[1:]] == _strikes(r).tolist()
        else:
            assert lines[1:] == ["stepped 10"]
