"""Early settling: end a cell's transient as soon as its post-impact states repeat.

A sweep walks a fixed 300-step transient at every value; most gaits are settled long before.
Here the transient stops at the first check where, for some k <= 16, the post-impact states
x_i repeat with period k and are estimated to lie within `settle_tol` of the k-cycle; then
`record_cycles` more cycles are simulated (and up to k - 1 steps more, so the run ends in
the phase of the cycle where the fixed `max_transient + record` steps end: the state carried
to the next cell is then the cycle point a sweep carries, which matters where basins meet)
and classified (`steady.period.detect_period`). The run is the fixed transient's run cut
short, so a transient that has not settled after `max_transient` steps is the fixed
transient to the bit, classified the same way on the next `record` steps.

The estimate is that of a linearly converging iteration. With D_b the largest change
|x_i - x_(i-k)| over the b-th last block of k states (b = 0 the newest) and r the largest
ratio D_b / D_(b+1) over the last four blocks, the distance to the cycle is about
D_0 r / (1 - r). A difference test alone (D_0 small) would take a slowly converging
transient for a settled gait: near a flip (multiplier close to -1) x_(i+2) is close to x_i
long before the 1-cycle is reached, and the ratio r ~ |multiplier|^k close to 1 is what tells.
A gait moving away from an unstable cycle has r > 1 and never passes. When D_0 is below
`settle_tol / 10` the states repeat to the FMU's own precision (at tol 1e-10 the step map is
reproduced to about 1e-12) and r is noise, so D_0 alone decides.

When a check fails, the next one is scheduled where the estimate predicts the tolerance will
be met (at least 1, at most 16 steps on), so checks cost little and overshoot little.
"""
from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from pvpdw_cosim.steady.period import MAX_PERIOD

BLOCKS = 4        # blocks of k states whose changes are compared (3 ratios)
NOISE = 0.1       # D_0 below NOISE * settle_tol: settled whatever the ratios say
MAX_GAP = 16      # at most this many steps between two checks
TAIL = (BLOCKS + 1) * MAX_PERIOD   # states a check looks at

# index arrays of the check, relative to the end of the tail: for each k and block b, the
# newest state i of each of the block's k positions (padded by repeating the block's last)
_K = np.arange(1, MAX_PERIOD + 1)
_IDX = np.empty((MAX_PERIOD, BLOCKS, MAX_PERIOD), dtype=int)
for _k in _K:
    for _b in range(BLOCKS):
        pos = TAIL - 1 - _b * _k - np.minimum(np.arange(MAX_PERIOD), _k - 1)
        _IDX[_k - 1, _b] = pos


def check(states: Sequence[Sequence[float]], settle_tol: float) -> tuple[int | None, int]:
    """(k, gap): the smallest settled period k of the post-impact states (None if none) and,
    when none, the number of steps until the next check is worth making."""
    n = len(states)
    kmax = min(MAX_PERIOD, n // (BLOCKS + 1))   # k needs (BLOCKS + 1) k states
    if kmax < 1:
        return None, max(BLOCKS + 1 - n, 1)
    x = np.array(states[-TAIL:], dtype=float)
    idx = _IDX[:kmax] - (TAIL - len(x))
    D = np.abs(x[idx] - x[idx - _K[:kmax, None, None]]).max(axis=(2, 3))   # (k, block)
    d0 = D[:, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.max(D[:, :-1] / D[:, 1:], axis=1)
        est = d0 * r / (1.0 - r)
        settled = (d0 < NOISE * settle_tol) | ((r < 1.0) & (d0 < settle_tol) & (est < settle_tol))
    hit = np.flatnonzero(settled)
    if hit.size:
        return int(hit[0]) + 1, 0
    # steps until the best contracting k is predicted to pass (the estimate shrinks by r per k steps)
    target = np.maximum(est, d0)
    with np.errstate(divide="ignore", invalid="ignore"):
        good = (r > 0.0) & (r < 1.0) & (target > 0.0) & np.isfinite(target)
        steps = _K[:kmax][good] * np.log(settle_tol / target[good]) / np.log(r[good])
    gap = int(math.ceil(steps.min())) if steps.size else 8
    return None, min(max(gap, 1), MAX_GAP)


class Settler:
    """A `Simulator.run` stop rule: end the transient when `check` passes, then stop after
    `record_cycles` cycles; or, unsettled at `max_transient` steps, after `record` more."""

    def __init__(self, settle_tol: float, max_transient: int, record: int, record_cycles: int) -> None:
        self.settle_tol, self.max_transient = settle_tol, max_transient
        self.record, self.record_cycles = record, record_cycles
        self.k: int | None = None          # the settled period
        self.settled_at: int | None = None  # steps of the transient
        self.stop_at = max_transient + record
        self.next_check = BLOCKS + 1   # the first k = 1 check needs BLOCKS + 1 states
        self.checks = 0

    def __call__(self, steps: Sequence[dict]) -> bool:
        n = len(steps)
        if self.settled_at is None and n < self.max_transient and n >= self.next_check:
            self.checks += 1
            k, gap = check([s["state_plus"] for s in steps[-TAIL:]], self.settle_tol)
            if k is not None:
                self.k, self.settled_at = k, n
                # end in the phase of the cycle where the fixed transient ends, so the state
                # carried to the next cell is the cycle point a sweep would carry
                self.stop_at = n + self.record_cycles * k
                self.stop_at += (self.max_transient + self.record - self.stop_at) % k
            else:
                self.next_check = n + gap
        return n >= self.stop_at

    @property
    def transient(self) -> int:
        """Steps before the recorded ones."""
        return self.settled_at if self.settled_at is not None else self.max_transient
