"""Basins of attraction on the post-impact section, computed on the atlas's engine.

A basin map is an atlas (pvpdw_cosim.atlas: Dask, the Zarr store, resume, the lock) of basin
cells (atlas.cells): its axes are section coordinates (alpha, dtheta1, dtheta2), every cell
walks from its own grid point with the parameters fixed, and stores the class of the attractor
it reaches (`attractor`, the atlas's row.Code: period k, 0 aperiodic, -1 fall) and
`steps_to_settle`. Coordinates not on the grid are fixed by `section` or take the values of
the gait the cells should reach: the open loop's stable gait (the smallest stable period, as
`pvpdw gsn` finds it: for Table I the 2-period gait), or with a controller (robustness.walker.
CONTROLLERS: the step-to-step law, the energy-tracking controller FMU) the 1-period gait it
holds. The store's summary.json gives each class's basin fraction.
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from pvpdw_cosim import params as parameters
from pvpdw_cosim.atlas.cells import SECTION, check_coordinate, section_point, section_state
from pvpdw_cosim.atlas.grid import Grid, Settings, parse_axis
from pvpdw_cosim.errors import InputError

from .walker import check_controller


@dataclass(frozen=True)
class Reference:
    """The gait a basin's cells should reach, its section point and the controller's data."""

    period: int
    section: dict[str, float]
    controller: dict | None

    def to_dict(self) -> dict:
        return {"period": self.period, "section": dict(self.section), "controller": self.controller}


def reference(params: Mapping[str, object] | None = None, controller: str = "none") -> Reference:
    """The open loop's stable gait (robustness.gsn.stable_gait), or the 1-period gait the
    step-to-step controller (systems.stepcontrol.design) or the energy-tracking controller
    (closed_loop.energy_cell) holds, at `params`."""
    if check_controller(controller) == "energy":
        from .closed_loop import energy_cell
        state_plus, cell = energy_cell(params)
        return Reference(1, section_point(state_plus), cell)
    if controller == "stepcontrol":
        from pvpdw_cosim.systems.stepcontrol import design
        c = design(params)
        return Reference(1, section_point(c.gait.state_plus),
                         {"name": "stepcontrol", "K": [float(k) for k in c.K],
                          "s_star": [float(s) for s in c.s_star], "dphi_max": float(c.dphi_max)})
    from pvpdw_cosim.robustness.gsn import stable_gait
    gait, _ = stable_gait(params)
    return Reference(gait.k, section_point(gait.state_plus), None)


def parse_section(sets: Sequence[str] | None, on_grid: Sequence[str],
                  option: str = "--set") -> dict[str, float]:
    """--set NAME=V of section coordinates (not on the grid) -> {name: value}."""
    out: dict[str, float] = {}
    for item in sets or []:
        name, sep, text = str(item).partition("=")
        name = name.strip()
        if not sep or not text.strip():
            raise InputError(f"{option} expects NAME=VALUE, got {item!r}")
        if name not in SECTION:
            raise InputError(f"{option} {name}: a basin's coordinates are {', '.join(SECTION)}; "
                             "give robot parameters with --param")
        if name in on_grid:
            raise InputError(f"{name} is on the grid and cannot also be {option}")
        if name in out:
            raise InputError(f"{option} {name} is given twice")
        try:
            value = float(text)
        except ValueError:
            raise InputError(f"{option} {name}: {text.strip()!r} is not a number") from None
        check_coordinate(name, value)
        out[name] = value
    return out


def basin_grid(grids: Sequence[str], sets: Sequence[str] | None = None,
               params: Mapping[str, object] | None = None, ref: Reference | None = None,
               controller: str = "none", settings: Settings | None = None) -> tuple[Grid, Reference]:
    """The basin map's Grid (its cell kind in `settings.cell`) and the reference gait. The
    grid is checked before the gait is solved for."""
    if isinstance(grids, (str, bytes)) or not isinstance(grids, Sequence) or not 2 <= len(grids) <= 3:
        raise InputError(f"a basin maps two or three section coordinates ({', '.join(SECTION)}): "
                         f"give two or three --grid, got {grids!r:.80}")
    axes = tuple(parse_axis(g, SECTION) for g in grids)
    section = parse_section(sets, [a.name for a in axes])
    fixed = parameters.check(params)
    ref = ref or reference(fixed, controller)
    point = ref.section | section
    base = settings or Settings()
    cell = {"kind": "basin", "period": ref.period, "section": point, "controller": ref.controller}
    kw = base.to_dict() | {"cell": cell}
    return Grid(axes, fixed, None, Settings.from_dict(kw)), ref   # keeps lyapunov_steps = 0


def run_basin(grids: Sequence[str], out: str | Path, sets: Sequence[str] | None = None,
              params: Mapping[str, object] | None = None, controller: str = "none",
              settings: Settings | None = None, ref: Reference | None = None, **run) -> dict:
    """Compute (or with resume=True complete) the basin map into the store `out` (`ref`: the
    reference gait, if already known); keyword arguments as for atlas.run.run_atlas.
    Returns {"reference", "summary", "run"}."""
    from pvpdw_cosim.atlas.run import run_atlas
    from pvpdw_cosim.atlas.store import Store
    grid, ref = basin_grid(grids, sets, params, ref, controller, settings)
    start = section_state(**grid.settings.cell["section"])
    s = run_atlas(grid, out, start=start, **run)
    summary = Store(out, writable=False).summary()
    return {"reference": ref.to_dict(), "summary": summary, "run": s.to_dict()}


def fractions(summary: Mapping) -> dict[str, float]:
    """class label -> basin fraction (of the cells computed), from a store's summary."""
    return {label: c["fraction"] for label, c in summary["classes"].items()}


def describe(result: Mapping) -> list[str]:
    """Text lines of a run_basin result: the reference, each attractor's fraction, the time."""
    ref, summ, run = result["reference"], result["summary"], result["run"]
    point = ", ".join(f"{k} = {v:.6g}" for k, v in ref["section"].items())
    lines = [f"basin of the {'closed' if ref['controller'] else 'open'} loop: the "
             f"{ref['period']}-period gait is at {point}",
             f"  {summ['cells_computed']} of {summ['cells']} cells computed:"]
    for label, c in summ["classes"].items():
        lines.append(f"    {label}: {c['cells']} cells, fraction {c['fraction']:.4f}")
    wall = run["wall_s"]
    lines.append(f"  {run['rows_computed']} rows computed ({run['where']}) in {wall:.1f} s"
                 if math.isfinite(wall) else f"  {run['where']}")
    return lines
