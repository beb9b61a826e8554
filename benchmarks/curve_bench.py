"""Time the period-1 doubling curve: `python benchmarks/curve_bench.py [--points N] [--no-codegen]`.

Prints the dict of pvpdw_cosim.periodic.curves.bench_pd_curve as JSON (seconds of the 50
points of the (l_T, R) curve from l_T = 0.19, R = 0.3, Newton iterations, and apart the
start's 1-parameter location and the one-off build). Target: 50 points in <= 10 s with
codegen. The lead wires the function into benchmarks/run.py.
"""
import argparse
import json

from pvpdw_cosim.periodic.curves import bench_pd_curve

if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=50)
    ap.add_argument("--no-codegen", action="store_true")
    a = ap.parse_args()
    print(json.dumps(bench_pd_curve(a.points, codegen=not a.no_codegen), indent=1))
