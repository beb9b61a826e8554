"""`pvpdw periodic` and `pvpdw continue`: periodic gaits and their branches from the shell.

`add_parsers(subparsers)` adds both subcommands to the main CLI's argparse subparsers; each
sets `func` (call `args.func(args)`, which returns the exit code). Bad input ends with one
line on stderr, `pvpdw: error: ...`, and a non-zero exit status. `main()` runs the commands
stand-alone (`python -m pvpdw_cosim.periodic ...`).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from pvpdw_cosim.periodic import params as parameters
from pvpdw_cosim.periodic.collocation import Scheme
from pvpdw_cosim.periodic.gait import GaitNotFound


def _fail(message: str) -> SystemExit:
    return SystemExit(f"pvpdw: error: {message}")


def _overrides(items: list[str]) -> dict[str, float]:
    """NAME=VALUE items, checked against the variable table (the CLI's one parser)."""
    from pvpdw_cosim.cli import UserError, parse_params
    try:
        return parse_params(items)
    except UserError as err:
        raise _fail(str(err)) from None


def _number(text: str, what: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise _fail(f"{what}: {text!r} is not a number") from None


def _period(text: str) -> int:
    try:
        k = int(text)
    except ValueError:
        raise _fail(f"--period: {text!r} is not an integer") from None
    if k < 1 or k & (k - 1):
        raise _fail(f"--period must be a power of 2 (1, 2, 4, ...), got {k}")
    return k


def _scheme(args: argparse.Namespace) -> Scheme:
    if args.elements < 2 or not 1 <= args.degree <= 9:
        raise _fail("--elements must be >= 2 and --degree in 1..9")
    return Scheme(args.elements, args.degree, args.points)


def _add_common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", action="store_true", help="print JSON instead of text")
    p.add_argument("--codegen", action="store_true",
                   help="generate the collocation residual and Jacobian to C (cc) and use it")
    p.add_argument("--elements", type=int, default=Scheme.elements,
                   help=f"collocation elements per step (default {Scheme.elements})")
    p.add_argument("--degree", type=int, default=Scheme.degree,
                   help=f"collocation points per element (default {Scheme.degree})")
    p.add_argument("--points", choices=("legendre", "radau"), default=Scheme.points)


def add_parsers(subparsers) -> None:
    """Add the `periodic` and `continue` subcommands to an argparse subparsers object."""
    p = subparsers.add_parser(
        "periodic", help="solve a k-period gait as a boundary-value problem",
        description="Find the k-period gait by direct collocation and Newton, with its "
                    "Floquet multipliers (Jacobian of the k-step map on the section).")
    p.add_argument("--period", "-k", default="1", metavar="K", help="gait period, a power of 2")
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help="set a model parameter (repeatable)")
    _add_common(p)
    p.set_defaults(func=run_periodic)

    c = subparsers.add_parser(
        "continue", help="continue periodic gaits in a parameter, with bifurcations",
        description="Trace the 1-period branch in one parameter, locate period doublings, "
                    "folds and loss of physical validity, switch to the doubled branches, "
                    "and write CSV, JSON and a bifurcation diagram.")
    c.add_argument("--param", action="append", default=[], metavar="NAME | NAME=VALUE",
                   help="the continued parameter NAME, and fixed values NAME=VALUE")
    c.add_argument("--from", dest="start", required=True, metavar="A")
    c.add_argument("--to", dest="stop", required=True, metavar="B")
    c.add_argument("--max-period", default="4", metavar="K",
                   help="follow doublings up to this period (power of 2, default 4)")
    c.add_argument("--out", type=Path, default=None, metavar="DIR",
                   help="output directory (default out/continue_NAME)")
    c.add_argument("--sweep", type=Path, default=None, metavar="FILE",
                   help="simulation sweep to overlay: a `pvpdw sweep` file (.jsonl or "
                        ".meta.json) or a CSV with columns param, alpha")
    c.add_argument("--ds-max", type=float, default=0.04, help="largest continuation step")
    c.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    _add_common(c)
    c.set_defaults(func=run_continue)


def run_periodic(args: argparse.Namespace) -> int:
    """Handler of `pvpdw periodic`."""
    from pvpdw_cosim.periodic.continuation import gait_at

    k = _period(args.period)
    overrides = _overrides(args.param)
    scheme = _scheme(args)
    t0 = time.perf_counter()
    try:
        gait = gait_at(k, overrides, scheme=scheme, codegen=args.codegen)
    except GaitNotFound as err:
        raise _fail(str(err)) from None
    out = gait.to_dict()
    out["seconds"] = time.perf_counter() - t0
    if args.json:
        print(json.dumps(out, indent=1))
        return 0
    x = out["state_plus"]
    print(f"{k}-period gait ({', '.join(f'{n}={v:g}' for n, v in overrides.items()) or 'defaults'})"
          f", {out['solver']['solver']} in {out['seconds']:.2f} s")
    print("state just after impact: theta1 = %.10f, theta2 = %.10f rad, dtheta1 = %.10f, "
          "dtheta2 = %.10f rad/s" % tuple(x))
    print(f"{'step':>4} {'alpha':>13} {'T':>13} {'dX':>13} {'v':>13} {'dE':>13} {'SR':>13}")
    for j, s in enumerate(out["steps"]):
        print(f"{j:>4} " + " ".join(f"{s[n]:13.10f}" for n in ("alpha", "T", "dX", "v", "dE", "SR")))
    print(f"cycle: v = {out['cycle_v']:.10f} m/s, SR = {out['cycle_SR']:.10f}")
    mus = ", ".join(f"{m[0]:.6f}{m[1]:+.6f}j" if m[1] else f"{m[0]:.6f}" for m in out["multipliers"])
    print(f"multipliers: {mus} -> {'stable' if out['stable'] else 'unstable'}"
          f"{'' if out['valid'] else ' (NOT physically valid)'}")
    return 0


def _continued(items: list[str]) -> tuple[str, dict[str, float]]:
    names = [i for i in items if "=" not in i]
    if len(names) != 1:
        raise _fail("give exactly one --param NAME to continue in (and NAME=VALUE to fix others)")
    name = names[0].strip()
    try:
        var = parameters.parameter(name)
    except ValueError as err:
        raise _fail(str(err)) from None
    if var.section != "parameter" or var.type != "Real":
        raise _fail(f"{name} is a {var.section} of type {var.type}; continue in a real model parameter")
    return name, _overrides([i for i in items if "=" in i])


def run_continue(args: argparse.Namespace) -> int:
    """Handler of `pvpdw continue`."""
    from pvpdw_cosim.periodic.continuation import Settings, analyse
    from pvpdw_cosim.periodic.output import write

    name, overrides = _continued(args.param)
    start, stop = _number(args.start, "--from"), _number(args.stop, "--to")
    for value in (start, stop):
        why = parameters.parameter(name).check(value)
        if why:
            raise _fail(why)
    if start == stop:
        raise _fail(f"--from and --to are equal ({start:g}); give a range")
    max_period = _period(args.max_period)
    if args.sweep is not None and not args.sweep.is_file():
        raise _fail(f"--sweep: no such file {args.sweep}")
    if not args.ds_max > 0:
        raise _fail("--ds-max must be positive")
    try:
        parameters.parameter_vector({**overrides, name: start})
        parameters.parameter_vector({**overrides, name: stop})
    except ValueError as err:
        raise _fail(str(err)) from None
    t0 = time.perf_counter()
    try:
        analysis = analyse(name, start, stop, overrides, max_period=max_period,
                           scheme=_scheme(args), codegen=args.codegen,
                           settings=Settings(ds_max=args.ds_max), progress=not args.no_progress)
    except GaitNotFound as err:
        raise _fail(str(err)) from None
    seconds = time.perf_counter() - t0
    out_dir = args.out or Path("out") / f"continue_{name}"
    try:
        paths = write(analysis, out_dir, args.sweep)
    except ValueError as err:
        raise _fail(str(err)) from None
    result = analysis.to_dict()
    result["seconds"] = seconds
    result["files"] = {k: str(v) for k, v in paths.items()}
    if args.json:
        print(json.dumps(result, indent=1))
        return 0
    print(f"continuation in {name} from {start:g} to {stop:g} in {seconds:.1f} s")
    for b in analysis.branches:
        print(f"branch {b.index}: period {b.period}, {len(b.points)} points, "
              f"{name} {b.points[0].param:.6f} .. {b.points[-1].param:.6f}, end: {b.end}")
    for f in analysis.bifurcations:
        print(f"{f.type:>7} period {f.period} at {name} = {f.param:.8f}"
              + (f" ({f.detail})" if f.detail else ""))
    print("wrote " + ", ".join(str(p) for p in paths.values()))
    return 0


class _OneLineParser(argparse.ArgumentParser):
    """Usage errors as one line, like the main CLI's."""

    def error(self, message: str) -> None:
        raise _fail(message)


def main(argv: list[str] | None = None) -> int:
    """Stand-alone entry point with the two subcommands."""
    parser = _OneLineParser(prog="pvpdw")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_OneLineParser)
    add_parsers(sub)
    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
