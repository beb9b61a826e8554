"""`pvpdw bench`: how fast a step, a sweep and a continuation run, against baselines."""
from __future__ import annotations

import argparse
import json
from pathlib import Path

from pvpdw_cosim.cli.args import output_file, positive_int

# the rows of pvpdw_cosim.bench.ALL_ROWS, in order (tests/test_layout.py checks they agree)
ROWS = ("fmpy-sim", "c-loop", "rk8-floor", "c-loop-eq", "fmpy-sim-eq", "fmpy-sim-3", "c-loop-3", "scipy-numpy",
        "scipy-casadi", "scipy-casadi-buf", "cvodes", "cvodes-adams", "sweep-1p", "sweep-2p", "sweep-1p-1e-08",
        "fixed-point",
        "continuation", "continuation-cg", "pd-curve", "atlas")


def cmd_bench(args: argparse.Namespace) -> int:
    from pvpdw_cosim import bench
    from pvpdw_cosim.bench import report
    if args.json:
        output_file(args.json, (".json",))
    if args.fmu:
        from pvpdw_cosim.simulate import read_fmu
        read_fmu(Path(args.fmu))
    sizes = bench.Sizes.quick() if args.quick else bench.Sizes()
    if args.repeats:
        sizes.repeats = args.repeats
    rows, acc, info = bench.run(sizes, args.only, args.skip, quick=args.quick, fmu=args.fmu)
    print(report.text(rows, acc, info, markdown=args.markdown, quick=args.quick))
    if args.json:
        from pvpdw_cosim.records import replacing
        with replacing(args.json) as tmp:
            tmp.write_text(json.dumps(report.to_json(rows, acc, info), indent=1) + "\n")
    if acc.get("steps_compared") and not acc.get("passed"):
        return 1
    return 0


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--quick", action="store_true",
                   help="tiny sizes, one repeat (a smoke test: seconds, not a measurement)")
    p.add_argument("--repeats", type=positive_int,
                   help="repeats of the step rows (default 5; median; fmpy-sim and c-loop interleaved)")
    p.add_argument("--only", nargs="+", metavar="ROW", choices=ROWS,
                   help=f"rows to run ({', '.join(ROWS)})")
    p.add_argument("--skip", nargs="+", metavar="ROW", choices=ROWS, help="rows to leave out")
    p.add_argument("--json", metavar="PATH", help="also write the results as JSON")
    p.add_argument("--markdown", action="store_true", help="print the table as Markdown")
    p.add_argument("--fmu", metavar="PATH",
                   help="benchmark this FMU (default: the cached build of the installed sources; "
                        "the periodic rows do not use the FMU)")


def add_parsers(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="benchmark a step, a sweep and a continuation against baselines")
    add_arguments(p)
    p.set_defaults(func=cmd_bench)
