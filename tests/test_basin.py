"""Basins of attraction on the atlas's engine (robustness.basin, atlas.cells): small grids.

The gait's own section point settles at once on it, a point far out falls, the fractions of
the classes add up to the cells computed, a map killed (SIGKILL) and resumed is the map run
whole, the LocalCluster map is the serial one, and bad grids are one clear line.
"""
from __future__ import annotations

import math
import multiprocessing
import os
import signal
import time
from pathlib import Path

import numpy as np
import pytest

from pvpdw_cosim.atlas.cells import section_state, steps_to_settle
from pvpdw_cosim.atlas.store import CREATED, TIMING, Store, load
from pvpdw_cosim.cli import main
from pvpdw_cosim.robustness.basin import reference, run_basin


def _same(a, b) -> list[str]:
    """Names of the data variables (timings aside) that differ between two stores."""
    return [v for v in a.data_vars if v not in TIMING
            and not np.array_equal(a[v].values, b[v].values, equal_nan=a[v].dtype.kind == "f")]


def _done(path) -> int:
    return int(Store(path, writable=False).verify()[0].sum()) if (Path(path) / CREATED).exists() else 0


@pytest.fixture(scope="module")
def refs():
    """Table I's reference gaits: the open loop's stable 2-period gait, the held 1-period one."""
    return {"none": reference({}, "none"), "stepcontrol": reference({}, "stepcontrol")}


def _grid_through(point: dict, n: int = 24) -> list[str]:
    """A grid through the gait's own point (to 12 digits, as grids round): alpha in steps of
    0.01 rad from 0.08 below it to 0.15 above it (n = 24); dtheta1 from 0.1 below it in steps
    of 0.05 rad/s and one 1.2 above it (6 rows; n = 2: the point and one 0.15 rad, 1.2 rad/s off)."""
    a = [point["alpha"] + 0.01 * i for i in range(-8, 16)] if n == 24 else [point["alpha"], point["alpha"] + 0.15]
    w = [point["dtheta1"] + 0.05 * j for j in range(-2, 3)] if n == 24 else [point["dtheta1"]]
    w.append(point["dtheta1"] + 1.2)
    return ["alpha=" + ",".join(f"{v:.12f}" for v in a), "dtheta1=" + ",".join(f"{v:.12f}" for v in w)]


@pytest.fixture(scope="module")
def maps(refs, tmp_path_factory, fmu_path):
    """The open loop's 24 x 6 map and the closed loop's 2 x 2 map, serial."""
    out = {}
    for ctrl, ref in refs.items():
        path = tmp_path_factory.mktemp("basin") / ctrl
        r = run_basin(_grid_through(ref.section, 24 if ctrl == "none" else 2), path, controller=ctrl,
                      ref=ref, serial=True, progress=False, report=lambda s: None, fmu_path=fmu_path)
        out[ctrl] = (r, load(path))
    return out


def test_reference_gaits_are_table_I_s(refs, reference):
    assert refs["none"].period == 2 and refs["none"].controller is None
    held = refs["stepcontrol"]
    assert held.period == 1 and held.controller["name"] == "stepcontrol"
    # the held gait is the 1-period gait of MODEL.md (alpha = -theta1 just after impact)
    assert held.section["alpha"] == pytest.approx(-reference["state_plus"][0], abs=1e-8)
    assert held.section["dtheta1"] == pytest.approx(reference["state_plus"][2], abs=1e-8)
    assert section_state(**held.section) == pytest.approx(reference["state_plus"], abs=1e-8)


@pytest.mark.parametrize("ctrl", ["none", "stepcontrol"])
def test_the_gaits_own_point_is_its_attractor_and_a_far_point_falls(maps, refs, ctrl):
    r, ds = maps[ctrl]
    att, settle = ds["attractor"].values, ds["steps_to_settle"].values
    i, j = (8, 2) if ctrl == "none" else (0, 0)         # the gait's own point
    assert att[i, j] == refs[ctrl].period, ds["fall_reason"].values[i, j]
    assert 0 <= settle[i, j] <= 1
    assert att[-1, -1] == -1 and settle[-1, -1] == -1   # 0.15 rad and 1.2 rad/s off: a fall
    assert "fell" in str(ds["fall_reason"].values[-1, -1])
    assert np.array_equal(att, ds["period"].values)     # the atlas's own class codes


def test_the_basin_fractions_add_up(maps):
    for r, ds in maps.values():
        classes = r["summary"]["classes"]
        assert sum(c["cells"] for c in classes.values()) == r["summary"]["cells_computed"] == ds["attractor"].size
        assert math.fsum(c["fraction"] for c in classes.values()) == pytest.approx(1.0, abs=1e-12)
        for label, c in classes.items():
            code = -1 if label == "fall" else int(label.split()[-1])
            assert c["cells"] == int((ds["attractor"].values == code).sum())


