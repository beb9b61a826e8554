"""`pvpdw bench`: how fast a step, a sweep and a continuation run, against the usual baselines.

One run measures the rows of `ALL_ROWS` and prints a table (medians of repeats) with the
number of right-hand-side (RHS) evaluations each row used, so the cost per evaluation and the
number of evaluations can be told apart, then the targets with a pass/miss mark.

  core.py       Row, Sizes, Context; the clocks; the FMU's counters (steps, RHS evaluations)
  steps.py      the step rows: the FMU through the Simulator and from C, the scipy and CVODES
                baselines; the accuracy check
  tasks.py      the task rows: sweeps, the fixed point, continuation, the doubling curve,
                the atlas on Dask
  baseline.py   the biped written again in numpy for scipy (checked against biped.py)
  native.py     the C loop (fmu_build/bench_loop.c): built with CMake, run on the FMU binary
  fmi3.py       the FMI 3 step rows: the Simulator and its C loop (fmu_build/bench_loop3.c)
  report.py     the table, the targets, the machine, the JSON

A new row is a function `row(ctx) -> Row` in steps.py or tasks.py and one line in ALL_ROWS
(and its name in the CLI's ROWS, cli/bench.py; tests/test_layout.py checks they agree).

RHS evaluations of the FMU come from its diagnostic Integer output `rhs_evaluations`; the
work a rollback (fmi2SetFMUstate) undoes is read before the rollback and added back.
"""
from __future__ import annotations

import contextlib
import sys
import time
from collections.abc import Callable
from pathlib import Path

from pvpdw_cosim.bench import fmi3, native, report, steps, tasks
from pvpdw_cosim.bench.core import Context, Row, Sizes
from pvpdw_cosim.errors import BuildError, InputError
from pvpdw_cosim.progress import Progress

__all__ = ["ALL_ROWS", "QUICK_SKIP", "Context", "Row", "Sizes", "run"]

# the rows, in the table's order: key -> row(ctx)
ALL_ROWS: dict[str, Callable[[Context], Row]] = {
    "fmpy-sim": steps.fmpy_sim,
    "c-loop": steps.c_loop,
    "rk8-floor": steps.rk8_floor,
    "c-loop-eq": steps.c_loop_eq,
    "fmpy-sim-eq": steps.fmpy_sim_eq,
    "fmpy-sim-3": fmi3.fmpy_sim_3,
    "c-loop-3": fmi3.c_loop_3,
    "scipy-numpy": steps.scipy_numpy,
    "scipy-casadi": steps.scipy_casadi,
    "scipy-casadi-buf": steps.scipy_casadi_buf,
    "cvodes": steps.cvodes,
    "cvodes-adams": steps.cvodes_adams,
    "sweep-1p": tasks.sweep_1p,
    "sweep-2p": tasks.sweep_2p,
    "sweep-1p-1e-08": tasks.sweep_1p_1e8,
    "fixed-point": tasks.fixed_point,
    "continuation": tasks.continuation,
    "continuation-cg": tasks.continuation_cg,
    "pd-curve": tasks.pd_curve,
    "atlas": tasks.atlas,
}
QUICK_SKIP = ("continuation-cg", "pd-curve")   # their first run compiles the BVP (~15 s)


def _stderr(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def run(sizes: Sizes, only: list[str] | None = None, skip: list[str] | None = None,
        log: Callable[[str], None] = _stderr, quick: bool = False,
        fmu: str | Path | None = None, progress: bool = True) -> tuple[list[Row], dict, dict]:
    """Measure the rows; return them, the accuracy check and the machine description.
    Progress (a bar over the rows, on stderr) unless `progress` is false."""
    from pvpdw_cosim.fmu.build import ensure_fmu
    from pvpdw_cosim.simulate import Simulator
    unknown = [k for k in (only or []) + (skip or []) if k not in ALL_ROWS]
    if unknown:
        raise InputError(f"unknown row(s) {', '.join(unknown)}; rows are: {', '.join(ALL_ROWS)}")
    keys = tuple(k for k in ALL_ROWS if (not only or k in only) and k not in (skip or [])
                 and not (quick and k in QUICK_SKIP))
    path = Path(fmu) if fmu else ensure_fmu()
    if not path.exists():
        raise InputError(f"no FMU at {path}")
    driver = native.driver() if {"c-loop", "rk8-floor", "c-loop-eq"} & set(keys) else None   # fails first
    if driver is None and "atlas" in keys:   # the atlas's C-loop share only: n/a without it
        with contextlib.suppress(BuildError):
            driver = native.driver()
    rows: list[Row] = []
    # one bar over the rows (its total is reached when the last row is done); the rows' own
    # lines go above it, or to `log` when a caller gives one
    bar = Progress(["bench"], [len(keys)], enabled=progress, unit="row", interval=0.0)
    say = bar.note if progress and log is _stderr else log
    try:
        with Simulator(path) as sim:
            ctx = Context(sizes, path, sim, keys, driver=driver, log=say)
            steps.reference_run(ctx)
            for i, k in enumerate(keys):
                bar.update(0, i, k)
                t0 = time.perf_counter()
                row = ALL_ROWS[k](ctx)
                say(f"bench: {k} {report.time_text(row)} ({time.perf_counter() - t0:.1f} s)")
                rows.append(row)
            bar.update(0, len(keys), "accuracy check")
            acc = steps.accuracy(ctx)
    finally:
        bar.close()
    info = report.machine()
    info["fmu"] = f"{path.parent.name}/{path.name} (GUID {sim.md.guid})"
    return rows, acc, info
