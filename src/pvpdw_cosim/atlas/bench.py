"""Where an atlas's time goes: `bench_atlas` (wired into benchmarks/run.py by pvpdw_cosim.bench).

The map of issue 11 (l_T -0.3..0.5 x R 0.15..0.45, n x n, tol 1e-10) is computed in one
process (serial), on a LocalCluster of 1 worker and of `workers` workers; each run is timed
end to end (the cluster's start, the collocation gait at the first cell, read from the cache
as in a user's second run and timed once without it, the store, the rows) and from the first
task to the last row written. The machine's load is noted with
each run: on a shared machine it moves the wall times, not the step counts. Step and RHS
counts come from the FMU and do not depend on the machine.
"""
from __future__ import annotations

import os
import resource
import tempfile
import time
from pathlib import Path

from pvpdw_cosim.periodic import solve_periodic_gait

from .grid import Settings, parse_grid
from .run import _collocation_origin, _start_client, _stop_client, dask_overhead, run_atlas

FIXED_STEPS = 332   # a sweep's cell: 300 transient + 32 recorded steps


def _load() -> str:
    """The 1, 5 and 15 minute load averages."""
    try:
        return " ".join(Path("/proc/loadavg").read_text().split()[:3])
    except OSError:
        return "unknown"


def approach_cost(tol: float = 1e-10) -> dict:
    """What the sweep's way to the first cell costs: the continuation from Table I to
    (l_T, R) = (-0.3, 0.15), in parameter steps and simulated steps, and seconds."""
    from pvpdw_cosim.simulate import Simulator
    from pvpdw_cosim.steady.approach import approach
    with Simulator() as sim:
        t0 = time.perf_counter()
        g = approach(sim, {"l_T": -0.3, "R": 0.15}, tol=tol)
        dt = time.perf_counter() - t0
    n = len(g.approach or [])
    return {"parameter_steps": n, "steps": n * FIXED_STEPS, "s": round(dt, 2), "fell": g.fell}


def _cpu(children: bool) -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN if children else resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def _timed(grids: list[str], settings: Settings, out: Path, **kw) -> dict:
    """One map, end to end, with load, CPU time (this process and its reaped children). The
    collocation start comes from the package's cache, as in a user's second run."""
    _collocation_origin.cache_clear()   # every run reads its start as a new process would
    grid = parse_grid(grids, settings=settings)
    load_before = _load()
    cpu0, kids0 = _cpu(False), _cpu(True)
    t0 = time.perf_counter()
    s = run_atlas(grid, out, progress=False, report=lambda text: None, **kw)
    total = time.perf_counter() - t0
    return {"where": s.where, "workers": s.workers, "total_s": round(total, 2),
            "map_s": round(s.wall_s, 2), "setup_s": round(s.setup_s, 2),
            "compute_s": round(s.compute_s, 2),
            "cpu_s": round(_cpu(False) - cpu0 + _cpu(True) - kids0, 2),
            "rows": s.rows_computed, "cells": s.cells, "steps": s.steps,
            "steps_per_cell": round(s.steps / max(s.cells, 1), 1),
            "rhs_per_step": round(s.rhs_evaluations / max(s.steps, 1), 1),
            "us_per_step_in_cells": round(1e6 * s.compute_s / max(s.steps, 1), 1),
            "per_row_overhead_s": None if s.per_row_overhead_s is None else round(s.per_row_overhead_s, 4),
            # the share of the workers' wall time spent inside cells (the rest: idle, Dask,
            # writing); robust to the machine's load, unlike the wall times
            "busy_fraction": round(s.compute_s / (s.workers * s.wall_s), 3) if s.wall_s else None,
            "load_before": load_before, "load_after": _load()}


def bench_atlas(n: int = 100, workers: int = 2, fixed: bool = False,
                tol: float = 1e-10) -> dict:
    """Time the n x n (l_T, R) map: serial, 1 worker, `workers` workers (LocalCluster);
    Dask's per-task overhead; the steps per cell (early settling; with `fixed`, also the
    sweep's fixed 332-step cells, serially). Returns a dict of plain numbers."""
    grids = [f"l_T=-0.3:0.5:{n}", f"R=0.15:0.45:{n}"]
    settings = Settings(tol=tol)
    out: dict = {"grid": grids, "tol": tol, "cores": os.cpu_count()}
    with tempfile.TemporaryDirectory(prefix="pvpdw-bench-atlas-") as tmp:
        tmp_path = Path(tmp)
        t0 = time.perf_counter()   # the start without the cache (the runs below read it there)
        gait = solve_periodic_gait(1, {"l_T": -0.3, "R": 0.15})
        out["collocation_origin_s"] = round(time.perf_counter() - t0, 2)
        out["origin"] = [float(v) for v in gait.state_plus]
        out["approach_from_table_I"] = approach_cost(tol)
        out["serial"] = _timed(grids, settings, tmp_path / "serial", serial=True)
        out["workers_1"] = _timed(grids, settings, tmp_path / "w1", workers=1)
        out[f"workers_{workers}"] = _timed(grids, settings, tmp_path / f"w{workers}", workers=workers)
        if fixed:
            out["fixed_serial"] = _timed(grids, Settings(tol=tol, early=False), tmp_path / "fixed",
                                         serial=True)
        client, cluster = _start_client(None, workers)
        try:
            out["dask_task_overhead_s"] = round(dask_overhead(client), 5)
        finally:
            _stop_client(client, cluster)   # workers leave first: no heartbeat tracebacks
    w1, wn = out["workers_1"]["map_s"], out[f"workers_{workers}"]["map_s"]
    out["efficiency_1_to_n"] = round(w1 / (workers * wn), 3) if wn else None
    out["efficiency_1_to_n_total"] = round(out["workers_1"]["total_s"] /
                                           (workers * out[f"workers_{workers}"]["total_s"]), 3)
    out["serial_over_1_worker"] = round(out["serial"]["map_s"] / w1, 3) if w1 else None
    # CPU seconds of the whole map on 1 and on n workers: parallel work that costs no more CPU
    # and keeps the workers busy scales on an idle machine (efficiency ~ busy x this ratio)
    out["cpu_ratio_1_to_n"] = round(out["workers_1"]["cpu_s"] / out[f"workers_{workers}"]["cpu_s"], 3)
    out["steps_per_cell_early"] = out["serial"]["steps_per_cell"]
    out["steps_per_cell_fixed"] = out["fixed_serial"]["steps_per_cell"] if fixed else FIXED_STEPS
    out["target_60s_met"] = out[f"workers_{workers}"]["total_s"] <= 60.0
    return out
