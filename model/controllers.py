"""The controllers' equations in CasADi, for controller FMUs built like the biped's.

pvpdw_law      the PVPDW law (Eq. 20): biped.control itself, evaluated with the biped's
               parameters that the law uses (m, m_T, a, b, R, phi, g) and thetaH as input
step_control   the step-to-step controller: dphi = clip(-K (s - s_star), +-dphi_max) from the
               post-impact section state s = (theta1, dtheta1, dtheta2)
energy_track   the energy-tracking controller: dphi = dphi_max tanh(k_E (E_ref - E) / dphi_max)
               with E_ref = E_star + M g tan(phi) Xhat(thetaH), continuously

Each `*_functions(prefix)` returns {"output": (u, p) -> y, "jacobian": (u, p) -> dy/du} with
u the table's Real inputs and p its parameters, in table order (controllers/*.toml).
"""
from __future__ import annotations

from pathlib import Path

import casadi as ca

from . import biped
from .variables import Table, load

SX = ca.SX
TABLES = Path(__file__).with_name("controllers")
PVPDW_LAW_TABLE = TABLES / "pvpdw_law.toml"
STEP_CONTROL_TABLE = TABLES / "step_control.toml"
ENERGY_TRACK_TABLE = TABLES / "energy_track.toml"

# biped parameters the law does not read, and the value that switches it on
_NEUTRAL = {"l_T": 0.0, "I": 0.0, "I_T": 0.0, "psi": 0.0, "gamma": 0.0, "pvpdw_on": 1.0, "y_hip_min": 0.0,
            "tol": 0.0, "dop853": 1.0}   # settings of the biped's solver, not of the law


def _symbols(table: Table) -> tuple[SX, SX, dict[str, SX]]:
    u = SX.sym("u", len([v for v in table.section("input") if v.type == "Real"]))
    p = SX.sym("p", len(table.model_parameters))
    return u, p, {v.name: p[i] for i, v in enumerate(table.model_parameters)}


def _functions(prefix: str, u: SX, p: SX, y: SX) -> dict[str, ca.Function]:
    return {"output": ca.Function(prefix + "output", [u, p], [y], ["u", "p"], ["y"]),
            "jacobian": ca.Function(prefix + "jacobian", [u, p], [ca.densify(ca.jacobian(y, u))],
                                    ["u", "p"], ["J"])}


def _law_params(path: Path, named: dict[str, SX]) -> biped.Params:
    """The biped's Params from a controller table's parameters (the rest neutral)."""
    fields = biped.Params.__dataclass_fields__
    missing = set(fields) - set(named) - set(_NEUTRAL)
    if missing:
        raise ValueError(f"{path}: parameters {sorted(missing)} of the law are missing")
    return biped.Params(**{f: named[f] if f in named else SX(_NEUTRAL[f]) for f in fields})


def pvpdw_law_functions(prefix: str = "") -> dict[str, ca.Function]:
    """(thetaH; m m_T a b R phi g) -> (u1, u2) through biped.control with no external input."""
    table = load(PVPDW_LAW_TABLE)
    u, p, named = _symbols(table)
    P = _law_params(PVPDW_LAW_TABLE, named)
    n_ext = len(load().section("input"))
    q = ca.vertcat(u[0], 0)           # control reads thetaH = q[0] - q[1] only
    u1, u2 = biped.control(q, SX.zeros(n_ext), P)
    return _functions(prefix, u, p, ca.vertcat(u1, u2))


def step_control_law(s: SX, s_star: SX, K: SX, bound: SX) -> tuple[SX, SX]:
    """(dphi, dphi_raw): dphi_raw = -K (s - s_star), dphi = dphi_raw limited to +-bound."""
    raw = -ca.dot(K, s - s_star)
    return ca.fmin(ca.fmax(raw, -bound), bound), raw


def step_control_functions(prefix: str = "") -> dict[str, ca.Function]:
    """(theta1_plus dtheta1_plus dtheta2_plus; K, s_star, dphi_max) -> (dphi, dphi_raw)."""
    table = load(STEP_CONTROL_TABLE)
    u, p, n = _symbols(table)
    K = ca.vertcat(n["K_theta1"], n["K_dtheta1"], n["K_dtheta2"])
    s_star = ca.vertcat(n["theta1_star"], n["dtheta1_star"], n["dtheta2_star"])
    dphi, raw = step_control_law(u, s_star, K, n["dphi_max"])
    return _functions(prefix, u, p, ca.vertcat(dphi, raw))


def pseudo_com(theta_h: SX, P: biped.Params) -> SX:
    """The pseudo centre of mass Xhat = R thetaH / 2 + (l - R) sin(thetaH / 2) (Eq. 22)."""
    return P.R * theta_h / 2 + (P.l - P.R) * ca.sin(theta_h / 2)


def energy_track_law(theta_h: SX, E: SX, E_star: SX, k_E: SX, dphi_max: SX,
                     P: biped.Params) -> tuple[SX, SX]:
    """(dphi, e): e = E_star + M g tan(phi) Xhat(thetaH) - E, dphi = dphi_max tanh(k_E e / dphi_max)."""
    e = E_star + P.M * P.g * ca.tan(P.phi) * pseudo_com(theta_h, P) - E
    return dphi_max * ca.tanh(k_E * e / dphi_max), e


def energy_track_functions(prefix: str = "") -> dict[str, ca.Function]:
    """(thetaH E; m m_T a b R phi g E_star k_E dphi_max) -> (dphi, E_error)."""
    table = load(ENERGY_TRACK_TABLE)
    u, p, n = _symbols(table)
    P = _law_params(ENERGY_TRACK_TABLE, n)
    dphi, e = energy_track_law(u[0], u[1], n["E_star"], n["k_E"], n["dphi_max"], P)
    return _functions(prefix, u, p, ca.vertcat(dphi, e))
