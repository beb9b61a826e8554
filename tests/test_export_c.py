"""`pvpdw export-c`: the standalone C tree builds with CMake alone and its example program,
which drives the model through the FMI 2.0 co-simulation calls, gives fmpy's numbers."""
from __future__ import annotations

import subprocess

import numpy as np
import pytest

from pvpdw_cosim.cli import main
from pvpdw_cosim.export.ctree import cmake_build, parse_example
from pvpdw_cosim.simulate import STEP_FIELDS

TREE_FILES = ("CMakeLists.txt", "pvpdw_model.c", "pvpdw_model.h", "model_vars.h", "model_sizes.h", "fmi2_biped.c",
              "fmi2_shared.inc", "cosim_solver.c", "cosim_solver.h",
              "pvpdw_biped_all.c", "fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h",
              "example_cosim.c", "modelDescription.xml", "README.txt")


@pytest.fixture(scope="module")
def tree(tmp_path_factory):
    dest = tmp_path_factory.mktemp("export") / "c"
    assert main(["export-c", str(dest)]) == 0
    return dest


@pytest.fixture(scope="module")
def example(tree):
    built = cmake_build(tree, tree / "build")
    assert "example" in built, "CMake did not build example_cosim"
    return built["example"]


def run_example(exe, *args) -> dict:
    r = subprocess.run([str(exe), *map(str, args)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr
    out = parse_example(r.stdout)
    assert out["live_blocks"] == 0, "the example's memory callbacks saw unfreed blocks"
    return out


def test_tree_is_complete_and_needs_no_python(tree):
    for name in TREE_FILES:
        assert (tree / name).is_file(), name
    cmake = (tree / "CMakeLists.txt").read_text().lower()
    assert "python" not in cmake
    for name in ("fmi2_biped.c", "pvpdw_model.c", "example_cosim.c"):
        text = (tree / name).read_text()
        assert "#include <Python.h>" not in text


def test_plain_cmake_commands_build_library_and_example(tree, tmp_path):
    """Exactly the two commands of the README, in a fresh build folder."""
    build = tmp_path / "b"
    for cmd in (["cmake", "-S", str(tree), "-B", str(build)], ["cmake", "--build", str(build)]):
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    assert (build / "example_cosim").exists() or (build / "Debug" / "example_cosim.exe").exists()


def test_example_matches_fmpy_to_1e_9(example, sim):
    out = run_example(example)
    steps = out["steps"]
    assert [s["step"] for s in steps] == list(range(1, 11))
    ref = sim.run_steps(10)
    assert not ref.fell and len(ref.steps) == 10
    worst = 0.0
    for got, want in zip(steps, ref.steps):
        for key, var in STEP_FIELDS.items():
            assert got[var] == pytest.approx(want[key], rel=1e-9, abs=1e-9), (got["step"], var)
            worst = max(worst, abs(got[var] - want[key]))
        assert np.allclose([got[n] for n in ("theta1_plus", "theta2_plus", "dtheta1_plus", "dtheta2_plus")],
                           want["state_plus"], rtol=1e-9, atol=1e-9)
    # the same FMI layer and solver: in practice the numbers are identical
    assert worst < 1e-12


def test_example_parameter_and_communication_step(example, sim):
    """phi from the command line reaches the model; the communication step does not matter."""
    a = run_example(example, 4, 0.01, 0.011)["steps"]
    b = run_example(example, 4, 0.13, 0.011)["steps"]
    ref = sim.run_steps(4, params={"phi": 0.011})
    default = sim.run_steps(4)
    t_a = np.array([s["t_impact_last"] for s in a])
    assert np.max(np.abs(t_a - ref.column("t_impact"))) < 1e-9
    assert np.max(np.abs(t_a - np.array([s["t_impact_last"] for s in b]))) < 1e-9
    assert abs(t_a[-1] - default.column("t_impact")[-1]) > 1e-3  # phi changed the gait


def test_example_rejects_bad_arguments(example):
    r = subprocess.run([str(example), "0"], capture_output=True, text=True, timeout=30)
    assert r.returncode == 2 and "usage" in r.stderr
