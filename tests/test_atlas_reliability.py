"""The atlas under faults (issue 16): damaged and interrupted stores, refusals that leave
nothing behind, schedulers that are none, workers and clients that die, bad arguments.

Each test reproduces one finding of the adversarial round and fails on the code before the
fix. Maps are 3 x 3 (or 3 x 2 x 2), serial unless the fault needs a cluster; agreement is
checked against an undamaged store computed once (bit for bit, timings aside).
"""
from __future__ import annotations

import contextlib
import http.server
import io
import json
import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_atlas import _done, _free_port, _same, real_cluster

from pvpdw_cosim.atlas.grid import LARGE_CELLS, Axis, Grid, Settings, parse_axis, parse_grid
from pvpdw_cosim.atlas.run import run_atlas
from pvpdw_cosim.atlas.store import CREATED, Store, _template, load
from pvpdw_cosim.cli import main
from pvpdw_cosim.errors import DataError, InputError, PvpdwError

GRIDS = ["l_T=0.1:0.4:3", "R=0.28:0.32:3"]
# the maps start on the Table I gait (conftest.REFERENCE): no collocation solve per map
START = (-0.2486345211, 0.2486345211, 0.6743433248, 0.6850429924)
ARGS = [a for g in GRIDS for a in ("--grid", g)] + ["--start=" + ",".join(map(str, START))]


def _run(out, grids=GRIDS, **kw):
    return run_atlas(parse_grid(list(grids)), out, progress=False, report=lambda s: None,
                     start=START, **({"serial": True} | kw))


def _one_line(capsys, *words) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("pvpdw: error: "), err
    assert all(w in err[0] for w in words), err
    return err[0]


@pytest.fixture(scope="module")
def base(tmp_path_factory, fmu_path):
    """The 3 x 3 map, undamaged."""
    out = tmp_path_factory.mktemp("base") / "base"
    _run(out, fmu_path=fmu_path)
    return out


@pytest.fixture
def copy(base, tmp_path):
    out = tmp_path / "copy"
    shutil.copytree(base, out)
    return out


# ---------------------------------------------------------------------------- 1. axis order
def test_resume_refuses_the_same_axes_in_another_order(tmp_path, capsys):
    """The axis order is part of the settings: l_T R phi resumed as l_T phi R put rows in
    cells with the R and phi indices swapped."""
    out = tmp_path / "cube"
    _run(out, ["l_T=0.1:0.4:3", "R=0.28,0.32", "phi=0.01,0.012"], max_rows=1)
    args = ["atlas", "--grid", "l_T=0.1:0.4:3", "--grid", "phi=0.01,0.012", "--grid", "R=0.28,0.32",
            ARGS[-1], "--out", str(out), "--serial", "--quiet", "--resume"]
    assert main(args) == 2
    _one_line(capsys, "another order of the grid axes", '["l_T", "R", "phi"] there')
    assert _done(out) == 1


# ---------------------------------------------------------------------------- 2, 3. damage
DAMAGE = {
    "a deleted period chunk": ("period/0.1", "delete", "period chunk 0.1 is missing"),
    "an emptied period chunk": ("period/0.2", "empty", "period chunk 0.2 is damaged"),
    "a deleted state chunk": ("state/0.1.0", "delete", "state chunk 0.1.0 is missing"),
    "a garbage state chunk": ("state/0.0.0", "garbage", "state chunk 0.0.0 is damaged"),
    "a deleted fall_reason chunk": ("fall_reason/0.2", "delete", "fall_reason chunk 0.2 is missing"),
    "an emptied done chunk": ("done/1", "empty", "done chunk 1 is unreadable"),
}


def _damage(path: Path, how: str) -> None:
    if how == "delete":
        path.unlink()
    elif how == "empty":
        path.write_bytes(b"")
    else:
        path.write_bytes(bytes(range(256)) * 2)


