"""The bifurcation diagram: alpha, cycle speed and cycle SR along every traced branch."""
from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from pvpdw_cosim.errors import DataError
from pvpdw_cosim.periodic.continuation import Analysis
from pvpdw_cosim.plots import save, subplots

MARKERS = {"PD": ("o", "red"), "fold": ("s", "black"), "NS": ("D", "magenta"),
           "invalid": ("x", "black")}


def read_sweep(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(param, alpha) of every recorded step of a simulation sweep: the harness's sweep files
    (`pvpdw sweep`: NAME.jsonl or NAME.meta.json) or a CSV with columns param, alpha."""
    path = Path(path)
    if path.name.endswith((".jsonl", ".meta.json")):
        from pvpdw_cosim.records import read_records
        data = path.with_name(path.name.removesuffix(".meta.json") + ".jsonl") \
            if path.name.endswith(".meta.json") else path
        pairs = [(r["value"], a) for r in read_records(data) if not r["fell"]
                 for a in r["steps"].get("alpha", [])]
        if not pairs:
            raise DataError(f"{path}: the sweep has no recorded steps")
        x, y = zip(*pairs)
        return np.array(x, dtype=float), np.array(y, dtype=float)
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows or not {"param", "alpha"} <= set(rows[0]):
        raise DataError(f"{path}: expected a CSV with columns param, alpha")
    return (np.array([float(r["param"]) for r in rows]), np.array([float(r["alpha"]) for r in rows]))


def _draw(ax, x: np.ndarray, y: np.ndarray, stable: np.ndarray, color: str, label: str | None) -> None:
    """A curve in runs: solid where both ends of a segment are stable, dashed otherwise."""
    seg_stable = stable[:-1] & stable[1:]
    start = 0
    for i in range(1, len(seg_stable) + 1):
        if i == len(seg_stable) or seg_stable[i] != seg_stable[start]:
            ax.plot(x[start:i + 1], y[start:i + 1], color=color, lw=1.4,
                    ls="-" if seg_stable[start] else "--", label=label)
            label = None
            start = i


def bifurcation_diagram(analysis: Analysis, path: Path, sweep: Path | None = None) -> Path:
    """Write the diagram (PNG) to path: stable branches solid, unstable dashed, points marked."""
    fig, axes = subplots(3, 1, figsize=(7, 9), sharex=True)
    colors = {}
    for br in analysis.branches:
        if len(br.points) < 2:
            continue
        color = colors.setdefault(br.period, f"C{len(colors)}")
        x = np.array([pt.param for pt in br.points])
        # |mu| = 1 at the located points themselves: they belong to both sides
        stable = np.array([np.max(np.abs(pt.gait.multipliers)) < 1 + 1e-6 for pt in br.points])
        alphas = np.array([[s["alpha"] for s in pt.gait.steps] for pt in br.points])
        label = f"{br.period}-period" if br.period not in [b.period for b in analysis.branches[:br.index]] else None
        for j in range(br.period):
            _draw(axes[0], x, alphas[:, j], stable, color, label if j == 0 else None)
        _draw(axes[1], x, np.array([pt.gait.cycle_v for pt in br.points]), stable, color, None)
        _draw(axes[2], x, np.array([pt.gait.cycle_SR for pt in br.points]), stable, color, None)
    seen = set()
    for bif in analysis.bifurcations:
        marker, color = MARKERS.get(bif.type, ("+", "gray"))
        g = bif.point.gait
        label = bif.type if bif.type not in seen else None
        seen.add(bif.type)
        axes[0].plot([bif.param] * g.k, g.alphas, marker, color=color, mfc="none", ms=7, label=label)
        axes[1].plot(bif.param, g.cycle_v, marker, color=color, mfc="none", ms=7)
        axes[2].plot(bif.param, g.cycle_SR, marker, color=color, mfc="none", ms=7)
    if sweep is not None:
        sx, sy = read_sweep(Path(sweep))
        axes[0].plot(sx, sy, ".", color="0.5", ms=2, label="simulation")
    axes[0].set_ylabel("alpha [rad]")
    axes[1].set_ylabel("cycle speed v [m/s]")
    axes[2].set_ylabel("cycle specific resistance")
    from pvpdw_cosim.model.variables import load
    unit = load()[analysis.name].unit
    axes[2].set_xlabel(f"{analysis.name} [{unit}]" if unit else analysis.name)
    fixed = ", ".join(f"{k}={v:g}" for k, v in analysis.base.items())
    axes[0].set_title(f"Periodic gaits in {analysis.name}" + (f" ({fixed})" if fixed else "")
                      + "; solid stable, dashed unstable", fontsize=10)
    axes[0].legend(fontsize=8, loc="best")
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.tight_layout()
    return save(fig, path, dpi=130)
