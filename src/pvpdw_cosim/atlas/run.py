"""Compute an atlas: plan the rows, run them (in this process or on Dask), write them.

**Seeding.** A row carries the state along its axis as a sweep does; its first cell needs a
start. The first cell of each row starts from the settled state of the first cell of a
neighbouring row, its parent (`Grid.parent`: one row index lower by one), and the root (the
grid's first cell) starts on the collocation solver's 1-period gait there
(`periodic.solve_periodic_gait`). The first cells form a tree, itself a set of sweeps along
the row axes, of depth sum(n - 1): a chain for a 2-D map, many branches at once for 3-D. A
row depends only on the first cells on its path to the root, never on another row's other
cells, and only through values: a row is computed from its seed's result, so the serial,
LocalCluster and cluster maps are identical, and a rerun after a lost worker recomputes the
same values. The root cell walks the full fixed transient: it starts on a gait that may be
unstable, where an early stop could take the unstable cycle for settled. On resume the
seeds of the missing rows come from the stored first cells of the rows already done.

**Scheduling on Dask.** Seeds (one cell) and rows are separate tasks without Dask
dependencies: the client submits a row task with its seed's result as a value, and the
seeds of the children at once. So Dask spreads the rows freely over the workers (a row task
that depended on a seed future would be placed where that seed ran, on one worker), and
seeds have the higher priority, so a worker that frees up keeps the tree growing first.

**The FMU on the workers.** Every task carries the FMU's bytes (52 kB) and their SHA-256; a
worker writes them to its own temporary folder once and keeps one Simulator per thread,
in a small cache keyed by the digest (atlas.fmu_copies): workers need no file system shared
with the client, a worker that joins mid-map needs nothing registered, and nothing of a
client killed mid-map stays on the workers beyond that bounded cache.

**Writing.** Only the client writes: each row as it completes (atlas.store).
"""
from __future__ import annotations

import contextlib
import functools
import hashlib
import json
import logging
import os
import socket
import struct
import sys
import time
import uuid
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pvpdw_cosim.errors import GaitNotFound, InputError, PvpdwError
from pvpdw_cosim.progress import Progress
from pvpdw_cosim.records import fmu_info

from .grid import LARGE_CELLS, Grid
from .row import FALL, carry, compute_row, compute_seed
from .store import Store, exists, interrupted, lock, make_meta

SCHEDULER_ENV = "DASK_SCHEDULER_ADDRESS"
WAIT_FOR_WORKERS = 60.0   # seconds a given scheduler may take to have a worker
CONNECT_TIMEOUT = 10.0    # seconds a scheduler may take to answer (--connect-timeout)
MAX_CONNECT_TIMEOUT = 3600.0
MAX_HANDSHAKE = 1 << 20   # bytes: a Dask handshake is a few hundred
NO_WORKERS = ("wait", "stop")
WATCH_S = 2.0             # seconds without a result before the workers are counted
SAY_SIZE_S = 60.0         # a map estimated to take longer is announced with its size and time
CELL_SECONDS = 4e-3       # per cell and worker thread: the 100 x 100 map (docs/atlas.md, Speed)
WORKER_CONFIG = {"distributed.worker.profile.enabled": False}   # see _start_client


# ---------------------------------------------------------------------------- the origin
def _origin_file(items: tuple[tuple[str, float], ...]) -> Path:
    """Where the collocation origin at `items` is kept: the cache, keyed by the parameters,
    the model's build key and the collocation solver's sources (a change of either makes a
    new key, never a stale start)."""
    from importlib.util import find_spec

    from pvpdw_cosim.cache import cache_dir
    from pvpdw_cosim.fmu.build import build_key
    h = hashlib.sha256(repr(items).encode())
    spec = find_spec("pvpdw_cosim.periodic")   # its sources, without importing it (CasADi)
    for f in sorted(Path(next(iter(spec.submodule_search_locations))).glob("*.py")):
        h.update(f.read_bytes())
    return cache_dir(build_key(), "atlas-origins") / f"{h.hexdigest()[:20]}.json"


