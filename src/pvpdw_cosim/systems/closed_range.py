"""The step-to-step controller's closed loop continued in l_T, with the multipliers of the
closed-loop step map as the co-simulation realises it (issue 19).

In the model the controller is designed on (stepcontrol.py), dphi[k] = -K ds[k] acts over
the whole step k + 1 and A - B K is nilpotent: its multipliers are 0 at every l_T. In the
co-simulation the controller sees heel strike k at the next communication point, so the
first part of the step still runs with dphi[k-1]. The closed-loop step map then acts on
z[k] = (ds[k], dphi[k-1]):

    ds[k+1] = A' ds[k] + a dphi[k-1],   dphi[k] = -K ds[k].

A' and a are fitted (least squares) from central differences of master runs started +-eps
off the gait in each section coordinate, over their first `fit_steps` heel strikes; the
multipliers are the eigenvalues of [[A', a], [-K, 0]]. Where the largest leaves the unit
circle names the loop's bifurcation: real and negative a flip, real and positive a fold,
complex a Neimark-Sacker.
"""
from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from pvpdw_cosim.systems.study import SECTION_IDX, hold

EPS = 1e-6          # rad, rad/s: start offset of the fitting runs
FIT_STEPS = 8       # heel strikes of each fitting run used


def crossing_type(mu: complex, tol: float = 1e-3) -> str:
    """The bifurcation a multiplier on the unit circle stands for."""
    if abs(mu.imag) > tol * max(1.0, abs(mu)):
        return "Neimark-Sacker"
    return "flip" if mu.real < 0 else "fold"


def fitted_map(master, s_star: Sequence[float], K: Sequence[float], h: float,
               eps: float = EPS, fit_steps: int = FIT_STEPS) -> np.ndarray:
    """[[A', a], [-K, 0]] of the sampled closed loop (module docstring), from 6 runs."""
    from pvpdw_cosim.params import STATES
    biped = master.system.component("biped")
    base = [float(biped.parameters[n]) for n in STATES]
    Z0, Z1 = [], []
    for i in range(3):
        runs = []
        for sign in (1.0, -1.0):
            x = list(base)
            j = SECTION_IDX[i]
            x[j] += sign * eps
            if j == 0:                      # on the section theta2 = -theta1
                x[1] = -x[0]
            biped.parameters.update(zip(STATES, x, strict=False))
            r = master.run(h, steps=fit_steps + 1)
            runs.append(np.array([[*np.asarray(s["state_plus"])[SECTION_IDX], s.get("dphi", 0.0)]
                                  for s in r.steps]))
        biped.parameters.update(zip(STATES, base, strict=False))
        n = min(len(runs[0]), len(runs[1]))
        d = (runs[0][:n] - runs[1][:n]) / 2          # (ds_k, dphi_{k-1}), k = 1..n
        Z0.extend(d[:-1])
        Z1.extend(d[1:, :3])
    Z0, Z1 = np.array(Z0), np.array(Z1)
    if len(Z0) < 4:
        raise ValueError("too few heel strikes to fit the closed-loop map")
    coef, *_ = np.linalg.lstsq(Z0, Z1, rcond=None)   # Z1 = Z0 coef
    F = np.zeros((4, 4))
    F[:3, :] = coef.T
    F[3, :3] = -np.asarray(K, float)
    return F


def closed_loop_range(values: Sequence[float], R: float = 0.3, h: float = 0.01, perturb: float = 1e-3,
                      n_steps: int = 200, tol: float = 1e-6, fit_steps: int = FIT_STEPS) -> list[dict]:
    """Per l_T: the 1-period gait (open-loop multipliers, validity margins), the deadbeat gain,
    the sampled closed loop's multipliers, and whether the loop holds the gait (within `tol`
    over steps n_steps/2..n_steps from `perturb` off, as docs/systems.md's l_T range)."""
    from pvpdw_cosim import params as parameters
    from pvpdw_cosim.systems.catalog import make_system
    from pvpdw_cosim.systems.master import Master
    for lT in values:   # every value checked before any work
        parameters.check({"R": R, "l_T": lT})
    rows = []
    for lT in values:
        over = {"R": R, "l_T": float(lT)}
        row: dict = {"l_T": float(lT), "R": R, "h": h}
        try:
            system, info = make_system("stabilized", over, step_size=h)
        except Exception as e:   # no 1-period gait or no gain here
            rows.append(row | {"held": False, "reason": f"{type(e).__name__}: {str(e).splitlines()[0]}"})
            continue
        ctrl = info["controller"]
        with Master(system) as m:
            F = fitted_map(m, ctrl["s_star"], ctrl["K"], h, fit_steps=fit_steps)
        mu = np.linalg.eigvals(F)
        top = mu[np.argmax(np.abs(mu))]
        r = hold(over, perturb, n_steps, h, system=system, info=info, window=(n_steps // 2, n_steps))
        row |= {"alpha_ratio": tail_ratio(r["alpha_closed"], r["alpha_star"]),
                "held": bool(not r["fell_closed"] and r["max_deviation_closed_window"] < tol),
                "max_deviation": r["max_deviation_closed_window"], "fell": r["fell_closed"],
                "max_abs_dphi": r["max_abs_dphi"],
                "open_loop_multipliers": ctrl["open_loop_multipliers"],
                "max_abs_open_loop_multiplier": max(math.hypot(*z) for z in ctrl["open_loop_multipliers"]),
                "design_closed_loop_multipliers": ctrl["closed_loop_multipliers"],
                "closed_loop_multipliers": [[float(z.real), float(z.imag)] for z in mu],
                "max_abs_closed_loop_multiplier": float(abs(top)),
                "leading": crossing_type(complex(top)), "delay_coefficient": F[:3, 3].tolist(),
                "K": ctrl["K"], "SR_held": info["cycle_SR"]}
        rows.append(row)
    return rows


def tail_ratio(alpha: Sequence[float], alpha_star: float, floor: float = 1e-9) -> float | None:
    """Median of (alpha[k+1] - alpha*) / (alpha[k] - alpha*) over the second half of a run
    (steps whose deviation is above `floor`): the leading closed-loop multiplier, measured
    without a model, when it is real (negative: the deviation alternates, a flip)."""
    d = np.asarray(alpha, float) - alpha_star
    d = d[len(d) // 2:]
    ok = np.abs(d[:-1]) > floor
    return float(np.median(d[1:][ok] / d[:-1][ok])) if ok.sum() >= 3 else None


def range_end(rows: Sequence[dict]) -> dict | None:
    """Where the sampled loop's largest multiplier crosses 1 between two rows (linear in l_T)
    and its type; None if it does not in the rows."""
    good = [r for r in rows if "max_abs_closed_loop_multiplier" in r]
    for a, b in zip(good, good[1:], strict=False):
        ma, mb = a["max_abs_closed_loop_multiplier"], b["max_abs_closed_loop_multiplier"]
        if ma < 1 <= mb:
            x = a["l_T"] + (1 - ma) / (mb - ma) * (b["l_T"] - a["l_T"])
            return {"l_T": x, "between": [a["l_T"], b["l_T"]], "type": b["leading"]}
    return None
