"""`pvpdw`: a thin command line over the package's Python API.

Each module here adds its subcommands with `add_parsers(subparsers)` and imports its feature
only inside the handlers, so building the parser stays cheap. A handler takes the parsed
arguments and returns the exit status. Errors the user can fix (`pvpdw_cosim.errors`,
ValueError, OSError) end the program with one line `pvpdw: error: ...` and status 2; Ctrl-C
with `pvpdw: interrupted` and status 130. Status 1 is a result, not an error: the biped fell.
"""
from __future__ import annotations

import argparse
import importlib
import os
import sys

# modules that add subcommands, in the order they appear in --help
COMMAND_MODULES = ("fmu", "steady", "periodic", "curves", "atlas", "systems", "walkers", "robustness", "energy",
                   "lyapunov", "checks", "bench")

USER_ERROR = 2
INTERRUPTED = 130


class Parser(argparse.ArgumentParser):
    """Usage errors as one line and status 2."""

    def error(self, message: str) -> None:
        print(f"pvpdw: error: {message}", file=sys.stderr)
        raise SystemExit(USER_ERROR)


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(prog="pvpdw", description="The PVPDW biped of Asano & Luo: FMU, gaits, "
                    "sweeps, periodic gaits and bifurcations.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser,
                                metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(f"{__name__}.{name}").add_parsers(sub)
    return parser


def _one_line(e: BaseException) -> str:
    lines = str(e).strip().splitlines()
    return lines[0] if lines else type(e).__name__


def main(argv: list[str] | None = None) -> int:
    from pvpdw_cosim.errors import BuildError, PvpdwError
    try:
        args = build_parser().parse_args(argv)
        from pvpdw_cosim.cli.args import apply_preset
        apply_preset(args)
        return int(args.func(args) or 0)
    except (PvpdwError, ValueError, OSError) as e:
        if isinstance(e, BrokenPipeError):   # `pvpdw gait | head`: the reader left
            _quiet_stdout()
            return 0
        print(f"pvpdw: error: {_one_line(e)}", file=sys.stderr)
        lines = str(e).strip().splitlines()
        if isinstance(e, BuildError) and len(lines) > 1:   # the compiler's last lines
            print("\n".join(lines[1:]), file=sys.stderr)
        return USER_ERROR
    except KeyboardInterrupt:
        return exit_status(interrupted=True)


def exit_status(interrupted: bool) -> int:
    """0, or after Ctrl-C the line `pvpdw: interrupted` and 130 (what was done is kept)."""
    if not interrupted:
        return 0
    print("pvpdw: interrupted", file=sys.stderr)
    return INTERRUPTED


def _quiet_stdout() -> None:
    """After a broken pipe, send what is left of stdout nowhere (no second error at exit)."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):
        pass
