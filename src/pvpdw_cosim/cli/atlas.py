"""`pvpdw atlas` and `pvpdw atlas-plot`: maps of the steady gait over several parameters."""
from __future__ import annotations

import argparse
import shlex

from pvpdw_cosim.cli.args import count, positive, positive_int, state, tolerance

# defaults of pvpdw_cosim.atlas.grid.Settings (tests/test_atlas.py checks that they agree)
SIM_TOL = 1e-10
PERIOD_TOL = 1e-6
SETTLE_TOL = 1e-10
MAX_TRANSIENT = 300
RECORD = 32
RECORD_CYCLES = 2
LYAPUNOV_STEPS = 0
CONNECT_TIMEOUT = 10.0   # atlas.run.CONNECT_TIMEOUT
LARGE_CELLS = 250_000    # atlas.grid.LARGE_CELLS


def cmd_atlas(args: argparse.Namespace) -> int:
    from pvpdw_cosim.atlas.grid import Settings, parse_grid
    from pvpdw_cosim.atlas.run import run_atlas
    settings = Settings(tol=args.tol, period_tol=args.period_tol, early=not args.fixed_transient,
                        settle_tol=args.settle_tol, max_transient=args.max_transient,
                        record=args.record, record_cycles=args.record_cycles,
                        lyapunov_steps=args.lyapunov_steps)
    grid = parse_grid(args.grid, args.set, args.along, settings)
    command = _command_line(args)
    s = run_atlas(grid, args.out, resume=args.resume, scheduler=args.scheduler,
                  workers=args.workers, serial=args.serial, start=args.start,
                  progress=not args.quiet, command=command, large=args.large,
                  connect_timeout=args.connect_timeout, if_no_workers=args.if_no_workers)
    shape = " x ".join(f"{a.name} {len(a)}" for a in grid.axes)
    print(f"atlas {shape}: {s.rows} rows along {grid.along}; {s.rows_before} were done, "
          f"{s.rows_computed} computed ({s.where})")
    if s.cells:
        print(f"  {s.cells} cells, {s.steps} steps simulated ({s.steps / s.cells:.1f} per cell), "
              f"{s.wall_s:.1f} s wall, {s.compute_s:.1f} s in cells")
    print(f"  {s.path}")
    return 0


def _command_line(args: argparse.Namespace) -> str:
    """The command as parsed (the same however `pvpdw` was called), for the store's attrs."""
    words = ["pvpdw", "atlas"]
    for g in args.grid:
        words += ["--grid", g]
    for s in args.set or []:
        words += ["--set", s]
    for opt in ("along", "out", "scheduler", "workers", "tol", "period_tol", "settle_tol",
                "max_transient", "record", "record_cycles", "lyapunov_steps"):
        value = getattr(args, opt)
        if value is not None:
            words += ["--" + opt.replace("_", "-"), f"{value:g}" if isinstance(value, float) else str(value)]
    if args.start is not None:
        words += ["--start", ",".join(repr(v) for v in args.start)]
    words += [f"--{flag.replace('_', '-')}" for flag in ("resume", "serial", "fixed_transient")
              if getattr(args, flag)]
    return shlex.join(words)


def cmd_atlas_plot(args: argparse.Namespace) -> int:
    from pvpdw_cosim.cli.args import parameters
    from pvpdw_cosim.plots.atlas import atlas_figure
    if args.summary:
        import json

        from pvpdw_cosim.atlas.store import Store
        print(json.dumps(Store(args.store, writable=False).summary(), indent=1))
        return 0
    at = parameters(args.at, "--at")
    path = atlas_figure(args.store, args.out, x=args.x, y=args.y, at=at, curves=args.curves or [])
    print(path)
    return 0


