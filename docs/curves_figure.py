"""docs/figures/curves_atlas.png: a coarse (l_T, R) atlas by simulation with the curves on it.

    python docs/curves_figure.py CURVE.json ... [--out docs/figures/curves_atlas.png]
                                 [--sweeps DIR] [--jobs N]

The atlas here is a stand-in made of `pvpdw sweep` rows (one l_T sweep per R, 300
transient + 32 recorded steps per value, each row until the biped falls): each cell is
coloured by the period the simulation settles on, or as a fall. The curves are drawn with
pvpdw_cosim.plots.curves.draw_curves, the function `pvpdw atlas-plot --curves` calls.
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from matplotlib.colors import BoundaryNorm, ListedColormap

from pvpdw_cosim.plots import save, subplots
from pvpdw_cosim.plots.curves import draw_curves
from pvpdw_cosim.steady.sweep import SweepSpec, run_sweeps

R_VALUES = np.round(np.arange(0.1, 0.601, 0.05), 3)
LT_START, LT_STOP, LT_STEP = -0.3, 1.2, 0.02
# cell classes: period 1, 2, 4, 8, 16, aperiodic, fell, not reached (after the fall)
CLASSES = ("1", "2", "4", "8+", "aperiodic", "fell", "")
COLORS = ("#c6e2c1", "#f9d9a8", "#f4b183", "#e58b6d", "#c9a0dc", "#9e9e9e", "#ffffff")


def _class(rec: dict) -> int:
    if rec["fell"]:
        return 5
    k = rec["period"]
    return {1: 0, 2: 1, 4: 2}.get(k, 3 if k else 4)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("curves", nargs="*", type=Path)
    ap.add_argument("--out", type=Path, default=Path(__file__).parent / "figures" / "curves_atlas.png")
    ap.add_argument("--sweeps", type=Path, default=Path("out/curves_atlas_sweeps"))
    ap.add_argument("--jobs", type=int, default=1)
    a = ap.parse_args()
    specs = [SweepSpec(param="l_T", start=LT_START, stop=LT_STOP, step=LT_STEP, fixed={"R": float(R)})
             for R in R_VALUES]
    rows = run_sweeps(specs, a.sweeps, resume=True, jobs=a.jobs, progress=False)
    lts = np.array(specs[0].values())
    grid = np.full((len(R_VALUES), len(lts)), 6)
    for i, recs in enumerate(rows):
        for j, rec in enumerate(recs):
            grid[i, j] = _class(rec)
    fig, ax = subplots(figsize=(11, 5.2))
    edges_x = np.append(lts - LT_STEP / 2, lts[-1] + LT_STEP / 2)
    dR = R_VALUES[1] - R_VALUES[0]
    edges_y = np.append(R_VALUES - dR / 2, R_VALUES[-1] + dR / 2)
    cmap = ListedColormap(COLORS)
    ax.pcolormesh(edges_x, edges_y, grid, cmap=cmap, norm=BoundaryNorm(np.arange(-0.5, 7), 7),
                  shading="flat")
    for c, name in zip(COLORS[:6], CLASSES[:6], strict=True):
        ax.fill_between([], [], color=c, label=f"period {name}" if name[0].isdigit() else name)
    # the simulation's fall boundary: the left edge of each row's first fall
    falls = [next((lts[j] for j, r in enumerate(recs) if r["fell"]), np.nan) for recs in rows]
    xs = np.repeat(np.array(falls) - LT_STEP / 2, 2)
    ys = np.ravel(np.column_stack([edges_y[:-1], edges_y[1:]]))
    ax.plot(xs, ys, color="black", lw=1.2, label="simulation falls from here on")
    draw_curves(ax, a.curves, "l_T", "R")
    ax.set_xlim(-0.1, 1.15)
    ax.set_ylim(0.0, 0.66)
    ax.set_xlabel("l_T [m]")
    ax.set_ylabel("R [m]")
    ax.set_title("Steady gaits by simulation (cells, each row until the first fall) and the "
                 "bifurcation curves of the periodic gaits", fontsize=9)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0)
    fig.tight_layout()
    print(save(fig, a.out, dpi=120))


if __name__ == "__main__":   # the guard matters: parallel sweeps start worker processes (spawn)
    main()
