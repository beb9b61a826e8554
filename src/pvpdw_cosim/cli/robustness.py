"""`pvpdw gsn`: the gait sensitivity norm and the floor-step limits of a walker's gait."""
from __future__ import annotations

import argparse
import json
import shlex

from pvpdw_cosim.atlas.cells import CONTROLLERS
from pvpdw_cosim.cli.args import add_param, count, parameters, positive, positive_int, tolerance


def add_parsers(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("gsn", help="gait sensitivity norm and floor-step limits of the stable gait",
                       description="Find the stable gait (the smallest stable period), compute Hobbelen "
                       "& Wisse's gait sensitivity norm to one floor step from the collocation's "
                       "linearized step map and from the FMU (central differences), and the largest "
                       "single step down and up it survives.")
    p.add_argument("--json", action="store_true", help="print JSON instead of text")
    p.add_argument("--steps", type=positive_int, default=100, metavar="K", help="strikes in the norm (default 100)")
    p.add_argument("--survive", type=positive_int, default=50, metavar="N",
                   help="steps without a fall that make a floor step tolerated (default 50)")
    p.add_argument("--scan-step", type=positive, default=1e-3, metavar="M", help="scan step in dh (m, default 0.001)")
    p.add_argument("--scan-to", type=positive, default=0.1, metavar="M",
                   help="largest |dh| scanned (m, default 0.1)")
    p.add_argument("--controller", choices=("stepcontrol", "energy"), default=None,
                   help="measure the 1-period gait held by this controller FMU (GSN from the FMUs only)")
    add_param(p)
    p.set_defaults(func=cmd_gsn)
    add_basin_parsers(sub)


def cmd_gsn(args: argparse.Namespace) -> int:
    from pvpdw_cosim.robustness.report import robustness
    if args.controller:
        return _controlled(args)
    out = robustness(parameters(args.param), K=args.steps, survive_steps=args.survive,
                     scan_step=args.scan_step, scan_to=args.scan_to)
    if args.json:
        print(json.dumps(out, indent=1))
        return 0
    for line in out.get("unstable", []):
        print(line)
    if out["gsn"] is None:
        print(f"no GSN: {out['why']}")
        return 0
    print(f"stable {out['stable_gait']['period']}-period gait; GSN over K = {out['K']} strikes:")
    for ph in out["phases"]:
        def edge(v):
            return "none up to the scan's end" if v is None else f"{v:.5f} m"
        print(f"  step at the strike ending step {ph['phase']}: GSN {ph['gsn_linear']:.10g} (linearized), "
              f"{ph['gsn_fmu']:.10g} (FMU); max step down {edge(ph['max_step_down'])}, up "
              f"{edge(ph['max_step_up'])}; tolerated beyond: down {ph['tolerated_beyond_down']}, "
              f"up {ph['tolerated_beyond_up']}")
    return 0


# ---------------------------------------------------------------------------- basins
def add_basin_parsers(sub: argparse._SubParsersAction) -> None:
    """`pvpdw basin` and `pvpdw basin-plot`."""
    from pvpdw_cosim.cli.atlas import CONNECT_TIMEOUT, MAX_TRANSIENT, SIM_TOL
    p = sub.add_parser(
        "basin", help="basin of attraction on the post-impact section (on the atlas's engine)",
        description="Walk from every point of a grid of post-impact section coordinates (alpha = "
        "-theta1 = theta2, dtheta1, dtheta2 just after a heel strike) with the parameters fixed, "
        "and store the attractor each reaches (its period, 0 aperiodic, -1 fall) and the steps "
        "it takes to settle, in an atlas store (Zarr; Dask, --resume and the lock as `pvpdw "
        "atlas`). Coordinates not on the grid are --set or take the values of the gait the cells "
        "should reach: the open loop's stable gait, or the 1-period gait the step-to-step "
        "controller holds. Prints each attractor's basin fraction (also in summary.json).")
    p.add_argument("--grid", action="append", required=True, metavar="NAME=START:STOP:N|NAME=V1,V2,...",
                   help="a section coordinate (alpha, dtheta1, dtheta2) on the grid; two or three")
    p.add_argument("--set", action="append", metavar="NAME=VALUE",
                   help="fix a section coordinate off the gait's value; repeatable")
    p.add_argument("--controller", choices=CONTROLLERS, default="none",
                   help="none (the open loop, default) or stepcontrol (the step-to-step controller)")
    p.add_argument("--out", required=True, metavar="DIR", help="the Zarr store (a folder)")
    p.add_argument("--resume", action="store_true", help="complete the map in --out")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="a running Dask scheduler (default: $DASK_SCHEDULER_ADDRESS, else a LocalCluster)")
    p.add_argument("--workers", type=positive_int, help="LocalCluster worker processes (default: one per core)")
    p.add_argument("--serial", action="store_true", help="compute in this process, without Dask")
    p.add_argument("--tol", type=tolerance, default=SIM_TOL, help=f"solver tolerance of the FMU (default {SIM_TOL:g})")
    p.add_argument("--max-transient", type=count, default=MAX_TRANSIENT,
                   help=f"cap of a cell's transient (default {MAX_TRANSIENT})")
    p.add_argument("--connect-timeout", type=positive, default=CONNECT_TIMEOUT, metavar="S",
                   help=f"seconds the --scheduler may take to answer (default {CONNECT_TIMEOUT:g})")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true", help="print the result as JSON instead of text")
    add_param(p)
    p.set_defaults(func=cmd_basin)

    p = sub.add_parser("basin-plot", help="draw basin maps side by side",
                       description="Draw the attractor class over two section coordinates of each "
                       "basin store, side by side, with the gait the cells should reach marked.")
    p.add_argument("stores", nargs="+", metavar="DIR", help="basin stores (pvpdw basin --out)")
    p.add_argument("--out", default="basin.png", help="the PNG to write (default basin.png)")
    p.add_argument("--x", metavar="NAME", help="horizontal coordinate (default: the first --grid)")
    p.add_argument("--y", metavar="NAME", help="vertical coordinate (default: the next)")
    p.add_argument("--at", action="append", metavar="NAME=VALUE",
                   help="fix a third grid coordinate at one of its values")
    p.set_defaults(func=cmd_basin_plot)


