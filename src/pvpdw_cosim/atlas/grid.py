"""An atlas's definition as plain data: the grid axes, the fixed parameters, the settings.

`--grid NAME=START:STOP:N` gives N values from START to STOP inclusive, `--grid
NAME=V1,V2,...` a list; at least two parameters, each with at least two strictly monotone
values. Values are rounded to 12 digits, as a sweep's are, so a grid value and the same
value of `pvpdw sweep` are the same float. Everything is checked here, before any work
starts, and a problem is one `InputError` naming it.

The states are carried along one axis (`along`, by default the first grid): the cells that
share the values of all other axes form a row, one task.
"""
from __future__ import annotations

import itertools
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field

from pvpdw_cosim import params as parameters
from pvpdw_cosim.errors import InputError
from pvpdw_cosim.params import convert
from pvpdw_cosim.simulate import DEFAULT_TOL

from .cells import COORDINATES, check_cell, check_coordinate

MAX_VALUES = 100_000   # per axis: far beyond any map one would compute
MAX_CELLS = 10_000_000  # a grid's total: its store's template alone is gigabytes beyond
LARGE_CELLS = 250_000   # above this a map must be asked for as large (hours of work)


@dataclass(frozen=True)
class Axis:
    """One grid parameter and its values, in the order the states are carried."""

    name: str
    values: tuple[float, ...]

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or self.name not in (*parameters.robot_names(), *COORDINATES):
            raise InputError(f"a grid axis is a robot parameter ({', '.join(parameters.robot_names())}) "
                             f"or a cell coordinate ({', '.join(COORDINATES)}), got {self.name!r:.40}")
        try:
            values = tuple(float(v) for v in self.values)
        except (TypeError, ValueError):
            raise InputError(f"--grid {self.name}: the values must be numbers, got {self.values!r:.80}") from None
        if any(isinstance(v, bool) for v in self.values) or not all(math.isfinite(v) for v in values):
            raise InputError(f"--grid {self.name}: the values must be finite numbers, got {self.values!r:.80}")
        if len(values) < 2 or len(values) > MAX_VALUES:
            raise InputError(f"--grid {self.name}: a grid axis has 2 to {MAX_VALUES} values, got {len(values)}")
        steps = [b - a for a, b in zip(values, values[1:], strict=False)]
        if not (all(d > 0 for d in steps) or all(d < 0 for d in steps)):
            raise InputError(f"--grid {self.name}: the values must be strictly increasing or decreasing")
        object.__setattr__(self, "values", values)

    def __len__(self) -> int:
        return len(self.values)


def _fmt(x: float) -> str:
    return f"{x:g}"


def _round(x: float) -> float:
    return round(x, 12) + 0.0


