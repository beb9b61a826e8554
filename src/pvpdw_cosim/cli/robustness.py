"""`pvpdw gsn`: the gait sensitivity norm and the floor-step limits of a walker's gait;
`pvpdw mfpt`, `pvpdw mfpt-plot`, `pvpdw rough`: rough terrain (mean first-passage time)."""
from __future__ import annotations

import argparse
import json
import shlex

from pvpdw_cosim.cli.args import (
    add_param,
    count,
    non_negative,
    numbers,
    output_file,
    parameters,
    positive,
    positive_int,
    tolerance,
)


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
    add_controller(p, "the open loop's stable gait (default), or the 1-period gait held by that "
                   "controller FMU (GSN from the FMUs only)")
    add_param(p)
    p.set_defaults(func=cmd_gsn)
    add_basin_parsers(sub)
    add_rough_parsers(sub)


def add_controller(p: argparse.ArgumentParser, help: str, many: bool = False) -> None:
    """--controller NAME (a comma list if `many`): one of robustness.walker.CONTROLLERS, checked
    by the feature (an unknown name is its one-line error)."""
    from pvpdw_cosim.robustness.walker import CONTROLLERS
    p.add_argument("--controller", default="none", metavar="NAME[,NAME...]" if many else "NAME",
                   help=f"{'/'.join(CONTROLLERS)}: {help}")


def cmd_gsn(args: argparse.Namespace) -> int:
    from pvpdw_cosim.robustness.report import robustness
    from pvpdw_cosim.robustness.walker import check_controller
    if check_controller(args.controller) != "none":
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
            return "none up to the scan's end" if v is None else f"{v:.8f} m"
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
        "should reach: the open loop's stable gait, or the 1-period gait the controller (the "
        "step-to-step law or the energy-tracking controller FMU) holds. Prints each attractor's "
        "basin fraction (also in summary.json).")
    p.add_argument("--grid", action="append", required=True, metavar="NAME=START:STOP:N|NAME=V1,V2,...",
                   help="a section coordinate (alpha, dtheta1, dtheta2) on the grid; two or three")
    p.add_argument("--set", action="append", metavar="NAME=VALUE",
                   help="fix a section coordinate off the gait's value; repeatable")
    add_controller(p, "the open loop (default), the step-to-step law applied at each heel strike, or "
                   "the energy-tracking controller FMU with the biped FMU (the package's master)")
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
            return "none up to the scan's end" if v is None else f"{v:.8f} m"
        print(f"1-period gait held by {args.controller}: GSN {out['gsn_fmu']:.10g} over K = {out['K']} strikes "
              f"(FMUs); max step down {edge(out['max_step_down'])}, up {edge(out['max_step_up'])}")
    return 0
# ---------------------------------------------------------------------------- rough terrain
def _sigmas(text: str) -> list[float]:
    values = numbers(text)
    if not values or any(v < 0 for v in values):
        raise argparse.ArgumentTypeError(f"sigma must be numbers >= 0 (m), got {text!r}")
    return values


def _walker_options(p: argparse.ArgumentParser) -> None:
    add_controller(p, "the open loop on its stable gait (default), the step-to-step law or the "
                   "energy-tracking controller FMU holding the 1-period gait; a comma list for several "
                   "(Markov: none and stepcontrol)", many=True)
    add_param(p)