def cmd_basin(args: argparse.Namespace) -> int:
    from pvpdw_cosim.atlas.grid import Settings
    from pvpdw_cosim.robustness.basin import describe, run_basin
    settings = Settings(tol=args.tol, max_transient=args.max_transient)
    result = run_basin(args.grid, args.out, args.set, parameters(args.param), args.controller, settings,
                       resume=args.resume, scheduler=args.scheduler, workers=args.workers,
                       serial=args.serial, progress=not args.quiet, connect_timeout=args.connect_timeout,
                       command=_command_line(args))
    print(json.dumps(result, indent=1) if args.json else "\n".join(describe(result)))
    return 0


def _command_line(args: argparse.Namespace) -> str:
    """The command as parsed, for the store's attributes."""
    words = ["pvpdw", "basin", "--controller", args.controller, "--out", str(args.out)]
    for opt, items in (("--grid", args.grid), ("--set", args.set), ("--param", args.param)):
        for item in items or []:
            words += [opt, item]
    return shlex.join(words)


def cmd_basin_plot(args: argparse.Namespace) -> int:
    from pvpdw_cosim.plots.basin import basin_figure
    print(basin_figure(args.stores, args.out, x=args.x, y=args.y, at=_at(args.at)))
    return 0


def _at(items: list[str] | None) -> dict[str, float]:
    from pvpdw_cosim.robustness.basin import parse_section
    return parse_section(items, (), "--at")


def _controlled(args: argparse.Namespace) -> int:
    from pvpdw_cosim.robustness.closed_loop import controlled_robustness
    out = controlled_robustness(args.controller, parameters(args.param), K=args.steps,
                                survive_steps=args.survive, scan_step=args.scan_step, scan_to=args.scan_to)
    if args.json:
        print(json.dumps(out, indent=1))
    elif out["gsn_fmu"] is None:
        print(f"no GSN: {out['why']}")
    else:
        def edge(v):
            return "none up to the scan's end" if v is None else f"{v:.5f} m"
        print(f"1-period gait held by {args.controller}: GSN {out['gsn_fmu']:.10g} over K = {out['K']} strikes "
              f"(FMUs); max step down {edge(out['max_step_down'])}, up {edge(out['max_step_up'])}")
    return 0
