"""Floor-step robustness of a controlled walker: the biped with a controller FMU, run by the
package's master (pvpdw_cosim.systems.master), behind the Simulator's `run_steps` interface,
so gsn.fmu_gsn and limits.step_limits measure it unchanged.

Controllers: "stepcontrol" (the catalog's `stabilized` system) and "energy" (the
energy-tracking controller, systems/energy_track.py). Both hold the 1-period gait of the
parameters; the floor step of the first heel strike is the biped's input dh, set at the start
of each communication step until that strike and 0 after it.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence

from pvpdw_cosim.errors import InputError
from pvpdw_cosim.params import STATES

CONTROLLERS = {"stepcontrol": "stabilized", "energy": "energy"}
STEP_SIZE = 0.01   # s, the communication step of docs/systems.md's measurements


def check_controller(name: object) -> str:
    if not isinstance(name, str) or name not in CONTROLLERS:
        raise InputError(f"unknown controller {name!r}; controllers are: {', '.join(CONTROLLERS)}")
    return name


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


class SystemWalker:
    """A controlled walker with `run_steps(n, state=, params=, tol=, schedule=)` (floor steps
    per heel strike, the last one held) returning the master's CosimRun."""

    def __init__(self, controller: str, overrides: Mapping[str, object] | None = None,
                 h: float = STEP_SIZE, **options) -> None:
        from pvpdw_cosim.systems.master import Master
        check_controller(controller)
        if controller == "energy":
            self.system, self.info = energy_system(overrides, step_size=h, **options)
        else:
            from pvpdw_cosim.systems.catalog import make_system
            self.system, self.info = make_system("stabilized", overrides, step_size=h, **options)
        self.controller, self.h = controller, h
        self.master = Master(self.system)

    def close(self) -> None:
        self.master.close()

    def __enter__(self) -> SystemWalker:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def run_steps(self, n: int, state: Sequence[float] | None = None, params: Mapping | None = None,
                  tol: float | None = None, schedule: Sequence[float] | None = None):
        """n heel strikes from `state` (the held gait's if None); `params` must be the
        system's own (the walker is built for them); schedule[k] is the floor step dh of
        strike k."""
        biped = self.system.component("biped")
        if params is not None:
            own = self.master.plant_params()
            differ = [k for k, v in params.items() if k in own and k != "tol" and own[k] != v]
            if differ:
                raise InputError(f"the {self.controller} walker is built for its own parameters; "
                                 f"{', '.join(differ)} differ")
        biped.parameters.update(zip(STATES, map(float, state if state is not None else
                                               self.info["state_plus"]), strict=False))
        if tol is not None:
            biped.parameters["tol"] = float(tol)
        dh = [float(v) for v in (schedule or [0.0])]
        count = [0]

        def on_step(rec: dict) -> None:
            count[0] += 1

        def ground(t: float) -> dict:
            return {("biped", "dh"): dh[min(count[0], len(dh) - 1)]}
        return self.master.run(self.h, steps=n, schedule=ground, on_step=on_step)


def controlled_robustness(controller: str, params: Mapping[str, float] | None = None, K: int = 100,
                          survive_steps: int = 50, scan_step: float = 1e-3, scan_to: float = 0.1,
                          h: float = STEP_SIZE, options: Mapping[str, float] | None = None) -> dict:
    """GSN (from the FMUs by central differences; the controlled loop has no collocation
    model) and single floor-step limits of the 1-period gait held by `controller`;
    `options` are the controller's settings (energy: k_E, dphi_max; stepcontrol: dphi_max)."""
    from pvpdw_cosim.periodic import solve_periodic_gait

    from . import gsn as _gsn
    from . import limits as _limits
    check_controller(controller)
    params = dict(params or {})
    if controller == "energy":
        from pvpdw_cosim.systems.energy_track import check_level
        check_level(params)   # before the gait is solved
    gait = solve_periodic_gait(1, params)
    out = {"params": params, "controller": controller, "options": dict(options or {}),
           "system": CONTROLLERS[controller], "step_size": h,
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
