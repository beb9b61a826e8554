"""The walker of each controller (walker.CONTROLLERS) at a robot's parameters: the open loop
and stepcontrol as walker.Walker, energy as closed_loop.EnergyWalker. Above both modules, so
neither imports the other's kind."""
from __future__ import annotations

from collections.abc import Mapping

from .walker import Walker, check_controller


def make_walker(params: Mapping[str, float] | None = None, controller: str = "none") -> Walker:
    """The walker at `params` (checked against the variable table) with `controller`."""
    from pvpdw_cosim import params as parameters

    from .gsn import _step_start, mf_params, stable_gait
    check_controller(controller)
    over = parameters.check(dict(params or {}))
    if controller == "none":
        gait, _ = stable_gait(over)
        cycle = tuple(tuple(float(v) for v in _step_start(gait, j)) for j in range(gait.k))
        return Walker("none", mf_params(gait), cycle, gait.k)
    if controller == "energy":
        from .closed_loop import energy_walker
        return energy_walker(over)
    from pvpdw_cosim.systems.stepcontrol import design
    ctrl = design(over)
    return Walker("stepcontrol", mf_params(ctrl.gait), (tuple(float(v) for v in _step_start(ctrl.gait, 0)),), 1,
                  tuple(float(v) for v in ctrl.K), tuple(float(v) for v in ctrl.s_star), float(ctrl.dphi_max))
