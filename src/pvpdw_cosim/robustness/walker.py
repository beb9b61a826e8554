"""A walker on rough terrain: a gait to start on, its parameters, and the control law if any.

`CONTROLLERS`: "none" walks the open loop from its stable gait (the stable valid k-period gait
of smallest k, as `pvpdw gsn` takes it); "stepcontrol" holds the 1-period gait with the
step-to-step law of `systems.stepcontrol` (dphi = -K (s - s*), limited to +-dphi_max, s the
post-impact section state), set at each heel strike from the state the strike left and
held over the step: the discrete loop the linear design assumes, without the communication
delay of the SSP system.

The step map x' = F(x, dh) of the walker (one step from the post-impact state x, landing on
the floor step dh) is the same whether one step or a whole walk is simulated: both the
Monte Carlo runs and the Markov chain's mesh use `step` and `walk` below.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from pvpdw_cosim.errors import InputError
from pvpdw_cosim.simulate import PLUS

CONTROLLERS = ("none", "stepcontrol")


@dataclass(frozen=True)
class Walker:
    """What a walk needs, picklable for Dask workers."""

    controller: str
    params: dict                    # the Simulator's parameters of the biped
    cycle: tuple[tuple[float, ...], ...]   # the gait's post-impact states, phase 0 first
    period: int
    gain: tuple[float, ...] = ()    # stepcontrol: K, s*, dphi_max
    s_star: tuple[float, ...] = ()
    dphi_max: float = 0.0

    @property
    def start(self) -> tuple[float, ...]:
        return self.cycle[0]

    def dphi(self, x: Sequence[float]) -> float:
        """The slope offset held over the step that starts at post-impact state x (0 open loop)."""
        if self.controller == "none":
            return 0.0
        import casadi as ca

        from pvpdw_cosim.model.controllers import step_control_law
        from pvpdw_cosim.periodic.model_functions import section_coordinates
        dphi, _ = step_control_law(ca.DM(section_coordinates(np.asarray(x))), ca.DM(self.s_star),
                                   ca.DM(self.gain), self.dphi_max)
        return float(dphi)

    def inputs(self, x: Sequence[float], dh: float) -> dict[str, float]:
        out = {"dh": float(dh)}
        if self.controller != "none":
            out["dphi"] = self.dphi(x)
        return out

    def step(self, sim, x: Sequence[float], dh: float) -> np.ndarray | None:
        """The post-impact state after one step from x landing on dh; None on a fall."""
        r = sim.run_steps(1, state=tuple(x), params=self.params, schedule=[self.inputs(x, dh)])
        if r.fell or len(r.steps) < 1:
            return None
        return np.array(r.steps[0]["state_plus"])

    def walk(self, sim, terrain: Sequence[float], state: Sequence[float] | None = None):
        """The run over `terrain` (strike k lands on terrain[k]) from `state` (the gait's)."""
        x0 = tuple(state) if state is not None else self.start
        if self.controller == "none":
            return sim.run_steps(len(terrain), state=x0, params=self.params, schedule=list(terrain))

        def plan(k: int) -> dict[str, float]:
            # called right after strike k is recorded: the FMU's post-impact outputs are its state
            x = x0 if k == 0 else sim.get(PLUS)
            return self.inputs(x, terrain[min(k, len(terrain) - 1)])
        return sim.run_steps(len(terrain), state=x0, params=self.params, schedule=plan)


def make_walker(params: Mapping[str, float] | None = None, controller: str = "none") -> Walker:
    """The walker at `params` (checked against the variable table) with `controller`."""
    from pvpdw_cosim import params as parameters

    from .gsn import _step_start, mf_params, stable_gait
    if controller not in CONTROLLERS:
        raise InputError(f"controller must be one of {', '.join(CONTROLLERS)}, got {controller!r}")
    over = parameters.check(dict(params or {}))
    if controller == "none":
        gait, _ = stable_gait(over)
        cycle = tuple(tuple(float(v) for v in _step_start(gait, j)) for j in range(gait.k))
        return Walker("none", mf_params(gait), cycle, gait.k)
    from pvpdw_cosim.systems.stepcontrol import design
    ctrl = design(over)
    return Walker("stepcontrol", mf_params(ctrl.gait), (tuple(float(v) for v in _step_start(ctrl.gait, 0)),), 1,
                  tuple(float(v) for v in ctrl.K), tuple(float(v) for v in ctrl.s_star), float(ctrl.dphi_max))


def steps_before_fall(run, limit: int) -> int | None:
    """The heel strikes a run took before it fell, None if it walked all `limit` (censored)."""
    if run.fell or len(run.steps) < limit:
        return len(run.steps)
    return None
