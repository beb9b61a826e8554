"""Robustness of a controlled walker: the biped with a controller FMU, run by the package's
master (pvpdw_cosim.systems.master), behind the Simulator's `run`/`run_steps` interface
(SystemSim), so gsn.fmu_gsn, limits.step_limits, the basin cells and the rough-terrain walks
measure it unchanged.

Systems: "stepcontrol" (the catalog's `stabilized` system) and "energy" (the
energy-tracking controller, systems/energy_track.py). Both hold the 1-period gait of the
parameters; the floor step of heel strike k is the biped's input dh, set at the first
communication point after strike k - 1 (the start for k = 0); the last one given is held.
`EnergyWalker` is the rough-terrain walker (robustness.walker's interface) of the energy
system: it carries the System, and a session rebuilds it on the FMU copies of a Dask worker.
"""
from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

from pvpdw_cosim.errors import FMUError, InputError
from pvpdw_cosim.params import STATES

from .walker import Walker, check_controller

SYSTEMS = {"stepcontrol": "stabilized", "energy": "energy"}   # controller -> catalog system
STEP_SIZE = 0.01   # s, the communication step of docs/systems.md's measurements


def controller_system(name: object) -> str:
    """The catalog system of a controller FMU (InputError for an unknown name or the open loop)."""
    if check_controller(name) not in SYSTEMS:
        raise InputError(f"the controller {name!r} has no controller FMU (the open loop is the biped alone)")
    return SYSTEMS[name]


def energy_system(overrides: Mapping[str, object] | None = None, k_E: float | None = None,
                  dphi_max: float | None = None, step_size: float = 0.01):
    """The `energy` system of the catalog with the gain k_E and bound dphi_max (the table's
    defaults when None); (System, info) as catalog.make_system."""
    from pvpdw_cosim import params as parameters
    from pvpdw_cosim.systems.catalog import make_system
    from pvpdw_cosim.systems.energy_track import CONTROLLER, check_level, controller_values
    check_level(parameters.check(overrides))   # before the gait is solved
    system, info = make_system("energy", overrides, step_size=step_size)
    values = controller_values(info["params"], info["state_plus"], k_E, dphi_max)
    system.component(CONTROLLER).parameters.update(values)
    return system, info | {"controller": {"k_E": values["k_E"], "dphi_max": values["dphi_max"],
                                          "E_star": values["E_star"]}}


class _Stop(Exception):
    """Raised from the master's on_step when a run's stop rule says so."""


class SystemSim:
    """A system of the biped and controller FMUs with the Simulator's `run(n_steps, state=,
    params=, tol=, stop=, schedule=)` (schedule: floor steps per heel strike, the last one
    held) and `get`/`vr` of the biped, returning the master's CosimRun."""

    def __init__(self, system, h: float = STEP_SIZE) -> None:
        from pvpdw_cosim.systems.master import Master
        self.system, self.h = system, h
        self.master = Master(system)
        self._plant = self.master.units[self.master.plant]
        self.vr = self._plant.var   # the biped's variables by name (atlas.row reads its counters)
        self.start_state = self.master.start_values()[1]   # the bound start, kept: runs rebind it

    def close(self) -> None:
        self.master.close()

    def __enter__(self) -> SystemSim:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def get(self, names: Sequence[str]) -> list:
        """The biped's variables `names` now."""
        from pvpdw_cosim.fmi_binding import WARNING
        values = self._plant.values(list(names))
        if values.read() > WARNING:
            raise FMUError(f"{self.system.label}: the biped refused to give {', '.join(names)}")
        return values.buf[:]

    def run(self, n_steps: int, state: Sequence[float] | None = None, params: Mapping | None = None,
            tol: float | None = None, stop: Callable[[list[dict]], bool] | None = None,
            schedule: Sequence[float | Mapping[str, float]] | None = None):
        """n heel strikes from `state` (the bound start state if None), or fewer when `stop(steps)`,
        asked after each strike, is true (the run then ends there, not fallen: a stop rule ends
        settled walks); `params` must be the system's own (the system is built for them);
        schedule[k] is the floor step dh of strike k (a number or {"dh": v}). Ctrl-C raises
        KeyboardInterrupt, as from the Simulator, so the walks and maps above stop."""
        from pvpdw_cosim.systems.master import CosimRun
        biped = self.system.component(self.master.plant)
        if params is not None:
            own = self.master.plant_params()
            differ = [k for k, v in params.items() if k in own and k != "tol" and own[k] != v]
            if differ:
                raise InputError(f"the {self.system.name} system is built for its own parameters; "
                                 f"{', '.join(differ)} differ")
        biped.parameters.update(zip(STATES, map(float, self.start_state if state is None else state), strict=True))
        if tol is not None:
            biped.parameters["tol"] = float(tol)
        dh = [_floor_step(v) for v in (schedule or [0.0])]
        steps: list[dict] = []

        def on_step(rec: dict) -> None:
            steps.append(rec)
            if stop is not None and stop(steps):
                raise _Stop

        def ground(t: float) -> dict:
            return {(self.master.plant, "dh"): dh[min(len(steps), len(dh) - 1)]}
        try:
            run = self.master.run(self.h, steps=n_steps, schedule=ground, on_step=on_step)
        except _Stop:
            return CosimRun(self.master.ordering, self.h, steps=steps, params=self.master.plant_params())
        if run.interrupted:   # the master keeps a Ctrl-C'd run; as the Simulator, pass Ctrl-C on
            raise KeyboardInterrupt
        return run

    def run_steps(self, n: int, **kw):
        """`n` heel strikes (see `run`)."""
        return self.run(n, **kw)