@functools.lru_cache(maxsize=16)
def _collocation_origin(items: tuple[tuple[str, float], ...]) -> tuple[float, ...]:
    """The 1-period gait's post-impact state at `items` by collocation, computed once and
    kept in the cache (a map's start: about 1 s, paid again by every run without it)."""
    from pvpdw_cosim.periodic import solve_periodic_gait
    from pvpdw_cosim.records import replacing
    path = _origin_file(items)
    with contextlib.suppress(OSError, ValueError, TypeError):
        state = json.loads(path.read_text())["state_plus"]
        if len(state) == 4 and all(isinstance(v, float) for v in state):
            return tuple(state)
    gait = solve_periodic_gait(1, dict(items))
    state = tuple(float(v) for v in gait.state_plus)
    with contextlib.suppress(OSError), replacing(path) as tmp:   # a cache: unwritable is fine
        tmp.write_text(json.dumps({"params": dict(items), "state_plus": state}))
    return state


def origin_state(grid: Grid, fmu_path: str | Path, start: Sequence[float] | None = None) -> dict:
    """Where the root of the tree of first cells starts: `start` if given, else the
    collocation solver's 1-period gait at the grid's first cell; if it finds none, the
    steady gait there reached by continuation from Table I (steady.approach, the sweep's
    way), once for the map."""
    if start is not None:
        from pvpdw_cosim.params import check_state
        return {"source": "given", "state": list(check_state(start))}
    first = grid.fixed | {a.name: a.values[0] for a in grid.axes}
    try:
        return {"source": "collocation", "state": list(_collocation_origin(tuple(sorted(first.items()))))}
    except GaitNotFound as e:
        note = str(e).splitlines()[0][:200]
    from pvpdw_cosim.simulate import Simulator
    from pvpdw_cosim.steady.approach import approach
    s = grid.settings
    with Simulator(fmu_path) as sim:
        g = approach(sim, first, tol=s.tol, period_tol=s.period_tol)
    if g.fell:
        raise GaitNotFound(f"no start for the atlas at its first cell ({first}): the collocation "
                           f"solver found no 1-period gait ({note}) and the continuation from "
                           f"Table I fell; give --start TH1,TH2,DTH1,DTH2")
    return {"source": "approach", "state": [float(v) for v in g.state], "note": note}


def check_fmu(grid: Grid, fmu_path: str | Path, state: Sequence[float]) -> None:
    """The FMU accepts the parameters at every corner of the grid's box (InputError with
    its message otherwise): it refuses combinations the parameter table alone cannot see
    (y_hip_min above the leg, ...), which are linear, so the corners suffice."""
    from pvpdw_cosim.simulate import Simulator
    with Simulator(fmu_path) as sim:
        for corner in grid.corners():
            sim.start(state, dict(grid.fixed) | corner, grid.settings.tol)


# ---------------------------------------------------------------------------- the plan
@dataclass
class Plan:
    """The rows to compute (each after its parent) and the known seeds: for a done row, or
    the root's origin, the state its children's first cells start from."""

    todo: list[tuple[int, ...]]
    carries: dict[tuple[int, ...], tuple[float, ...]]
    origin: tuple[float, ...]

    def start(self, grid: Grid, row: tuple[int, ...]) -> tuple[float, ...] | None:
        """Where the first cell of `row` starts, if known yet."""
        parent = grid.parent(row)
        return self.origin if parent is None else self.carries.get(parent)


def plan(grid: Grid, store: Store, done: np.ndarray, origin: Sequence[float]) -> Plan:
    """The rows not done (`done`: the verified flags, Store.verify) and the carries of the
    rows done (row.carry of their stored first cells)."""
    first = store.first_cells(done) if done.any() else None
    todo, carries = [], {}
    for row in grid.rows():
        if done[row]:
            assert first is not None
            carries[row] = carry({k: first[k][row] for k in ("period", "state")}, first["start"][row])
        else:
            todo.append(row)
    return Plan(todo, carries, tuple(float(v) for v in origin))


SEGMENT = 8   # first cells per seed task: rows become ready early, at few round trips


