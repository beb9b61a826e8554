"""Step-to-step Jacobians and Floquet multipliers from the collocation equations.

A step's residual r(y0, z) = 0 (collocation, continuity, guard) defines z = (T, Xc, Xb) as an
implicit function of the post-impact section state y0; by the implicit function theorem
dz/dy0 = -r_z^-1 r_y0, and the reduced step map y0 -> y_next has the Jacobian
A = dy_next/dy0 + dy_next/dz dz/dy0. These are exact derivatives of the discretised map at
the solution, one sparse LU per step; nothing is re-simulated or perturbed. The k-step map
of a k-period gait has the Jacobian A[k-1] ... A[0]; its eigenvalues are the multipliers.
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .collocation import NY, StepModel


def to_scipy(m: ca.DM) -> sp.csc_matrix:
    """A CasADi sparse DM as a scipy CSC matrix (same pattern)."""
    sparsity = m.sparsity()
    colind, row = sparsity.get_ccs()
    return sp.csc_matrix((np.asarray(m.nonzeros()), row, colind), shape=m.shape)


@dataclass
class StepSensitivity:
    """A = dy_next/dy0 (3x3) and dw/dy0 (size of w x 3) of one step at its solution."""

    A: np.ndarray
    dw: np.ndarray


def step_sensitivity(step: StepModel, w: np.ndarray, p: np.ndarray) -> StepSensitivity:
    """Sensitivities of one collocated step with respect to its post-impact state y0."""
    r_w, _, y_w, _ = (to_scipy(m) for m in step.jacobian(w, p))
    r_z, r_y = r_w[:, NY:].tocsc(), r_w[:, :NY].toarray()
    dz = -spla.splu(r_z).solve(r_y)
    A = y_w[:, :NY].toarray() + y_w[:, NY:] @ dz
    return StepSensitivity(np.asarray(A), np.vstack([np.eye(NY), dz]))


def input_sensitivity(step: StepModel, w: np.ndarray, p: np.ndarray,
                      u: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) of the step map y_next(y0, u) at a solved step w, the biped's inputs u held over
    the step (default 0): A = dy_next/dy0 (3x3), B = dy_next/du (3 x inputs).

    Both from one Jacobian of the collocation equations and one sparse LU of r_z:
    dz/d(y0, u) = -r_z^-1 [r_y0, r_u], then y_next's total derivatives. At u = 0, A is
    `step_sensitivity`'s A.
    """
    u = np.zeros(step.input_jacobian.size1_in(2)) if u is None else np.asarray(u, float)
    r_w, r_u, y_w, y_u = (to_scipy(m) for m in step.input_jacobian(w, p, u))
    r_z = r_w[:, NY:].tocsc()
    dz = -spla.splu(r_z).solve(np.hstack([r_w[:, :NY].toarray(), r_u.toarray()]))
    total = np.hstack([y_w[:, :NY].toarray(), y_u.toarray()]) + y_w[:, NY:] @ dz
    return np.asarray(total[:, :NY]), np.asarray(total[:, NY:])


def cycle_sensitivities(step: StepModel, W: np.ndarray, k: int, p: np.ndarray) -> list[StepSensitivity]:
    """Sensitivities of each of the k steps of a k-period solution W."""
    n = step.layout.size
    return [step_sensitivity(step, W[j * n:(j + 1) * n], p) for j in range(k)]


def monodromy(sens: list[StepSensitivity]) -> np.ndarray:
    """Jacobian of the k-step reduced map at the first step's post-impact state."""
    M = np.eye(NY)
    for s in sens:
        M = s.A @ M
    return M


def multipliers(M: np.ndarray) -> np.ndarray:
    """Eigenvalues of M, largest modulus first (ties: real part)."""
    mu = np.linalg.eigvals(M)
    return mu[np.lexsort((-mu.real, -np.abs(mu)))]


def is_stable(mu: np.ndarray) -> bool:
    """All multipliers strictly inside the unit circle."""
    return bool(np.all(np.abs(mu) < 1.0))


def critical_directions(sens: list[StepSensitivity], target: float = -1.0) -> list[np.ndarray]:
    """Per-step y0 perturbations of the real multiplier closest to `target`, carried around.

    The eigenvector v of the k-step map is propagated by the step Jacobians,
    dy[0] = v, dy[j+1] = A[j] dy[j]; for a doubling (multiplier -1) the 2k-period
    perturbation is (dy, -dy).
    """
    mu, V = np.linalg.eig(monodromy(sens))
    i = int(np.argmin(np.abs(mu - target) + 1e3 * np.abs(mu.imag)))
    v = np.real(V[:, i])
    dys = [v / np.linalg.norm(v)]
    for s in sens[:-1]:
        dys.append(s.A @ dys[-1])
    return dys


def test_functions(M: np.ndarray) -> dict[str, float]:
    """Scalar functions that change sign at bifurcations of the gait.

    PD: det(M + I) (a real multiplier through -1); fold: det(M - I) (through +1);
    NS: product of (mu_i mu_j - 1) over pairs (a complex pair through the unit circle).
    """
    mu = np.linalg.eigvals(M)
    ns = np.prod([mu[i] * mu[j] - 1 for i in range(len(mu)) for j in range(i + 1, len(mu))])
    return {"PD": float(np.linalg.det(M + np.eye(len(M)))),
            "fold": float(np.linalg.det(M - np.eye(len(M)))), "NS": float(np.real(ns))}