def _floor_step(entry: object) -> float:
    if isinstance(entry, Mapping):
        if set(entry) - {"dh"}:
            raise InputError(f"a controlled walker takes only the floor step dh per heel strike, "
                             f"got {dict(entry)!r:.80}")
        entry = entry.get("dh", 0.0)
    if isinstance(entry, bool) or not isinstance(entry, (int, float)):
        raise InputError(f"a floor step dh is a number of m, got {entry!r:.40}")
    return float(entry)


class SystemWalker(SystemSim):
    """The system of `controller` (stepcontrol or energy) for `overrides`, communication step
    h; `info` as catalog.make_system's, its gait's post-impact state the default start."""

    def __init__(self, controller: str, overrides: Mapping[str, object] | None = None,
                 h: float = STEP_SIZE, **options) -> None:
        if controller_system(controller) == "energy":
            system, self.info = energy_system(overrides, step_size=h, **options)
        else:
            from pvpdw_cosim.systems.catalog import make_system
            system, self.info = make_system("stabilized", overrides, step_size=h, **options)
        self.controller = controller
        super().__init__(system, h)


@dataclass(frozen=True)
class EnergyWalker(Walker):
    """The rough-terrain walker of the energy system (the controller is inside its FMU)."""

    system: object = field(default=None, compare=False)   # systems.ssp.System, the client's FMU paths
    h: float = STEP_SIZE

    def fmus(self) -> dict[str, Path]:
        return {c.name: Path(c.fmu) for c in self.system.components}

    @contextlib.contextmanager
    def session(self, fmus: Mapping[str, Path]) -> Iterator[SystemSim]:
        system = replace(self.system, components=[replace(c, fmu=Path(fmus[c.name]), parameters=dict(c.parameters))
                                                  for c in self.system.components])
        with SystemSim(system, self.h) as sim:
            yield sim

    def step(self, sim, x: Sequence[float], dh: float):
        return super().step(_own(sim), x, dh)

    def walk(self, sim, terrain: Sequence[float], state: Sequence[float] | None = None):
        return super().walk(_own(sim), terrain, state)


def _own(sim) -> SystemSim:
    """`sim` if it is a system's (a bare biped Simulator would walk without the controller)."""
    if not isinstance(sim, SystemSim):
        raise InputError("the energy walker walks in its own session (walker.session(walker.fmus())), "
                         f"not on a {type(sim).__name__} of the biped alone")
    return sim


def energy_cell(overrides: Mapping[str, object] | None = None, h: float = STEP_SIZE) -> tuple[list[float], dict]:
    """The post-impact state of the gait the energy controller holds, and a basin cell's
    controller (atlas.cells): the controller FMU's parameter values, the communication step
    and the FMU (its model and SHA-256 digest, so a Dask worker finds the copy shipped to it)."""
    from pvpdw_cosim.atlas.fmu_copies import packed
    from pvpdw_cosim.systems.energy_track import CONTROLLER
    system, info = energy_system(overrides, step_size=h)
    ctrl = system.component(CONTROLLER)
    digest, _ = packed(ctrl.fmu)
    return info["state_plus"], {"name": "energy", "values": dict(ctrl.parameters), "step_size": h,
                                "fmu": {"model": CONTROLLER, "sha256": digest}}


