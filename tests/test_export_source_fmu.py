"""Source FMU: `build-fmu --with-sources` ships the C sources, and `fmpy compile` on a copy
without binaries/ rebuilds an FMU that simulates like the original."""
from __future__ import annotations

import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
import zipfile

import fmpy
import numpy as np
import pytest
from fmpy.validation import validate_fmu

from pvpdw_cosim.cli import main

BINARY = f"binaries/{fmpy.platform}/pvpdw_biped{fmpy.sharedLibraryExtension}"


@pytest.fixture(scope="module")
def source_fmu(tmp_path_factory):
    out = tmp_path_factory.mktemp("srcfmu") / "pvpdw_biped.fmu"
    assert main(["build-fmu", "--with-sources", "--out", str(out)]) == 0
    return out


@pytest.fixture(scope="module")
def rebuilt(source_fmu, tmp_path_factory):
    """A copy without binaries/, compiled by `fmpy compile` (its own CMake project)."""
    out = tmp_path_factory.mktemp("rebuilt") / "pvpdw_biped.fmu"
    with zipfile.ZipFile(source_fmu) as src, zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as dst:
        for info in src.infolist():
            if not info.filename.startswith("binaries/"):
                dst.writestr(info, src.read(info))
    with zipfile.ZipFile(out) as z:
        assert not any(n.startswith("binaries/") for n in z.namelist())
    r = subprocess.run([sys.executable, "-m", "fmpy.cli", "compile", "--all-warnings", "--warning-as-error", str(out)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    return out


def test_sources_listed_and_present(source_fmu):
    with zipfile.ZipFile(source_fmu) as z:
        names = set(z.namelist())
        root = ET.fromstring(z.read("modelDescription.xml"))
    for iface in ("ModelExchange", "CoSimulation"):
        files = [f.get("name") for f in root.find(iface).find("SourceFiles")]
        assert files == ["pvpdw_biped_all.c"], files
        for f in files:
            assert f"sources/{f}" in names
    for header in ("fmi2Functions.h", "model_vars.h", "pvpdw_model.h", "pvpdw_model.c", "fmi2_biped.c"):
        assert f"sources/{header}" in names, header
    assert BINARY in names
    assert validate_fmu(str(source_fmu)) == []


def walk(fmu, n_steps=10):
    """Per-step descriptors of a co-simulation through fmpy.simulate_fmu.

    (Not a second Simulator in this process: each Simulator registers its logger with fmpy's
    process-global logger proxy, and a freed one crashes the next FMU that logs.)
    """
    names = ["step_count", "t_impact_last", "alpha_last", "T_last", "dX_last", "SR_last", "impulse_y_last"]
    res = fmpy.simulate_fmu(str(fmu), fmi_type="CoSimulation", stop_time=1.3 * n_steps, output_interval=0.05,
                            output=names, validate=False)
    first = np.concatenate([[True], np.diff(res["step_count"]) > 0]) & (res["step_count"] > 0)
    rows = res[first][:n_steps]
    assert list(rows["step_count"]) == list(range(1, n_steps + 1))
    return rows


def test_fmpy_compile_rebuilds_a_working_fmu(rebuilt, source_fmu, sim):
    with zipfile.ZipFile(rebuilt) as z:
        assert BINARY in z.namelist()
    assert validate_fmu(str(rebuilt)) == []
    a, b = walk(source_fmu), walk(rebuilt)
    for key in ("t_impact_last", "alpha_last", "T_last", "dX_last", "SR_last", "impulse_y_last"):
        assert np.max(np.abs(a[key] - b[key])) < 1e-12, key
    ref = sim.run_steps(10)
    assert np.max(np.abs(b["t_impact_last"] - ref.column("t_impact"))) < 1e-12


def test_rebuilt_binary_exports_only_fmi2_functions(rebuilt, tmp_path):
    nm = shutil.which("nm")
    if nm is None or not sys.platform.startswith("linux"):
        pytest.skip("symbol table check needs GNU nm on Linux")
    with zipfile.ZipFile(rebuilt) as z:
        z.extract(BINARY, tmp_path)
    out = subprocess.run([nm, "-D", "--defined-only", str(tmp_path / BINARY)], capture_output=True,
                         text=True, check=True).stdout
    symbols = [line.split()[-1] for line in out.splitlines() if line.split()[1:2] in (["T"], ["D"], ["B"], ["R"])]
    assert len(symbols) == 44, symbols   # the 44 functions of FMI 2.0 ME + CS
    assert all(s.startswith("fmi2") for s in symbols), [s for s in symbols if not s.startswith("fmi2")]


def test_rebuilt_fmu_model_exchange_through_fmpy(rebuilt, sim):
    """The other interface of the rebuilt binary: fmpy's CVode with event location."""
    res = fmpy.simulate_fmu(str(rebuilt), fmi_type="ModelExchange", stop_time=3.0, output_interval=0.01,
                            relative_tolerance=1e-8, output=["step_count", "t_impact_last"], validate=False)
    ref = sim.run_steps(2)
    assert res["step_count"][-1] == 2
    t_me = np.unique(res["t_impact_last"][res["step_count"] > 0])
    assert np.max(np.abs(t_me - ref.column("t_impact"))) < 1e-5
