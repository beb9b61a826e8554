"""The figure of the energy budget along a parameter (pvpdw_cosim.robustness.energy)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from pvpdw_cosim.plots import save, subplots

STYLE = {1: ("C0", "1-period (held past its doubling)"), 2: ("C1", "2-period"), 4: ("C2", "4-period"),
         8: ("C3", "8-period")}


def _series(points: list[dict], period: int, key: str) -> tuple[np.ndarray, np.ndarray]:
    """(param, values) of the per-step `key` of the gaits of `period`, steps ranked by
    |W_neg| (the strong-retraction step first), one column per rank."""
    rows = sorted((p for p in points if p["period"] == period), key=lambda p: p["x"])
    x = np.array([p["x"] for p in rows])
    vals = []
    for p in rows:
        steps = sorted(p["steps"], key=lambda s: s["W_neg"])
        vals.append([np.nan if s[key] is None else s[key] for s in steps])
    return x, np.array(vals, float).reshape(len(rows), period)


def budget_figure(result: dict, path: str | Path) -> Path:
    """Cycle SR and its excess over tan(phi); each step's negative work, impact loss and
    the time from the swing leg's retraction to the strike, against the parameter."""
    name = result["param"]
    points = [dict(p, x=p[name]) for p in result["points"]]
    periods = sorted({p["period"] for p in points})
    fig, axes = subplots(2, 2, figsize=(11, 7.5), sharex=True)
    (a_sr, a_neg), (a_loss, a_ret) = axes
    for k in periods:
        color, label = STYLE.get(k, ("C7", f"{k}-period"))
        rows = sorted((p for p in points if p["period"] == k), key=lambda p: p["x"])
        x = [p["x"] for p in rows]
        a_sr.plot(x, [p["cycle_SR"] for p in rows], "o-", color=color, ms=3, label=label)
        a_sr.plot(x, [p["tan_phi"] + p["SR_excess"] for p in rows], "k+", ms=4)
        for key, ax in (("W_neg", a_neg), ("E_loss", a_loss), ("retraction_before_strike", a_ret)):
            xs, v = _series(points, k, key)
            for r in range(k):
                ax.plot(xs, -v[:, r] if key == "W_neg" else v[:, r], "o-" if r == 0 else "s--",
                        color=color, ms=3, alpha=1.0 - 0.5 * r / max(k, 1),
                        label=f"{label}, step {r + 1} of {k} by retraction" if key == "W_neg" else None)
    if points:
        a_sr.axhline(points[0]["tan_phi"], color="0.5", ls=":", label="tan(phi)")
    for b in result.get("bifurcations", []):
        for ax in axes.ravel():
            ax.axvline(b["param"], color="0.75", lw=0.8, ls="--")
    a_sr.set_ylabel("cycle SR (+: tan phi + 2 sum|W-| / (M g sum dX))")
    a_neg.set_ylabel("negative input work of a step, |W-| [J]")
    a_loss.set_ylabel("heel-strike loss of a step [J]")
    a_ret.set_ylabel("retraction before the strike [s]")
    for ax in axes[1]:
        ax.set_xlabel(f"{name} [m]")
    for ax in axes.ravel():
        ax.grid(True, alpha=0.3)
    a_sr.legend(fontsize=7)
    a_neg.legend(fontsize=6)
    fig.suptitle("Where the input energy goes: each step's budget along the branches "
                 "(dashed: period doublings)", fontsize=11)
    fig.tight_layout()
    return save(fig, path)
