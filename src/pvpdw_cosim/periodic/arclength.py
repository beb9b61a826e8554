"""Pseudo-arclength pieces shared by branches (continuation.BranchSystem: one parameter free)
and bifurcation curves (curve_system.CurveSystem: two parameters free).

A system is H(Z, pb) = 0 with one equation fewer than Z has unknowns. A step predicts along
the unit tangent t and corrects by Newton on H = 0 together with <t, Z - Z_pred> = 0, one
CasADi rootfinder built once. The inner product weighs only the post-impact states, the
step durations and the free parameters, so a step length means the same for any mesh; the
tangent comes from the bordered Jacobian [H_Z; t_prev], which stays regular at folds.
"""
from __future__ import annotations

import casadi as ca
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from . import stability
from .collocation import StepLayout


def arclength_weights(layout: StepLayout, k: int, size: int, n_free: int) -> np.ndarray:
    """1 on each of the k steps' post-impact state and duration and on the n_free
    parameters (the last entries of Z), 0 elsewhere."""
    w = np.zeros(size)
    for j in range(k):
        o = j * layout.size
        w[o + layout.y0.start:o + layout.y0.stop] = 1.0
        w[o + layout.T] = 1.0
    w[size - n_free:] = 1.0
    return w


class ArclengthSystem:
    """Corrector, tangent and inner product of H(Z, pb) = 0 under `weights` (see above).

    `iterations` counts the Newton iterations of all corrections (for the benchmark)."""

    def __init__(self, name: str, Z: ca.MX, pb: ca.MX, H: ca.MX, weights: np.ndarray, tol: float):
        self.size = Z.numel()
        self.jacobian = ca.Function(f"{name}_jac", [Z, pb], [ca.jacobian(H, Z)])
        self.weights = weights
        # the arclength row touches only the weighted entries, so the Jacobian stays sparse
        self.sub = np.flatnonzero(weights)
        zp, tw = ca.MX.sym("zp", self.size), ca.MX.sym("tw", len(self.sub))
        F = ca.Function(f"{name}_row", [Z, ca.vertcat(pb, zp, tw)],
                        [ca.vertcat(H, ca.dot(tw, (Z - zp)[self.sub.tolist()]))])
        self.corrector = ca.rootfinder(f"{name}_newton", "newton", F,
                                       {"abstol": tol, "abstolStep": 1e-14, "max_iter": 12,
                                        "error_on_fail": False})
        self.iterations = 0

    def inner(self, a: np.ndarray, b: np.ndarray) -> float:
        """The weighted inner product <a, b>."""
        return float(np.sum(self.weights * a * b))

    def norm(self, v: np.ndarray) -> float:
        return float(np.sqrt(np.sum(self.weights * v * v)))

    def correct(self, z_pred: np.ndarray, t: np.ndarray, pb: np.ndarray) -> tuple[np.ndarray | None, int]:
        """Newton from z_pred on the plane through it normal to t; (None, iters) on failure."""
        z = np.asarray(self.corrector(z_pred, np.concatenate(
            [pb, z_pred, (self.weights * t)[self.sub]]))).ravel()
        st = self.corrector.stats()
        iters = int(st.get("iter_count", 0))
        self.iterations += iters
        ok = bool(st.get("success")) and np.all(np.isfinite(z))
        return (z if ok else None), iters

    def tangent(self, z: np.ndarray, pb: np.ndarray, t_prev: np.ndarray) -> np.ndarray:
        """Unit tangent at z, oriented along t_prev: solves [H_Z; w t_prev] t = [0; 1]."""
        Hz = stability.to_scipy(self.jacobian(z, pb))
        A = sp.vstack([Hz, sp.csr_matrix(self.weights * t_prev)]).tocsc()
        rhs = np.zeros(self.size)
        rhs[-1] = 1.0
        t = spla.splu(A).solve(rhs)
        return t / self.norm(t)