def parse_axis(text: str, coordinates: Sequence[str] = (), single: str = "fix a single value with --set") -> Axis:
    """'l_T=-0.3:0.5:100' or 'R=0.3,0.35,0.4' -> Axis (checked; InputError otherwise).
    `coordinates`: the cell kind's coordinates (atlas.cells), mapped instead of parameters;
    `single`: how the caller's command takes one value instead, said when only one is given."""
    name, sep, spec = str(text).partition("=")
    name, spec = name.strip(), spec.strip()
    if not sep or not name or not spec:
        raise InputError(f"--grid expects NAME=START:STOP:N or NAME=V1,V2,..., got {text!r}")
    if coordinates and name not in coordinates:
        raise InputError(f"--grid {name}: not a coordinate of this map ({', '.join(coordinates)})")
    if not coordinates and name not in parameters.robot_names():
        parameters.variable(name)   # an unknown name: the parameters' own message
        raise InputError(f"--grid {name}: only robot parameters can be mapped "
                         f"({', '.join(parameters.robot_names())}); give settings as options")
    if ":" in spec:
        parts = [p.strip() for p in spec.split(":")]
        if len(parts) != 3 or not all(parts):
            raise InputError(f"--grid {name}={spec}: a range is START:STOP:N")
        start, stop = (_number(name, p) for p in parts[:2])
        try:
            n = int(parts[2])
        except ValueError:
            raise InputError(f"--grid {name}={spec}: N = {parts[2]!r} is not a whole number") from None
        if n < 2:
            raise InputError(f"--grid {name}={spec}: N must be at least 2, got {n}")
        if n > MAX_VALUES:
            raise InputError(f"--grid {name}={spec}: N = {n} is more than {MAX_VALUES}")
        if start == stop:
            raise InputError(f"--grid {name}={spec}: START and STOP are both {_fmt(start)}")
        values = [start] + [_round(start + (stop - start) * i / (n - 1)) for i in range(1, n - 1)] + [stop]
    else:
        values = [_number(name, p.strip()) for p in spec.split(",") if p.strip()]
        if len(values) < 2:
            raise InputError(f"--grid {name}={spec}: a grid needs at least two values ({single})")
    if len(set(values)) != len(values):
        raise InputError(f"--grid {name}={spec}: a value is given twice")
    if len(values) > MAX_VALUES:
        raise InputError(f"--grid {name}={spec}: {len(values)} values, more than {MAX_VALUES}")
    for v in (min(values), max(values)):   # a parameter's range is an interval: the ends suffice
        check_coordinate(name, v) if coordinates else parameters.convert(name, v)
    return Axis(name, tuple(float(v) for v in values))


