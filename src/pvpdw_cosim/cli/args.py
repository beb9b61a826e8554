"""Argument types and shared options of the `pvpdw` subcommands.

A type function raises argparse.ArgumentTypeError; argparse turns it into the one-line
usage error `pvpdw <command>: error: argument --x: ...` (exit status 2).
"""
from __future__ import annotations

import argparse
import math
from pathlib import Path

from pvpdw_cosim.errors import InputError

# the FMUs the package builds (pvpdw_cosim.systems.controllers.MODELS; tests/test_layout.py
# holds the two equal): a literal here, so building the parser imports no feature
FMU_MODELS = ("biped", "pvpdw_law", "stepcontrol", "energytrack")


def number(text: str) -> float:
    """A finite number."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
    return value


def positive(text: str) -> float:
    """A finite number > 0."""
    value = number(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be positive, got {text}")
    return value


def non_negative(text: str) -> float:
    value = number(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text}")
    return value


def tolerance(text: str) -> float:
    """The FMU solver's tolerance, within the range of the variable table's `tol`."""
    from pvpdw_cosim.params import convert
    value = number(text)
    try:
        return float(convert("tol", value))
    except InputError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def count(text: str) -> int:
    """A whole number >= 0."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text}")
    return value


def positive_int(text: str) -> int:
    """A whole number >= 1."""
    value = count(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {text}")
    return value


def period(text: str) -> int:
    """A gait period: a power of 2."""
    k = positive_int(text)
    if k & (k - 1):
        raise argparse.ArgumentTypeError(f"must be a power of 2 (1, 2, 4, ...), got {k}")
    return k


def state(text: str) -> tuple[float, ...]:
    """A post-impact state TH1,TH2,DTH1,DTH2."""
    parts = [p for p in text.replace(",", " ").split() if p]
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not 4 numbers") from None
    if len(values) != 4 or not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(
            f"need 4 finite numbers theta1,theta2,dtheta1,dtheta2, got {text!r}")
    return values


def numbers(text: str) -> list[float]:
    """A comma-separated list of finite numbers."""
    try:
        values = [float(p) for p in text.split(",") if p.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a comma-separated list of numbers") from None
    if not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f"{text!r}: every value must be finite")
    return values


def parameters(items: list[str] | None, option: str = "--param") -> dict[str, float | bool]:
    """NAME=VALUE items, checked against the variable table (InputError names the problem)."""
    from pvpdw_cosim.params import parse_assignments
    return parse_assignments(items, option)


def value_sets(items: list[str] | None, option: str = "--set") -> list[dict[str, float]]:
    """['R=0.3,0.4', 'phi=0.01'] -> [{'R': 0.3, 'phi': 0.01}, {'R': 0.4, 'phi': 0.01}]."""
    import itertools
    names, choices = [], []
    for item in items or []:
        name, sep, values = item.partition("=")
        name = name.strip()
        if not sep or not name or not values.strip():
            raise InputError(f"{option} expects NAME=VALUE[,VALUE...], got {item!r}")
        if name in names:
            raise InputError(f"{option} {name} is given twice; list its values with commas")
        names.append(name)
        choices.append([v.strip() for v in values.split(",")])
    combos = []
    for combo in itertools.product(*choices):
        checked = parameters([f"{k}={v}" for k, v in zip(names, combo)], option)
        combos.append(checked)
    return combos


def add_param(p: argparse.ArgumentParser, help_text: str | None = None) -> None:
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help=help_text or "set a model parameter or setting (m m_T a b l_T I I_T R "
                                     "psi phi gamma g, pvpdw_on y_hip_min tol); repeatable, "
                                     "overrides --preset")
    add_preset(p)


def add_preset(p: argparse.ArgumentParser) -> None:
    """--preset NAME: a named walker of model/presets.toml (its parameters and start state),
    applied by `apply_preset` before the command runs."""
    p.add_argument("--preset", default=None, metavar="NAME",
                   help="start from a named walker's parameters (table1, table1-slope, compass-gait, "
                        "simplest-walker; model/presets.toml) and its start state; --param "
                        "overrides single values")


def apply_preset(args: argparse.Namespace) -> None:
    """Turn --preset NAME into --param items placed before the user's (who override them by
    name) and, for a command with --state not given, into the start state."""
    name = getattr(args, "preset", None)
    if name is None:
        return
    from pvpdw_cosim import presets
    preset = presets.get(name)
    given = {str(item).partition("=")[0].strip() for item in args.param}
    args.param = [f"{k}={v!r}" for k, v in preset.params.items() if k not in given] + list(args.param)
    if getattr(args, "state", False) is None:
        args.state = preset.state


def output_dir(path: str | Path) -> Path:
    """A folder the command will write into: made now and probed, so an unwritable place is
    refused before the work starts, not after it."""
    from pvpdw_cosim.cache import writable_folder
    folder = Path(path)
    try:
        return writable_folder(folder)
    except OSError as e:
        raise InputError(f"cannot write into {folder}: {e.strerror or e}") from None


def output_file(path: str | Path, suffixes: tuple[str, ...] = ()) -> Path:
    """A file the command will write: not a folder, with one of `suffixes`, in a folder that
    can be written (checked before the work starts)."""
    out = Path(path)
    if out.is_dir():
        raise InputError(f"{out} is a folder; give a file name" + (f" ending in {suffixes[0]}" if suffixes else ""))
    if suffixes and out.suffix.lower() not in suffixes:
        raise InputError(f"{out}: the file name must end in {' or '.join(suffixes)}")
    output_dir(out.parent if str(out.parent) else ".")
    return out
