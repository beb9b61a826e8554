"""Cell kinds besides the atlas's gait cell: the basin cell, walked from its grid point.

An atlas cell (atlas.row) is the gait at one parameter set, its start carried along the row.
A *basin* cell fixes the parameters and takes its start from the grid: the axes are
coordinates of the post-impact section theta2 = -theta1 (model/CONVENTIONS.md; the section of
the collocation and of the step-to-step controller's state s = (theta1, dtheta1, dtheta2)):

    alpha    = -theta1 = theta2 just after a heel strike (rad), the alpha_prev of the step
    dtheta1, dtheta2   the rates just after it (rad/s)

so a grid point is the post-impact state (-alpha, alpha, dtheta1, dtheta2). The coordinates
not on the grid take the values in the kind's `section` (the gait the cells should reach).
A cell walks as an atlas cell does (early settling, the same classes, atlas.row.Code) and
adds `attractor` (the class of the attractor reached: period k, 0 aperiodic, -1 fall, -3 no
gait) and `steps_to_settle` (the first step from which every post-impact state lies within
`period_tol` of the attractor's cycle; 0 on the cycle itself, -1 if no cycle is reached).

The kind is `Settings.cell`, plain JSON data, so it is stored with the grid, compared on
resume and sent with each task: {"kind": "basin", "period": k of the gait to reach,
"section": {coordinate: value},
"controller": None, {"name": "stepcontrol", "K": [3], "s_star": [3], "dphi_max": x} or
{"name": "energy", "values": {NAME: x}, "step_size": H, "fmu": {"model": M, "sha256": D}}}.
With the step-to-step controller (systems.stepcontrol), dphi = clip(-K (s - s_star)) of the
FMU's own law (stepcontrol.step_law) is set just after each heel strike from its post-impact
state and held over the step: the ideal step-to-step loop the gain is designed for, without
a co-simulation master's communication delay. With the energy-tracking controller the cell
walks the biped FMU and the controller FMU (its parameter values `values`) under the
package's master at communication step H (robustness.closed_loop.energy_cell_sim); a Dask
task ships the controller FMU's bytes with the biped's (`companion_fmus`; atlas.fmu_copies.companion).
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from pvpdw_cosim.errors import InputError

from .fmu_copies import companion

SECTION = ("alpha", "dtheta1", "dtheta2")
COORDINATES = SECTION            # every grid coordinate a cell kind defines
KINDS = ("basin",)
EXTRA = {"basin": {"attractor": np.int8, "steps_to_settle": np.int32}}
NEVER = -1                       # steps_to_settle of a cell that reaches no cycle
PLUS = ("theta1_plus", "theta2_plus", "dtheta1_plus", "dtheta2_plus")


def section_state(alpha: float, dtheta1: float, dtheta2: float) -> tuple[float, float, float, float]:
    """The post-impact state (theta1, theta2, dtheta1, dtheta2) of a section point."""
    return (-float(alpha), float(alpha), float(dtheta1), float(dtheta2))


def section_point(state: Sequence[float]) -> dict[str, float]:
    """The section coordinates of a post-impact state on the section (theta2 = -theta1)."""
    th1, _, w1, w2 = (float(v) for v in state)
    return {"alpha": -th1, "dtheta1": w1, "dtheta2": w2}


def check_coordinate(name: str, value: float) -> None:
    """A section coordinate's value: finite, |alpha| < pi/2 (InputError otherwise)."""
    if not math.isfinite(value):
        raise InputError(f"--grid {name}: {value!r} is not a finite number")
    if name == "alpha" and not abs(value) < math.pi / 2:
        raise InputError(f"--grid alpha: {value:g} rad is not a leg angle (|alpha| < pi/2)")


def check_cell(cell: Any) -> dict:
    """A cell kind's definition, checked (InputError naming the problem)."""
    if not isinstance(cell, Mapping) or cell.get("kind") not in KINDS:
        raise InputError(f"a cell kind is a mapping with kind one of {', '.join(KINDS)}, got {cell!r:.80}")
    section = cell.get("section")
    if not isinstance(section, Mapping) or sorted(section) != sorted(SECTION):
        raise InputError(f"a basin cell's section gives {', '.join(SECTION)}, got {section!r:.80}")
    for name, v in section.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise InputError(f"section {name} must be a number, got {v!r:.40}")
        check_coordinate(name, float(v))
    ctrl = check_controller(cell.get("controller"))
    period = cell.get("period")
    if isinstance(period, bool) or not isinstance(period, int) or period < 1:
        raise InputError(f"a basin cell's period (of the gait to reach) is a whole number >= 1, got {period!r:.40}")
    return {"kind": cell["kind"], "period": period, "section": {k: float(section[k]) for k in SECTION},
            "controller": ctrl}


def check_controller(ctrl: Any) -> dict | None:
    """A basin cell's controller (None, stepcontrol's law or the energy system), checked."""
    if ctrl is None:
        return None
    name = ctrl.get("name") if isinstance(ctrl, Mapping) else None
    if name == "energy":
        return _check_energy(ctrl)
    if name != "stepcontrol":
        raise InputError(f"a basin's controller is None, the step-to-step law or the energy system, got {ctrl!r:.80}")
    for key, n in (("K", 3), ("s_star", 3)):
        v = np.asarray(ctrl.get(key, ()), dtype=float)
        if v.shape != (n,) or not np.all(np.isfinite(v)):
            raise InputError(f"the controller's {key} is {n} finite numbers, got {ctrl.get(key)!r:.60}")
    from pvpdw_cosim.systems.stepcontrol import check_dphi_max
    check_dphi_max(ctrl.get("dphi_max"))
    return {"name": "stepcontrol", "K": [float(x) for x in ctrl["K"]],
            "s_star": [float(x) for x in ctrl["s_star"]], "dphi_max": float(ctrl["dphi_max"])}


