"""Numeric access to biped.py's CasADi functions, built once per process.

The periodic-gait code never re-derives the equations: it calls `biped.functions()` (the same
Functions the FMU is generated from) and a few helpers defined on top of them here.
"""
from __future__ import annotations

from functools import cache

import casadi as ca
import numpy as np

from pvpdw_cosim.model import biped
from pvpdw_cosim.model.variables import load

N_MECH = 4   # theta1, theta2, dtheta1, dtheta2
N_STATE = len(load().section("state"))   # + work, abs_work
N_INPUT = len(load().section("input"))
SECTION = [0, 2, 3]   # section coordinates y = (theta1, dtheta1, dtheta2) of x; theta2 = -theta1


@cache
def functions() -> dict[str, ca.Function]:
    """biped.functions(), cached: ode, indicators, impact, descriptors, ..."""
    return biped.functions()


_RHS_CALLS = [0]


def rhs_calls() -> int:
    """How many times the rhs functions made by `buffered_rhs` were called in this process."""
    return _RHS_CALLS[0]


def buffered_rhs(p: np.ndarray, u: np.ndarray | None = None):
    """solve_ivp-style rhs(t, x) of the stance dynamics through `Function.buffer()`.

    Calling a CasADi Function as f(x, u, p) from Python converts every argument and result
    (about 45 us a call); the buffer reads and writes preallocated arrays (about 1.3 us).
    """
    ode = functions()["ode"]
    buf, trigger = ode.buffer()
    xa, ya = np.zeros(ode.size1_in(0)), np.zeros(ode.size1_out(0))
    ua = np.zeros(ode.size1_in(1)) if u is None else np.array(u, float)
    pa = np.array(p, float)
    for i, a in enumerate((xa, ua, pa)):
        buf.set_arg(i, memoryview(a))
    buf.set_res(0, memoryview(ya))

    def rhs(t: float, x: np.ndarray) -> np.ndarray:
        _RHS_CALLS[0] += 1
        xa[:] = x
        trigger()
        return ya.copy()
    rhs._keep = (buf, trigger, xa, ya, ua, pa)   # the buffer reads these arrays
    return rhs


def full_state(X: np.ndarray) -> np.ndarray:
    """States (rows) padded with zeros to biped's full state vector (work, abs_work unused)."""
    X = np.atleast_2d(np.asarray(X, float).T).T if np.ndim(X) == 1 else np.asarray(X, float)
    return np.vstack([X, np.zeros((N_STATE - X.shape[0], X.shape[1]))])


def section_embedding() -> np.ndarray:
    """S (4x3): mechanical state on the section from y = (theta1, dtheta1, dtheta2), theta2 = -theta1."""
    return np.array([[1.0, 0, 0], [-1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]])


def section_coordinates(x: np.ndarray) -> np.ndarray:
    """y = (theta1, dtheta1, dtheta2) of a mechanical state on the section."""
    return np.asarray(x, float)[SECTION]


def impact(x_minus: np.ndarray, p: np.ndarray) -> dict[str, np.ndarray | float]:
    """Heel strike at the pre-impact mechanical state: post-impact state and impulse data."""
    out = functions()["impact"](x=full_state(np.asarray(x_minus, float)[:N_MECH]), p=p)
    lam = np.asarray(out["impulse"]).ravel()
    return {"x_plus": np.asarray(out["x_plus"]).ravel()[:N_MECH], "impulse_x": float(lam[0]),
            "impulse_y": float(lam[1]), "liftoff_speed": float(out["liftoff_speed"]),
            "E_loss": float(out["E_loss"])}


def descriptors(alpha_prev: float, alpha: float, T: float, work: float, abs_work: float,
                p: np.ndarray) -> dict[str, float]:
    """Per-step descriptors (dX, v, dE, SR) from biped.descriptors."""
    out = functions()["descriptors"](alpha_prev=alpha_prev, alpha=alpha, T=T, work=work,
                                     abs_work=abs_work, p=p)
    return {k: float(out[k]) for k in ("dX", "v", "dE", "SR")}
