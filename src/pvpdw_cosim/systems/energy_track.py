"""The energy-tracking system: the biped with its own PVPDW law, the energy-tracking
controller FMU (model/controllers/energy_track.toml) acting on its slope-angle offset.

The controller makes E follow E_ref = E_star + M g tan(phi) Xhat(thetaH) (Eq. 22, 24 of the
paper); E_star is the value of E - M g tan(phi) Xhat on the held gait. On the PVPDW gait it
is the same just after every impact (the impact loses what the step restored, Eq. 21, while
Xhat jumps back by the step length), so one number is the reference of the whole gait and
the controller commands nothing on it.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from functools import cache

import numpy as np

from pvpdw_cosim import params as parameters
from pvpdw_cosim.errors import InputError
from pvpdw_cosim.model.variables import load

CONTROLLER = "energytrack"
SIGNALS = ("thetaH", "E")


def table():
    from pvpdw_cosim.model.controllers import ENERGY_TRACK_TABLE
    return load(ENERGY_TRACK_TABLE)


def virtual_energy(state: Sequence[float], overrides: Mapping[str, object] | None = None) -> float:
    """E - M g tan(phi) Xhat(thetaH) at a mechanical state (theta1, theta2, dtheta1, dtheta2),
    on level ground (E from the biped's own energy function, model/mechanics.py)."""
    return energies(state, parameters.vector(overrides))[1]


def energies(state: Sequence[float], p: Sequence[float]) -> tuple[float, float]:
    """(E, E - M g tan(phi) Xhat(thetaH)) at a mechanical state, p the biped's parameter vector."""
    E, Ev = _energies()(np.asarray(state, float)[:4], np.asarray(p, float))
    return float(E), float(Ev)


@cache
def _energies():
    import casadi as ca

    from pvpdw_cosim.model import biped, controllers
    x, _, p, P = biped.symbols()
    E = biped.energy(x[0:2], x[2:4], P)
    Ev = E - P.M * P.g * ca.tan(P.phi) * controllers.pseudo_com(x[0] - x[1], P)
    return ca.Function("energies", [x[0:4], p], [E, Ev])


def check_level(overrides: Mapping[str, object]) -> None:
    """The reference is defined on level ground: a real slope gamma is refused."""
    if float(parameters.full(overrides)["gamma"]) != 0.0:
        raise InputError("the energy-tracking controller holds a gait on level ground: gamma must be 0 "
                         "(on a real slope E falls with the distance walked)")


def controller_values(overrides: Mapping[str, object], state_plus: Sequence[float],
                      k_E: float | None = None, dphi_max: float | None = None) -> dict[str, float]:
    """The controller FMU's parameter values for the gait just after impact at `state_plus`."""
    t = table()
    p = parameters.full(overrides)
    values = {n: float(p[n]) for n in t.names("parameter") if n in p}
    values["E_star"] = virtual_energy(state_plus, overrides)
    for name, value in (("k_E", k_E), ("dphi_max", dphi_max)):
        if value is None:
            values[name] = float(t[name].start)
            continue
        if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) \
                or not np.isfinite(value):
            raise InputError(f"{name} must be a finite number, got {value!r}")
        problem = t[name].check(float(value))
        if problem:
            raise InputError(problem)
        values[name] = float(value)
    return values


def parts(overrides: Mapping[str, object], state_plus: Sequence[float], biped_values: dict,
          k_E: float | None = None, dphi_max: float | None = None):
    """(components, connections) of the energy-tracking system: biped.thetaH, biped.E ->
    controller; controller.dphi -> biped.dphi."""
    from pvpdw_cosim.systems import controllers
    check_level(overrides)
    ctrl_values = controller_values(overrides, state_plus, k_E, dphi_max)
    return wiring(controllers.fmu_path("biped"), controllers.fmu_path(CONTROLLER), biped_values, ctrl_values)


def wiring(biped_fmu, ctrl_fmu, biped_values: Mapping[str, object], ctrl_values: Mapping[str, float]):
    """(components, connections) of `parts` on the given FMU files (a Dask worker's copies)."""
    from pvpdw_cosim.systems.ssp import Component, fmu_connectors
    comps = [Component("biped", biped_fmu, dict(biped_values), fmu_connectors(biped_fmu)),
             Component(CONTROLLER, ctrl_fmu, dict(ctrl_values), fmu_connectors(ctrl_fmu))]
    conns = [("biped", s, CONTROLLER, s) for s in SIGNALS] + [(CONTROLLER, "dphi", "biped", "dphi")]
    return comps, conns
