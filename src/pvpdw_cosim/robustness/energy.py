"""Where a gait's input energy goes, step by step: the paper's open question of why the
efficiency worsens faster after the first period doubling (issue 19).

Per step of a periodic gait (from its collocation solution, u2 = 0 under the PVPDW law):
    W_pos = (dE + |W|) / 2,  W_neg = (dE - |W|) / 2      (dE the net input work, |W| Eq. 26's
                                                          absolute work)
    E_loss                                              the heel strike's loss
    W_pos + W_neg - E_loss = E(after the strike) - E(after the previous strike)
and the time from the swing leg's retraction (the last change of thetaH' from + to - before
the strike, where u1 > 0 starts doing negative work) to the strike. Over a cycle the net
work is M g tan(phi) sum dX (Eq. 21), so the specific resistance splits exactly as
    SR = tan(phi) + 2 sum |W_neg| / (M g sum dX):
all of SR's excess over tan(phi) is the negative work of the retraction.
"""
from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from pvpdw_cosim import params as parameters
from pvpdw_cosim.periodic import model_functions as mf
from pvpdw_cosim.periodic.gait import PeriodicGait


def _retraction(t: np.ndarray, rate: np.ndarray) -> float | None:
    """Time of the last + -> - change of thetaH' (linear between collocation nodes), or None."""
    down = np.flatnonzero((rate[:-1] > 0) & (rate[1:] <= 0))
    if not len(down):
        return None
    i = down[-1]
    return float(t[i] + (t[i + 1] - t[i]) * rate[i] / (rate[i] - rate[i + 1]))


def step_budget(gait: PeriodicGait) -> list[dict]:
    """The energy budget of each step of `gait` (see the module's docstring)."""
    from pvpdw_cosim.systems.energy_track import energies
    lay, out = gait.step.layout, []
    for j, rec in enumerate(gait.steps):
        w = gait.step_w(j)
        t, X = lay.nodes(w)
        start = mf.section_embedding() @ lay.unpack(w)["y0"]
        E0, E1 = energies(start, gait.p)[0], energies(rec["state_plus"], gait.p)[0]
        w_pos, w_neg = (rec["dE"] + rec["abs_work"]) / 2, (rec["dE"] - rec["abs_work"]) / 2
        t_r = _retraction(t, X[2] - X[3])   # thetaH' = dtheta1 - dtheta2
        out.append({"step": j, "T": rec["T"], "alpha": rec["alpha"], "alpha_prev": rec["alpha_prev"],
                    "dX": rec["dX"], "v": rec["v"], "SR": rec["SR"], "W_pos": w_pos, "W_neg": w_neg,
                    "E_loss": rec["E_loss"], "E_change": E1 - E0,
                    "balance": w_pos + w_neg - rec["E_loss"] - (E1 - E0),
                    "retraction_before_strike": None if t_r is None else rec["T"] - t_r,
                    "retraction_fraction": None if t_r is None else (rec["T"] - t_r) / rec["T"]})
    return out


def gait_budget(gait: PeriodicGait) -> dict:
    """The steps' budgets and the cycle's: SR = tan(phi) + 2 sum|W_neg| / (M g sum dX)."""
    steps = step_budget(gait)
    p = parameters.as_dict(gait.p)
    Mg = parameters.total_mass(p) * float(p["g"])
    dX = sum(s["dX"] for s in steps)
    neg = sum(-s["W_neg"] for s in steps)
    return {"period": gait.k, "stable": bool(gait.stable), "valid": bool(gait.valid),
            "abs_multipliers": [abs(complex(m)) for m in gait.multipliers],
            "cycle_SR": gait.cycle_SR, "cycle_v": gait.cycle_v, "tan_phi": math.tan(float(p["phi"])),
            "SR_excess": 2 * neg / (Mg * dX), "cycle_W_neg": -neg, "cycle_E_loss": sum(s["E_loss"] for s in steps),
            "steps": steps}


def budget_along(name: str = "l_T", start: float = 0.0, stop: float = 0.345,
                 overrides: Mapping[str, float] | None = None, max_period: int = 4,
                 every: int = 1) -> dict:
    """The budget of every `every`-th point of each branch the continuation traces in
    [start, stop] (the 1-period branch, held past its doubling by the step-to-step
    controller with dphi = 0 on it, and the 2-, 4-period branches born at the doublings)."""
    from pvpdw_cosim.errors import InputError
    from pvpdw_cosim.periodic.continuation import analyse
    every = parameters.whole("every", every, least=1)
    over = {"R": 0.3} if overrides is None else dict(overrides)
    an = analyse(name, start, stop, over, max_period=max_period)
    if not an.branches:
        raise InputError(f"no branch traced in {name} = {start:g} .. {stop:g}")
    rows = []
    for br in an.branches:
        pts = br.points[::every] + ([br.points[-1]] if (len(br.points) - 1) % every else [])
        for pt in pts:
            rows.append({name: pt.param, "branch": br.index, **gait_budget(pt.gait)})
    return {"param": name, "from": start, "to": stop, "base": an.base, "max_period": max_period,
            "every": every, "bifurcations": [b.record(name) for b in an.bifurcations],
            "branches": [{"index": b.index, "period": b.period, "end": b.end, "n_points": len(b.points)}
                         for b in an.branches], "points": rows}
