"""Model parameter vectors for the periodic-gait tools, validated against the variable table.

The CasADi model takes p in `load().model_parameters` order with defaults from the table's
`start` values; everything in this package builds p through `parameter_vector`, so a name or
range error is reported once, in the table's own words.
"""
from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from pvpdw_cosim.model.variables import Variable, load, parameter_values


def parameter_names() -> list[str]:
    """Names of the entries of p, in order."""
    return [v.name for v in load().model_parameters]


def parameter(name: str) -> Variable:
    """The table row of model parameter `name`; ValueError if it is not one."""
    table = load()
    names = parameter_names()
    if name not in names:
        raise ValueError(f"unknown parameter {name!r}; known: {', '.join(names)}")
    return table[name]


def index(name: str) -> int:
    """Position of parameter `name` in p."""
    parameter(name)
    return parameter_names().index(name)


def check(name: str, value: float) -> float:
    """Return `value` if it is allowed for parameter `name`, else raise ValueError."""
    why = parameter(name).check(float(value))
    if why:
        raise ValueError(why)
    return float(value)


def parameter_vector(overrides: Mapping[str, float] | None = None) -> np.ndarray:
    """p with the table defaults, `overrides` applied and checked (also R < a + b)."""
    return np.array([float(v) for v in parameter_values(overrides).values()])
