"""The gait atlas: grids, early settling, the store, resume, and the execution paths agree.

The maps are small (2-8 rows of 7 cells). Agreement is checked between independent
computations: an atlas row against `pvpdw sweep`, early settling against the fixed transient,
a resumed store after kill -9 against an uninterrupted one, and the serial, LocalCluster and
real-cluster (`dask scheduler` + `dask worker` processes) maps against each other, bit for bit.
"""
from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from row_gate import kill_mid_map

from pvpdw_cosim.atlas import settle as settle_mod
from pvpdw_cosim.atlas.grid import Settings, parse_grid
from pvpdw_cosim.atlas.run import origin_state, run_atlas
from pvpdw_cosim.atlas.store import CREATED, TIMING, Store, load, lock
from pvpdw_cosim.cli import main
from pvpdw_cosim.errors import Busy, DataError, InputError

L_T = "l_T=0.1:0.4:7"          # through the first doublings to the fall (R about 0.3)
R2 = "R=0.28,0.32"


def _same(a, b) -> list[str]:
    """Names of the data variables (timings aside) that differ between two atlases."""
    bad = [v for v in a.data_vars if v not in TIMING
           and not np.array_equal(a[v].values, b[v].values, equal_nan=a[v].dtype.kind == "f")]
    bad += [c for c in a.coords if not np.array_equal(a[c].values, b[c].values)]
    return bad


def _done(path) -> int:
    """Rows written and verified (0 while the store is being made)."""
    return int(Store(path, writable=False).verify()[0].sum()) if (Path(path) / CREATED).exists() else 0


def _map(tmp_path, name, grids=(L_T, R2), settings=None, **kw):
    grid = parse_grid(list(grids), settings=settings or Settings())
    out = tmp_path / name
    summary = run_atlas(grid, out, progress=False, report=lambda s: None,
                        **({"serial": True} | kw))
    return grid, out, summary


@pytest.fixture(scope="module")
def early(tmp_path_factory, fmu_path):
    """The small map with early settling, serial."""
    return _map(tmp_path_factory.mktemp("early"), "early", fmu_path=fmu_path)