def energy_cell_sim(biped_fmu: Path, robot: Mapping[str, object], cell_controller: Mapping) -> SystemSim:
    """The energy system of a basin cell: the biped FMU `biped_fmu` with the robot's values
    `robot` (the grid's fixed parameters) and the controller of `energy_cell`."""
    from pvpdw_cosim.atlas.fmu_copies import companion
    from pvpdw_cosim.systems.energy_track import wiring
    from pvpdw_cosim.systems.ssp import System
    fmu = cell_controller["fmu"]
    comps, conns = wiring(Path(biped_fmu), companion(fmu["model"], fmu["sha256"]), robot, cell_controller["values"])
    h = cell_controller["step_size"]
    return SystemSim(System("energy", comps, conns, "a basin cell's energy system", h), h)


def energy_walker(overrides: Mapping[str, object] | None = None, h: float = STEP_SIZE, **options) -> EnergyWalker:
    """The energy walker at the checked `overrides`, on the 1-period gait it holds."""
    system, info = energy_system(overrides, step_size=h, **options)
    start = tuple(float(v) for v in info["state_plus"])
    return EnergyWalker("energy", dict(info["params"]), (start,), 1, system=system, h=h)


def controlled_robustness(controller: str, params: Mapping[str, float] | None = None, K: int = 100,
                          survive_steps: int = 50, scan_step: float = 1e-3, scan_to: float = 0.1,
                          h: float = STEP_SIZE, options: Mapping[str, float] | None = None) -> dict:
    """GSN (from the FMUs by central differences; the controlled loop has no collocation
    model) and single floor-step limits of the 1-period gait held by `controller`;
    `options` are the controller's settings (energy: k_E, dphi_max; stepcontrol: dphi_max)."""
    from pvpdw_cosim.periodic import solve_periodic_gait

    from . import gsn as _gsn
    from . import limits as _limits
    system = controller_system(controller)
    params = dict(params or {})
    if controller == "energy":
        from pvpdw_cosim.systems.energy_track import check_level
        check_level(params)   # before the gait is solved
    gait = solve_periodic_gait(1, params)
    out = {"params": params, "controller": controller, "options": dict(options or {}),
           "system": system, "step_size": h,
           "held_gait": {"period": 1, "state_plus": [float(v) for v in gait.state_plus],
                         "abs_multipliers_open_loop": [abs(complex(m)) for m in gait.multipliers]}, "K": K}
    with SystemWalker(controller, params, h, **dict(options or {})) as walker:
        held = holds(walker, HOLD_STEPS)
        out["holds"] = held
        if not held["held"]:
            return out | {"gsn": None, "gsn_fmu": None,
                          "why": f"the {controller} controller does not hold the 1-period gait (from "
                                 f"{HOLD_PERTURB:g} off, {held['deviation_last']:.3g} off after {HOLD_STEPS} steps)"}
        fd = _gsn.fmu_gsn(walker, gait, K)
        lim = _limits.step_limits(walker, tuple(walker.info["state_plus"]), None, survive_steps,
                                  scan_step, scan_to)
    return out | {"gsn": None, "gsn_fmu": fd["gsn"], "fd_step": fd["h"], "fd_tol": fd["tol"], **lim}


HOLD_PERTURB, HOLD_TOL, HOLD_STEPS = 1e-3, 1e-6, 40


def holds(walker: SystemWalker, n: int) -> dict:
    """Does the walker, started HOLD_PERTURB off the gait (each section coordinate), come back
    within HOLD_TOL of it in n steps on level ground?"""
    from pvpdw_cosim.systems.master import perturbed
    from pvpdw_cosim.systems.study import deviation
    star = walker.info["state_plus"]
    r = walker.run_steps(n, state=perturbed(star, HOLD_PERTURB))
    s_star = [star[i] for i in (0, 2, 3)]
    last = deviation(r.steps[-1]["state_plus"], s_star) if r.steps else float("inf")
    return {"held": bool(not r.fell and len(r.steps) == n and last < HOLD_TOL), "deviation_last": last,
            "fell": r.fell, "steps": len(r.steps)}