def test_steps_to_settle_counts_from_the_last_state_off_the_cycle():
    cycle = [(0.0, 0.0), (1.0, 1.0)]
    states = [(5.0, 5.0), (0.5, 0.0), (1.0, 1.0 + 1e-9), (0.0, 0.0), (1.0, 1.0), (0.0, 0.0)]
    assert steps_to_settle(states, cycle, 1e-6) == 2
    assert steps_to_settle(states[2:], cycle, 1e-6) == 0
    assert steps_to_settle(states + [(3.0, 0.0)], cycle, 1e-6) == -1


def test_bad_grid_names_are_one_clear_error(capsys, tmp_path):
    for args, problem in (
            (["--grid", "l_T=0.1:0.3:3", "--grid", "alpha=0.2:0.3:3"],
             "--grid l_T: not a coordinate of this map (alpha, dtheta1, dtheta2)"),
            (["--grid", "alpha=0.2:0.3:3", "--grid", "dtheta1=0.5,0.6", "--set", "alpha=0.2"],
             "alpha is on the grid and cannot also be --set"),
            (["--grid", "alpha=0.2:0.3:3", "--grid", "dtheta1=0.5,0.6", "--set", "R=0.2"],
             "--set R: a basin's coordinates are alpha, dtheta1, dtheta2"),
            (["--grid", "alpha=0.2:1.7:3", "--grid", "dtheta1=0.5,0.6"],
             "--grid alpha: 1.7 rad is not a leg angle"),
            (["--grid", "alpha=0.2:0.3:3"], "a basin maps two or three section coordinates")):
        assert main(["basin", *args, "--out", str(tmp_path / "never-made")]) == 2
        err = capsys.readouterr().err
        assert err.startswith("pvpdw: error: ") and problem in err and err.count("\n") == 1, err
    assert not (tmp_path / "never-made").exists()


def _walk_basin(grids, out, ref, fmu_path, tmp) -> None:
    """The forked child of the kill test: its temporary files (the FMU's unzipped copy) go
    to `tmp`, inside the test's folder, since a process killed with SIGKILL cannot clean up."""
    import tempfile

    from row_gate import hold_after
    tempfile.tempdir = str(tmp)
    hold_after(2)   # the kill comes mid-map however the processes are scheduled
    run_basin(grids, out, ref=ref, serial=True, progress=False, report=lambda s: None, fmu_path=fmu_path)


def test_resume_after_kill_9_gives_the_same_store(tmp_path, maps, refs, fmu_path):
    """The open loop's map killed (SIGKILL) after two rows; a resume completes it into the
    store the uninterrupted run made, bit for bit. (The map runs in a forked child: it has the
    reference gait and the imports already, as a second `pvpdw basin` would not.)"""
    grids = _grid_through(refs["none"].section)
    killed, tmp = tmp_path / "killed", tmp_path / "tmp"
    tmp.mkdir()
    child = multiprocessing.get_context("fork").Process(
        target=_walk_basin, args=(grids, killed, refs["none"], fmu_path, tmp))
    child.start()
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and child.is_alive() and _done(killed) < 2:
            time.sleep(0.01)
        os.kill(child.pid, signal.SIGKILL)
        child.join(10)
    finally:
        if child.is_alive():
            child.kill()
    rows_at_kill = _done(killed)
    assert rows_at_kill == 2, rows_at_kill   # held there
    run_basin(grids, killed, ref=refs["none"], resume=True, serial=True, progress=False,
              report=lambda s: None, fmu_path=fmu_path)
    a, whole = load(killed), maps["none"][1]
    assert not _same(a, whole)
    assert (a["attractor"].values == 2).any() and (a["attractor"].values == -1).any()


def test_the_localcluster_map_is_the_serial_map(maps, refs, tmp_path, fmu_path):
    r, serial = maps["stepcontrol"]
    run_basin(_grid_through(refs["stepcontrol"].section, 2), tmp_path / "dask", controller="stepcontrol",
              ref=refs["stepcontrol"], workers=1, progress=False, report=lambda s: None, fmu_path=fmu_path)
    assert not _same(load(tmp_path / "dask"), serial)


def test_basin_plot_draws_the_stores_side_by_side(maps, tmp_path, capsys):
    paths = [r["run"]["path"] for r, _ in maps.values()]
    assert main(["basin-plot", *paths, "--out", str(tmp_path / "b.png")]) == 0
    assert capsys.readouterr().out.strip() == str(tmp_path / "b.png")
    assert (tmp_path / "b.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