def seed_segments(grid: Grid, todo: Sequence[tuple[int, ...]],
                  size: int = SEGMENT) -> list[list[tuple[int, ...]]]:
    """The rows to compute as runs of at most `size`, each row's parent the one before it
    (the first row's parent is done, the root, or in another run): one seed task each."""
    out: list[list[tuple[int, ...]]] = []
    last: dict[tuple[int, ...], list[tuple[int, ...]]] = {}   # run by its last row
    for row in todo:   # parents come first
        parent = grid.parent(row)
        run = last.get(parent) if parent is not None else None
        if run is None or run[-1] != parent or len(run) >= size or not _same_line(parent, row):
            run = [row]
            out.append(run)
        else:
            run.append(row)
        last[row] = run
    return out


def _same_line(a: tuple[int, ...], b: tuple[int, ...]) -> bool:
    """b continues a's line: b = a one step further along the axis of a's last nonzero index."""
    j = max((i for i, v in enumerate(a) if v), default=None)
    return j is not None and b == a[:j] + (a[j] + 1,) + a[j + 1:]


def _seed_params(grid: Grid, row: Sequence[int]) -> dict[str, float]:
    return grid.row_params(row) | {grid.along: grid.along_axis.values[0]}


# ---------------------------------------------------------------------------- running
@dataclass
class Summary:
    """What a run did: counts, times, where it ran."""

    path: str
    rows: int
    rows_before: int
    rows_computed: int
    cells: int
    steps: int = 0
    rhs_evaluations: int = 0
    compute_s: float = 0.0          # the cells' own time, summed over workers
    wall_s: float = 0.0             # from the first task to the last row written
    setup_s: float = 0.0            # cluster start, plugin, origin, store
    workers: int = 1
    where: str = "serial"
    dashboard: str | None = None
    notes: list[str] = field(default_factory=list)

    @property
    def per_row_overhead_s(self) -> float | None:
        """Wall time per row not spent in cells, per worker: (wall x workers - compute) / rows."""
        if not self.rows_computed:
            return None
        return (self.wall_s * self.workers - self.compute_s) / self.rows_computed

    def to_dict(self) -> dict:
        d = {k: getattr(self, k) for k in self.__dataclass_fields__}
        d["per_row_overhead_s"] = self.per_row_overhead_s
        return d


Report = Callable[[str], None]


def _brief(grid: Grid, row: Sequence[int], res: Mapping) -> str:
    name = ", ".join(f"{a.name}={a.values[i]:g}" for a, i in zip(grid.row_axes, row, strict=True))
    per = res["period"]
    walked = [int(p) for p in per if p >= 0]
    falls = int((per == FALL).sum())
    return f"{name}: periods {sorted(set(walked)) or '-'}, {falls} falls"


def _check_options(out: Any, resume: Any, scheduler: Any, workers: Any, serial: Any, progress: Any,
                   max_rows: Any, large: Any, connect_timeout: Any, if_no_workers: Any) -> None:
    """Refuse bad options (InputError naming the option) before anything happens."""
    if not isinstance(out, (str, os.PathLike)) or not str(out):
        raise InputError(f"out must be a folder path, got {out!r:.60}")
    for name, v in (("resume", resume), ("serial", serial), ("progress", progress), ("large", large)):
        if not isinstance(v, bool):
            raise InputError(f"{name} must be True or False, got {v!r:.40}")
    if scheduler is not None and (not isinstance(scheduler, str) or not scheduler.strip()):
        raise InputError(f"--scheduler must be an address such as tcp://HOST:8786, got {scheduler!r:.60}")
    for name, v in (("workers", workers), ("max_rows", max_rows)):
        if v is not None and (isinstance(v, bool) or not isinstance(v, int) or v < 1):
            raise InputError(f"{'--' + name if name == 'workers' else name} must be a whole number "
                             f">= 1, got {v!r:.40}")
    if isinstance(connect_timeout, bool) or not isinstance(connect_timeout, (int, float)) \
            or not (0 < connect_timeout <= MAX_CONNECT_TIMEOUT):
        raise InputError(f"--connect-timeout must be a number of seconds in (0, {MAX_CONNECT_TIMEOUT:g}], "
                         f"got {connect_timeout!r:.40}")
    if if_no_workers not in NO_WORKERS:
        raise InputError(f"--if-no-workers must be one of {', '.join(NO_WORKERS)}, got {if_no_workers!r:.40}")
    if serial and scheduler:
        raise InputError("--serial and --scheduler exclude each other")
    if workers is not None and (serial or scheduler):
        raise InputError("--workers sizes the LocalCluster; it has no effect with "
                         + ("--serial" if serial else "--scheduler"))