def add_rough_parsers(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("mfpt", help="mean first-passage time (steps before a fall) on rough terrain",
                       description="Mean number of steps before a fall when every heel strike lands on "
                       "a floor step dh ~ N(0, sigma^2): by seeded Monte Carlo runs on Dask (95 %% "
                       "interval, runs capped at --max-steps and counted as censored) and/or by a "
                       "Markov chain on a mesh of the step map (Byl & Tedrake).")
    p.add_argument("--sigma", type=_sigmas, required=True, metavar="S[,S...]", help="terrain std (m)")
    p.add_argument("--method", choices=("montecarlo", "markov", "both"), default="montecarlo")
    p.add_argument("--runs", type=positive_int, default=200, help="Monte Carlo runs (default 200)")
    p.add_argument("--seed", type=count, default=0, help="terrain seed (default 0)")
    p.add_argument("--max-steps", type=positive_int, default=10_000, metavar="L",
                   help="step limit of a run (default 10000)")
    # (the defaults are robustness.markov's RESOLUTION, BINS, MAX_POINTS, PILOTS: not imported here,
    # since that module imports scipy and the parser must stay cheap to build)
    p.add_argument("--resolution", type=positive, default=0.5, help="Markov mesh spacing, in "
                   "spreads of one step's outcome (default 0.5)")
    p.add_argument("--bins", type=positive_int, default=21, help="Markov quadrature nodes in dh (odd, default 21)")
    p.add_argument("--max-points", type=positive_int, default=3000, help="Markov mesh size cap (default 3000)")
    p.add_argument("--pilots", type=count, default=200, metavar="N",
                   help="Markov: seeded pilot walks whose states make the mesh (default 200; where "
                        "walks are long, e.g. Table I at 0.5 mm, 2000 with --max-points 12000)")
    p.add_argument("--scheduler", metavar="ADDRESS", help="a running Dask scheduler (default: a LocalCluster)")
    p.add_argument("--workers", type=positive_int, help="LocalCluster workers (default: the CPU count)")
    p.add_argument("--serial", action="store_true", help="Monte Carlo in this process, without Dask")
    p.add_argument("--out", metavar="FILE.json", help="also write the results to this JSON file")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true", help="print JSON instead of text")
    _walker_options(p)
    p.set_defaults(func=cmd_mfpt)

    p = sub.add_parser("mfpt-plot", help="figure of MFPT against sigma from `pvpdw mfpt --out` files")
    p.add_argument("results", nargs="+", metavar="FILE.json")
    p.add_argument("--out", required=True, metavar="FIG.png")
    p.set_defaults(func=cmd_mfpt_plot)

    p = sub.add_parser("rough", help="walk one rough terrain and print every step",
                       description="Walk from the gait over dh ~ N(0, sigma^2) per heel strike (the "
                       "terrain of Monte Carlo run --run of seed --seed) and print each step.")
    p.add_argument("--sigma", type=non_negative, required=True, metavar="S", help="terrain std (m)")
    p.add_argument("--steps", type=positive_int, default=100, metavar="N")
    p.add_argument("--seed", type=count, default=0)
    p.add_argument("--run", type=count, default=0, help="run index of the terrain (default 0)")
    p.add_argument("--json", action="store_true", help="print JSON instead of text")
    _walker_options(p)
    p.set_defaults(func=cmd_rough)


def _controllers(args: argparse.Namespace) -> list[str]:
    from pvpdw_cosim.robustness.walker import check_controller
    return [check_controller(c.strip()) for c in args.controller.split(",")]


def cmd_mfpt(args: argparse.Namespace) -> int:
    from pvpdw_cosim.records import write_json_atomic
    from pvpdw_cosim.robustness.mfpt import mfpt_study
    out_path = output_file(args.out, (".json",)) if args.out else None
    res = mfpt_study(parameters(args.param), args.sigma, _controllers(args), args.method, runs=args.runs,
                     seed=args.seed, max_steps=args.max_steps, resolution=args.resolution, bins=args.bins,
                     max_points=args.max_points, pilots=args.pilots, scheduler=args.scheduler, workers=args.workers,
                     serial=args.serial, progress=not args.quiet)
    if out_path:
        write_json_atomic(out_path, res)
    if args.json:
        print(json.dumps(res, indent=1))
        return 0
    for r in res["results"]:
        if r["method"] == "montecarlo":
            ci = r["ci95"] or [float("nan")] * 2
            print(f"{r['controller']:11s} sigma {r['sigma']:g} m  Monte Carlo: MFPT {r['mfpt']:.4g} steps "
                  f"(95 % {ci[0]:.4g}..{ci[1]:.4g}), {r['runs']} runs, {r['censored']} censored at "
                  f"{r['max_steps']}{' (a lower bound)' if r['censored'] else ''}, {r['wall_s']:.1f} s")
        else:
            v = "never falls" if r["mfpt"] is None else f"MFPT {r['mfpt']:.4g} steps"
            print(f"{r['controller']:11s} sigma {r['sigma']:g} m  Markov chain: {v} (1/(1-lambda2) "
                  f"{r['mfpt_lambda2'] if r['mfpt_lambda2'] is None else round(r['mfpt_lambda2'], 4)}), "
                  f"{r['mesh_points']} mesh points, {r['wall_s']:.1f} s")
    return 0


def cmd_mfpt_plot(args: argparse.Namespace) -> int:
    from pvpdw_cosim.plots.mfpt import plot_mfpt
    from pvpdw_cosim.records import read_json
    out = output_file(args.out, (".png", ".pdf", ".svg"))
    plot_mfpt([read_json(f) for f in args.results], out)
    print(out)
    return 0


def cmd_rough(args: argparse.Namespace) -> int:
    from pvpdw_cosim.robustness.mfpt import rough_walk
    controller = _controllers(args)
    res = rough_walk(parameters(args.param), args.sigma, args.steps, args.seed, args.run, controller[0])
    if args.json:
        print(json.dumps(res, indent=1))
        return 1 if res["fell"] else 0
    for s in res["steps"]:
        print(f"step {s['step']:4d}  dh {s['dh']:+.6f} m  T {s['T']:.6f} s  alpha {s['alpha']:.6f} rad")
    print(res["outcome"])
    return 1 if res["fell"] else 0
