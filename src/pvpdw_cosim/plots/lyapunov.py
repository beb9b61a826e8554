"""The largest Lyapunov exponent along a parameter, with the doublings of a continuation."""
from __future__ import annotations

from pathlib import Path

from pvpdw_cosim.plots import save, subplots


def exponent_plot(sweep: dict, path: str | Path, doublings: list[dict] | None = None) -> Path:
    """lambda (per step) against the swept parameter; `doublings` (periodic.cascade's) are
    drawn as dotted lines labelled k -> 2k."""
    fig, ax = subplots(figsize=(7, 3.6))
    xs = [p["value"] for p in sweep["points"]]
    ys = [p["exponent"] for p in sweep["points"]]
    ax.plot(xs, ys, ".-", color="C0", lw=0.8, ms=3)
    ax.axhline(0.0, color="k", lw=0.6)
    for d in doublings or []:
        if xs and min(xs) <= d["param"] <= max(xs):
            ax.axvline(d["param"], color="C3", ls=":", lw=0.8)
            ax.annotate(f"{d['period']}\u2192{d['to_period']}", (d["param"], ax.get_ylim()[1]),
                        rotation=90, va="top", ha="right", fontsize=7, color="C3")
    if sweep.get("fell_at"):
        ax.axvline(sweep["fell_at"]["value"], color="k", ls="--", lw=0.8)
    ax.set_xlabel(f"{sweep['param']} [m]" if sweep["param"] in ("l_T", "R", "a", "b") else sweep["param"])
    ax.set_ylabel("largest Lyapunov exponent [1/step]")
    ax.set_title(f"step map, {sweep['method']}; {sweep['steps']} steps per value", fontsize=9)
    fig.tight_layout()
    return save(fig, path)
