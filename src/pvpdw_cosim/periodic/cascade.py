"""The period-doubling cascade of a continuation and its Feigenbaum ratios.

A cascade is the sequence of doublings 1 -> 2 -> 4 -> ... met along the branches of one
continuation, each the first PD of the k-period branch that the (k/2 -> k) doubling started.
With l_n the parameter of the n-th doubling, the Feigenbaum ratios are

    delta_n = (l_n - l_{n-1}) / (l_{n+1} - l_n),

which tend to Feigenbaum's delta = 4.6692... for a map with a quadratic extremum; the
accumulation point is estimated from the last three doublings as l_inf = l_{n+1} +
(l_{n+1} - l_n) / (delta_n - 1).
"""
from __future__ import annotations

from collections.abc import Sequence

FEIGENBAUM_DELTA = 4.669201609102990


def cascade(bifurcations: Sequence) -> dict:
    """The doubling sequence (period -> 2 period, parameter) of a continuation's special
    points (`continuation.Bifurcation`s or their records), its ratios and accumulation
    estimate. The chain starts at period 1 and stops at the first period without a doubling."""
    def get(b, key):
        return b[key] if isinstance(b, dict) else getattr(b, key)
    first: dict[int, float] = {}
    for b in bifurcations:
        if get(b, "type") == "PD" and get(b, "period") not in first:
            first[int(get(b, "period"))] = float(get(b, "param"))
    seq, k = [], 1
    while k in first:
        seq.append({"period": k, "to_period": 2 * k, "param": first[k]})
        k *= 2
    values = [s["param"] for s in seq]
    ratios = [(values[i] - values[i - 1]) / (values[i + 1] - values[i]) for i in range(1, len(values) - 1)]
    accumulation = None
    if ratios and ratios[-1] != 1.0:
        accumulation = values[-1] + (values[-1] - values[-2]) / (ratios[-1] - 1)
    return {"doublings": seq, "ratios": ratios, "accumulation": accumulation,
            "feigenbaum_delta": FEIGENBAUM_DELTA}