@pytest.mark.parametrize("what", list(DAMAGE))
def test_a_damaged_chunk_is_named_and_a_resume_recomputes_its_row(what, base, copy, capsys, fmu_path):
    """Before: a deleted period chunk read as 'aperiodic' (the plot drew it, --resume found
    nothing to do), deleted state / fall_reason chunks read as NaN / '', and an emptied or
    garbage chunk gave a traceback on --resume."""
    chunk, how, message = DAMAGE[what]
    _damage(copy / chunk, how)
    with pytest.raises(DataError, match=f"damaged: {message}"):
        load(copy)
    assert main(["atlas-plot", str(copy), "--out", str(copy.parent / "a.png")]) == 2
    _one_line(capsys, message, "--resume")
    assert main(["atlas", *ARGS, "--out", str(copy), "--serial", "--quiet", "--resume"]) == 0
    out = capsys.readouterr()
    note = next(line for line in out.err.splitlines() if "note:" in line)
    assert message in note and note.endswith("its row is computed again") and "1 computed" in out.out
    assert not _same(load(copy), load(base))


@pytest.mark.parametrize("what", ["grid {}", "no grid_parameters", "an edited shape",
                                  "a garbage coordinate", "a foreign store"])
def test_a_damaged_store_is_one_line_for_plot_and_resume(what, copy, capsys):
    attrs_file = copy / ".zattrs"
    attrs = json.loads(attrs_file.read_text())
    if what == "grid {}":
        attrs["grid"] = {}
        attrs_file.write_text(json.dumps(attrs))
    elif what == "no grid_parameters":
        del attrs["grid_parameters"]
        attrs_file.write_text(json.dumps(attrs))
    elif what == "an edited shape":
        meta = json.loads((copy / ".zmetadata").read_text())
        meta["metadata"]["period/.zarray"]["shape"] = [3, 4]
        (copy / ".zmetadata").write_text(json.dumps(meta))
    elif what == "a garbage coordinate":
        (copy / "R" / "0").write_bytes(b"\x00" * 40)
    else:   # a Zarr store of someone else's that carries the format attribute
        import zarr
        shutil.rmtree(copy)
        g = zarr.open_group(str(copy), mode="w", zarr_format=2)
        g.attrs["format"] = attrs["format"]
        g.create_array("x", shape=(3,), dtype="f8")
        (copy / CREATED).write_text("{}")
    for args in (["atlas-plot", str(copy), "--out", str(copy.parent / "a.png")],
                 ["atlas", *ARGS, "--out", str(copy), "--serial", "--quiet", "--resume"]):
        assert main(args) == 2
        _one_line(capsys, str(copy))


# ---------------------------------------------------------------------------- 4, 7. creation
@pytest.mark.filterwarnings("ignore:Object at")
def test_an_interrupted_creation_is_made_afresh(base, tmp_path, capsys, fmu_path):
    """A creation cut short (Ctrl-C, kill -9, a full disk) leaves Zarr metadata and no marker;
    before, --resume refused it ("remove it and start again") and a plain rerun said "exists;
    add --resume". Clearing it also keeps xarray's append mode from meeting arrays that exist,
    the path of "variable 'elapsed' already exists, but encoding was provided"."""
    grid = parse_grid(GRIDS)
    meta = json.loads((base / ".zattrs").read_text())
    for args in (["--resume"], []):
        out = tmp_path / f"cut{len(args)}"
        out.mkdir()
        Store.create(out, grid, meta)
        (out / CREATED).unlink()            # killed between the metadata and the marker
        (out / "alpha" / ".zarray").unlink()   # ... or while the arrays were being made
        ds, enc = _template(grid, meta)
        with pytest.raises(ValueError, match="already exists, but encoding was provided"):
            ds.to_zarr(str(out), mode="a", encoding=enc, zarr_format=2, compute=False)
        with pytest.raises(DataError, match="creation was interrupted"):
            load(out)
        assert main(["atlas", *ARGS, "--out", str(out), "--serial", "--quiet", *args]) == 0
        assert "creation was interrupted; making it afresh" in capsys.readouterr().err
        assert not _same(load(out), load(base))