def _check_energy(ctrl: Mapping) -> dict:
    from pvpdw_cosim.systems.energy_track import CONTROLLER, table
    from pvpdw_cosim.systems.master import MAX_COMM_STEP
    values, h, fmu = ctrl.get("values"), ctrl.get("step_size"), ctrl.get("fmu")
    t = table()
    if not isinstance(values, Mapping) or not values:
        raise InputError(f"the energy controller's values are a mapping NAME -> number, got {values!r:.60}")
    for name, v in values.items():
        if name not in t.names("parameter"):
            raise InputError(f"the energy controller has no parameter {name!r:.40}")
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise InputError(f"the energy controller's {name} must be a finite number, got {v!r:.40}")
        problem = t[name].check(float(v))
        if problem:
            raise InputError(problem)
    if isinstance(h, bool) or not isinstance(h, (int, float)) or not 0 < h <= MAX_COMM_STEP:
        raise InputError(f"the energy system's step_size is a number of s in (0, {MAX_COMM_STEP:g}], got {h!r:.40}")
    if not isinstance(fmu, Mapping) or fmu.get("model") != CONTROLLER or not _is_digest(fmu.get("sha256")):
        raise InputError(f"the energy controller's fmu is {{model: {CONTROLLER}, sha256: its digest}}, got {fmu!r:.80}")
    return {"name": "energy", "values": {k: float(v) for k, v in values.items()}, "step_size": float(h),
            "fmu": {"model": CONTROLLER, "sha256": fmu["sha256"]}}


def _is_digest(text: object) -> bool:
    return isinstance(text, str) and len(text) == 64 and all(c in "0123456789abcdef" for c in text)


def companion_fmus(cell: Mapping | None) -> dict[str, Path]:
    """The FMUs besides the biped's that the cells of kind `cell` run (digest -> this
    machine's file): what a Dask task ships with the biped's bytes."""
    ctrl = cell.get("controller") if cell else None
    if not ctrl or ctrl["name"] != "energy":
        return {}
    fmu = ctrl["fmu"]
    return {fmu["sha256"]: companion(fmu["model"], fmu["sha256"])}


def extra_scalars(cell: Mapping | None) -> dict[str, Any]:
    """The per-cell variables a kind adds to the atlas's (none for the gait cell)."""
    return {} if cell is None else EXTRA[cell["kind"]]


def steps_to_settle(states: Sequence[Sequence[float]], cycle: Sequence[Sequence[float]],
                    eps: float) -> int:
    """The first index i from which every state lies within `eps` (max norm) of a point of
    `cycle`; NEVER when the last does not."""
    x = np.asarray(states, dtype=float)
    c = np.asarray(cycle, dtype=float)
    d = np.abs(x[:, None, :] - c[None, :, :]).max(axis=2).min(axis=1)
    far = np.flatnonzero(d > eps)
    if far.size and far[-1] == len(x) - 1:
        return NEVER
    return int(far[-1]) + 1 if far.size else 0


def step_control(sim, start: Sequence[float], ctrl: Mapping):
    """The per-step schedule of the step-to-step loop: step k's dphi from the post-impact
    state that begins it (the start for k = 0, the FMU's outputs after strike k)."""
    from pvpdw_cosim.systems.stepcontrol import law_values, step_law
    law = step_law(law_values(ctrl["K"], ctrl["s_star"], ctrl["dphi_max"]))

    def schedule(k: int) -> dict[str, float]:
        x = start if k == 0 else sim.get(PLUS)
        return {"dphi": law([x[0], x[2], x[3]])}
    return schedule


def start_state(params: Mapping[str, float], cell: Mapping) -> tuple[float, float, float, float]:
    """Where a basin cell starts: its grid coordinates in `params`, the others the section's."""
    return section_state(**(dict(cell["section"]) | {k: float(v) for k, v in params.items() if k in SECTION}))


def compute_cell(sim, params: Mapping[str, float], settings, walk) -> dict:
    """A basin cell: `params` holds the robot's parameters and the cell's grid coordinates;
    `walk` is atlas.row.walk (passed in: row imports this module)."""
    cell = settings.cell
    robot = {k: v for k, v in params.items() if k not in SECTION}
    start = start_state(params, cell)
    ctrl = cell.get("controller")
    if ctrl and ctrl["name"] == "energy":
        from pvpdw_cosim.robustness.closed_loop import energy_cell_sim
        with energy_cell_sim(sim.path, robot, ctrl) as system:
            out = walk(system, robot, start, settings, keep_states=True)
    else:
        schedule = step_control(sim, start, ctrl) if ctrl else None
        out = walk(sim, robot, start, settings, schedule=schedule, keep_states=True)
    states = [start, *out.pop("states")]
    code = int(out["period"])
    out["attractor"] = code
    out["steps_to_settle"] = steps_to_settle(states, states[-code:], settings.period_tol) \
        if code > 0 else NEVER
    return out
