"""One cell and one row of an atlas, as pure functions of their inputs.

A cell is a gait by simulation at one parameter set from one start state: the FMU walks an
early-settled transient (atlas.settle) or the fixed one of a sweep, and the recorded steps
give the class (period k, 0 aperiodic, -1 fall, -3 no gait: at rest or dying out) and the
cycle values (pvpdw_cosim.cycle). An aperiodic cell also gets its largest Lyapunov exponent
(`lyapunov`, per step, robustness.lyapunov.largest_exponent from the cell's end state over
`settings.lyapunov_steps` steps after LYAPUNOV_ALIGN aligning ones): positive is chaos, zero or
negative a slow transient; NaN for every other class, and for an aperiodic cell that falls
on the way.
A row walks the cells along the carried axis as a sweep does: each cell starts from the last
post-impact state of the last cell that walked, the first from the row's start state.

Nothing here depends on where it runs: the result is a function of (parameters, start state,
settings) and the FMU, so the serial, LocalCluster and cluster maps are the same to the bit,
and a row recomputed after a lost worker is the row it would have been.
"""
from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from enum import IntEnum
from typing import Any

import numpy as np

from pvpdw_cosim.cycle import cycle_values, not_a_gait
from pvpdw_cosim.errors import GaitNotFound, InputError
from pvpdw_cosim.params import robot
from pvpdw_cosim.steady.gait import settle
from pvpdw_cosim.steady.period import MAX_PERIOD, detect_period

from .cells import compute_cell as kind_cell
from .cells import extra_scalars, start_state
from .grid import Settings
from .settle import Settler

REASON_CHARS = 200   # the fall reason is stored in a fixed-width string
COUNTERS = ("rhs_evaluations", "solver_steps")   # FMU diagnostics, when it publishes them

# per-cell scalar results and their dtypes (the store's data variables, atlas.store)
SCALARS: dict[str, Any] = {
    "period": np.int8, "speed": np.float64, "SR": np.float64, "step_period": np.float64,
    "dX": np.float64, "cycle_time": np.float64, "spread": np.float64,
    "steps_simulated": np.int32, "transient": np.int32, "rhs_evaluations": np.int64,
    "elapsed": np.float64,
}

LYAPUNOV = {"lyapunov": np.float64}   # the scalar of a store with Settings.lyapunov_steps > 0
LYAPUNOV_ALIGN = 20   # steps that turn the tangent vector before the exponent's mean


class Code(IntEnum):
    """A cell's `period` besides k = 1..16: the one list of the atlas's class codes."""

    APERIODIC = 0
    FALL = -1
    NOT_DONE = -2    # the store's value for a cell whose row is not computed (yet)
    NO_GAIT = -3     # at rest or dying out (the reason in fall_reason)


APERIODIC, FALL, NO_GAIT = int(Code.APERIODIC), int(Code.FALL), int(Code.NO_GAIT)


def _counters(sim) -> np.ndarray:
    """(RHS evaluations, solver steps) of the FMU's last run, zeros when it has no counters."""
    if not all(n in sim.vr for n in COUNTERS):
        return np.zeros(2, dtype=np.int64)
    return np.array(sim.get(COUNTERS), dtype=np.int64)


def _result(p: Mapping[str, float], steps: list[dict], period: int | None, spread: float,
            fell: bool, reason: str | None, n: int, transient: int, state, rhs: int,
            elapsed: float) -> dict:
    """A cell's record: scalars, the alphas of the cycle (NaN-padded), the end state."""
    alpha = np.full(MAX_PERIOD, np.nan)
    no_gait = None if fell else not_a_gait(steps, settled=period is not None)
    code = FALL if fell else NO_GAIT if no_gait else (APERIODIC if period is None else period)
    out: dict[str, Any] = {"period": code,
                           "spread": spread if math.isfinite(spread) else np.nan,
                           "steps_simulated": n, "transient": n if fell else transient,
                           "rhs_evaluations": rhs, "elapsed": elapsed,
                           "fall_reason": (reason if fell else no_gait or "")[:REASON_CHARS]}
    if fell or no_gait:   # no cycle values; at rest or dying out, the state goes on
        out |= dict.fromkeys(("speed", "SR", "step_period", "dX", "cycle_time"), np.nan)
        out["state"] = np.full(4, np.nan) if fell else np.array(state, dtype=float)
    else:
        cyc = steps[-period:] if period else steps
        c = cycle_values(cyc, p)
        out |= {"speed": c["cycle_v"], "SR": c["cycle_SR"], "cycle_time": c["cycle_T"],
                "step_period": c["cycle_T"] / len(cyc), "dX": c["cycle_dX"] / len(cyc)}
        shown = cyc[-MAX_PERIOD:]
        alpha[:len(shown)] = [s["alpha"] for s in shown]
        out["state"] = np.array(state, dtype=float)
    out["alpha"] = alpha
    return out


