"""Steady gaits by simulation: run a transient, detect the period, compute cycle values.

The period is read off the post-impact states (`state_plus`) of the recorded steps: a gait
has period k when the recorded states, grouped by step index modulo k, each lie within
`period_tol` (max norm over theta1, theta2, dtheta1, dtheta2). The smallest such k up to 16
is reported; otherwise the gait is aperiodic (chaotic, or not settled yet). Grouping over the
whole window, rather than comparing x_i with x_(i+k) only, keeps a slowly converging
1-period transient near a flip bifurcation (multiplier close to -1, so x_(i+2) ~ x_i) from
passing as a 2-period gait; and when a divisor of the first passing period nearly passes as
well, the states have not settled enough to tell the two apart, and the gait is reported as
aperiodic rather than guessed.

Cycle values (model/CONVENTIONS.md): over the k steps of one period, speed = total travel /
total time and SR = total absolute input work / (M g total travel).
"""
from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from typing import Mapping, Sequence

import numpy as np

from pvpdw_cosim.model.variables import load
from pvpdw_cosim.simulate import Simulator, check_params, default_state

DEFAULT_TRANSIENT = 300
DEFAULT_RECORD = 32
PERIOD_TOL = 1e-6
MAX_PERIOD = 16
AMBIGUOUS = 10.0   # a divisor period within this factor of the tolerance makes k ambiguous
SIM_TOL = 1e-10


def table_params() -> dict[str, float]:
    """The robot parameters of the table (Table I, phi = 0.01 rad)."""
    return {k: float(v) for k, v in load().defaults("parameter").items()}


def full_params(params: Mapping[str, float] | None = None) -> dict[str, float]:
    """The table's robot parameters overridden by `params` (checked)."""
    return table_params() | check_params(params)


def total_mass(p: Mapping[str, float]) -> float:
    return 2.0 * p["m"] + p["m_T"]


