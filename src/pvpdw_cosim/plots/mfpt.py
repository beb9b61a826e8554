"""MFPT against the terrain's sigma (`pvpdw mfpt-plot`): for each controller, the Monte Carlo
means with their 95 % intervals and the Markov chain's values, on a log scale."""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

from pvpdw_cosim.errors import DataError
from pvpdw_cosim.plots import save, subplots

COLOURS = {"none": "#1f77b4", "stepcontrol": "#d62728", "energy": "#2ca02c"}
LABELS = {"none": "open loop (stable gait)", "stepcontrol": "step-to-step control (1-period gait)",
          "energy": "energy tracking (controller FMU)"}


def _results(studies: Sequence[Mapping]) -> list[Mapping]:
    out = []
    for s in studies:
        res = s.get("results") if isinstance(s, Mapping) else None
        if not isinstance(res, list) or not all(isinstance(r, Mapping) and "method" in r for r in res):
            raise DataError("not a `pvpdw mfpt --out` result: it has no list of results")
        out += res
    if not out:
        raise DataError("the MFPT results are empty")
    return out


def plot_mfpt(studies: Sequence[Mapping], out: str | Path) -> Path:
    """Draw MFPT (steps) against sigma (mm) from `pvpdw mfpt` results; censored Monte Carlo
    means (lower bounds) are drawn as open triangles."""
    fig, ax = subplots(figsize=(6.4, 4.4))
    results = _results(studies)
    for ctrl in dict.fromkeys(r.get("controller", "none") for r in results):
        c = COLOURS.get(ctrl, "k")
        mc = sorted((r for r in results if r["method"] == "montecarlo" and r.get("controller") == ctrl),
                    key=lambda r: r["sigma"])
        mk = sorted((r for r in results if r["method"] == "markov" and r.get("controller") == ctrl
                     and r.get("mfpt") is not None), key=lambda r: r["sigma"])
        full = [r for r in mc if not r.get("censored")]
        if full:
            ax.errorbar([1e3 * r["sigma"] for r in full], [r["mfpt"] for r in full],
                        yerr=[[r["mfpt"] - r["ci95"][0] for r in full], [r["ci95"][1] - r["mfpt"] for r in full]],
                        fmt="o", color=c, capsize=3, label=f"{LABELS.get(ctrl, ctrl)}: Monte Carlo, 95 %")
        cens = [r for r in mc if r.get("censored")]
        if cens:
            ax.plot([1e3 * r["sigma"] for r in cens], [r["mfpt"] for r in cens], "^", mfc="none", color=c,
                    label=f"{LABELS.get(ctrl, ctrl)}: Monte Carlo with censored runs (lower bound)")
        if mk:
            ax.plot([1e3 * r["sigma"] for r in mk], [r["mfpt"] for r in mk], "s--", mfc="none", color=c,
                    label=f"{LABELS.get(ctrl, ctrl)}: Markov chain")
    ax.set_yscale("log")
    ax.set_xlabel("terrain sigma (mm)")
    ax.set_ylabel("mean first-passage time (steps)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="lower left")
    return save(fig, out)
