"""Files of a continuation run: points and special points as CSV, everything as JSON."""
from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from pvpdw_cosim.records import replacing

from .continuation import Analysis

POINT_COLUMNS = ("branch", "period", "param", "step", "alpha", "T", "dX", "dE", "SR",
                 "cycle_v", "cycle_SR", "max_abs_multiplier", "stable", "valid")


def point_rows(analysis: Analysis) -> list[dict]:
    """One row per step of every branch point (a k-period point gives k rows)."""
    rows = []
    for br in analysis.branches:
        for pt in br.points:
            g = pt.gait
            for j, s in enumerate(g.steps):
                rows.append({"branch": br.index, "period": g.k, "param": pt.param, "step": j,
                             "alpha": s["alpha"], "T": s["T"], "dX": s["dX"], "dE": s["dE"],
                             "SR": s["SR"], "cycle_v": g.cycle_v, "cycle_SR": g.cycle_SR,
                             "max_abs_multiplier": float(np.max(np.abs(g.multipliers))),
                             "stable": int(g.stable), "valid": int(g.valid)})
    return rows


def write(analysis: Analysis, out_dir: Path) -> dict[str, Path]:
    """Write points.csv, bifurcations.csv and continuation.json to out_dir (the diagram is
    pvpdw_cosim.plots.bifurcation's)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"points": out / "points.csv", "bifurcations": out / "bifurcations.csv",
             "json": out / "continuation.json"}
    data = analysis.to_dict()
    with replacing(paths["points"]) as tmp, open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, POINT_COLUMNS)
        w.writeheader()
        w.writerows(point_rows(analysis))
    with replacing(paths["bifurcations"]) as tmp, open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, ("type", "param", "period", "branch", "detail", "alpha", "multipliers"))
        w.writeheader()
        for rec in data["bifurcations"]:
            w.writerow({**{k: rec[k] for k in ("type", "param", "period", "branch", "detail")},
                        "alpha": " ".join(f"{a:.10g}" for a in rec["alpha"]),
                        "multipliers": " ".join(f"{m[0]:.6g}{m[1]:+.6g}j" for m in rec["multipliers"])})
    with replacing(paths["json"]) as tmp:
        tmp.write_text(json.dumps(data, indent=1))
    return paths