def size_note(grid: Grid, threads: int) -> str:
    """The map's size and an estimate of its time (from the measured time per cell)."""
    hours = grid.n_cells * CELL_SECONDS / max(threads, 1) / 3600
    when = f"{hours:.1f} h" if hours >= 1 else f"{hours * 60:.0f} min" if hours >= 1 / 60 else \
        f"{hours * 3600:.0f} s"
    shape = " x ".join(str(len(a)) for a in grid.axes)
    return (f"{grid.n_cells} cells ({shape}) in {grid.n_rows} rows: about {when} on {threads} "
            f"worker thread{'s' if threads != 1 else ''} ({CELL_SECONDS * 1e3:g} ms a cell, as measured)")


def run_atlas(grid: Grid, out: str | Path, *, resume: bool = False, scheduler: str | None = None,
              workers: int | None = None, serial: bool = False,
              start: Sequence[float] | None = None, progress: bool = True, command: str = "",
              fmu_path: str | Path | None = None, report: Report | None = None,
              max_rows: int | None = None, large: bool = False,
              connect_timeout: float = CONNECT_TIMEOUT, if_no_workers: str = "wait") -> Summary:
    """Compute (or, with `resume`, complete) the atlas `grid` into the store `out`.

    `serial`: in this process, no Dask. Otherwise on the Dask scheduler at `scheduler` (or
    $DASK_SCHEDULER_ADDRESS; `connect_timeout` seconds to answer), else on a LocalCluster of
    `workers` single-threaded worker processes (default: one per core), started and stopped
    here. A map of more than LARGE_CELLS cells needs `large`. `if_no_workers`: "wait" (say
    so and wait for a worker) or "stop" when every worker of a scheduler is gone. `report`
    gets one-line notes (size, cluster, dashboard). `max_rows` stops after that many rows
    (for tests and benchmarks: a partial store, completed by a resume).
    Everything is checked, the start found and the cluster reached before the store is made.
    """
    from pvpdw_cosim.fmu.build import ensure_fmu
    t_setup = time.perf_counter()
    if not isinstance(grid, Grid):
        raise InputError(f"grid must be a Grid (atlas.grid.parse_grid), got {type(grid).__name__}")
    _check_options(out, resume, scheduler, workers, serial, progress, max_rows, large,
                   connect_timeout, if_no_workers)
    if report is not None and not callable(report):
        raise InputError(f"report must be a function of one text, got {report!r:.40}")
    say = report or (lambda text: print(f"pvpdw: {text}", file=sys.stderr))
    scheduler = scheduler or (None if serial else os.environ.get(SCHEDULER_ENV) or None)
    threads = 1 if serial else (workers or os.cpu_count() or 1)
    if grid.n_cells > LARGE_CELLS and not large:
        raise InputError(f"a large map: {size_note(grid, threads)}; add --large to compute it "
                         f"(above {LARGE_CELLS} cells)")
    fmu_path = Path(fmu_path) if fmu_path else ensure_fmu()
    info = fmu_info(fmu_path)
    out = Path(out)
    client = cluster = None
    with lock(out):
        try:
            store, done = None, None
            if exists(out) and not interrupted(out):
                if not resume:
                    raise InputError(f"{out} exists; add --resume to complete it, or choose another --out")
                store = Store(out)
                given = origin_state(grid, fmu_path, start) if start is not None else \
                    {"source": "collocation"}
                for w in store.check(make_meta(grid, info, given, command)):
                    say(f"warning: {w}")
                origin = store.meta["origin"]
                done, problems = store.verify()
                for p in problems:
                    say(f"note: {out}: {p}; its row is computed again")
            else:
                if exists(out):
                    say(f"note: {out}: its creation was interrupted; making it afresh")
                origin = origin_state(grid, fmu_path, start)
            check_fmu(grid, fmu_path, origin["state"])
            todo = grid.n_rows - (int(done.sum()) if done is not None else 0)
            if todo and not serial:   # reach the cluster before the store is made
                client, cluster = _start_client(scheduler, workers, connect_timeout)
                threads = _threads(client)
            if todo and grid.n_cells * CELL_SECONDS / threads >= SAY_SIZE_S:
                say(size_note(grid, threads) if done is None else
                    f"{todo} of {grid.n_rows} rows left: " + size_note(grid, threads).split(": ", 1)[1])
            if store is None:
                store = Store.create(out, grid, make_meta(grid, info, origin, command))
                done = np.zeros(tuple(len(a) for a in grid.row_axes), dtype=bool)
            return _compute(grid, store, done, origin, fmu_path, serial, client, cluster, say,
                            progress, max_rows, t_setup, if_no_workers)
        finally:
            if client is not None:
                _stop_client(client, cluster)


