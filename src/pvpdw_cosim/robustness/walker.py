"""A walker on rough terrain: a gait to start on, its parameters, and the control law if any.

`CONTROLLERS`, the one list of the robustness commands' controllers:
- "none" walks the open loop from its stable gait (the stable valid k-period gait of
  smallest k, as `pvpdw gsn` takes it);
- "stepcontrol" holds the 1-period gait with the step-to-step law (systems.stepcontrol.
  step_law: dphi = -K (s - s*), limited to +-dphi_max, s the post-impact section state), set
  at each heel strike from the state the strike left and held over the step: the discrete
  loop the linear design assumes, without the communication delay of the SSP system;
- "energy" holds the 1-period gait with the energy-tracking controller FMU, a continuous law
  run by the package's master with the biped FMU (closed_loop.EnergyWalker, same interface).

A walker says which FMUs it needs (`fmus`: role -> path, whose bytes a Dask task ships) and
opens the simulator it walks with on copies of them (`session`). The step map x' = F(x, dh)
of the walker (one step from the post-impact state x, landing on the floor step dh) is the
same whether one step or a whole walk is simulated for the open loop and stepcontrol: both
the Monte Carlo runs and the Markov chain's mesh use `step` and `walk` below.
"""
from __future__ import annotations

import contextlib
import functools
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pvpdw_cosim.errors import InputError

CONTROLLERS = ("none", "stepcontrol", "energy")
CHAIN_CONTROLLERS = ("none", "stepcontrol")   # whose loop state at a heel strike is the biped's alone


def check_controller(name: object) -> str:
    """`name` if it is one of CONTROLLERS, else InputError naming them."""
    if not isinstance(name, str) or name not in CONTROLLERS:
        raise InputError(f"unknown controller {name!r:.40}; controllers are: {', '.join(CONTROLLERS)}")
    return name


def check_chain(name: object) -> str:
    """A controller the Markov chain is built for (InputError for energy: with the controller
    inside a co-simulation the state at a heel strike is not the biped's post-impact state
    alone, the held dphi and the communication grid's phase are part of it)."""
    if check_controller(name) not in CHAIN_CONTROLLERS:
        raise InputError(f"the Markov chain is built for the open loop and stepcontrol only (controller "
                         f"{name!r}: its loop state at a heel strike is more than the biped's); use "
                         "--method montecarlo")
    return name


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

    def fmus(self) -> dict[str, Path]:
        """The FMUs a walk runs, by role: the biped's."""
        from pvpdw_cosim.fmu.build import ensure_fmu
        return {"biped": ensure_fmu()}

    @contextlib.contextmanager
    def session(self, fmus: Mapping[str, Path]) -> Iterator:
        """The simulator to walk with, on the FMUs `fmus` (role -> path, as `fmus()`)."""
        from pvpdw_cosim.simulate import Simulator
        with Simulator(fmus["biped"]) as sim:
            yield sim

    def dphi(self, x: Sequence[float]) -> float:
        """The slope offset held over the step that starts at post-impact state x (0 open loop)."""
        if self.controller != "stepcontrol":
            return 0.0
        return _law(self.gain, self.s_star, self.dphi_max)([x[0], x[2], x[3]])

    def inputs(self, x: Sequence[float], dh: float) -> dict[str, float]:
        out = {"dh": float(dh)}
        if self.controller == "stepcontrol":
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
        if self.controller != "stepcontrol":   # no law applied from here
            return sim.run_steps(len(terrain), state=x0, params=self.params, schedule=list(terrain))
        from pvpdw_cosim.simulate import PLUS
        law = _law(self.gain, self.s_star, self.dphi_max)

        def plan(k: int) -> dict[str, float]:
            # called right after strike k is recorded: the FMU's post-impact outputs are its state
            x = x0 if k == 0 else sim.get(PLUS)
            return {"dh": float(terrain[min(k, len(terrain) - 1)]), "dphi": law([x[0], x[2], x[3]])}
        return sim.run_steps(len(terrain), state=x0, params=self.params, schedule=plan)


@functools.cache
def _law(gain: tuple[float, ...], s_star: tuple[float, ...], dphi_max: float):
    """The step-to-step law of a stepcontrol walker, built once per gain (not once per step:
    the Markov chain asks `dphi` at every outcome it simulates)."""
    from pvpdw_cosim.systems.stepcontrol import law_values, step_law
    return step_law(law_values(gain, s_star, dphi_max))


def steps_before_fall(run, limit: int) -> int | None:
    """The heel strikes a run took before it fell, None if it walked all `limit` (censored)."""
    if run.fell or len(run.steps) < limit:
        return len(run.steps)
    return None
