"""MFPT from a Markov chain on a mesh of the step map (Byl & Tedrake 2009).

The mesh: points of the post-impact state (theta1, theta2, dtheta1, dtheta2; after an uneven
step the posture is not symmetric, so the whole state), grown from the gait's post-impact
states over the states the walker reaches. Each point is stepped over the quadrature nodes of
dh ~ N(0, sigma^2): `bins` equal bins over +-`z_max` sigma (the outer ones open), each node
carrying its bin's probability. Each outcome gets a fate: it fell, it is doomed (it falls
within `probe` steps on level ground) or safe; where the fate changes between neighbouring
nodes, the edge in dh is bisected to `edge_tol` sigma and becomes the cells' boundary. An
outcome goes to the nearest mesh point of its fate, or becomes a new point when that is
farther than resolution * (1 + d / grading) (distances in units of each coordinate's spread
after one step from the gait, `scales`; d the outcome's distance from the gait), up to
`max_points`. A fall goes to the absorbing state.

With Q the transitions among the mesh points, the expected number of steps before the fall
from point i is t_i = [(I - Q)^-1 1]_i - 1 (the fatal step is not counted, as in the Monte
Carlo runs); the MFPT is t at the gait's point. The metastable estimate 1 / (1 - lambda_2),
lambda_2 the largest eigenvalue of Q, is reported beside it. docs/robustness-of-gaits.md
compares both with Monte Carlo: they agree only where the MFPT is short (below about 8).
"""
from __future__ import annotations

import math
import time
from collections import deque

import numpy as np
from scipy import sparse
from scipy.sparse.linalg import eigs, spsolve
from scipy.stats import norm

from pvpdw_cosim.errors import InputError
from pvpdw_cosim.progress import Progress

from .terrain import check_sigma
from .walker import Walker

BINS = 21
Z_MAX = 5.0
EDGE_TOL = 1e-3        # in units of sigma
RESOLUTION = 0.5       # in units of each coordinate's spread
MAX_POINTS = 3000
GRADING = 2.0          # the mesh coarsens with the distance from the gait (in spreads)
PROBE = 10             # level-ground steps that tell a doomed state from a safe one


def quadrature(sigma: float, bins: int = BINS, z_max: float = Z_MAX) -> tuple[np.ndarray, np.ndarray]:
    """(nodes, cell boundaries) of dh: bins equal bins over +-z_max sigma, the outer ones open."""
    if isinstance(bins, bool) or not isinstance(bins, (int, np.integer)) or bins < 3 or bins % 2 == 0:
        raise InputError(f"bins must be an odd whole number >= 3, got {bins!r}")
    edges = np.linspace(-z_max, z_max, bins + 1) * sigma
    nodes = 0.5 * (edges[:-1] + edges[1:])
    bounds = edges.copy()
    bounds[0], bounds[-1] = -np.inf, np.inf
    return nodes, bounds


def scales(sim, walker: Walker, sigma: float) -> np.ndarray:
    """Each post-impact coordinate's spread after one step on the terrain: the standard
    deviation of F(x, dh) - F(x, 0) over dh ~ N(0, sigma^2) (Gauss-Hermite, 9 nodes), the
    largest over the gait's states x; floored at 1e-9 of the coordinate's size."""
    z, w = np.polynomial.hermite_e.hermegauss(9)
    w = w / w.sum()
    spread = np.zeros(4)
    for x in walker.cycle:
        y0 = walker.step(sim, x, 0.0)
        ys = [walker.step(sim, x, sigma * zk) for zk in z]
        ok = [(y, wk) for y, wk in zip(ys, w) if y is not None]
        if y0 is None or not ok:
            continue
        d = np.array([y - y0 for y, _ in ok])
        wk = np.array([wk for _, wk in ok]) / sum(wk for _, wk in ok)
        spread = np.maximum(spread, np.sqrt(wk @ d ** 2))
    size = np.maximum(np.abs(np.array(walker.cycle)).max(axis=0), 1e-3)
    return np.maximum(spread, 1e-9 * size)


SAFE, DOOMED, FELL = 0, 1, 2


def _fate(sim, walker: Walker, x: np.ndarray | None, probe: int) -> int:
    """FELL (x is None: the step fell), DOOMED (on level ground from x the walker falls
    within `probe` steps) or SAFE."""
    if x is None:
        return FELL
    r = walker.walk(sim, [0.0] * probe, state=x)
    return DOOMED if (r.fell or len(r.steps) < probe) else SAFE


def _edge(classify, a: float, b: float, tol: float) -> float:
    """The dh between a and b (of different classes) where the class of a ends."""
    ca = classify(a)[1]
    while abs(b - a) > tol:
        m = 0.5 * (a + b)
        if classify(m)[1] == ca:
            a = m
        else:
            b = m
    return 0.5 * (a + b)


def _outcomes(sim, walker, x, sigma, nodes, bounds, edge_tol, probe):
    """For the step from x: [(next state, its fate, probability)] of the surviving cells, and
    the fall probability. Cells are split where the fate changes between nodes."""
    def classify(dh):
        y = walker.step(sim, x, dh)
        return y, _fate(sim, walker, y, probe)
    got = [classify(dh) for dh in nodes]
    b = bounds.copy()
    for k in range(1, len(nodes)):
        if got[k - 1][1] != got[k][1]:
            b[k] = _edge(classify, nodes[k - 1], nodes[k], edge_tol * sigma)
    cdf = norm.cdf(b / sigma)
    out = [(y, fate, float(cdf[k + 1] - cdf[k])) for k, (y, fate) in enumerate(got) if fate != FELL]
    return out, max(0.0, 1.0 - sum(p for _, _, p in out))