def test_a_full_disk_during_creation_leaves_a_store_a_rerun_completes(base, tmp_path, monkeypatch,
                                                                     capsys):
    """The marker's write fails (ENOSPC): one line, and the same command then makes the map."""
    import pvpdw_cosim.atlas.store as store_mod
    out = tmp_path / "full"
    real = store_mod.replacing

    @contextlib.contextmanager
    def full(path):
        with real(path) as tmp:
            raise OSError(28, "No space left on device", str(tmp))
            yield tmp   # pragma: no cover

    monkeypatch.setattr(store_mod, "replacing", full)
    assert main(["atlas", *ARGS, "--out", str(out), "--serial", "--quiet"]) == 2
    _one_line(capsys, "No space left on device")
    monkeypatch.setattr(store_mod, "replacing", real)
    assert main(["atlas", *ARGS, "--out", str(out), "--serial", "--quiet"]) == 0
    assert not _same(load(out), load(base))


# ---------------------------------------------------------------------------- 5. refusals first
@pytest.mark.parametrize("extra, words", [
    (["--max-transient", "1000000000"], ["--max-transient 1000000000", "more than one run holds"]),
    (["--record", "1000000000"], ["--record 1000000000", "more than one run holds"]),
    (["--set", "y_hip_min=2"], ["y_hip_min"]),
    (["--scheduler", "SCHED"], ["cannot reach the Dask scheduler"]),
])
def test_a_refusal_leaves_no_store(tmp_path, capsys, extra, words):
    out = tmp_path / "never"
    extra = [f"tcp://127.0.0.1:{_free_port()}" if e == "SCHED" else e for e in extra]
    assert main(["atlas", *ARGS, "--out", str(out), "--quiet", *extra]
                + ([] if "--scheduler" in extra else ["--serial"])) == 2
    line = _one_line(capsys, *words)
    assert "n_steps" not in line and not out.exists()


# ---------------------------------------------------------------------------- 6. size, schedulers
def test_the_grids_total_size_is_checked_first(tmp_path, capsys):
    """Only the size per axis was capped: 100000 x 100000 ran out of memory after a minute,
    and 3000 x 3000 started without a word."""
    out = tmp_path / "big"
    assert main(["atlas", "--grid", "l_T=0:0.3:100000", "--grid", "R=0.2:0.4:100000",
                 "--out", str(out), "--serial"]) == 2
    _one_line(capsys, "10000000000 cells", "more than an atlas holds")
    assert main(["atlas", "--grid", "l_T=0:0.3:3000", "--grid", "R=0.2:0.4:3000",
                 "--out", str(out), "--serial"]) == 2
    _one_line(capsys, "9000000 cells (3000 x 3000)", "h on 1 worker thread", "add --large")
    assert not out.exists() and LARGE_CELLS < 3000 * 3000


@contextlib.contextmanager
def _server(kind: str):
    """A TCP server on 127.0.0.1 that is no Dask scheduler: an HTTP server, or one that
    sends garbage (which Dask read as a frame length of gigabytes)."""
    if kind == "http":
        srv = http.server.HTTPServer(("127.0.0.1", 0), http.server.SimpleHTTPRequestHandler)
        t = threading.Thread(target=srv.serve_forever, daemon=True)
        t.start()
        try:
            yield srv.server_address[1]
        finally:
            srv.shutdown()
        return
    sock = socket.create_server(("127.0.0.1", 0))
    stop = threading.Event()

    def serve():
        while not stop.is_set():
            with contextlib.suppress(OSError):
                conn, _ = sock.accept()
                conn.sendall(b"\xff" * 64)
                conn.close()
    threading.Thread(target=serve, daemon=True).start()
    try:
        yield sock.getsockname()[1]
    finally:
        stop.set()
        sock.close()