def _number(name: str, text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise InputError(f"--grid {name}: {text!r} is not a number") from None
    if not math.isfinite(value):
        raise InputError(f"--grid {name}: {text!r} is not a finite number")
    return _round(value)


def _opt(name: str) -> str:
    return "--" + name.replace("_", "-")


@dataclass(frozen=True)
class Settings:
    """How each cell is simulated and classified (see atlas.settle)."""

    tol: float = DEFAULT_TOL        # the FMU's solver tolerance (its table default)
    period_tol: float = 1e-6        # steady.period.detect_period's tolerance
    early: bool = True              # end the transient when the states repeat
    settle_tol: float = 1e-10       # estimated distance to the cycle that ends the transient
    max_transient: int = 300        # cap of the transient (early) / the transient (fixed)
    record: int = 32                # steps classified after a transient that did not settle
    record_cycles: int = 2          # cycles recorded after an early-settled transient
    cell: Mapping | None = None     # another cell kind's definition (atlas.cells); None: the gait
    lyapunov_steps: int = 0         # steps of an aperiodic cell's Lyapunov exponent (0: none, the default)

    def __post_init__(self) -> None:
        if self.cell is not None:
            object.__setattr__(self, "cell", check_cell(self.cell))
        for name in ("tol", "period_tol", "settle_tol"):
            x = getattr(self, name)
            if isinstance(x, bool) or not isinstance(x, (int, float)) or not (math.isfinite(x) and x > 0):
                raise InputError(f"{_opt(name)} must be a positive number, got {x!r}")
            object.__setattr__(self, name, float(x))
        convert("tol", self.tol)   # the FMU's own range for its solver tolerance
        if not isinstance(self.early, bool):
            raise InputError(f"early must be True or False, got {self.early!r}")
        if self.cell is not None and not self.early:
            raise InputError("a basin's cells settle early: no fixed transient")
        for name, least in (("max_transient", 0), ("record", 2), ("record_cycles", 2),
                            ("lyapunov_steps", 0)):
            x = getattr(self, name)
            if isinstance(x, bool) or not isinstance(x, int) or x < least:
                raise InputError(f"{_opt(name)} must be a whole number >= {least}, got {x!r}")
        from pvpdw_cosim.robustness.lyapunov import MAX_STEPS as MOST
        if self.lyapunov_steps > MOST:
            raise InputError(f"--lyapunov-steps must be at most {MOST}, got {self.lyapunov_steps}")
        # the longest run of a cell (row.compute_cell) must fit in one FMU run
        from pvpdw_cosim.simulate import MAX_STEPS
        if self.longest_run() > MAX_STEPS:
            raise InputError(f"--max-transient {self.max_transient} with --record {self.record} and "
                             f"--record-cycles {self.record_cycles}: a cell would walk up to "
                             f"{self.longest_run()} steps, more than one run holds ({MAX_STEPS})")

    def longest_run(self) -> int:
        """The most steps one cell walks: the transient's cap and what is recorded after it."""
        from pvpdw_cosim.steady.period import MAX_PERIOD
        return self.max_transient + max(self.record, (self.record_cycles + 1) * MAX_PERIOD)

    def to_dict(self) -> dict:
        """The fields; `cell` and `lyapunov_steps` only when set, so a store made without
        them (or before them) has the same settings as one made with them off."""
        return {k: getattr(self, k) for k in self.__dataclass_fields__
                if (k != "cell" or self.cell is not None) and (k != "lyapunov_steps" or self.lyapunov_steps)}

    @classmethod
    def from_dict(cls, d: Mapping) -> Settings:
        """The Settings of `to_dict` (a missing `lyapunov_steps` is 0: a store without it)."""
        return cls(**{"lyapunov_steps": 0, **d})

    @property
    def coordinates(self) -> tuple[str, ...]:
        """The grid coordinates of the cell kind (none for the gait cell: parameters)."""
        return () if self.cell is None else COORDINATES


@dataclass(frozen=True)
class Grid:
    """The axes (command-line order), the carried axis, fixed parameters and settings."""

    axes: tuple[Axis, ...]
    fixed: Mapping[str, float] = field(default_factory=dict)
    along: str | None = None
    settings: Settings = field(default_factory=Settings)

    def __post_init__(self) -> None:
        if not isinstance(self.axes, (tuple, list)) or not all(isinstance(a, Axis) for a in self.axes):
            raise InputError(f"axes must be a sequence of Axis (parse_axis), got {self.axes!r:.80}")
        object.__setattr__(self, "axes", tuple(self.axes))
        if not isinstance(self.fixed, Mapping):
            raise InputError(f"fixed must be a mapping of parameter values, got {self.fixed!r:.80}")
        if not isinstance(self.settings, Settings):
            raise InputError(f"settings must be a Settings, got {self.settings!r:.80}")
        if self.along is not None and not isinstance(self.along, str):
            raise InputError(f"along must be a parameter name, got {self.along!r:.80}")
        names = [a.name for a in self.axes]
        coords = self.settings.coordinates
        odd = next((n for n in names if (n in coords) != bool(coords)), None)
        if odd:
            raise InputError(f"--grid {odd}: " + (f"not a coordinate of this map ({', '.join(coords)})"
                             if coords else "a cell coordinate, not a robot parameter"))
        if len(self.axes) < 2:
            raise InputError(f"an atlas maps at least two parameters: give two or more --grid "
                             f"(got {len(self.axes)}; `pvpdw sweep` does one)")
        dup = next((n for n in names if names.count(n) > 1), None)
        if dup:
            raise InputError(f"--grid {dup} is given twice")
        fixed = dict(parameters.check(self.fixed))
        both = sorted(set(fixed) & set(names))
        if both:
            raise InputError(f"{both[0]} is on the grid and cannot also be --set")
        if "tol" in fixed:
            raise InputError("give the solver tolerance with --tol, not --set tol")
        object.__setattr__(self, "fixed", dict(sorted(fixed.items())))
        along = self.along or names[0]
        if along not in names:
            raise InputError(f"--along {along}: not a grid parameter ({', '.join(names)})")
        object.__setattr__(self, "along", along)
        cells = math.prod(len(a) for a in self.axes)
        if cells > MAX_CELLS:
            raise InputError(f"the grid has {cells} cells ({' x '.join(str(len(a)) for a in self.axes)}), "
                             f"more than an atlas holds ({MAX_CELLS}); map it in parts")
        # every range holds at each value; R < a + b is linear, so the box's corners suffice
        for corner in self.corners():
            parameters.robot(self.fixed | corner)

    # -------------------------------------------------------------- shape
    @property
    def names(self) -> list[str]:
        return [a.name for a in self.axes]

    @property
    def parameter_axes(self) -> tuple[Axis, ...]:
        """The axes that are robot parameters (all but a cell kind's coordinates)."""
        return tuple(a for a in self.axes if a.name not in self.settings.coordinates)

    def corners(self) -> list[dict[str, float]]:
        """The corners of the box of the parameter axes (one empty corner if there are none)."""
        axes = self.parameter_axes
        return [dict(zip([a.name for a in axes], c, strict=True))
                for c in itertools.product(*[(a.values[0], a.values[-1]) for a in axes])]

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(len(a) for a in self.axes)

    def axis(self, name: str) -> Axis:
        return self.axes[self.names.index(name)]

    @property
    def along_axis(self) -> Axis:
        return self.axis(self.along)

    @property
    def row_axes(self) -> tuple[Axis, ...]:
        """The axes a row is fixed on (all but `along`), in command-line order."""
        return tuple(a for a in self.axes if a.name != self.along)

    @property
    def n_rows(self) -> int:
        return math.prod(len(a) for a in self.row_axes)

    @property
    def n_cells(self) -> int:
        return math.prod(self.shape)

    def rows(self) -> list[tuple[int, ...]]:
        """All row indices (over `row_axes`), each after its parent (lexicographic order)."""
        return list(itertools.product(*[range(len(a)) for a in self.row_axes]))

    @staticmethod
    def parent(row: Sequence[int]) -> tuple[int, ...] | None:
        """The row whose first cell seeds this row's first cell: the last nonzero index one
        lower. A neighbour (one index differs by one); the rows form a tree rooted at
        (0, ..., 0) of depth sum(n - 1), so with several row axes many rows can start at once."""
        row = tuple(row)
        nonzero = [i for i, v in enumerate(row) if v]
        if not nonzero:
            return None
        j = nonzero[-1]
        return row[:j] + (row[j] - 1,) + row[j + 1:]

    def row_params(self, row: Sequence[int]) -> dict[str, float]:
        """The fixed parameters and the row's values of the row axes."""
        return dict(self.fixed) | {a.name: a.values[i] for a, i in zip(self.row_axes, row, strict=True)}

    def robot_params(self) -> dict[str, float | bool]:
        """Every robot parameter at the grid's first cell (the grid axes vary from it)."""
        return parameters.robot(self.fixed | {a.name: a.values[0] for a in self.parameter_axes})

    def to_dict(self) -> dict:
        return {"axes": {a.name: list(a.values) for a in self.axes}, "along": self.along,
                "fixed": dict(self.fixed), "settings": self.settings.to_dict()}

    @classmethod
    def from_dict(cls, d: Mapping) -> Grid:
        """The Grid of `to_dict` (InputError when `d` is not one)."""
        try:
            return cls(tuple(Axis(n, tuple(v)) for n, v in d["axes"].items()), d["fixed"], d["along"],
                       Settings.from_dict(d["settings"]))
        except (KeyError, TypeError, AttributeError) as e:
            raise InputError(f"not a grid description ({type(e).__name__}: {e})") from None


def parse_grid(grids: Iterable[str] | None, sets: Iterable[str] | None = None,
               along: str | None = None, settings: Settings | None = None) -> Grid:
    """A Grid from --grid and --set texts (InputError names the first problem)."""
    for name, texts in (("--grid", grids), ("--set", sets)):
        if texts is not None and (isinstance(texts, (str, bytes)) or not isinstance(texts, Iterable)):
            raise InputError(f"{name} takes a list of texts, got {texts!r:.60}")
    settings = settings or Settings()
    axes = tuple(parse_axis(g, settings.coordinates) for g in grids or [])
    fixed = parameters.parse_assignments(sets, "--set")
    return Grid(axes, fixed, along, settings)
