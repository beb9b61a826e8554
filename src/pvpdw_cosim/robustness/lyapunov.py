"""The largest Lyapunov exponent of the step-to-step map along a walker's attractor.

The step map P takes a post-impact state on the section y = (theta1, dtheta1, dtheta2)
(theta2 = -theta1) to the next one. Along the orbit y_0, y_1, ... of the attractor a tangent
vector is carried by the step map's Jacobians and renormalised each step (Benettin's method,
the one-vector form), and

    lambda = (1/n) sum_k log |J(y_k) v_k|,   v_{k+1} = J(y_k) v_k / |J(y_k) v_k|

(per step, natural logarithm), averaged after `align` steps that only turn v towards the
most expanding direction (so the start vector's transient stays out of the mean). On a
k-period gait lambda -> (1/k) log |mu_max| (mu the gait's Floquet multipliers); on a stable
gait it is negative; a positive lambda on a bounded walk is chaos. Two independent ways to
the Jacobian-vector products:

fmu          the FMU itself: J v = (P(y + eps v) - P(y - eps v)) / (2 eps), each P one FMU
             run of one step at solver tolerance 1e-12 (eps = 1e-6: the difference error is
             about tol / eps and eps^2, both near 1e-12 relative)
collocation  the step's collocation equations (periodic.collocation.FloorStep), solved from
             each post-impact state (the scipy map's step as the Newton guess) and
             differentiated by the implicit function theorem: an exact Jacobian of the
             discretised step
"""
from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from pvpdw_cosim import params as parameters
from pvpdw_cosim import presets
from pvpdw_cosim.errors import GaitNotFound, InputError
from pvpdw_cosim.periodic import model_functions as mf

METHODS = ("fmu", "collocation")
FD_EPS = 1e-6        # the FMU method's difference step on the section (rad, rad/s)
FD_TOL = 1e-12       # the FMU's solver tolerance for it
MAX_STEPS = 1_000_000


@dataclass
class Lyapunov:
    """The exponent (per step) and how it was obtained."""

    exponent: float
    steps: int                       # steps averaged over
    discarded: int                   # transient steps walked first
    aligned: int                     # steps that turned the tangent vector, not averaged
    method: str
    running: list[float] = field(default_factory=list)   # the estimate after each step
    end_state: tuple[float, ...] = ()

    def as_dict(self) -> dict:
        return {"exponent": self.exponent, "steps": self.steps, "discarded": self.discarded,
                "aligned": self.aligned,                 "method": self.method, "end_state": list(self.end_state),
                "running": self.running}


def _check(steps: object, discard: object, align: object, method: object) -> tuple[int, int, int, str]:
    n = parameters.whole("steps", steps, least=1, most=MAX_STEPS)
    d = parameters.whole("discard", discard, least=0, most=MAX_STEPS)
    a = parameters.whole("align", align, least=0, most=MAX_STEPS)
    if method not in METHODS:
        raise InputError(f"method must be one of {', '.join(METHODS)}, not {method!r}")
    return n, d, a, str(method)


def _fmu_map(sim, params: Mapping[str, float | bool]) -> Callable[[np.ndarray], np.ndarray]:
    def step(y: np.ndarray) -> np.ndarray:
        x = sim.step_map(tuple(mf.section_embedding() @ y), params=params, tol=FD_TOL)
        return mf.section_coordinates(x)
    return step


def _fmu_tangent(step: Callable[[np.ndarray], np.ndarray], y: np.ndarray, v: np.ndarray) -> np.ndarray:
    return (step(y + FD_EPS * v) - step(y - FD_EPS * v)) / (2 * FD_EPS)