@pytest.mark.parametrize("kind, words", [("http", ["did not answer as a Dask scheduler within 0.5 s"]),
                                         ("garbage", ["is no Dask scheduler"])])
def test_a_server_that_is_no_scheduler_gets_one_line(tmp_path, capsys, kind, words):
    """Before: > 150 s of waiting at an HTTP server, a MemoryError traceback at garbage."""
    out = tmp_path / "never"
    with _server(kind) as port:
        assert main(["atlas", *ARGS, "--out", str(out), "--quiet", "--connect-timeout", "0.5",
                     "--scheduler", f"tcp://127.0.0.1:{port}"]) == 2
    _one_line(capsys, *words)
    assert not out.exists()


# ---------------------------------------------------------------------------- 5, 6. a real cluster
def _wait_for(cond, proc, what: str, limit: float = 120) -> None:
    deadline = time.monotonic() + limit
    while not cond():
        assert proc.poll() is None, f"the map ended before {what}: {proc.stderr.read()[-800:]}"
        assert time.monotonic() < deadline, f"no {what} within {limit} s"
        time.sleep(0.02)


def test_clients_and_workers_killed_on_a_real_cluster(tmp_path, fmu_path):
    """kill -9 of a client mid-map left its FMU plugin on every worker for good; now nothing
    of it stays but the worker's bounded FMU cache. kill -9 of every worker left the client
    waiting silently; with --if-no-workers stop it says so and stops, the rows kept. Each map
    is killed into while the worker holds its second row (tests/row_gate.py)."""
    grids = ["l_T=0.1:0.4:7", "R=0.24:0.36:8"]
    args = [sys.executable, "-m", "pvpdw_cosim.cli", "atlas",
            *[a for g in grids for a in ("--grid", g)], ARGS[-1], "--fixed-transient", "--quiet"]
    env = os.environ | {"PVPDW_CACHE": str(Path(fmu_path).parent.parent)}
    with real_cluster(tmp_path, 1, gated=True) as c:   # a map's second row waits for SIGUSR1
        from distributed import Client
        first = tmp_path / "first"
        proc = subprocess.Popen([*args, "--out", str(first), "--scheduler", c["address"]], env=env,
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        try:
            _wait_for(lambda: _done(first) >= 1, proc, "a row")
            proc.send_signal(signal.SIGKILL)
            proc.wait(30)
        finally:
            proc.kill()
        c["workers"][0].send_signal(signal.SIGUSR1)   # the dead client's held row may end

        def held(dask_worker):
            from pvpdw_cosim.atlas import fmu_copies
            return [n for n in dask_worker.plugins if "pvpdw" in n], len(fmu_copies._cache)
        with Client(c["address"], timeout="30s") as client:
            (plugins, copies), = client.run(held).values()
        assert plugins == [] and copies <= 1

        second = tmp_path / "second"
        proc = subprocess.Popen([*args, "--out", str(second), "--scheduler", c["address"],
                                 "--if-no-workers", "stop"], env=env,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            _wait_for(lambda: _done(second) >= 1, proc, "a row")
            victim = c["workers"][0]
            victim.send_signal(signal.SIGKILL)
            victim.wait(30)
            _, err = proc.communicate(timeout=120)
        finally:
            proc.kill()
        assert proc.returncode == 2 and "Traceback" not in err, err
        assert "no Dask worker is left" in err and "add --resume" in err
        assert _done(second) == 1   # the gate held the second row


# ---------------------------------------------------------------------------- 8. first use
def test_progress_counts_in_the_works_unit_and_closes_at_the_total():
    from pvpdw_cosim.progress import Progress
    buf = io.StringIO()
    bar = Progress(["curve"], [400], stream=buf, unit="pt")
    for i in range(1, 101):
        bar.update(0, i)
    bar.close()   # the curve ended at 100 of at most 400 points
    text = buf.getvalue().replace("\r", "\n").strip().splitlines()
    assert "100/100 pt" in text[-1] and "100%" in text[-1] and "pt/s" in text[-1], text[-1]
    buf = io.StringIO()
    bar = Progress(["continuation"], [1000], stream=buf, unit="‰")
    bar.update_fraction(0, 0.5)
    with contextlib.suppress(KeyboardInterrupt):
        try:
            raise KeyboardInterrupt
        finally:
            bar.close()   # interrupted: the bar stays where it stopped
    last = buf.getvalue().replace("\r", "\n").strip().splitlines()[-1]
    assert "50%" in last and "/s" not in last, last


def test_a_loaded_store_holds_numbers_and_its_summary_counts_them(base):
    """The docs' snippet printed lazy dask arrays; its class counts were typed by hand."""
    ds = load(base)
    assert isinstance(ds.period.data, np.ndarray) and ds.period.dtype == np.int8
    summary = json.loads((base / "summary.json").read_text())
    codes, counts = np.unique(ds.period.values, return_counts=True)
    names = {0: "aperiodic", -1: "fall", -3: "no gait"}
    assert {names.get(int(c), f"period {c}"): int(n) for c, n in zip(codes, counts, strict=True)} == \
        {k: v["cells"] for k, v in summary["classes"].items()}
    assert summary["steps"] == int(ds.steps_simulated.values.sum())
    assert summary == Store(base, writable=False).summary()


def test_the_class_colours_are_not_the_curves_and_the_axes_have_units(base):
    from matplotlib.colors import to_rgb

    from pvpdw_cosim.plots.atlas import CLASSES, plot_atlas
    from pvpdw_cosim.plots.curves import EVENT_STYLE, KIND_COLORS
    curves = {to_rgb(c) for c in KIND_COLORS.values()} | {to_rgb(c) for _, c in EVENT_STYLE.values()}
    mine = [to_rgb(c) for _, _, c in CLASSES]
    assert len(set(mine)) == len(mine)
    assert min(math.dist(a, b) for a in mine for b in curves) > 0.19
    fig = plot_atlas(load(base))
    assert fig.axes[0].get_xlabel() == "l_T [m]" and fig.axes[0].get_ylabel() == "R [m]"


# ---------------------------------------------------------------------------- 9. the Python API
anything = st.one_of(st.none(), st.booleans(), st.integers(-10**12, 10**12),
                     st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=6),
                     st.lists(st.floats(), max_size=3), st.dictionaries(st.text(max_size=3), st.integers(), max_size=2))


@settings(max_examples=60, deadline=None)
@given(text=st.one_of(st.text(max_size=30), anything,
                      st.builds(lambda n, a, b, k: f"{n}={a}:{b}:{k}",
                                st.sampled_from(["l_T", "R", "phi", "m"]), st.floats(-1, 1),
                                st.floats(-1, 1), st.one_of(st.integers(-3, 50),
                                                            st.sampled_from([100_001, 10**9])))))
def test_parse_axis_gives_an_axis_or_one_clear_error(text):
    try:
        axis = parse_axis(text)
    except PvpdwError:
        return
    assert len(axis) >= 2 and all(math.isfinite(v) for v in axis.values)


@settings(max_examples=80, deadline=None)
@given(name=st.one_of(st.sampled_from(["l_T", "R"]), anything),
       values=st.one_of(st.lists(st.one_of(st.floats(-1, 1), anything), max_size=4), anything),
       kw=st.dictionaries(st.sampled_from(["tol", "period_tol", "settle_tol", "max_transient",
                                           "record", "record_cycles", "early"]), anything, max_size=3),
       along=st.one_of(st.none(), st.sampled_from(["l_T", "R", "m"]), anything),
       fixed=st.one_of(st.dictionaries(st.sampled_from(["m_T", "phi", "x"]), anything, max_size=2), anything))
def test_the_grid_types_give_a_grid_or_one_clear_error(name, values, kw, along, fixed):
    """A wrong type, NaN or a huge value is a PvpdwError naming the argument."""
    try:
        grid = Grid((Axis(name, values), parse_axis("R=0.28,0.32")), fixed, along, Settings(**kw))
    except PvpdwError:
        return
    assert grid.n_cells == len(grid.axes[0]) * 2 and grid.settings.longest_run() > 0


not_a_path = st.one_of(st.none(), st.booleans(), st.integers(), st.floats(), st.just(""),
                       st.lists(st.integers(), max_size=2))


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(kw=st.dictionaries(st.sampled_from(["resume", "scheduler", "workers", "progress", "max_rows",
                                           "large", "connect_timeout", "if_no_workers", "report"]),
                          anything, min_size=1, max_size=3),
       out=st.one_of(st.just("OUT"), not_a_path))
def test_run_atlas_refuses_bad_arguments_with_one_clear_error(tmp_path, kw, out, fmu_path):
    """Only refusals are exercised (a run would take seconds): every bad value is refused
    before anything is computed or written."""
    target = tmp_path / "h"
    shutil.rmtree(target, ignore_errors=True)
    grid = parse_grid(GRIDS)
    args = {"progress": False, "report": lambda s: None, "serial": True, "fmu_path": fmu_path} | kw
    try:
        run_atlas(grid, target if out == "OUT" else out, **args)
    except PvpdwError:
        return
    except TypeError as e:   # an unknown keyword is Python's own business, not ours
        assert "unexpected keyword" in str(e)
        return
    assert _done(target) >= 1   # it ran: then it wrote rows


@settings(max_examples=40, deadline=None)
@given(grids=st.one_of(anything, st.lists(st.one_of(st.sampled_from(GRIDS), anything), max_size=3)),
       sets=st.one_of(anything, st.lists(st.one_of(st.just("m_T=11"), anything), max_size=2)),
       along=st.one_of(st.just("R"), anything))
def test_parse_grid_gives_a_grid_or_one_clear_error(grids, sets, along):
    try:
        grid = parse_grid(grids, sets, along)
    except PvpdwError:
        return
    assert grid.n_cells == 9 and grid.along in grid.names


@settings(max_examples=30, deadline=None)
@given(path=anything)
def test_load_refuses_what_is_no_store(path):
    with pytest.raises(PvpdwError):
        load(path)


def test_settings_name_the_option():
    with pytest.raises(InputError, match="--max-transient must be a whole number >= 0, got nan"):
        Settings(max_transient=float("nan"))
    with pytest.raises(InputError, match="--period-tol must be a positive number, got 'x'"):
        Settings(period_tol="x")


def test_a_task_that_fails_on_a_worker_is_one_clear_error():
    """A worker without this package, or Dask's KilledWorker after a task's workers kept
    dying, came back from the cluster as a traceback."""
    from pvpdw_cosim.atlas.run import _result

    class Failed:
        def __init__(self, e):
            self.e = e

        def result(self):
            raise self.e
    with pytest.raises(PvpdwError, match=r"a task failed on the Dask cluster \(ModuleNotFoundError: "
                                         r"No module named 'pvpdw_cosim'\).*add --resume"):
        _result(Failed(ModuleNotFoundError("No module named 'pvpdw_cosim'")))
    with pytest.raises(InputError, match="y_hip_min"):   # the package's own errors pass as they are
        _result(Failed(InputError("y_hip_min = 2 m")))


def test_a_refusal_leaves_a_users_folder_as_it_was(tmp_path, capsys):
    """--out at a folder of the user's: refused, and no lock file is left in it."""
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("x")
    assert main(["atlas", *ARGS, "--out", str(mine), "--serial", "--quiet", "--resume"]) == 2
    _one_line(capsys, "not an atlas store")
    assert [p.name for p in mine.iterdir()] == ["notes.txt"]
    assert main(["atlas", *ARGS, "--out", str(mine / "notes.txt"), "--serial", "--quiet"]) == 2
    _one_line(capsys, "a file, not an atlas folder")
