"""`pvpdw periodic` and `pvpdw continue`: periodic gaits as BVPs, and their branches."""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from pvpdw_cosim.cli import exit_status
from pvpdw_cosim.cli.args import (
    add_param,
    add_preset,
    number,
    output_dir,
    parameters,
    period,
    positive,
    positive_int,
    state,
)
from pvpdw_cosim.errors import InputError

# collocation defaults (periodic.collocation.Scheme; tests/test_layout.py checks they agree)
ELEMENTS, DEGREE, POINTS = 30, 4, "legendre"


def _scheme(args: argparse.Namespace):
    """The collocation scheme of --elements, --degree, --points (Scheme bounds them)."""
    from pvpdw_cosim.periodic.collocation import Scheme
    return Scheme(args.elements, args.degree, args.points)


def out_folder(path: Path | None) -> Path | None:
    """--out DIR, made and probed before the work (an unwritable place or a file is refused
    at once, not after a long run)."""
    if path is None:
        return None
    if path.exists() and not path.is_dir():
        raise InputError(f"--out {path} is a file; give a folder")
    return output_dir(path)


def _add_common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", action="store_true", help="print JSON instead of text")
    p.add_argument("--codegen", action="store_true",
                   help="generate the collocation residual and Jacobian to C (cc) and use it")
    p.add_argument("--elements", type=positive_int, default=ELEMENTS,
                   help=f"collocation elements per step (default {ELEMENTS})")
    p.add_argument("--degree", type=positive_int, default=DEGREE,
                   help=f"collocation points per element (default {DEGREE})")
    p.add_argument("--points", choices=("legendre", "radau"), default=POINTS)


def run_periodic(args: argparse.Namespace) -> int:
    """Handler of `pvpdw periodic`."""
    from pvpdw_cosim.periodic import solve_periodic_gait
    from pvpdw_cosim.periodic.continuation import check_period, collocation_parameters

    k = check_period(args.period)
    overrides = collocation_parameters(parameters(args.param))
    scheme = _scheme(args)
    t0 = time.perf_counter()
    gait = solve_periodic_gait(k, overrides, scheme=scheme, codegen=args.codegen, x_start=args.state)
    out = gait.to_dict()
    out["seconds"] = time.perf_counter() - t0
    if args.json:
        print(json.dumps(out, indent=1))
        return 0
    x = out["state_plus"]
    print(f"{k}-period gait ({', '.join(f'{n}={v:g}' for n, v in overrides.items()) or 'defaults'})"
          f", {out['solver']['solver']} in {out['seconds']:.2f} s")
    print("state just after impact: theta1 = {:.10f}, theta2 = {:.10f} rad, dtheta1 = {:.10f}, "
          "dtheta2 = {:.10f} rad/s".format(*tuple(x)))
    print(f"{'step':>4} {'alpha':>13} {'T':>13} {'dX':>13} {'v':>13} {'dE':>13} {'SR':>13}")
    for j, s in enumerate(out["steps"]):
        print(f"{j:>4} " + " ".join(f"{s[n]:13.10f}" for n in ("alpha", "T", "dX", "v", "dE", "SR")))
    print(f"cycle: v = {out['cycle_v']:.10f} m/s, SR = {out['cycle_SR']:.10f}")
    mus = ", ".join(f"{m[0]:.6f}{m[1]:+.6f}j" if m[1] else f"{m[0]:.6f}" for m in out["multipliers"])
    print(f"multipliers: {mus} -> {'stable' if out['stable'] else 'unstable'}"
          f"{'' if out['valid'] else ' (NOT physically valid)'}")
    return 0


def _continued(items: list[str]) -> tuple[str, dict[str, float]]:
    """The one --param NAME to continue in, and the NAME=VALUE items fixed."""
    from pvpdw_cosim.periodic.continuation import check_continued, collocation_parameters
    names = [i for i in items if "=" not in i]
    if len(names) != 1:
        raise InputError("give exactly one --param NAME to continue in (and NAME=VALUE to fix others)")
    return check_continued(names[0]), collocation_parameters(parameters([i for i in items if "=" in i]))