def _compute(grid: Grid, store: Store, done, origin: Mapping, fmu_path: Path, serial: bool,
             client, cluster, say: Report, progress: bool, max_rows: int | None, t_setup: float,
             if_no_workers: str) -> Summary:
    """Plan the rows not done and compute them into `store`."""
    pl = plan(grid, store, done, origin["state"])
    summary = Summary(str(store.path), grid.n_rows, grid.n_rows - len(pl.todo), 0, 0,
                      where="nothing left to compute")
    if max_rows is not None:
        pl.todo = pl.todo[:max_rows]
    if not pl.todo:
        return summary
    summary.where = "serial" if serial else "dask"
    bar: Progress | None = None

    def ready() -> None:
        nonlocal bar
        bar = Progress(["rows"], [grid.n_rows], enabled=progress, unit="rows",
                       done=[summary.rows_before])   # rows done before: not in the rate

    def write(row: tuple[int, ...], res: Mapping) -> None:
        store.write_row(row, res)
        summary.rows_computed += 1
        summary.cells += len(res["period"])
        summary.steps += int(res["steps_simulated"].sum())
        summary.rhs_evaluations += int(res["rhs_evaluations"].sum())
        summary.compute_s += float(res["elapsed"].sum())
        if bar is not None:
            bar.update(0, summary.rows_before + summary.rows_computed, _brief(grid, row, res))

    finished = False
    try:
        if serial:
            summary.setup_s = time.perf_counter() - t_setup
            ready()
            _run_serial(grid, pl, fmu_path, write, summary)
        else:
            _run_dask(grid, pl, fmu_path, write, summary, client, cluster, say, t_setup, ready,
                      if_no_workers)
        finished = True
    finally:
        if bar is not None:
            bar.close(finished)
    try:
        store.write_summary()
    except OSError as e:   # the map is written; only its summary file is missing
        say(f"warning: {store.path}/summary.json not written ({e.strerror or e})")
    return summary
def _run_serial(grid: Grid, pl: Plan, fmu_path: Path, write, summary: Summary) -> None:
    from pvpdw_cosim.simulate import Simulator
    values = grid.along_axis.values
    t0 = time.perf_counter()
    with Simulator(fmu_path) as sim:
        for row in pl.todo:   # parents come first
            start = pl.start(grid, row)
            assert start is not None
            seed = compute_seed(sim, _seed_params(grid, row), start, grid.settings,
                                grid.parent(row) is None)
            pl.carries[row] = seed["carry"]
            write(row, compute_row(sim, grid.row_params(row), grid.along, values, seed, grid.settings))
    summary.wall_s = time.perf_counter() - t0


def _has_bokeh() -> bool:
    try:
        import bokeh  # noqa: F401
    except ImportError:
        return False
    return True


def probe_scheduler(address: str, timeout: float) -> None:
    """Refuse (InputError) an address where no Dask scheduler answers within `timeout` s.

    A Dask scheduler greets a new connection first: 8 bytes giving the length of a short
    handshake message, then the message. A server that says nothing (an HTTP server) or
    something else (garbage, which Dask would take for a length of gigabytes) is refused
    here, within the timeout, instead of hanging the client or running it out of memory."""
    scheme, sep, rest = address.partition("://")
    if not sep:
        scheme, rest = "tcp", address
    if scheme != "tcp":
        return   # tls, ws, inproc: left to Dask's own timeout
    host, _, port = rest.rpartition(":")
    host = host.strip("[]")
    try:
        port_n = int(port.split("/")[0])
    except ValueError:
        raise InputError(f"--scheduler {address}: expected tcp://HOST:PORT") from None
    where = f"the Dask scheduler at {address}"
    deadline = time.monotonic() + timeout
    try:
        with socket.create_connection((host, port_n), timeout=timeout) as sock:
            head = _recv(sock, 8, deadline)
            (n,) = struct.unpack("<Q", head)
            if not 0 < n <= MAX_HANDSHAKE:
                raise InputError(f"{where} is no Dask scheduler (it sent {head!r} first)")
            _recv(sock, n, deadline)
    except TimeoutError:
        raise InputError(f"{where} did not answer as a Dask scheduler within {timeout:g} s "
                         "(--connect-timeout); is it one?") from None
    except OSError as e:
        raise InputError(f"cannot reach {where}: {e.strerror or e}") from None