def compute_cell(sim, params: Mapping[str, float], start: Sequence[float], settings: Settings,
                 fixed: bool = False) -> dict:
    """The gait at `params` from post-impact state `start`; a cell of another kind
    (`settings.cell`, atlas.cells) takes its start from `params` instead."""
    if settings.cell is not None:
        cell = kind_cell(sim, params, settings, walk)
    else:
        cell = walk(sim, params, start, settings, fixed)
    if settings.lyapunov_steps:
        t0 = time.perf_counter()
        cell["lyapunov"] = exponent(sim, params, cell, settings.lyapunov_steps)
        cell["elapsed"] += time.perf_counter() - t0
    return cell


def scalars(settings: Settings) -> dict[str, Any]:
    """The per-cell scalars (name -> dtype) of an atlas with `settings`."""
    return SCALARS | extra_scalars(settings.cell) | (LYAPUNOV if settings.lyapunov_steps else {})


def exponent(sim, params: Mapping[str, float], cell: Mapping, steps: int) -> float:
    """The largest Lyapunov exponent of an aperiodic `cell` from its end state (NaN for any
    other class, or when the walker falls on the way)."""
    from pvpdw_cosim.robustness.lyapunov import largest_exponent
    if cell["period"] != APERIODIC:
        return math.nan
    try:
        return largest_exponent(robot(params), state=cell["state"], steps=steps, discard=0,
                                align=LYAPUNOV_ALIGN, sim=sim).exponent
    except GaitNotFound:
        return math.nan


def walk(sim, params: Mapping[str, float], start: Sequence[float], settings: Settings,
         fixed: bool = False, schedule=None, keep_states: bool = False) -> dict:
    """The gait at robot parameters `params` from post-impact state `start`.

    Early settling unless `fixed` or `settings.early` is false: then the sweep's fixed
    transient of `max_transient` steps and `record` recorded steps (steady.gait.settle).
    `schedule`: the per-step inputs (Simulator.run; early settling only); `keep_states`:
    the result holds the post-impact states of the run under "states" (not stored).
    """
    t0 = time.perf_counter()
    p = robot(params)
    s = settings
    if (fixed or not s.early) and (schedule is not None or keep_states):
        raise InputError("a cell with a schedule or its states kept settles early (no fixed transient)")
    if fixed or not s.early:
        g = settle(sim, p, start, s.max_transient, s.record, s.tol, s.period_tol)
        return _result(p, g.steps, g.period, g.spread, g.fell, g.reason, g.n_steps,
                       s.max_transient, g.state, int(_counters(sim)[0]), time.perf_counter() - t0)
    rule = Settler(s.settle_tol, s.max_transient, s.record, s.record_cycles)
    # the rule stops the run; the bound leaves room for the cycles after a late settling
    bound = s.max_transient + max(s.record, (s.record_cycles + 1) * MAX_PERIOD)
    r = sim.run(n_steps=bound, state=start, params=p, tol=s.tol, stop=rule, schedule=schedule)
    rhs = int(_counters(sim)[0])
    n = len(r.steps)
    if r.fell:
        out = _result(p, r.steps, None, math.inf, True, r.reason, n, rule.transient, (), rhs,
                      time.perf_counter() - t0)
    else:
        recorded = r.steps[rule.transient:]
        period, spread = detect_period([x["state_plus"] for x in recorded], s.period_tol)
        out = _result(p, recorded, period, spread, False, None, n, rule.transient,
                      r.steps[-1]["state_plus"], rhs, time.perf_counter() - t0)
    if keep_states:
        out["states"] = [x["state_plus"] for x in r.steps]
    return out


def carry(cell: Mapping, start: Sequence[float]) -> tuple[float, ...]:
    """The state the next cell starts from: this cell's end state, or `start` after a fall."""
    if cell["period"] == FALL:
        return tuple(float(v) for v in start)
    return tuple(float(v) for v in cell["state"])


def compute_seed(sim, params: Mapping[str, float], start: Sequence[float], settings: Settings,
                 fixed: bool = False) -> dict:
    """A row's first cell, from the state carried down the chain of first cells; returns
    {"start", "cell", "carry"} (carry: where the next row's first cell starts)."""
    start = tuple(float(v) for v in start) if settings.cell is None else start_state(params, settings.cell)
    cell = compute_cell(sim, params, start, settings, fixed)
    return {"start": start, "cell": cell, "carry": carry(cell, start)}


def compute_row(sim, row_params: Mapping[str, float], along: str, values: Sequence[float],
                seed: Mapping, settings: Settings) -> dict:
    """The cells of one row: `seed` (compute_seed's result) is the first, then the others
    from the carried state. Returns {"start", variable: array over the row}."""
    cells = [seed["cell"]]
    state = seed["carry"]
    for v in values[1:]:
        cell = compute_cell(sim, dict(row_params) | {along: v}, state, settings)
        state = carry(cell, state)
        cells.append(cell)
    out: dict[str, Any] = {"start": np.array(seed["start"], dtype=float)}
    for key, dtype in scalars(settings).items():
        out[key] = np.array([c[key] for c in cells], dtype=dtype)
    out["alpha"] = np.array([c["alpha"] for c in cells])
    out["state"] = np.array([c["state"] for c in cells])
    out["fall_reason"] = np.array([c["fall_reason"] for c in cells], dtype=f"<U{REASON_CHARS}")
    return out
