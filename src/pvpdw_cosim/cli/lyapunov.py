"""`pvpdw lyapunov`: the largest Lyapunov exponent of the step map along the attractor."""
from __future__ import annotations

import argparse
import json
from pathlib import Path

from pvpdw_cosim.cli import exit_status
from pvpdw_cosim.cli.args import add_param, apply_preset, count, output_dir, parameters, positive_int, state


def add_parsers(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("lyapunov", help="largest Lyapunov exponent of the step map on the attractor",
                       description="Walk --discard steps from the start state onto the attractor, "
                       "then carry a tangent vector of the step map along it (Benettin's method) "
                       "and print the largest Lyapunov exponent per step: negative on a stable "
                       "gait, (1/k) log|largest multiplier| on a k-period gait, positive in chaos. "
                       "The step map's Jacobian-vector products come from the FMU (central "
                       "differences) or from the step's collocation (implicit function theorem).")
    p.add_argument("--steps", type=positive_int, default=1000, metavar="N", help="steps averaged (default 1000)")
    p.add_argument("--discard", type=count, default=200, metavar="N",
                   help="transient steps walked first (default 200)")
    p.add_argument("--align", type=count, default=20, metavar="N",
                   help="steps that turn the tangent vector before the average starts (default 20)")
    p.add_argument("--method", choices=("fmu", "collocation"), default="fmu",
                   help="where the Jacobian-vector products come from (default fmu)")
    p.add_argument("--state", type=state, default=None, metavar="T1,T2,DT1,DT2",
                   help="post-impact start state (default: the parameters' start state)")
    p.add_argument("--grid", default=None, metavar="NAME=START:STOP:N",
                   help="a sweep: the exponent at each value of a robot parameter, the state carried "
                        "from value to value; writes lyapunov.json and lyapunov.png to --out")
    p.add_argument("--out", type=Path, default=Path("lyapunov"), metavar="DIR", help="the sweep's folder")
    p.add_argument("--cascade", type=Path, default=None, metavar="FILE",
                   help="a continuation.json (pvpdw continue) whose doublings the sweep's figure marks")
    p.add_argument("--json", action="store_true", help="print JSON (with the running estimate)")
    add_param(p)
    p.set_defaults(func=cmd_lyapunov)


def cmd_lyapunov(args: argparse.Namespace) -> int:
    from pvpdw_cosim.progress import Progress
    from pvpdw_cosim.robustness.lyapunov import largest_exponent
    apply_preset(args)
    if args.grid is not None:
        return _sweep(args)
    bar = Progress(["lyapunov"], [args.steps], unit="steps")
    try:
        result = largest_exponent(parameters(args.param), state=args.state, steps=args.steps,
                                  discard=args.discard, align=args.align, method=args.method,
                                  progress=lambda k: bar.update(0, k))
    finally:
        bar.close()
    if args.json:
        print(json.dumps(result.as_dict(), indent=1))
        return 0
    print(f"largest Lyapunov exponent {result.exponent:.6g} per step ({result.method}; "
          f"{result.steps} steps after {result.discarded} transient and {result.aligned} aligning steps)")
    return 0


def _sweep(args: argparse.Namespace) -> int:
    from pvpdw_cosim.atlas.grid import parse_axis
    from pvpdw_cosim.progress import Progress
    from pvpdw_cosim.robustness.lyapunov import sweep_study
    axis = parse_axis(args.grid, single=f"for one value drop --grid and give --param {args.grid.partition('=')[0]}=V")
    out = output_dir(args.out)
    bar = Progress(["lyapunov"], [len(axis.values)], unit="values")
    try:
        result = sweep_study(out, axis.name, axis.values, parameters(args.param), continuation=args.cascade,
                             state=args.state, steps=args.steps, discard=args.discard, align=args.align,
                             method=args.method, progress=lambda i: bar.update(0, i))
    finally:
        bar.close()
    if args.json:
        print(json.dumps(result, indent=1))
        return exit_status(result["interrupted"])
    for pt in result["points"]:
        print(f"{axis.name} = {pt['value']:.6g}: {pt['exponent']:+.5f} per step")
    if result["fell_at"]:
        print(f"fell at {axis.name} = {result['fell_at']['value']:.6g}: {result['fell_at']['why']}")
    if result["cascade"] and result["cascade"]["ratios"]:
        print("Feigenbaum ratios: " + ", ".join(f"{d:.4f}" for d in result["cascade"]["ratios"]))
    print(f"wrote {result['files']['json']}, {result['files']['figure']}")
    return exit_status(result["interrupted"])   # after Ctrl-C the values so far are written
