"""MFPT from a Markov chain on a mesh of the step map (Byl & Tedrake 2009).

The mesh: points of the post-impact state (theta1, theta2, dtheta1, dtheta2; after an uneven
step the posture is not symmetric, so the whole state): the gait's post-impact states, then
the states `pilots` seeded walks on the terrain reach, each kept when it is farther than
resolution * (1 + d / grading) from every kept point of its fate (distances in units of each
coordinate's spread after one step from the gait, `scales`; d the state's distance from the
gait), up to `max_points`. Each point is stepped over the quadrature nodes of dh ~ N(0,
sigma^2): `bins` equal bins over +-`z_max` sigma (the outer ones open), each node carrying its
bin's probability. Each outcome gets a fate: it fell, it is doomed (it falls within `probe`
steps on level ground) or safe; where the fate changes between neighbouring nodes, the edge in
dh is bisected to `edge_tol` sigma and becomes the cells' boundary. An outcome goes to the
nearest mesh point of its fate; a fall to the absorbing state.

Why pilots and a fine spacing far out: the snapping of an outcome to a mesh point adds a
spread of the order of the spacing at every step, and the open loop's gait is weakly damped,
so its walks spread over 8 to 18 spreads (standard deviations) before they fall. A mesh grown
from the gait over every outcome, coarsening as 1 + d/2, was 25 to 35 % short there; at
1 + d/8 it passed 5000 points at 1 mm (the tails of the quadrature spawn points nobody walks
to). The pilots put the points where walks go; where walks are very long (Table I at 0.5 mm)
they reach the fall boundary thinly and the chain is long. docs/robustness-of-gaits.md gives
the measurements.

With Q the transitions among the mesh points, the expected number of steps before the fall
from point i is t_i = [(I - Q)^-1 1]_i - 1 (the fatal step is not counted, as in the Monte
Carlo runs); the MFPT is t at the gait's point. The metastable estimate 1 / (1 - lambda_2),
lambda_2 the largest eigenvalue of Q, is reported beside it.
"""
from __future__ import annotations

import math
import time

import numpy as np
from scipy import sparse
from scipy.sparse.linalg import eigs, spsolve
from scipy.stats import norm

from pvpdw_cosim.errors import InputError
from pvpdw_cosim.progress import Progress

from .terrain import check_sigma, rough_terrain
from .walker import Walker

BINS = 21
Z_MAX = 5.0
EDGE_TOL = 1e-3        # in units of sigma
RESOLUTION = 0.5       # in units of each coordinate's spread
MAX_POINTS = 3000
GRADING = 8.0          # the mesh coarsens with the distance from the gait (in spreads)
PROBE = 10             # level-ground steps that tell a doomed state from a safe one
PILOTS = 200           # walks whose states place the mesh
PILOT_STEPS = 1000     # steps of a pilot walk at most
PILOT_SEED = 1_000_003  # their terrains' seed, not one a Monte Carlo study uses by default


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


def pilot_states(sim, walker: Walker, sigma: float, pilots: int = PILOTS, steps: int = PILOT_STEPS,
                 seed: int = PILOT_SEED) -> np.ndarray:
    """The post-impact states of `pilots` walks from the gait over rough terrain (run i walks
    `rough_terrain(steps, sigma, seed, run=i)`; a seed of its own, so the mesh is not fitted to
    the Monte Carlo runs' terrains), in the order they were reached."""
    out = []
    for i in range(pilots):
        r = walker.walk(sim, rough_terrain(steps, sigma, seed, run=i))
        out += [s["state_plus"] for s in r.steps]
    return np.array(out, dtype=float).reshape(-1, 4)


def markov_chain(sim, walker: Walker, sigma: float, bins: int = BINS, z_max: float = Z_MAX,
                 resolution: float = RESOLUTION, max_points: int = MAX_POINTS, edge_tol: float = EDGE_TOL,
                 probe: int = PROBE, grading: float = GRADING, pilots: int = PILOTS,
                 pilot_steps: int = PILOT_STEPS, progress: bool = True) -> dict:
    """The mesh, its transitions (sparse Q, fall probabilities) and what they give."""
    sigma = check_sigma(sigma)
    if not (isinstance(resolution, (int, float)) and resolution > 0 and math.isfinite(resolution)):
        raise InputError(f"the mesh resolution must be a positive number, got {resolution!r}")
    for name, value, low in (("max_points", max_points, 1), ("pilots", pilots, 0), ("pilot_steps", pilot_steps, 1)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
            raise InputError(f"{name} must be a whole number >= {low}, got {value!r}")
    t0 = time.perf_counter()
    if sigma == 0:
        nodes, bounds, scale = np.zeros(1), np.array([-np.inf, np.inf]), np.ones(4)
    else:
        nodes, bounds = quadrature(sigma, bins, z_max)
        scale = scales(sim, walker, sigma)
    pts, fates = _mesh(sim, walker, sigma, scale, resolution, grading, max_points, probe, pilots, pilot_steps)
    n = len(pts)
    rows, cols, vals, fall = [], [], [], np.zeros(n)
    capped, far = 0, 0.0
    bar = Progress(["mesh"], [n], enabled=progress, unit="points")
    try:
        for i in range(n):
            outs, fall[i] = _outcomes(sim, walker, pts[i], sigma, nodes, bounds, edge_tol, probe)
            for y, fate, p in outs:
                gap = np.sqrt(np.sum(((y - pts) / scale) ** 2, axis=1))
                d = np.where(fates == fate, gap, np.inf)   # never snap across the level-ground fate
                j = int(np.argmin(d)) if np.isfinite(d).any() else int(np.argmin(gap))
                if gap[j] > _spacing(gap[:len(walker.cycle)], resolution, grading):
                    capped += 1                            # beyond the states the pilots reached
                    far = max(far, float(gap[j]))
                rows.append(i)
                cols.append(j)
                vals.append(p)
            bar.update(0, i + 1)
    finally:
        bar.close()
    Q = sparse.csr_matrix((vals, (rows, cols)), shape=(n, n))
    return {"Q": Q, "fall": fall, "points": pts, "scale": scale, "nodes": nodes, "capped": capped,
            "farthest_capped": far, "build_s": time.perf_counter() - t0}


def _spacing(gap_to_cycle: np.ndarray, resolution: float, grading: float) -> float:
    """The mesh spacing at a state whose distances from the gait's states are `gap_to_cycle`."""
    return resolution * (1.0 + float(np.min(gap_to_cycle)) / grading)


def _mesh(sim, walker, sigma, scale, resolution, grading, max_points, probe, pilots, pilot_steps):
    """The gait's states, then each pilot state farther than the spacing from every point of its
    level-ground fate so far (up to max_points); and the points' fates."""
    cycle = np.array(walker.cycle, dtype=float)
    pts = np.zeros((max(max_points, len(cycle)), 4))
    pts[:len(cycle)] = cycle
    fates = np.full(len(pts), SAFE)
    n = len(cycle)
    for y in pilot_states(sim, walker, sigma, pilots, pilot_steps) if sigma > 0 else ():
        if n >= max_points:
            break
        fate = _fate(sim, walker, y, probe)
        gap = np.sqrt(np.sum(((y - pts[:n]) / scale) ** 2, axis=1))
        if np.min(gap[fates[:n] == fate], initial=np.inf) > _spacing(gap[:len(cycle)], resolution, grading):
            pts[n], fates[n] = y, fate
            n += 1
    return pts[:n], fates[:n]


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
