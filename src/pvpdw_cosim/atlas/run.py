"""Compute an atlas: plan the rows, run them (in this process or on Dask), write them.

**Seeding.** A row carries the state along its axis as a sweep does; its first cell needs a
start. Rows are taken in a snake order (grid.row_order: each row a neighbour of the one
before), and the first cell of each row starts from the settled state of the first cell of
the row before it: the first cells form a chain, itself a sweep along the other axes, and the
chain's head (the grid's first cell) starts on the collocation solver's 1-period gait there
(`periodic.solve_periodic_gait`). So every row depends only on the chain up to it, never on
another row's other cells, and the dependency is explicit: on Dask a seed task per row (one
cell) takes the previous seed's result, and the row task takes its seed. The chain costs one
cell per row, runs first (higher priority), and is the same however the rows are spread over
workers, so the serial, LocalCluster and cluster maps are identical, and a rerun after a lost
worker recomputes the same values. The head cell walks the full fixed transient: it starts on
a gait that may be unstable, where an early stop could take the unstable cycle for settled.
On resume the chain restarts from the stored first cells of the rows already done.

**The FMU on the workers.** The client sends the FMU's bytes once, in a worker plugin
(`FMUPlugin`); each worker writes them to its own temporary folder and keeps one Simulator
(one per worker thread): workers need no file system shared with the client.

**Writing.** Only the client writes: each row as it completes (atlas.store).
"""
from __future__ import annotations

import contextlib
import functools
import hashlib
import logging
import os
import sys
import time
import uuid
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pvpdw_cosim.errors import GaitNotFound, InputError
from pvpdw_cosim.progress import Progress
from pvpdw_cosim.records import fmu_info

from .grid import Grid
from .row import FALL, compute_row, compute_seed
from .store import Store, exists, lock, make_meta

SCHEDULER_ENV = "DASK_SCHEDULER_ADDRESS"


# ---------------------------------------------------------------------------- the origin
@functools.lru_cache(maxsize=16)
def _collocation_origin(items: tuple[tuple[str, float], ...]) -> tuple[float, ...]:
    from pvpdw_cosim.periodic import solve_periodic_gait
    gait = solve_periodic_gait(1, dict(items))
    return tuple(float(v) for v in gait.state_plus)


def origin_state(grid: Grid, fmu_path: str | Path, start: Sequence[float] | None = None) -> dict:
    """Where the chain of first cells starts: `start` if given, else the collocation solver's
    1-period gait at the grid's first cell; if it finds none, the steady gait there reached
    by continuation from Table I (steady.approach), the sweep's way, once for the map."""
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


# ---------------------------------------------------------------------------- the plan
@dataclass
class Planned:
    """A row to compute: its index, and its first cell's start state (None: the carry of the
    row planned before it)."""

    row: tuple[int, ...]
    start: tuple[float, ...] | None
    head: bool           # the chain's head: the full fixed transient


def plan(grid: Grid, store: Store, origin: Sequence[float]) -> list[Planned]:
    """The rows not done yet, in chain order, each with where its first cell starts."""
    done = store.done()
    first = store.first_cells() if done.any() else None
    carry: tuple[float, ...] | None = tuple(float(v) for v in origin)
    out = []
    for pos, row in enumerate(grid.row_order()):
        if done[row]:
            assert first is not None
            src = first["start"][row] if first["period"][row] == FALL else first["state"][row]
            carry = tuple(float(v) for v in src)
        else:
            out.append(Planned(row, carry, pos == 0))
            carry = None
    return out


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


def run_atlas(grid: Grid, out: str | Path, *, resume: bool = False, scheduler: str | None = None,
              workers: int | None = None, serial: bool = False,
              start: Sequence[float] | None = None, progress: bool = True, command: str = "",
              fmu_path: str | Path | None = None, report: Report | None = None,
              max_rows: int | None = None) -> Summary:
    """Compute (or, with `resume`, complete) the atlas `grid` into the store `out`.

    `serial`: in this process, no Dask. Otherwise on the Dask scheduler at `scheduler` (or
    $DASK_SCHEDULER_ADDRESS), else on a LocalCluster of `workers` single-threaded worker
    processes (default: one per core), started and stopped here. `report` gets one-line
    notes (the cluster, the dashboard). `max_rows` stops after that many rows (for tests and
    benchmarks: a partial store, completed by a resume).
    """
    from pvpdw_cosim.fmu.build import ensure_fmu
    t_setup = time.perf_counter()
    say = report or (lambda text: print(f"pvpdw: {text}", file=sys.stderr))
    fmu_path = Path(fmu_path) if fmu_path else ensure_fmu()
    info = fmu_info(fmu_path)
    out = Path(out)
    if serial and scheduler:
        raise InputError("--serial and --scheduler exclude each other")
    if workers is not None and workers < 1:
        raise InputError(f"--workers must be at least 1, got {workers}")
    scheduler = scheduler or (None if serial else os.environ.get(SCHEDULER_ENV) or None)
    with lock(out):
        if exists(out):
            if not resume:
                raise InputError(f"{out} exists; add --resume to complete it, or choose another --out")
            store = Store(out)
            given = origin_state(grid, fmu_path, start) if start is not None else \
                {"source": "collocation"}
            for w in store.check(make_meta(grid, info, given, command)):
                say(f"warning: {w}")
            origin = store.meta["origin"]
        else:
            origin = origin_state(grid, fmu_path, start)
            store = Store.create(out, grid, make_meta(grid, info, origin, command))
        todo = plan(grid, store, origin["state"])
        summary = Summary(str(out), grid.n_rows, grid.n_rows - len(todo), 0, 0)
        if max_rows is not None:
            todo = todo[:max_rows]
        if not todo:
            return summary
        bar: Progress | None = None

        def ready() -> None:
            nonlocal bar
            bar = Progress(["rows"], [grid.n_rows], enabled=progress, unit="row")
            bar.update(0, summary.rows_before)

        def write(p: Planned, res: Mapping) -> None:
            store.write_row(p.row, res)
            summary.rows_computed += 1
            summary.cells += len(res["period"])
            summary.steps += int(res["steps_simulated"].sum())
            summary.rhs_evaluations += int(res["rhs_evaluations"].sum())
            summary.compute_s += float(res["elapsed"].sum())
            if bar is not None:
                bar.update(0, summary.rows_before + summary.rows_computed, _brief(grid, p.row, res))

        try:
            if serial:
                summary.setup_s = time.perf_counter() - t_setup
                ready()
                _run_serial(grid, todo, fmu_path, write, summary)
            else:
                _run_dask(grid, todo, fmu_path, write, summary, scheduler, workers, say, t_setup,
                          ready)
        finally:
            if bar is not None:
                bar.close()
    return summary