def markov_chain(sim, walker: Walker, sigma: float, bins: int = BINS, z_max: float = Z_MAX,
                 resolution: float = RESOLUTION, max_points: int = MAX_POINTS, edge_tol: float = EDGE_TOL,
                 probe: int = PROBE, grading: float = GRADING, progress: bool = True) -> dict:
    """The mesh, its transitions (sparse Q, fall probabilities) and what they give."""
    sigma = check_sigma(sigma)
    if not (isinstance(resolution, (int, float)) and resolution > 0 and math.isfinite(resolution)):
        raise InputError(f"the mesh resolution must be a positive number, got {resolution!r}")
    if isinstance(max_points, bool) or not isinstance(max_points, (int, np.integer)) or max_points < 1:
        raise InputError(f"max_points must be a whole number >= 1, got {max_points!r}")
    t0 = time.perf_counter()
    if sigma == 0:
        nodes, bounds, scale = np.zeros(1), np.array([-np.inf, np.inf]), np.ones(4)
    else:
        nodes, bounds = quadrature(sigma, bins, z_max)
        scale = scales(sim, walker, sigma)
    pts = np.zeros((max_points, 4))
    fates = np.zeros(max_points, dtype=int)
    n = 0
    for x in walker.cycle:
        pts[n] = x
        n += 1
    n_cycle = n
    queue = deque(range(n))
    rows, cols, vals, fall = [], [], [], {}
    capped, far, done = 0, 0.0, 0
    bar = Progress(["mesh"], [n], enabled=progress, unit="points")
    try:
        while queue:
            i = queue.popleft()
            outs, fall[i] = _outcomes(sim, walker, pts[i], sigma, nodes, bounds, edge_tol, probe)
            for y, fate, p in outs:
                gap = np.sqrt(np.sum(((y - pts[:n]) / scale) ** 2, axis=1))
                d = gap.copy()
                d[fates[:n] != fate] = np.inf     # never snap across the level-ground fate
                j = int(np.argmin(d))
                if d[j] > resolution * (1.0 + float(np.min(gap[:n_cycle])) / grading):
                    if n < max_points:
                        pts[n], fates[n], j = y, fate, n
                        queue.append(n)
                        n += 1
                    elif np.isfinite(d[j]):
                        capped += 1
                        far = max(far, float(d[j]))
                    else:   # no mesh point of this fate and no room: the nearest of any
                        capped += 1
                        j = int(np.argmin(gap))
                rows.append(i)
                cols.append(j)
                vals.append(p)
            done += 1
            bar.totals[0] = n
            bar.update(0, done)
    finally:
        bar.close()
    Q = sparse.csr_matrix((vals, (rows, cols)), shape=(n, n))
    f = np.array([fall[i] for i in range(n)])
    return {"Q": Q, "fall": f, "points": pts[:n], "scale": scale, "nodes": nodes, "capped": capped,
            "farthest_capped": far, "build_s": time.perf_counter() - t0}


def solve_chain(chain: dict) -> dict:
    """MFPT from the gait's point (index 0) and 1 / (1 - lambda_2) of a chain, on the points
    reachable from the gait's (a reachable point from which no fall is reachable: no fall)."""
    Q, f = chain["Q"], chain["fall"]
    live = _search(Q, [0])
    falls = _search(Q.T.tocsr(), np.flatnonzero(f > 0))
    if not np.all(falls[live]):
        return {"mfpt": None, "never_falls": True, "lambda2": 1.0, "mfpt_lambda2": None}
    keep = np.flatnonzero(live)           # sorted: the gait's point stays first
    Qk = Q[keep][:, keep]
    t = spsolve((sparse.identity(len(keep), format="csc") - Qk.tocsc()), np.ones(len(keep)))
    lam = _lambda2(Qk)
    return {"mfpt": float(t[0] - 1.0), "never_falls": False, "lambda2": lam,
            "mfpt_lambda2": 1.0 / (1.0 - lam) if lam < 1 else None,
            "one_step_fall_probability_at_gait": float(f[0]), "points_reached": int(len(keep))}


def _search(A, start) -> np.ndarray:
    """The points reachable from `start` along the nonzero entries of A (row -> column)."""
    seen = np.zeros(A.shape[0], dtype=bool)
    seen[list(start)] = True
    stack = list(start)
    while stack:
        i = stack.pop()
        for j in A.indices[A.indptr[i]:A.indptr[i + 1]]:
            if not seen[j]:
                seen[j] = True
                stack.append(j)
    return seen


def _lambda2(Q) -> float:
    if Q.shape[0] <= 2:
        return float(np.max(np.abs(np.linalg.eigvals(Q.toarray()))))
    try:
        return float(np.max(np.abs(eigs(Q, k=1, which="LM", return_eigenvectors=False, tol=1e-10))))
    except Exception:  # noqa: BLE001 (ARPACK did not converge: the dense matrix)
        return float(np.max(np.abs(np.linalg.eigvals(Q.toarray()))))


def markov(sim, walker: Walker, sigma: float, **kw) -> dict:
    """The MFPT of `walker` at `sigma` from the Markov chain: a JSON-ready result."""
    chain = markov_chain(sim, walker, sigma, **kw)
    out = {"method": "markov", "controller": walker.controller, "sigma": float(sigma), **solve_chain(chain),
           "mesh_points": int(chain["Q"].shape[0]), "nodes": len(chain["nodes"]),
           "resolution": kw.get("resolution", RESOLUTION), "capped_outcomes": chain["capped"],
           "farthest_capped": chain["farthest_capped"], "wall_s": chain["build_s"]}
    return out