def _recv(sock: socket.socket, n: int, deadline: float) -> bytes:
    out = b""
    while len(out) < n:
        sock.settimeout(max(deadline - time.monotonic(), 1e-3))
        part = sock.recv(n - len(out))
        if not part:
            raise OSError(0, "the connection was closed before a Dask handshake")
        out += part
    return out


def _threads(client) -> int:
    return max(1, sum(client.nthreads().values()))


def _start_client(scheduler: str | None, workers: int | None, connect_timeout: float = CONNECT_TIMEOUT):
    """(client, cluster or None): connect to `scheduler`, or start a LocalCluster."""
    from distributed import Client, LocalCluster
    if scheduler:
        probe_scheduler(scheduler, connect_timeout)
        try:
            client = Client(scheduler, timeout=f"{connect_timeout}s")
        except (OSError, TimeoutError) as e:
            raise InputError(f"cannot reach the Dask scheduler at {scheduler}: {e}") from None
        try:
            client.wait_for_workers(1, timeout=WAIT_FOR_WORKERS)
        except TimeoutError:
            client.close()
            raise InputError(f"the Dask scheduler at {scheduler} has no workers (waited "
                             f"{WAIT_FOR_WORKERS:g} s); start some with `dask worker "
                             f"{scheduler} --nthreads 1`") from None
        return client, None
    import dask
    n = workers or os.cpu_count() or 1
    # a free port for the dashboard (other LocalClusters on the machine may hold 8787), and no
    # statistical profiler in the workers: sampling the stack every 10 ms costs the cells 8 %
    with dask.config.set(WORKER_CONFIG):
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                               dashboard_address=":0", silence_logs=logging.CRITICAL)
    # (a task's error comes back to the client and is reported there as one line; the
    # workers' own log of it would be a traceback on stderr)
    return Client(cluster), cluster


def _stop_client(client, cluster) -> None:
    """Close the client, and a LocalCluster of ours after its workers have left: a worker
    whose scheduler went first logs heartbeat tracebacks on the way out."""
    with contextlib.suppress(Exception):   # the cluster may be going away (interrupt)
        if cluster is not None:
            cluster.scale(0)   # the nannies stop their workers; then the scheduler may go
            deadline = time.monotonic() + 10
            while client.nthreads() and time.monotonic() < deadline:
                time.sleep(0.05)
    with contextlib.suppress(Exception):
        client.close()
    if cluster is not None:
        with contextlib.suppress(Exception):
            cluster.close()