def detect_period(states: Sequence[Sequence[float]], tol: float = PERIOD_TOL,
                  max_period: int = MAX_PERIOD) -> tuple[int | None, float]:
    """(k, spread): the smallest period k <= max_period of the post-impact states, or None.

    Each residue class modulo k needs at least two members, so k <= len(states) // 2.
    When a proper divisor d of the first passing k has a spread below AMBIGUOUS * tol the
    states are not settled enough to tell d from k and the result is None (aperiodic).
    `spread` is the largest within-class spread for the k that passed, or the smallest
    spread over all candidates when none passed.
    """
    x = np.asarray(states, dtype=float)
    if x.ndim != 2 or len(x) < 2:
        return None, math.inf
    spreads: dict[int, float] = {}
    for k in range(1, min(max_period, len(x) // 2) + 1):
        spreads[k] = max(float(np.ptp(x[r::k], axis=0).max()) for r in range(k))
        if spreads[k] < tol:
            # ambiguous: a divisor period nearly passes too (a slow transient close to a
            # bifurcation, where e.g. a drifting 2-cycle can pass as 8 and not as 2)
            if any(spreads[d] < AMBIGUOUS * tol for d in spreads if d < k and k % d == 0):
                return None, spreads[k]
            return k, spreads[k]
    return None, min(spreads.values())


def cycle_values(steps: Sequence[Mapping], period: int | None, p: Mapping[str, float]) -> dict:
    """Cycle values over the last `period` steps (all of `steps` when aperiodic)."""
    cyc = list(steps[-period:]) if period else list(steps)
    if not cyc:
        return {"cycle_steps": 0, "cycle_T": None, "cycle_dX": None, "cycle_v": None,
                "cycle_dE": None, "cycle_abs_work": None, "cycle_SR": None}
    T = sum(s["T"] for s in cyc)
    dX = sum(s["dX"] for s in cyc)
    dE = sum(s["dE"] for s in cyc)
    work = sum(s["abs_work"] for s in cyc)
    return {"cycle_steps": len(cyc), "cycle_T": T, "cycle_dX": dX, "cycle_v": dX / T,
            "cycle_dE": dE, "cycle_abs_work": work,
            "cycle_SR": work / (total_mass(p) * p["g"] * dX)}


def step_record(s: Mapping) -> dict:
    """A per-step record as plain JSON-able values."""
    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in s.items()}


@dataclass
class Gait:
    """What a simulation settled on for one parameter set."""

    params: dict[str, float]
    period: int | None
    spread: float
    steps: list[dict]                   # the recorded steps (the last `record` of the run)
    fell: bool = False
    reason: str | None = None
    n_steps: int = 0                    # steps simulated at these parameters
    state: tuple[float, ...] = ()       # last post-impact state
    approach: list[dict] | None = None  # parameter sets of a continuation, when one was used
    notes: list[str] = field(default_factory=list)

    @property
    def cycle_steps(self) -> list[dict]:
        return self.steps[-self.period:] if self.period else list(self.steps)

    @property
    def cycle(self) -> dict:
        """Cycle values; all None after a fall (the steps before a fall are no gait)."""
        return cycle_values([] if self.fell else self.steps, self.period, self.params)

    def to_dict(self) -> dict:
        spread = self.spread if math.isfinite(self.spread) else None
        return {"params": self.params, "period": self.period, "spread": spread,
                "fell": self.fell, "reason": self.reason, "n_steps": self.n_steps,
                **self.cycle,
                "steps": [step_record(s) for s in self.cycle_steps],
                "recorded": [step_record(s) for s in self.steps],
                "state": list(self.state), "approach": self.approach, "notes": self.notes}


def settle(sim: Simulator, params: Mapping[str, float] | None, state: Sequence[float] | None,
           transient: int = DEFAULT_TRANSIENT, record: int = DEFAULT_RECORD,
           tol: float = SIM_TOL, period_tol: float = PERIOD_TOL) -> Gait:
    """One run of `transient + record` steps from `state`; the period of the last `record`."""
    if transient < 0 or record < 1:
        raise ValueError(f"need transient >= 0 and record >= 1, got {transient} and {record}")
    p = full_params(params)
    start = tuple(state) if state is not None else default_state()
    r = sim.run(n_steps=transient + record, state=start, params=p, tol=tol)
    rec = r.steps[-record:]
    if r.fell:
        period, spread = None, math.inf
    else:
        period, spread = detect_period([s["state_plus"] for s in rec], period_tol)
    last = tuple(r.steps[-1]["state_plus"]) if r.steps else start
    return Gait(params=p, period=period, spread=spread, steps=rec, fell=r.fell, reason=r.reason,
                n_steps=len(r.steps), state=last)


def _linear(a: Mapping[str, float], b: Mapping[str, float], n: int | None) -> list[dict]:
    """Substeps from `a` (excluded) to `b` (included, exactly), linear in every parameter.

    With n None the number of substeps follows the largest relative change (5 % a substep,
    between 5 and 200 substeps).
    """
    if n is None:
        rel = [abs(v - a[k]) / max(abs(a[k]), abs(v)) for k, v in b.items() if v != a[k]]
        n = min(max(math.ceil(max(rel, default=0.0) / 0.05), 5), 200)
    return [{k: a[k] + (v - a[k]) * j / n for k, v in b.items()} for j in range(1, n)] + [dict(b)]


def approach_paths(target: Mapping[str, float], n: int | None = None) -> list[list[dict]]:
    """Candidate continuation paths from Table I to `target`.

    First all changed parameters together; then, when several change, one parameter at a
    time in each order (all orders for up to three parameters), because moving them together
    can cross a region without a gait (e.g. l_T = 0.44 m only walks once R is large).
    """
    base = table_params()
    target = base | full_params(target)
    base = {k: base.get(k, v) for k, v in target.items()}
    changed = [k for k in target if target[k] != base[k]]
    paths = [_linear(base, target, n)]
    if len(changed) > 1:
        orders = (list(itertools.permutations(changed)) if len(changed) <= 3
                  else [tuple(changed), tuple(reversed(changed))])
        for order in orders:
            path, cur = [], dict(base)
            for k in order:
                nxt = cur | {k: target[k]}
                path += _linear(cur, nxt, n)
                cur = nxt
            paths.append(path)
    return paths


def continuation(sim: Simulator, target: Mapping[str, float], n: int | None = None,
                 transient: int = DEFAULT_TRANSIENT, record: int = DEFAULT_RECORD,
                 tol: float = SIM_TOL, period_tol: float = PERIOD_TOL) -> Gait:
    """Walk from Table I and its start state to `target`, carrying the post-impact state.

    Tries the paths of `approach_paths` in turn and returns the first that arrives; when all
    fall, the first path's fall. `Gait.approach` holds the path taken.
    """
    first = None
    for path in approach_paths(target, n):
        state: tuple[float, ...] = default_state()
        for p in path:
            g = settle(sim, p, state, transient, record, tol, period_tol)
            if g.fell:
                break
            state = g.state
        g.approach = path
        if not g.fell:
            return g
        first = first or g
    assert first is not None
    return first


def _changed(p: Mapping[str, float]) -> str:
    base = table_params()
    diff = [f"{k} = {v:g}" for k, v in p.items() if k in base and v != base[k]]
    return ", ".join(diff) or "Table I"


def find_gait(sim: Simulator, params: Mapping[str, float] | None = None,
              state: Sequence[float] | None = None, transient: int = DEFAULT_TRANSIENT,
              record: int = DEFAULT_RECORD, max_transient: int | None = None,
              approach: str = "auto", approach_steps: int | None = None,
              tol: float = SIM_TOL, period_tol: float = PERIOD_TOL) -> Gait:
    """The steady gait for `params`, by simulation.

    Starts from `state` (default: the table's start state, which walks for Table I). With
    approach = "auto" a fall from the table's start state is retried by a continuation from
    Table I (`continuation`); "always" goes by continuation directly, "never" reports the
    fall. When the recorded steps show no period yet, the run is extended in chunks of
    `transient` steps until they do or `max_transient` steps have been simulated.
    """
    if approach not in ("auto", "always", "never"):
        raise ValueError(f"approach must be auto, always or never, got {approach!r}")
    target = full_params(params)
    notes: list[str] = []
    g = None
    if approach != "always":
        g = settle(sim, target, state, transient, record, tol, period_tol)
    if approach == "always" or (g.fell and approach == "auto" and state is None
                                and target != table_params()):
        if g is not None:
            notes.append(f"from the table's start state the biped fell: {g.reason}")
        g = continuation(sim, target, approach_steps, transient, record, tol, period_tol)
        notes.append(f"approached {_changed(target)} by continuation from Table I in "
                     f"{len(g.approach)} parameter steps of {transient + record} walking "
                     f"steps each, carrying the post-impact state")
        if g.fell:
            notes.append(f"the continuation fell at {_changed(g.params)}")
            g.params = target
    total = g.n_steps
    chunk = max(transient, record)
    while (not g.fell and g.period is None and max_transient is not None
           and total - record < max_transient):
        more = settle(sim, g.params, g.state, chunk - record, record, tol, period_tol)
        more.approach = g.approach
        g, total = more, total + more.n_steps
    if total != g.n_steps:
        notes.append(f"the period needed {total - record} transient steps")
    g.n_steps = total
    g.notes = notes
    return g
