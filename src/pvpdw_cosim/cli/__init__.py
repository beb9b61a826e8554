"""`pvpdw`: a thin command line over the package's Python API.

Each feature module contributes its subcommands through `add_parsers(subparsers)`; every
handler takes the parsed arguments and returns an exit code. Errors the user can fix end
the program with one readable line and a non-zero exit code.
"""
from __future__ import annotations

import argparse
import importlib
import sys
from pathlib import Path

# modules that add subcommands, in the order they appear in --help
COMMAND_MODULES = ("pvpdw_cosim.cli", "pvpdw_cosim.cli.steady",
                   "pvpdw_cosim.cli.periodic", "pvpdw_cosim.cli.export",
                   "pvpdw_cosim.bench")


class UserError(Exception):
    """A problem with the user's input or environment, reported as one line."""


def parse_params(items: list[str] | None) -> dict[str, float]:
    """Turn ['l_T=0.2', 'R=0.4'] into {'l_T': 0.2, 'R': 0.4}, checked against the table."""
    from pvpdw_cosim.simulate import check_params
    out: dict[str, float] = {}
    for item in items or []:
        name, sep, value = item.partition("=")
        if not sep or not name:
            raise UserError(f"--param expects NAME=VALUE, got {item!r}")
        try:
            out[name.strip()] = float(value)
        except ValueError:
            raise UserError(f"--param {name}: {value!r} is not a number") from None
    try:
        return check_params(out)
    except ValueError as e:
        raise UserError(str(e)) from None


# ---------------------------------------------------------------------------- core commands
def cmd_build_fmu(args: argparse.Namespace) -> int:
    from pvpdw_cosim.fmu.build import build_fmu
    out = Path(args.out) if args.out else Path.cwd() / "pvpdw_biped.fmu"
    path = build_fmu(out, with_sources=args.with_sources)
    print(path)
    if getattr(args, "reference", False):
        from pvpdw_cosim.export.crosscheck import write_reference
        for f in write_reference(path):
            print(f)
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    """Build the FMU if needed, simulate the Table I gait, print the steps, plot."""
    from pvpdw_cosim.fmu.build import default_fmu_path, ensure_fmu
    from pvpdw_cosim.plots.run import plot_run
    from pvpdw_cosim.simulate import Simulator

    if not default_fmu_path().exists():
        print("building the FMU (first run only) ...", file=sys.stderr, flush=True)
    path = ensure_fmu()
    print(f"FMU: {path}")
    with Simulator(path) as sim:
        run = sim.run(t_end=args.time, series_dt=0.01)
    header = f"{'step':>4} {'t [s]':>9} {'alpha [rad]':>12} {'T [s]':>9} {'dX [m]':>9} " \
             f"{'v [m/s]':>9} {'dE [J]':>9} {'SR':>9} {'impulse [Ns]':>12}"
    print("Table I gait, co-simulation through fmpy; per-step descriptors:")
    print(header)
    for i, s in enumerate(run.steps, 1):
        print(f"{i:>4} {s['t_impact']:9.4f} {s['alpha']:12.8f} {s['T']:9.6f} {s['dX']:9.6f} "
              f"{s['v']:9.6f} {s['dE']:9.6f} {s['SR']:9.6f} {s['impulse_y']:12.6f}")
    if run.fell:
        print(f"the run ended early: {run.reason}")
    elif len(run.steps) > 2:
        drift = abs(run.steps[-1]["alpha"] - run.steps[0]["alpha"])
        print(f"The run starts on the 1-period gait of Table I, which is flip-unstable under this "
              f"model's heel strike (alpha has drifted by {drift:.1e} rad); `pvpdw gait` follows it "
              f"to the stable 2-period gait.")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    png = plot_run(run, out / "pvpdw_demo.png",
                   title=f"PVPDW biped, Table I, phi = 0.01 rad ({len(run.steps)} steps)")
    print(f"plot: {png}")
    return 1 if run.fell else 0


def add_parsers(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("build-fmu", help="build the FMU (co-simulation + model exchange)")
    p.add_argument("--out", help="where to write the FMU (default ./pvpdw_biped.fmu)")
    p.add_argument("--with-sources", action="store_true",
                   help="also put the C sources in sources/ (a source FMU)")
    p.add_argument("--reference", action="store_true",
                   help="also write <model>_ref.csv and <model>_ref.opt next to the FMU")
    p.set_defaults(func=cmd_build_fmu)
    p = sub.add_parser("demo", help="build the FMU if needed and simulate the Table I gait")
    p.add_argument("--time", type=_positive, default=30.0, help="simulated time in s (default 30)")
    p.add_argument("--out", default=".", help="folder for the plot (default .)")
    p.set_defaults(func=cmd_demo)


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be positive, got {text}")
    return value


# ---------------------------------------------------------------------------- entry point
class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit code 2
        print(f"pvpdw: error: {message}", file=sys.stderr)
        raise SystemExit(2)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="pvpdw", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for name in COMMAND_MODULES:
        module = sys.modules[__name__] if name == __name__ else importlib.import_module(name)
        module.add_parsers(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from pvpdw_cosim.fmu.build import BuildError
    try:
        return int(args.func(args) or 0)
    except (UserError, ValueError, BuildError, OSError) as e:
        msg = str(e).strip().splitlines()
        print(f"pvpdw: error: {msg[0] if msg else type(e).__name__}", file=sys.stderr)
        if len(msg) > 1 and isinstance(e, BuildError):
            print("\n".join(msg[1:]), file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("pvpdw: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    # run the module's own copy, so feature modules' UserError is the one caught here
    from pvpdw_cosim.cli import main as _main
    sys.exit(_main())
