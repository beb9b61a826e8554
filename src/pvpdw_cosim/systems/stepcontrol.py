"""A step-to-step controller that holds the 1-period gait, from the collocation solver.

On the post-impact section theta2 = -theta1 the step map is s[k+1] = P(s[k], dphi[k]) with
s = (theta1, dtheta1, dtheta2) just after a heel strike and dphi the biped's slope-angle
offset, held over the step. Around the 1-period gait (dphi = 0) it is linearised as

    ds[k+1] = A ds[k] + B dphi[k],

A and B from the implicit function theorem on the collocation equations (one Jacobian, one
sparse LU: pvpdw_cosim.periodic.stability.input_sensitivity), not from simulations. The gain
is deadbeat: dphi[k] = -K ds[k] with A - B K nilpotent (Ackermann's formula), so in the
linear model any deviation is gone after three steps. Deadbeat rather than LQR because it
needs no weights without a physical meaning here, returns fastest, and (for Table I) keeps the
loop stable while the input acts with 0.5 to 2 times its modelled effect (LQR with Q = I,
R = 1: 0.75 to above 2): the communication delay makes dphi act on less than the whole
step, the weak side. The gain acts on deviations only, so the gait held is the open-loop
1-period gait itself.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from functools import cache

import numpy as np

from pvpdw_cosim import params as parameters
from pvpdw_cosim.errors import GaitNotFound, InputError
from pvpdw_cosim.model.variables import load
from pvpdw_cosim.periodic import model_functions as mf
from pvpdw_cosim.periodic import stability
from pvpdw_cosim.periodic.gait import PeriodicGait

GAIN_NAMES = ("K_theta1", "K_dtheta1", "K_dtheta2")
STAR_NAMES = ("theta1_star", "dtheta1_star", "dtheta2_star")
SECTION_NAMES = ("theta1", "dtheta1", "dtheta2")


def dphi_index() -> int:
    """Position of dphi among the biped's inputs (the columns of input_sensitivity's B)."""
    return load().names("input").index("dphi")


def linearise(gait: PeriodicGait) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) of the step map of a 1-period gait: A 3x3, B (3,) for dphi."""
    if not isinstance(gait, PeriodicGait):
        raise InputError(f"linearise takes a PeriodicGait, not {type(gait).__name__}")
    if gait.k != 1:
        raise GaitNotFound(f"the step-to-step controller holds a 1-period gait, not a {gait.k}-period one")
    A, B = stability.input_sensitivity(gait.step, gait.step_w(0), gait.p)
    return A, B[:, dphi_index()]


