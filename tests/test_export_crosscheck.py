"""`build-fmu --reference`: FMI Cross-Check style `<model>_ref.opt` / `<model>_ref.csv` next to
the FMU, in the format the cross-check scripts read, reproduced by re-simulation."""
from __future__ import annotations

import math

import fmpy
import numpy as np
import pytest

from pvpdw_cosim.cli import main
from pvpdw_cosim.export import crosscheck


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("xc") / "pvpdw_biped.fmu"
    assert main(["build-fmu", "--reference", "--out", str(out)]) == 0
    return out


def test_files_are_named_after_the_fmu(reference):
    assert crosscheck.reference_paths(reference) == (reference.with_name("pvpdw_biped_ref.csv"),
                                                     reference.with_name("pvpdw_biped_ref.opt"))
    for p in crosscheck.reference_paths(reference):
        assert p.is_file()


def test_opt_file_follows_the_rules(reference):
    _, opt = crosscheck.reference_paths(reference)
    lines = opt.read_text().splitlines()
    assert all(len(line.split(",")) == 2 for line in lines)
    opts = crosscheck.read_opt(opt)
    assert opts == {"StartTime": 0.0, "StopTime": 10.0, "StepSize": 0.01, "RelTol": 1e-10}


def test_csv_follows_the_rules(reference):
    csv, opt = crosscheck.reference_paths(reference)
    header = csv.read_text().splitlines()[0].split(",")
    assert header[0] == '"time"' and all(h.startswith('"') and h.endswith('"') for h in header)
    ref = crosscheck.read_reference(csv)
    opts = crosscheck.read_opt(opt)
    assert ref.dtype.names[0] == "time"
    assert np.all(np.diff(ref["time"]) > 0)
    n = round((opts["StopTime"] - opts["StartTime"]) / opts["StepSize"]) + 1
    assert len(ref) == n and ref["time"][0] == 0.0 and ref["time"][-1] == pytest.approx(10.0)
    outputs = crosscheck.output_names(reference)
    assert list(ref.dtype.names[1:]) == outputs
    # the same reader as the cross-check scripts
    traj = np.genfromtxt(csv, delimiter=",", names=True, deletechars="")
    assert len(traj) == n
    # the gait walks through the reference: heel strikes every ~1.27 s
    assert ref["step_count"][-1] == 7
    first = int(np.argmax(ref["step_count"] > 0))
    # every output is finite at every point (OMSimulator refuses NaN); before the first strike
    # the step outputs describe the start state and step_count = 0 says no step has ended
    assert all(np.all(np.isfinite(ref[n])) for n in outputs), [n for n in outputs if not np.all(np.isfinite(ref[n]))]
    assert np.all(ref["alpha_last"][:first] == -ref["theta1_plus"][0]) and np.all(ref["T_last"][:first] == 0)
    assert np.all(ref["T_last"][first:] > 1.0)


def test_fmpy_resimulation_reproduces_the_csv(reference):
    csv, opt = crosscheck.reference_paths(reference)
    ref = crosscheck.read_reference(csv)
    result = crosscheck.simulate(reference, crosscheck.read_opt(opt))
    dev = crosscheck.max_deviation(result, ref)
    assert max(dev.values()) < 1e-12, {k: v for k, v in dev.items() if v >= 1e-12}


def test_libcosim_resimulation_reproduces_the_csv(reference):
    pytest.importorskip("libcosimpy", reason="libcosimpy (pip install libcosimpy) is not installed")
    from pvpdw_cosim.conformance.importers import libcosim_series
    csv, opt = crosscheck.reference_paths(reference)
    ref = crosscheck.read_reference(csv)
    opts = crosscheck.read_opt(opt)
    names = crosscheck.output_names(reference)
    got = libcosim_series(reference, names, opts["StopTime"], opts["StepSize"])
    rows = ref[1:]   # libcosim reports after each step, from t = StepSize on
    assert np.max(np.abs(got["time"] - rows["time"])) < 1e-9
    worst = {}
    for name in names:
        a, b = got[name], rows[name].astype(float)
        assert np.array_equal(np.isnan(a), np.isnan(b)), name
        worst[name] = float(np.nanmax(np.abs(a - b))) if not np.all(np.isnan(a)) else 0.0
    assert max(worst.values()) < 1e-9, worst


def test_reference_csv_changes_when_the_model_does(reference, tmp_path):
    """The comparison can fail: a run with another phi is far from the reference."""
    csv, opt = crosscheck.reference_paths(reference)
    ref = crosscheck.read_reference(csv)
    opts = crosscheck.read_opt(opt)
    other = fmpy.simulate_fmu(str(reference), fmi_type="CoSimulation", stop_time=opts["StopTime"],
                              output_interval=opts["StepSize"], start_values={"phi": 0.012},
                              output=["x_hip"], validate=False)
    dev = crosscheck.max_deviation(other, ref, ["x_hip"])
    assert dev["x_hip"] > 1e-3 and math.isfinite(dev["x_hip"])


def test_the_fmu_carries_the_reference_run_as_fmi_ls_ref(reference):
    """`--reference` also puts the run into the FMU (FMI-LS-REF): the chosen variables of the
    same run, to the last digit of the CSV next to it."""
    import zipfile
    with zipfile.ZipFile(reference) as z:
        names = z.namelist()
        assert "extra/org.fmi-standard.fmi-ls-ref/fmi-ls-manifest.xml" in names
        inside = z.read("extra/org.fmi-standard.fmi-ls-ref/table1_ref.csv").decode().splitlines()
    beside = crosscheck.read_reference(crosscheck.reference_paths(reference)[0])
    header = [h.strip('"') for h in inside[0].split(",")]
    assert header == ["time", *crosscheck.REF_VARIABLES["biped"]] and len(inside) == len(beside) + 1
    last = dict(zip(header, map(float, inside[-1].split(",")), strict=True))
    assert all(last[n] == beside[n][-1] for n in header)