def _run_dask(grid: Grid, pl: Plan, fmu_path: Path, write, summary: Summary, client, cluster,
              say: Report, t_setup: float, ready: Callable[[], None], if_no_workers: str) -> None:
    from distributed import as_completed

    from .cells import companion_fmus
    from .fmu_copies import packed
    from .worker import row_task, seed_task
    key, fmu = packed(fmu_path)
    companions = tuple(packed(p) for p in companion_fmus(grid.settings.cell).values())
    token = uuid.uuid4().hex[:12]
    live: dict[str, Any] = {}
    try:
        info = client.scheduler_info()
        summary.workers = _threads(client)
        summary.where = f"dask {'LocalCluster' if cluster else 'scheduler'} {client.scheduler.address}"
        if "dashboard" in info.get("services", {}):
            summary.dashboard = client.dashboard_link
            say(f"Dask dashboard: {client.dashboard_link}" + ("" if _has_bokeh() else
                " (it shows pages once bokeh is installed: pip install bokeh)"))
        say(f"computing {len(pl.todo)} rows on {summary.where} with {summary.workers} worker threads")
        ready()
        values = list(grid.along_axis.values)
        order = {row: i for i, row in enumerate(pl.todo)}
        segments = seed_segments(grid, pl.todo)
        waiting: dict[tuple[int, ...], list[list[tuple[int, ...]]]] = {}
        for seg in segments:
            waiting.setdefault(grid.parent(seg[0]), []).append(seg)   # type: ignore[arg-type]
        n = len(pl.todo)
        summary.setup_s = time.perf_counter() - t_setup
        t0 = time.perf_counter()
        pending = as_completed()

        def submit_seeds(seg: list[tuple[int, ...]], start: tuple[float, ...]) -> None:
            i = order[seg[0]]
            f = client.submit(seed_task, key, fmu, [_seed_params(grid, r) for r in seg], start,
                              grid.settings, grid.parent(seg[0]) is None, companions,
                              key=f"pvpdw-atlas-seeds-{token}-{i}", priority=2 * n - i, pure=False)
            live[f.key] = ("seeds", seg, f)
            pending.add(f)

        for seg in segments:
            start = pl.start(grid, seg[0])
            if start is not None:
                submit_seeds(seg, start)
        watch = _Watch(client, say, if_no_workers)
        while not pending.is_empty():
            if not pending.has_ready():
                with pending.thread_condition:
                    pending.thread_condition.wait(timeout=WATCH_S)
                if not pending.has_ready():
                    watch.check()
                    continue
            for fut in pending.next_batch(block=False):
                kind, what, _ = live.pop(fut.key)
                res = _result(fut)
                fut.release()
                if kind == "row":
                    write(what, res)
                    continue
                for row, seed in zip(what, res, strict=True):
                    i = order[row]
                    f = client.submit(row_task, key, fmu, grid.row_params(row), grid.along, values,
                                      seed, grid.settings, companions, key=f"pvpdw-atlas-row-{token}-{i}",
                                      priority=n - i, pure=False)
                    live[f.key] = ("row", row, f)
                    pending.add(f)
                    for seg in waiting.get(row, []):
                        submit_seeds(seg, seed["carry"])
        summary.wall_s = time.perf_counter() - t0
    finally:
        for _, _, f in live.values():
            f.cancel()


def _result(fut) -> Any:
    """A task's result; its error as one PvpdwError (a worker without this package, a task
    whose workers kept dying: Dask's KilledWorker, ...), the rows written kept."""
    try:
        return fut.result()
    except PvpdwError:
        raise
    except Exception as e:  # noqa: BLE001 (whatever a worker raised)
        text = str(e).splitlines()[0][:300] if str(e) else ""
        raise PvpdwError(f"a task failed on the Dask cluster ({type(e).__name__}: {text}); the "
                         "rows written are kept: fix the cause and add --resume") from None


class _Watch:
    """While no result arrives: is any worker left? Say so once, and stop if asked to."""

    def __init__(self, client, say: Report, if_no_workers: str) -> None:
        self.client, self.say, self.mode = client, say, if_no_workers
        self.alone = False

    def check(self) -> None:
        where = self.client.scheduler.address
        try:
            n = len(self.client.nthreads())
            what = "no Dask worker is left on"
        except Exception:  # noqa: BLE001 (the scheduler itself is gone or does not answer)
            n, what = 0, "the Dask scheduler does not answer at"
        if n == 0 and self.mode == "stop":
            raise PvpdwError(f"{what} {where}; the rows written are kept: start workers and "
                             "add --resume")
        if n == 0 and not self.alone:
            self.say(f"{what} {where}: waiting (Ctrl-C stops; the rows written are kept and "
                     "--resume completes the map; --if-no-workers stop stops instead)")
        elif n and self.alone:
            self.say(f"{n} Dask worker{'s' if n > 1 else ''} back on {where}: computing on")
        self.alone = n == 0


def dask_overhead(client, n: int = 200) -> float:
    """Seconds per trivial task (submit, run, gather) on `client`'s cluster: what Dask adds
    to each task whatever it computes."""
    from distributed import wait

    from .worker import noop
    client.gather(client.map(noop, range(10), pure=False))
    t0 = time.perf_counter()
    futs = client.map(noop, range(n), pure=False)
    wait(futs)
    client.gather(futs)
    return (time.perf_counter() - t0) / n