# ---------------------------------------------------------------------------- grids
@pytest.mark.parametrize("args, problem", [
    (["--grid", "l_T=", "--grid", R2], "expects NAME=START:STOP:N"),
    (["--grid", "l_T=0.1", "--grid", R2], "at least two values"),
    (["--grid", "l_T=0.1:0.4:1", "--grid", R2], "N must be at least 2"),
    (["--grid", "l_T=0.1:0.4:x", "--grid", R2], "not a whole number"),
    (["--grid", "l_T=0.1:0.1:3", "--grid", R2], "START and STOP are both"),
    (["--grid", "l_T=0.1,0.3,0.2", "--grid", R2], "strictly increasing or decreasing"),
    (["--grid", "l_T=0.1,0.1", "--grid", R2], "given twice"),
    (["--grid", "foo=0:1:3", "--grid", R2], "unknown parameter 'foo'"),
    (["--grid", "tol=1e-8,1e-9", "--grid", R2], "only robot parameters"),
    (["--grid", L_T, "--grid", "l_T=0:1:3"], "--grid l_T is given twice"),
    (["--grid", L_T], "at least two parameters"),
    (["--grid", L_T, "--grid", R2, "--set", "R=0.3"], "cannot also be --set"),
    (["--grid", L_T, "--grid", "R=0.3,1.2"], "R = 1.2"),
    (["--grid", L_T, "--grid", R2, "--along", "m"], "--along m"),
    (["--grid", L_T, "--grid", R2, "--workers", "2"], "--workers sizes the LocalCluster"),
])
def test_bad_grids_give_one_line_errors(tmp_path, capsys, args, problem):
    out = tmp_path / "never"
    assert main(["atlas", *args, "--out", str(out), "--serial", "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("pvpdw: error: ") and problem in err[0], err
    assert not out.exists()


def test_grid_values_are_the_sweep_values():
    """START:STOP:N values are rounded as a sweep's, so they are the same floats."""
    from pvpdw_cosim.steady.sweep import SweepSpec
    g = parse_grid([L_T, "R=0.45:0.15:4"])
    assert list(g.axis("l_T").values) == SweepSpec("l_T", 0.1, 0.4, 0.05).values()
    assert g.axis("R").values == (0.45, 0.35, 0.25, 0.15)
    assert (g.along, g.n_rows, g.n_cells) == ("l_T", 4, 28)


def test_rows_form_a_tree_of_neighbours():
    """Each row's first cell is seeded by a neighbouring row's, and every row is reached from
    the first: a tree of depth sum(n - 1), not a chain through all rows."""
    g = parse_grid(["l_T=0:0.2:3", "R=0.2:0.3:3", "phi=0.01,0.012", "m_T=9,10,11"])
    rows = g.rows()
    assert len(set(rows)) == 3 * 2 * 3 and g.parent(rows[0]) is None
    seen = {rows[0]}
    for r in rows[1:]:
        p = g.parent(r)
        assert p in seen and sum(abs(a - b) for a, b in zip(p, r, strict=True)) == 1
        seen.add(r)

    def depth(r):
        return 0 if g.parent(r) is None else 1 + depth(g.parent(r))
    assert max(depth(r) for r in rows) == (3 - 1) + (2 - 1) + (3 - 1)


def test_cli_defaults_agree_with_the_settings():
    from pvpdw_cosim.atlas import grid, run
    from pvpdw_cosim.cli import atlas as cli
    assert (cli.CONNECT_TIMEOUT, cli.LARGE_CELLS) == (run.CONNECT_TIMEOUT, grid.LARGE_CELLS)
    s = Settings()
    ours = (s.tol, s.period_tol, s.settle_tol, s.max_transient, s.record, s.record_cycles)
    assert ours == (cli.SIM_TOL, cli.PERIOD_TOL, cli.SETTLE_TOL, cli.MAX_TRANSIENT, cli.RECORD,
                    cli.RECORD_CYCLES)


# ---------------------------------------------------------------------------- early settling
def _sequence(n, lam, amp, cycle=((0.0,) * 4,)):
    """x_i = cycle point (i mod k) + amp lam^i (1, -1, 0.5, 2): a linear transient."""
    c = np.array(cycle, float)
    v = np.array([1.0, -1.0, 0.5, 2.0])
    return [tuple(c[i % len(c)] + amp * lam ** i * v) for i in range(n)]


def test_settling_sees_through_a_slowly_converging_flip():
    """Multiplier -0.99999: x_(i+2) - x_i is 2e-11, under the tolerance, yet the 1-cycle is
    1e-6 away; a difference test would call it settled, the ratio estimate does not."""
    xs = _sequence(80, -0.99999, 1e-6)
    assert np.abs(np.subtract(xs[-1], xs[-3])).max() < 1e-10
    assert settle_mod.check(xs, 1e-10)[0] is None


def test_settling_finds_the_cycle_only_once_converged():
    two = ((0.1, 0.2, 0.3, 0.4), (0.1 + 1e-4, 0.2, 0.3, 0.4))
    assert settle_mod.check(_sequence(60, 0.5, 1e-3, two), 1e-10)[0] == 2
    assert settle_mod.check(_sequence(20, 0.5, 1e-3, two), 1e-10)[0] is None   # 1e-9 away
    assert settle_mod.check(_sequence(60, -0.5, 1e-3), 1e-10)[0] == 1
    assert settle_mod.check(_sequence(30, -1.5, 1e-12), 1e-10)[0] is None     # leaving a cycle


def test_early_settling_gives_the_fixed_transients_classes_and_cycle_values(tmp_path, early, fmu_path):
    """The same map with the sweep's fixed 300 + 32 steps: same classes, cycle values to 1e-8,
    far fewer steps."""
    _, out, s_early = early
    _, fixed_out, s_fixed = _map(tmp_path, "fixed", settings=Settings(early=False), fmu_path=fmu_path)
    a, b = load(out), load(fixed_out)
    assert np.array_equal(a.period.values, b.period.values)
    assert {1, 2, -1} <= set(a.period.values.ravel().tolist())   # the map crosses doublings and falls
    for v in ("speed", "SR", "step_period", "dX", "cycle_time", "alpha", "state"):
        assert np.allclose(a[v].values, b[v].values, rtol=0, atol=1e-8, equal_nan=True), v
    assert (b.steps_simulated.values[b.period.values >= 0] == 332).all()
    assert s_early.steps < 0.6 * s_fixed.steps


def test_early_settling_agrees_with_the_fixed_transient_at_a_flip(tmp_path, fmu_path):
    """Across the first doubling at R = 0.3 (l_T = 0.1861 by continuation) the transients
    converge too slowly to settle; early settling must not call them settled 1- or 2-cycles:
    the classes are the fixed transient's, aperiodic cells included."""
    grids = ("l_T=0.178:0.194:9", "R=0.3,0.33")
    _, e_out, _ = _map(tmp_path, "early", grids, fmu_path=fmu_path)
    _, f_out, _ = _map(tmp_path, "fixed", grids, Settings(early=False), fmu_path=fmu_path)
    a, b = load(e_out), load(f_out)
    assert np.array_equal(a.period.values, b.period.values)
    assert {0, 1, 2} <= set(a.period.values.ravel().tolist())
    assert (a.steps_simulated.values[a.period.values == 0] == 332).all()   # never settled
    assert (a.steps_simulated.values < 332).any()
    for v in ("speed", "SR", "alpha"):
        assert np.allclose(a[v].values, b[v].values, rtol=0, atol=1e-8, equal_nan=True), v


def test_an_atlas_row_equals_pvpdw_sweep(tmp_path, early):
    """Row R = 0.32 against `pvpdw sweep` of l_T from the row's start state: same classes,
    the cycle's alphas to 1e-9."""
    from pvpdw_cosim.records import read_records
    grid, out, _ = early
    ds = load(out)
    row = ds.sel(R=0.32)
    start = ",".join(repr(float(v)) for v in row.start.values)
    assert main(["sweep", "--param", "l_T", "--from", "0.1", "--to", "0.4", "--step", "0.05",
                 "--set", "R=0.32", f"--state={start}", "--continue-after-fall", "--jobs", "1",
                 "--out", str(tmp_path), "--quiet"]) == 0
    (data,) = tmp_path.glob("*.jsonl")
    records = read_records(data)
    assert [r["value"] for r in records] == list(row.l_T.values)
    for j, r in enumerate(records):
        cell = row.isel(l_T=j)
        code = -1 if r["fell"] else (r["period"] or 0)
        assert int(cell.period) == code
        if code > 0:
            alphas = r["steps"]["alpha"][-code:]
            assert np.allclose(cell.alpha.values[:code], alphas, rtol=0, atol=1e-9)
            assert np.isnan(cell.alpha.values[code:]).all()


# ---------------------------------------------------------------------------- the store
def test_store_layout_and_attributes(early, fmu_path):
    from pvpdw_cosim.records import fmu_info
    grid, out, summary = early
    ds = load(out)
    assert ds.period.dims == ("l_T", "R") and ds.alpha.dims == ("l_T", "R", "step")
    assert ds.period.dtype == np.int8 and (ds.done.values == 1).all()
    assert list(ds.R.values) == [0.28, 0.32]
    assert ds.attrs["fmu"]["guid"] == fmu_info(fmu_path)["guid"]
    assert ds.attrs["params"]["m_T"] == 10.0 and "l_T" not in ds.attrs["params"]
    assert ds.attrs["origin"]["source"] == "collocation"
    assert {"fmpy", "dask", "xarray", "zarr"} <= set(ds.attrs["versions"])
    assert (ds.steps_simulated.values >= 0).all() and summary.steps == ds.steps_simulated.values.sum()
    falls = ds.period.values == -1
    assert all(r.startswith(("the biped fell", "non-physical")) for r in ds.fall_reason.values[falls])
    assert np.isnan(ds.speed.values[falls]).all() and not np.isnan(ds.speed.values[~falls]).any()


def test_resume_refuses_another_map_or_fmu(tmp_path, early, fmu_path):
    grid, out, _ = early
    with pytest.raises(InputError, match="exists; add --resume"):
        run_atlas(grid, out, serial=True, progress=False, fmu_path=fmu_path)
    other = parse_grid([L_T, R2], ["m_T=11"])
    with pytest.raises(DataError, match="made with another grid, fixed parameters"):
        run_atlas(other, out, resume=True, serial=True, progress=False, fmu_path=fmu_path)
    copy = tmp_path / "copy"
    _map(tmp_path, "copy", fmu_path=fmu_path)
    attrs = json.loads((copy / ".zattrs").read_text())
    attrs["fmu"]["guid"] = "{00000000-0000-0000-0000-000000000000}"
    (copy / ".zattrs").write_text(json.dumps(attrs))
    with pytest.raises(DataError, match="made with FMU"):
        run_atlas(grid, copy, resume=True, serial=True, progress=False, fmu_path=fmu_path)
    again = run_atlas(grid, out, resume=True, serial=True, progress=False, fmu_path=fmu_path)
    assert again.rows_computed == 0 and again.rows_before == grid.n_rows


def test_a_second_writer_is_busy(early, fmu_path):
    grid, out, _ = early
    with lock(out), pytest.raises(Busy, match="another pvpdw atlas"):
        run_atlas(grid, out, resume=True, serial=True, progress=False, fmu_path=fmu_path)


def test_resume_after_kill_9_gives_the_same_store(tmp_path, fmu_path):
    """A map killed (SIGKILL) after two rows (held there by tests/row_gate.py, so the kill is
    mid-map however it is scheduled); --resume completes it into the store an uninterrupted
    run makes, bit for bit."""
    grids = ["l_T=0.1:0.4:7", "R=0.24:0.36:8"]
    grid = parse_grid(grids)
    start = origin_state(grid, fmu_path)["state"]
    args = [a for g in grids for a in ("--grid", g)] + [
        "--start=" + ",".join(repr(v) for v in start), "--serial", "--quiet", "--fixed-transient"]
    killed = tmp_path / "killed"
    env = os.environ | {"PVPDW_CACHE": str(Path(fmu_path).parent.parent)}
    proc = subprocess.Popen([sys.executable, str(GATE), "2", "atlas", *args, "--out", str(killed)],
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 300
        while time.monotonic() < deadline and proc.poll() is None:
            if _done(killed) >= 2:
                break
            time.sleep(0.01)
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
    rows_at_kill = _done(killed)
    assert rows_at_kill == 2, (rows_at_kill, proc.stderr.read().decode()[-500:])   # held there
    assert main(["atlas", *args, "--out", str(killed), "--resume"]) == 0
    assert main(["atlas", *args, "--out", str(tmp_path / "whole")]) == 0
    assert not _same(load(killed), load(tmp_path / "whole"))


# ---------------------------------------------------------------------------- Dask
def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.kill()
    proc.wait(10)


DASK = {"scheduler": "distributed.cli.dask_scheduler", "worker": "distributed.cli.dask_worker"}
GATE = Path(__file__).with_name("row_gate.py")


@contextlib.contextmanager
def real_cluster(tmp: Path, workers: int, gated: bool = False):
    """A real Dask cluster on localhost: `dask scheduler` and `workers` `dask worker`
    processes (one thread each, no nanny, so a killed worker stays dead; as the modules, so
    no `dask` script on PATH is needed). The workers' PVPDW_CACHE is an empty folder: they get
    the FMU from the client, not from a file. `gated`: each worker holds a map's second row
    until SIGUSR1 (tests/row_gate.py), for tests that kill something mid-map."""
    cache = tmp / "worker-cache"
    cache.mkdir()
    env = os.environ | {"PVPDW_CACHE": str(cache)}
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    procs = [subprocess.Popen([sys.executable, "-m", DASK["scheduler"], "--host", "127.0.0.1",
                               "--port", str(port), "--no-dashboard"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env, cwd=tmp)]
    try:
        from distributed import Client
        line = b""
        deadline = time.monotonic() + 30
        while b"Scheduler at" not in line and time.monotonic() < deadline:
            line = procs[0].stderr.readline()
            assert line or procs[0].poll() is None, "dask scheduler ended"
        assert address.encode() in line, line
        threading.Thread(target=procs[0].stderr.read, daemon=True).start()   # keep the pipe drained
        for i in range(workers):
            procs.append(subprocess.Popen(
                [sys.executable, "-m", DASK["worker"], address, "--nthreads", "1", "--no-nanny",
                 "--no-dashboard", "--local-directory", str(tmp / f"w{i}"), "--name", f"w{i}",
                 *(["--preload", str(GATE)] if gated else [])],
                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env, cwd=tmp))
        with Client(address, timeout="30s") as client:
            client.wait_for_workers(workers, timeout=60)
        yield {"address": address, "workers": procs[1:], "cache": cache}
    finally:
        for p in reversed(procs):
            _stop(p)


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """Two workers (see real_cluster)."""
    with real_cluster(tmp_path_factory.mktemp("cluster"), 2) as c:
        yield c


def test_serial_localcluster_and_real_cluster_maps_are_identical(tmp_path, early, cluster, fmu_path,
                                                                monkeypatch, capfd):
    """The map on `dask scheduler` + two `dask worker` processes (found through
    DASK_SCHEDULER_ADDRESS) and on a LocalCluster of two workers equals the serial map to the
    bit; the workers built no FMU of their own. The LocalCluster's start and stop write
    nothing on stderr (its worker processes share it): no heartbeat tracebacks at the end."""
    _, serial_out, _ = early
    monkeypatch.setenv("DASK_SCHEDULER_ADDRESS", cluster["address"])
    _, real, s_real = _map(tmp_path, "real", serial=False, fmu_path=fmu_path)
    monkeypatch.delenv("DASK_SCHEDULER_ADDRESS")
    capfd.readouterr()
    _, local, s_local = _map(tmp_path, "local", serial=False, workers=2, fmu_path=fmu_path)
    err = capfd.readouterr().err
    assert "Traceback" not in err and "distributed." not in err, err
    assert s_real.where.startswith("dask scheduler") and s_real.workers == 2
    assert s_local.where.startswith("dask LocalCluster") and s_local.workers == 2
    a = load(serial_out)
    assert not _same(a, load(real)) and not _same(a, load(local))
    assert not any(cluster["cache"].iterdir())


def test_a_3d_map_on_the_cluster_holds_the_2d_map_as_its_first_slice(tmp_path, early, cluster, fmu_path,
                                                                     capsys):
    """l_T x R x phi: its phi = 0.01 slice is seeded through the same first cells as the 2-D
    map (phi's default is 0.01), so it is that map to the bit; the other slice is another map."""
    _, flat, _ = early
    _, out, s = _map(tmp_path, "cube", (L_T, R2, "phi=0.01,0.014"), serial=False,
                     scheduler=cluster["address"], fmu_path=fmu_path)
    assert s.rows_computed == 4
    cube, plane = load(out), load(flat)
    assert cube.period.dims == ("l_T", "R", "phi") and cube.start.dims == ("R", "phi", "component")
    first = cube.isel(phi=0).drop_vars("phi")
    assert not _same(plane[list(plane.data_vars)], first[list(plane.data_vars)])
    assert not np.array_equal(cube.speed.isel(phi=1).values, plane.speed.values, equal_nan=True)
    assert main(["atlas-plot", str(out), "--out", str(tmp_path / "p.png")]) == 2
    assert "give --at phi=VALUE" in capsys.readouterr().err
    assert main(["atlas-plot", str(out), "--at", "phi=0.014", "--out", str(tmp_path / "p.png")]) == 0


def test_a_worker_killed_mid_map_loses_nothing(tmp_path, fmu_path):
    """kill -9 of one of the two workers once the first row is in (both hold their next row,
    tests/row_gate.py): Dask reruns its tasks on the other, and the map equals the serial one."""
    grids = ["l_T=0.1:0.4:7", "R=0.24:0.36:8"]
    _, serial_out, _ = _map(tmp_path, "serial", grids, fmu_path=fmu_path)
    grid = parse_grid(grids)
    out = tmp_path / "killed"
    errors: list[BaseException] = []

    def run() -> None:
        try:
            run_atlas(grid, out, scheduler=cluster["address"], progress=False,
                      report=lambda s: None, fmu_path=fmu_path)
        except BaseException as e:  # noqa: BLE001 (reported below)
            errors.append(e)

    with real_cluster(tmp_path, 2, gated=True) as cluster:
        t = threading.Thread(target=run)
        t.start()
        rows_at_kill = kill_mid_map(lambda: _done(out), t.is_alive, cluster["workers"])
        t.join(120)
    assert not t.is_alive() and not errors, errors
    assert 1 <= rows_at_kill <= 2 < grid.n_rows   # a row per worker, then held
    assert not _same(load(serial_out), load(out))


def test_seed_segments_follow_the_lines_of_the_tree():
    from pvpdw_cosim.atlas.run import seed_segments
    g = parse_grid(["l_T=0:0.2:3", "R=0.2:0.3:20", "phi=0.01,0.012,0.014"])
    rows = g.rows()
    segs = seed_segments(g, rows, size=8)
    assert sorted(r for s in segs for r in s) == sorted(rows)
    for s in segs:
        assert len(s) <= 8 and all(g.parent(b) == a for a, b in zip(s, s[1:], strict=False))
    # the R line from the root: 19 rows after it in runs of 8, 8, 3
    along_r = [s for s in segs if all(r[1] == 0 for r in s) and s[0] != (0, 0)]
    assert [len(s) for s in along_r] == [8, 8, 3]
    # with rows 5 and 6 of that line done, the line restarts after them
    todo = [r for r in rows if r not in ((5, 0), (6, 0))]
    assert next(s for s in seed_segments(g, todo) if s[0] == (7, 0))[:2] == [(7, 0), (8, 0)]


# ---------------------------------------------------------------------------- figures
def test_atlas_plot_draws_the_classes_and_the_curves(tmp_path, early, capsys):
    from pvpdw_cosim.plots.atlas import CLASSES, class_codes, plot_atlas
    _, out, _ = early
    ds = load(out)
    curve = tmp_path / "flip.csv"
    curve.write_text("curve,l_T,R\n0,0.18,0.28\n0,0.2,0.32\n1,0.3,0.28\n1,0.33,0.32\n")
    fig = plot_atlas(ds, curves=[curve])
    mesh = fig.axes[0].collections[0]
    codes = [c for c, _, _ in CLASSES]
    shown = np.asarray(mesh.get_array()).reshape(ds.R.size, ds.l_T.size)
    expected = np.searchsorted(codes, class_codes(ds.period.transpose("R", "l_T").values))
    assert np.array_equal(shown, expected)
    lines = fig.axes[0].get_lines()
    assert [list(ln.get_xdata()) for ln in lines] == [[0.18, 0.2], [0.3, 0.33]]
    png = tmp_path / "atlas.png"
    assert main(["atlas-plot", str(out), "--out", str(png), "--curves", str(curve)]) == 0
    assert png.stat().st_size > 10_000
    assert main(["atlas-plot", str(out), "--x", "m_T"]) == 2
    assert "m_T is not a parameter of this atlas" in capsys.readouterr().err


def test_the_worker_fmu_copy_frees_an_instance_only_when_no_task_uses_it(fmu_path):
    """Closing a copy (pushed out of the cache) while a task still runs must not free its
    FMU under it."""
    from pvpdw_cosim.atlas.fmu_copies import FMUCopy
    plugin = FMUCopy(Path(fmu_path).read_bytes(), "test")
    inside, release = threading.Event(), threading.Event()
    seen = {}

    def task():
        with plugin.use() as sim:
            inside.set()
            release.wait(10)
            seen["steps"] = len(sim.run(n_steps=2).steps)   # the instance still works
        seen["closed"] = sim.fmu is None

    t = threading.Thread(target=task)
    t.start()
    assert inside.wait(30)
    plugin.close()
    assert plugin.path.exists()           # still in use: nothing freed yet
    release.set()
    t.join(30)
    assert seen == {"steps": 2, "closed": True} and not plugin.dir.exists()
    with pytest.raises(RuntimeError, match="was closed"), plugin.use():
        pass