def _collocation_step(p: np.ndarray) -> Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]:
    """y -> (y_next, J (3x3)) from the collocation of the step starting at y."""
    from pvpdw_cosim.periodic import scipy_map
    from pvpdw_cosim.periodic.collocation import floor_step
    floor = floor_step()
    S = mf.section_embedding()

    def step(y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x0 = S @ y
        sim_step, reason = scipy_map.simulate_step(x0, p, rtol=1e-10, atol=1e-10)
        if sim_step is None or reason:
            raise GaitNotFound(f"the walker falls on the attractor: {reason}")
        w0 = floor.layout.from_path(y, sim_step.record["T"], sim_step.path)
        w = floor.solve(w0, x0, p)
        sens = floor.sensitivity(w, x0, p)
        x_plus = floor.outputs(w, x0, p)[:mf.N_MECH]
        return mf.section_coordinates(x_plus), sens[:mf.N_MECH, :mf.N_MECH][mf.SECTION] @ S
    return step


def largest_exponent(params: Mapping[str, object] | None = None, *, state: Sequence[float] | None = None,
                     steps: int = 1000, discard: int = 200, align: int = 20, method: str = "fmu", sim=None,
                     progress: Callable[[int], None] | None = None) -> Lyapunov:
    """The largest Lyapunov exponent (per step) of the step map at `params`, along the orbit
    from post-impact `state` (default: the parameters' start state) after `discard` steps,
    over `steps` steps that follow `align` steps of turning the tangent vector.

    GaitNotFound if the walker falls on the way (a fall is no attractor). `sim` (a
    Simulator) is used by the fmu method and for the transient; one is opened when None.
    `progress(k)` is called after each averaged step.
    """
    n, d, a, method = _check(steps, discard, align, method)
    params = parameters.check(params)
    params.pop("tol", None)
    start = parameters.check_state(state) if state is not None else presets.start_state(params)
    own = sim is None
    if own:
        from pvpdw_cosim.simulate import Simulator
        sim = Simulator()
    try:
        run = sim.run(n_steps=d, state=start, params=params, tol=FD_TOL) if d else None
        if run is not None and (run.fell or len(run.steps) < d):
            raise GaitNotFound(f"the walker falls in the transient, at step {len(run.steps)}: {run.reason}")
        x = np.array(run.steps[-1]["state_plus"] if run else start, float)
        y = mf.section_coordinates(x)
        if method == "fmu":
            fmu_step = _fmu_map(sim, params)
        else:
            colloc_step = _collocation_step(parameters.vector(params))
        v = np.ones(3) / np.sqrt(3.0)
        total, running = 0.0, []
        for k in range(a + n):
            if method == "fmu":
                y_next, w = fmu_step(y), _fmu_tangent(fmu_step, y, v)
            else:
                y_next, J = colloc_step(y)
                w = J @ v
            if not (np.all(np.isfinite(y_next)) and np.all(np.isfinite(w))):
                raise GaitNotFound(f"the walker falls on the attractor, at step {d + k + 1}")
            g = float(np.linalg.norm(w))
            if g == 0.0:
                raise GaitNotFound("the tangent vector vanished: the step map is singular there")
            if k >= a:
                total += np.log(g)
                running.append(total / (k - a + 1))
                if progress:
                    progress(k - a + 1)
            v, y = w / g, y_next
        return Lyapunov(exponent=total / n, steps=n, discarded=d, aligned=a, method=method, running=running,
                        end_state=tuple(float(c) for c in mf.section_embedding() @ y))
    finally:
        if own:
            sim.close()


def exponent_sweep(name: str, values: Sequence[float], params: Mapping[str, object] | None = None, *,
                   state: Sequence[float] | None = None, steps: int = 200, discard: int = 100,
                   align: int = 20, method: str = "fmu",
                   progress: Callable[[int], None] | None = None) -> dict:
    """The exponent along `values` of parameter `name`, each value starting where the last
    one ended (as the paper's sweeps carry the state, so the walk stays on the attractor
    through the doublings). The sweep ends at the first value where the walker falls, which
    is named in the result, or at Ctrl-C (`interrupted`, the values so far kept);
    `progress(i)` after each value."""
    from pvpdw_cosim.simulate import Simulator
    params = parameters.check(params)
    out: dict = {"param": name, "base": {k: v for k, v in params.items() if k != name}, "steps": steps,
                 "discard": discard, "align": align, "method": method, "points": [], "fell_at": None,
                 "interrupted": False}
    x = state
    with Simulator() as sim:
        try:
            for i, value in enumerate(values):
                try:
                    r = largest_exponent({**params, name: float(value)}, state=x, steps=steps,
                                         discard=discard, align=align, method=method, sim=sim)
                except GaitNotFound as e:
                    out["fell_at"] = {"value": float(value), "why": str(e)}
                    break
                out["points"].append({"value": float(value), "exponent": r.exponent})
                x = r.end_state
                if progress:
                    progress(i + 1)
        except KeyboardInterrupt:
            out["interrupted"] = True
    return out


def sweep_study(out_dir, name: str, values: Sequence[float], params: Mapping[str, object] | None = None, *,
                continuation=None, **kw) -> dict:
    """`exponent_sweep` written to out_dir as lyapunov.json and lyapunov.png; the doublings
    of a continuation's JSON file (`pvpdw continue`'s continuation.json), when given, are
    marked in the figure and their Feigenbaum ratios stored beside the sweep."""
    import json
    from pathlib import Path

    from pvpdw_cosim.errors import DataError
    from pvpdw_cosim.periodic.cascade import cascade
    from pvpdw_cosim.plots.lyapunov import exponent_plot
    from pvpdw_cosim.records import replacing
    chain = None
    if continuation is not None:
        try:
            chain = cascade(json.loads(Path(continuation).read_text())["bifurcations"])
        except (OSError, ValueError, KeyError, TypeError) as e:
            raise DataError(f"{continuation}: not a continuation.json of pvpdw continue ({e})") from None
    result = exponent_sweep(name, values, params, **kw)
    result["cascade"] = chain
    out = Path(out_dir)
    with replacing(out / "lyapunov.json") as tmp:
        tmp.write_text(json.dumps(result, indent=1))
    exponent_plot(result, out / "lyapunov.png", chain["doublings"] if chain else None)
    result["files"] = {"json": str(out / "lyapunov.json"), "figure": str(out / "lyapunov.png")}
    return result