def run_continue(args: argparse.Namespace) -> int:
    """Handler of `pvpdw continue`."""
    from pvpdw_cosim import params as model_params
    from pvpdw_cosim.periodic.continuation import Settings, analyse
    from pvpdw_cosim.periodic.output import write
    from pvpdw_cosim.plots.bifurcation import bifurcation_diagram

    name, overrides = _continued(args.param)
    start, stop = args.start, args.stop
    for value in (start, stop):
        model_params.convert(name, value)
    if start == stop:
        raise InputError(f"--from and --to are equal ({start:g}); give a range")
    if args.sweep is not None and not args.sweep.is_file():
        raise InputError(f"--sweep: no such file {args.sweep}")
    model_params.vector({**overrides, name: start})
    model_params.vector({**overrides, name: stop})
    out_dir = out_folder(args.out or Path("out") / f"continue_{name}")
    t0 = time.perf_counter()
    start_gait = None
    if args.state is not None:   # --state or a preset's start state: the first gait's guess
        from pvpdw_cosim.periodic import solve_periodic_gait
        start_gait = solve_periodic_gait(1, {**overrides, name: start}, scheme=_scheme(args),
                                         codegen=args.codegen, x_start=args.state)
    analysis = analyse(name, start, stop, overrides, max_period=args.max_period,
                       scheme=_scheme(args), codegen=args.codegen,
                       settings=Settings(ds_max=args.ds_max), progress=not args.no_progress,
                       start_gait=start_gait)
    seconds = time.perf_counter() - t0
    paths = write(analysis, out_dir)
    paths["figure"] = bifurcation_diagram(analysis, Path(out_dir) / "bifurcation.png", args.sweep)
    result = analysis.to_dict()
    result["seconds"] = seconds
    result["files"] = {k: str(v) for k, v in paths.items()}
    if args.json:
        print(json.dumps(result, indent=1))
        return exit_status(analysis.interrupted)
    print(f"continuation in {name} from {start:g} to {stop:g} in {seconds:.1f} s"
          + (" (interrupted: the branches so far)" if analysis.interrupted else ""))
    for b in analysis.branches:
        print(f"branch {b.index}: period {b.period}, {len(b.points)} points, "
              f"{name} {b.points[0].param:.6f} .. {b.points[-1].param:.6f}, end: {b.end}")
    for f in analysis.bifurcations:
        print(f"{f.type:>7} period {f.period} at {name} = {f.param:.8f}"
              + (f" ({f.detail})" if f.detail else ""))
    ratios = result["cascade"]["ratios"]
    if ratios:
        print("Feigenbaum ratios of the doubling cascade: " + ", ".join(f"{d:.4f}" for d in ratios)
              + f" (accumulation near {name} = {result['cascade']['accumulation']:.8f}; delta = 4.6692)")
    print("wrote " + ", ".join(str(p) for p in paths.values()))
    return exit_status(analysis.interrupted)


def add_parsers(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "periodic", help="solve a k-period gait as a boundary-value problem",
        description="Find the k-period gait by direct collocation and Newton, with its "
                    "Floquet multipliers (Jacobian of the k-step map on the section).")
    p.add_argument("--period", "-k", type=period, default=1, metavar="K",
                   help="gait period, a power of 2 (default 1)")
    add_param(p)
    p.add_argument("--state", type=state, metavar="TH1,TH2,DTH1,DTH2",
                   help="post-impact state the guess's simulation starts from (default: the "
                        "preset's or the table's start state)")
    _add_common(p)
    p.set_defaults(func=run_periodic)

    c = subparsers.add_parser(
        "continue", help="continue periodic gaits in a parameter, with bifurcations",
        description="Trace the 1-period branch in one parameter, locate period doublings, "
                    "folds and loss of physical validity, switch to the doubled branches, "
                    "and write CSV, JSON and a bifurcation diagram.")
    c.add_argument("--param", action="append", default=[], metavar="NAME | NAME=VALUE",
                   help="the continued parameter NAME, and fixed values NAME=VALUE")
    add_preset(c)
    c.add_argument("--state", type=state, metavar="TH1,TH2,DTH1,DTH2",
                   help="post-impact state the first gait's guess is simulated from (default: the "
                        "preset's start state, or the table's)")
    c.add_argument("--from", dest="start", type=number, required=True, metavar="A")
    c.add_argument("--to", dest="stop", type=number, required=True, metavar="B")
    c.add_argument("--max-period", type=period, default=4, metavar="K",
                   help="follow doublings up to this period (power of 2, default 4)")
    c.add_argument("--out", type=Path, default=None, metavar="DIR",
                   help="output directory (default out/continue_NAME)")
    c.add_argument("--sweep", type=Path, default=None, metavar="FILE",
                   help="simulation sweep to overlay: a `pvpdw sweep` file (.jsonl or "
                        ".meta.json) or a CSV with columns param, alpha")
    c.add_argument("--ds-max", type=positive, default=0.04, help="largest continuation step")
    c.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    _add_common(c)
    c.set_defaults(func=run_continue)
