"""The FMI 3 FMU's heel-strike records in bulk (strike_records, fmu_build/fmi3_biped.c): the
Simulator's bulk runs give the per-strike runs' records bit for bit, the array and its count
behave as declared, and the FMU stays one a plain importer (fmpy) runs."""
from __future__ import annotations

import shutil
import xml.etree.ElementTree as ET
import zipfile

import fmpy
import numpy as np
import pytest
from fmpy.fmi1 import FMICallException
from fmpy.fmi3 import FMU3Slave

from pvpdw_cosim.fmu.build import ensure_fmu
from pvpdw_cosim.fmu.description import STRIKE_COLUMNS, STRIKE_ROWS
from pvpdw_cosim.simulate import RECORD_VARIABLES, Simulator


@pytest.fixture(scope="module")
def fmu3():
    return ensure_fmu(fmi_version=3)


@pytest.fixture(scope="module")
def sim3(fmu3):
    with Simulator(fmu3) as s:
        yield s


def _both(sim: Simulator, **kw):
    """The same run in bulk and heel strike by heel strike (the Simulator without its bulk)."""
    bulk = sim.bulk
    assert bulk is not None
    a = sim.run(**kw)
    sim.bulk = None
    try:
        b = sim.run(**kw)
    finally:
        sim.bulk = bulk
    return a, b


@pytest.mark.parametrize("kw", [
    {"n_steps": 20},
    {"t_end": 14.0},                     # ends between heel strikes
    {"n_steps": 20, "u_ext": (1.0, 0.0)},   # falls after 6 heel strikes
], ids=["20 steps", "t_end", "a fall"])
def test_bulk_records_equal_the_per_strike_records(sim3, kw):
    a, b = _both(sim3, **kw)
    assert a.steps == b.steps and len(a.steps) > 5   # every value bit for bit (the same solver path)
    assert (a.fell, a.reason, a.end_time, a.state) == (b.fell, b.reason, b.end_time, b.state)
    assert [r["t_impact"] for r in a.steps] == sorted({r["t_impact"] for r in a.steps})
    # the stepping API goes on a heel strike at a time after a bulk run
    if not a.fell:
        n = sim3.step_count
        assert sim3.step_to_strike() is not None and sim3.step_count == n + 1


def test_columns_are_the_record_variables():
    assert STRIKE_COLUMNS == RECORD_VARIABLES


def test_declaration_is_valid_fmi3(fmu3):
    fmpy.read_model_description(str(fmu3), validate=True)   # the FMI 3.0 schema and fmpy's rules
    with zipfile.ZipFile(fmu3) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
    rec = root.find("ModelVariables/Float64[@name='strike_records']")
    # local, not output: an importer reading each output as one value never meets the array
    assert (rec.get("causality"), rec.get("variability")) == ("local", "discrete")
    assert [d.get("start") for d in rec.findall("Dimension")] == [str(STRIKE_ROWS), str(len(RECORD_VARIABLES))]
    assert rec.get("description").endswith("columns " + " ".join(RECORD_VARIABLES))
    filled = root.find("ModelVariables/Int32[@name='strike_records_filled']")
    per = root.find("ModelVariables/Int32[@name='strikes_per_return']")
    assert filled.get("causality") == "local"
    assert (per.get("causality"), per.get("variability"), per.get("start")) == ("parameter", "tunable", "1")
    for v in (rec, filled):
        for tag in ("Output", "InitialUnknown"):
            assert root.find(f"ModelStructure/{tag}[@valueReference='{v.get('valueReference')}']") is None


def test_count_resets_and_the_rows_are_the_strikes(fmu3, sim3):
    want = sim3.run_steps(5).steps
    md = fmpy.read_model_description(str(fmu3))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    unzipped = fmpy.extract(str(fmu3))
    messages = []
    s = FMU3Slave(guid=md.guid, unzipDirectory=unzipped, modelIdentifier=md.coSimulation.modelIdentifier,
                  instanceName="bulk")
    try:
        s.instantiate(earlyReturnAllowed=True, logMessage=lambda env, st, cat, m: messages.append(m.decode()))
        s.enterInitializationMode()
        s.exitInitializationMode()

        def step(h, per):
            s.setInt32([vr["strikes_per_return"]], [per])
            _, terminate, early, t = s.doStep(s.time, h)
            s.time = t if early else s.time + h
            n = s.getInt32([vr["strike_records_filled"]])[0]
            rows = np.array(s.getFloat64([vr["strike_records"]], nValues=STRIKE_ROWS * len(RECORD_VARIABLES)))
            return n, early, rows.reshape(STRIKE_ROWS, -1)

        s.time = 0.0
        n, early, rows = step(100.0, 3)   # returns early at the third heel strike
        assert (n, early) == (3, True) and s.getInt32([vr["step_count"]])[0] == 3
        assert s.time == want[2]["t_impact"]
        n2, _, rows2 = step(100.0, 1)     # the count starts again: one strike
        assert n2 == 1 and s.getInt32([vr["step_count"]])[0] == 4
        assert step(1e-3, 1)[0] == 0        # no strike in the step: none filled
        got = [*rows[:3], rows2[0]]
        for g, w in zip(got, want[:4], strict=True):
            assert list(g) == [*(w[k] for k in list(w)[:-1]), *w["state_plus"]]
        with pytest.raises(FMICallException):
            s.setInt32([vr["strikes_per_return"]], [STRIKE_ROWS + 1])
        assert messages[-1] == f"fmi3SetInt32: strikes_per_return = {STRIKE_ROWS + 1} is outside [1, {STRIKE_ROWS}] " \
                               "(the rows of strike_records)"
    finally:
        s.freeInstance()
        shutil.rmtree(unzipped, ignore_errors=True)


@pytest.mark.parametrize("kind", ["CoSimulation", "ModelExchange"])
def test_fmpy_simulate_fmu_runs_it_with_the_array(fmu3, sim3, kind):
    r = fmpy.simulate_fmu(str(fmu3), stop_time=4.0, output_interval=0.1, fmi_type=kind,   # (locals: named)
                          output=["strike_records", "strike_records_filled", "step_count", *RECORD_VARIABLES])
    strikes = sim3.run(t_end=4.0).steps
    assert r["strike_records"].shape[1:] == (STRIKE_ROWS, len(RECORD_VARIABLES))
    assert r["step_count"][-1] == len(strikes) >= 2
    if kind == "ModelExchange":   # there the count runs from initialization
        n = r["strike_records_filled"][-1]
        rows = r["strike_records"][-1][:n]
        assert n == len(strikes)   # the last row is the scalar outputs of the last strike, exactly
        assert list(rows[-1]) == [r[name][-1] for name in RECORD_VARIABLES]
        # the times as fmpy's solver located the events (its default tolerance)
        np.testing.assert_allclose(rows[:, 0], [x["t_impact"] for x in strikes], atol=1e-4)