def deadbeat_gain(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """K with A - B K nilpotent (Ackermann): K = e_n^T C^-1 A^n, C = [B, A B, ..., A^(n-1) B]."""
    A, B = np.asarray(A, dtype=float), np.asarray(B, dtype=float)
    if A.ndim != 2 or A.shape[0] != A.shape[1] or B.shape != (A.shape[0],):
        raise InputError(f"A must be n x n and B of length n, got shapes {A.shape} and {B.shape}")
    if not (np.all(np.isfinite(A)) and np.all(np.isfinite(B))):
        raise InputError("A and B must be finite")
    n = A.shape[0]
    C = np.column_stack([np.linalg.matrix_power(A, j) @ B for j in range(n)])
    if np.linalg.cond(C) > 1e12:
        raise GaitNotFound("the gait is not controllable through dphi (controllability matrix "
                           f"condition {np.linalg.cond(C):.1e})")
    e = np.zeros(n)
    e[-1] = 1.0
    return e @ np.linalg.solve(C.T, np.eye(n)).T @ np.linalg.matrix_power(A, n)


@dataclass
class StepController:
    """The held gait, its linearised step map and the gain."""

    gait: PeriodicGait
    A: np.ndarray
    B: np.ndarray
    K: np.ndarray
    dphi_max: float
    overrides: dict = field(default_factory=dict)

    @property
    def s_star(self) -> np.ndarray:
        """The gait's section state (theta1, dtheta1, dtheta2) just after impact."""
        return mf.section_coordinates(self.gait.state_plus)

    @property
    def closed_loop(self) -> np.ndarray:
        return self.A - np.outer(self.B, self.K)

    @property
    def open_loop_multipliers(self) -> np.ndarray:
        return stability.multipliers(self.A)

    @property
    def closed_loop_multipliers(self) -> np.ndarray:
        return stability.multipliers(self.closed_loop)

    def fmu_parameters(self) -> dict[str, float]:
        """Parameter values of the step-control FMU (model/controllers/step_control.toml)."""
        return law_values(self.K, self.s_star, self.dphi_max)

    def to_dict(self) -> dict:
        def cplx(mu):
            return [[float(m.real), float(m.imag)] for m in mu]
        return {"params": self.overrides, "section": list(SECTION_NAMES),
                "s_star": self.s_star.tolist(), "A": self.A.tolist(), "B": self.B.tolist(),
                "K": self.K.tolist(), "dphi_max": self.dphi_max,
                "open_loop_multipliers": cplx(self.open_loop_multipliers),
                "closed_loop_multipliers": cplx(self.closed_loop_multipliers),
                "cycle_SR": self.gait.cycle_SR, "state_plus": self.gait.state_plus.tolist()}


def design(overrides: Mapping[str, object] | None = None, dphi_max: float | None = None,
           gait: PeriodicGait | None = None) -> StepController:
    """The controller for the 1-period gait at the given parameters (solved if not given)."""
    from pvpdw_cosim.periodic import solve_periodic_gait
    over = parameters.check(overrides)
    dphi_max = float(load(_step_table())["dphi_max"].start) if dphi_max is None else check_dphi_max(dphi_max)
    if gait is not None and not isinstance(gait, PeriodicGait):
        raise InputError(f"gait must be a PeriodicGait, not {type(gait).__name__}")
    gait = gait if gait is not None else solve_periodic_gait(1, over)
    A, B = linearise(gait)
    return StepController(gait, A, B, deadbeat_gain(A, B), float(dphi_max), dict(over))


def law_values(K: Sequence[float], s_star: Sequence[float], dphi_max: float) -> dict[str, float]:
    """The step-control FMU's parameter values for gain K, held section state s_star, bound."""
    return {**dict(zip(GAIN_NAMES, map(float, K), strict=True)),
            **dict(zip(STAR_NAMES, map(float, s_star), strict=True)), "dphi_max": float(dphi_max)}


def step_law(values: Mapping[str, float]) -> Callable[[Sequence[float]], float]:
    """The law applied: section state s = (theta1, dtheta1, dtheta2) just after a heel strike
    -> dphi = clip(-K (s - s_star), +-dphi_max), held over the step the strike begins.

    `values` are the step-control FMU's parameters (law_values; those not given take the
    table's start values). Evaluated by the FMU's own CasADi function, so the Python loops
    (basin cells, the rough-terrain walker, the one-FMU reference of early return) apply
    the law the controller FMU applies."""
    table = load(_step_table())
    p = [float(values.get(v.name, v.start)) for v in table.model_parameters]
    f = _law_function()
    return lambda s: float(f(list(map(float, s)), p)[0])


@cache
def _law_function():
    from pvpdw_cosim.model.controllers import step_control_functions
    return step_control_functions()["output"]


def check_dphi_max(value: object) -> float:
    """The bound on |dphi|: a number within the step-control table's range, else InputError."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise InputError(f"dphi_max must be a number of rad, got {value!r}")
    problem = load(_step_table())["dphi_max"].check(float(value))
    if problem or not math.isfinite(value):
        raise InputError(problem or f"dphi_max = {value!r} is not finite")
    return float(value)


def _step_table():
    from pvpdw_cosim.model.controllers import STEP_CONTROL_TABLE
    return STEP_CONTROL_TABLE