def add_parsers(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "atlas", help="map the steady gait over two or more parameters (on Dask)",
        description="Map the gait class (period k, aperiodic, fall) and the cycle values over a "
        "grid of two or more parameters. States are carried along one axis (--along, default "
        "the first --grid) as in a sweep: a row is one task. Each row is written to the Zarr "
        "store in --out as it finishes; --resume computes the rows not yet there. Runs on a "
        "Dask LocalCluster with one worker process per core (default), on an existing cluster "
        "(--scheduler or $DASK_SCHEDULER_ADDRESS), or in this process (--serial).")
    p.add_argument("--grid", action="append", required=True,
                   metavar="NAME=START:STOP:N|NAME=V1,V2,...",
                   help="a mapped parameter: N values from START to STOP inclusive, or a list; "
                        "at least two, repeatable")
    p.add_argument("--set", action="append", metavar="NAME=VALUE",
                   help="fix a parameter off the table's value; repeatable")
    p.add_argument("--along", metavar="NAME", help="the axis states are carried along "
                   "(default: the first --grid)")
    p.add_argument("--out", required=True, metavar="DIR", help="the Zarr store (a folder)")
    p.add_argument("--resume", action="store_true",
                   help="complete the map in --out (refused if it was made for another map or FMU)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="a running Dask scheduler, e.g. tcp://10.0.0.5:8786 (default: "
                        "$DASK_SCHEDULER_ADDRESS, else a LocalCluster started here)")
    p.add_argument("--workers", type=positive_int,
                   help="LocalCluster worker processes (default: one per core)")
    p.add_argument("--serial", action="store_true", help="compute in this process, without Dask")
    p.add_argument("--start", type=state, metavar="TH1,TH2,DTH1,DTH2",
                   help="post-impact state at the first cell (default: the collocation "
                        "solver's 1-period gait there)")
    p.add_argument("--tol", type=tolerance, default=SIM_TOL,
                   help=f"solver tolerance of the FMU (default {SIM_TOL:g})")
    p.add_argument("--period-tol", type=positive, default=PERIOD_TOL,
                   help=f"max spread of post-impact states within a period class (default {PERIOD_TOL:g})")
    p.add_argument("--settle-tol", type=positive, default=SETTLE_TOL,
                   help=f"end the transient when the states are estimated within this of a cycle "
                        f"(default {SETTLE_TOL:g})")
    p.add_argument("--max-transient", type=count, default=MAX_TRANSIENT,
                   help=f"cap of the transient (default {MAX_TRANSIENT}); unsettled cells are "
                        f"classified on the next --record steps, as a sweep's")
    p.add_argument("--record", type=positive_int, default=RECORD,
                   help=f"steps classified after an unsettled transient (default {RECORD})")
    p.add_argument("--record-cycles", type=positive_int, default=RECORD_CYCLES,
                   help=f"cycles recorded after a settled transient (default {RECORD_CYCLES})")
    p.add_argument("--lyapunov-steps", type=count, default=LYAPUNOV_STEPS, metavar="N",
                   help=f"steps of the largest Lyapunov exponent of each aperiodic cell, from its "
                        f"end state (variable `lyapunov`; > 0: chaos; default {LYAPUNOV_STEPS}, "
                        f"0: none)")
    p.add_argument("--fixed-transient", action="store_true",
                   help="no early settling: every cell walks --max-transient + --record steps, "
                        "as a sweep's values do")
    p.add_argument("--large", action="store_true",
                   help=f"compute a map of more than {LARGE_CELLS} cells (its size and time are printed)")
    p.add_argument("--connect-timeout", type=positive, default=CONNECT_TIMEOUT, metavar="S",
                   help=f"seconds the --scheduler may take to answer (default {CONNECT_TIMEOUT:g})")
    p.add_argument("--if-no-workers", choices=("wait", "stop"), default="wait",
                   help="when every worker of the --scheduler is gone: wait for one (default) "
                        "or stop (the rows written are kept for --resume)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_atlas)

    p = sub.add_parser(
        "atlas-plot", help="heat maps of an atlas: gait class, speed, SR",
        description="Draw the gait class (1, 2, 4, 8, 16, other periods, aperiodic, fall), the "
        "speed and the SR of an atlas over two of its parameters; the others are fixed with "
        "--at. Curves (e.g. bifurcation curves of a two-parameter continuation) are drawn over "
        "the maps from CSV files with a column for each of the two parameters (and optionally "
        "`curve`, to split them into lines, and `label`).")
    p.add_argument("store", metavar="DIR", help="the atlas store (pvpdw atlas --out)")
    p.add_argument("--out", default="atlas.png", help="the PNG to write (default atlas.png)")
    p.add_argument("--x", metavar="NAME", help="horizontal parameter (default: the carried axis)")
    p.add_argument("--y", metavar="NAME", help="vertical parameter (default: the next axis)")
    p.add_argument("--at", action="append", metavar="NAME=VALUE",
                   help="fix a further grid parameter at one of its values; repeatable")
    p.add_argument("--curves", action="extend", nargs="+", metavar="FILE",
                   help="curves to overlay: curve.json files of `pvpdw curve`, or CSV; repeatable")
    p.add_argument("--summary", action="store_true",
                   help="print the store's summary (cells per class, steps) as JSON instead")
    p.set_defaults(func=cmd_atlas_plot)
