"""The cost of a cell in a 3-D atlas against the 2-D map (issue 20).

    python benchmarks/atlas3d.py                     # 100 x 100 and 100 x 100 x 4, 2 workers
    python benchmarks/atlas3d.py --n 20 --layers 2   # smaller
    python benchmarks/atlas3d.py --json atlas3d.json

Runs the 2-D map (l_T -0.3 .. 0.5, R 0.15 .. 0.45, n x n, at the table's phi) and the 3-D map
with a third axis phi 0.006 .. 0.014 (`layers` values) on a LocalCluster of `workers`
workers, in the order 2-D, 3-D, 2-D (so a change of the machine's load shows as a difference
of the two 2-D runs), each end to end as `pvpdw atlas` runs it. Prints, per run, the wall and
map times, the cells, steps and wall seconds per cell and worker, and the 3-D map's cost per
cell over the mean of the two 2-D runs.
"""
from __future__ import annotations

import argparse
import json
import statistics
import tempfile
from pathlib import Path

from pvpdw_cosim.atlas.bench import _timed
from pvpdw_cosim.atlas.grid import Settings
from pvpdw_cosim.records import replacing

PHI = "phi=0.006:0.014"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=100, help="values of l_T and of R (default 100)")
    ap.add_argument("--layers", type=int, default=4, help="values of phi in the 3-D map (default 4)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--json", type=Path, help="also write the results here")
    a = ap.parse_args()
    plane = [f"l_T=-0.3:0.5:{a.n}", f"R=0.15:0.45:{a.n}"]
    runs = {}
    with tempfile.TemporaryDirectory(prefix="pvpdw-atlas3d-") as tmp:
        for name, grids in (("2d", plane), ("3d", [*plane, f"{PHI}:{a.layers}"]), ("2d_again", plane)):
            r = _timed(grids, Settings(tol=1e-10), Path(tmp) / name, workers=a.workers)
            r["grid"] = grids
            r["s_per_cell_and_worker"] = r["total_s"] * r["workers"] / r["cells"]
            r["map_s_per_cell_and_worker"] = r["map_s"] * r["workers"] / r["cells"]
            runs[name] = r
            print(f"{name}: {' '.join(grids)}: {r['total_s']} s end to end, map {r['map_s']} s, "
                  f"{r['cells']} cells, {r['steps_per_cell']} steps/cell, "
                  f"{1e3 * r['s_per_cell_and_worker']:.2f} ms per cell and worker; "
                  f"load {r['load_before']} -> {r['load_after']}", flush=True)
    two = statistics.mean(runs[k]["map_s_per_cell_and_worker"] for k in ("2d", "2d_again"))
    runs["cost_per_cell_3d_over_2d"] = runs["3d"]["map_s_per_cell_and_worker"] / two
    runs["steps_per_cell_3d_over_2d"] = runs["3d"]["steps_per_cell"] / runs["2d"]["steps_per_cell"]
    print(f"3-D over 2-D, per cell: map time {runs['cost_per_cell_3d_over_2d']:.3f}, "
          f"steps {runs['steps_per_cell_3d_over_2d']:.3f}")
    if a.json:
        with replacing(a.json) as t:
            t.write_text(json.dumps(runs, indent=1) + "\n")


if __name__ == "__main__":
    main()