def _run_serial(grid: Grid, todo: list[Planned], fmu_path: Path, write, summary: Summary) -> None:
    from pvpdw_cosim.simulate import Simulator
    values = grid.along_axis.values
    t0 = time.perf_counter()
    with Simulator(fmu_path) as sim:
        prev = None
        for p in todo:
            start = p.start if p.start is not None else prev["carry"]
            seed = compute_seed(sim, _seed_params(grid, p.row), start, grid.settings, p.head)
            write(p, compute_row(sim, grid.row_params(p.row), grid.along, values, seed, grid.settings))
            prev = seed
    summary.wall_s = time.perf_counter() - t0


def _has_bokeh() -> bool:
    try:
        import bokeh  # noqa: F401
    except ImportError:
        return False
    return True


def _start_client(scheduler: str | None, workers: int | None):
    """(client, cluster or None): connect to `scheduler`, or start a LocalCluster."""
    from distributed import Client, LocalCluster
    if scheduler:
        try:
            return Client(scheduler, timeout="20s"), None
        except (OSError, TimeoutError) as e:
            raise InputError(f"cannot reach the Dask scheduler at {scheduler}: {e}") from None
    n = workers or os.cpu_count() or 1
    # a free port for the dashboard: other LocalClusters on the machine may hold 8787
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                           dashboard_address=":0", silence_logs=logging.ERROR)
    return Client(cluster), cluster


def _run_dask(grid: Grid, todo: list[Planned], fmu_path: Path, write, summary: Summary,
              scheduler: str | None, workers: int | None, say: Report, t_setup: float,
              ready: Callable[[], None]) -> None:
    from distributed import as_completed

    from .worker import FMUPlugin, row_task, seed_task
    client, cluster = _start_client(scheduler, workers)
    fmu = fmu_path.read_bytes()
    name = "pvpdw-fmu-" + hashlib.sha256(fmu).hexdigest()[:16]
    futures: list = []
    try:
        client.register_plugin(FMUPlugin(fmu, name), name=name)
        info = client.scheduler_info()
        summary.workers = max(1, sum(w.get("nthreads", 1) for w in info.get("workers", {}).values()))
        summary.where = f"dask {'LocalCluster' if cluster else 'scheduler'} {client.scheduler.address}"
        if "dashboard" in info.get("services", {}):
            summary.dashboard = client.dashboard_link
            say(f"Dask dashboard: {client.dashboard_link}" + ("" if _has_bokeh() else
                " (it shows pages once bokeh is installed: pip install bokeh)"))
        say(f"computing {len(todo)} rows on {summary.where} with {summary.workers} worker threads")
        ready()
        token = uuid.uuid4().hex[:12]
        values = list(grid.along_axis.values)
        rows: dict[Any, Planned] = {}
        prev = None
        n = len(todo)
        summary.setup_s = time.perf_counter() - t_setup
        t0 = time.perf_counter()
        for i, p in enumerate(todo):
            src = p.start if p.start is not None else prev
            seed = client.submit(seed_task, name, _seed_params(grid, p.row), src, grid.settings,
                                 p.head, key=f"pvpdw-atlas-seed-{token}-{i}", priority=2 * n - i,
                                 pure=False)
            rowf = client.submit(row_task, name, grid.row_params(p.row), grid.along, values, seed,
                                 grid.settings, key=f"pvpdw-atlas-row-{token}-{i}", priority=n - i,
                                 pure=False)
            futures += [seed, rowf]
            rows[rowf.key] = p
            prev = seed
        for fut in as_completed([f for f in futures if f.key in rows]):
            write(rows[fut.key], fut.result())
            fut.release()
        summary.wall_s = time.perf_counter() - t0
    finally:
        for f in futures:
            f.cancel()
        with contextlib.suppress(Exception):   # the cluster may be going away (interrupt)
            client.unregister_worker_plugin(name)
        client.close()
        if cluster is not None:
            cluster.close()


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
