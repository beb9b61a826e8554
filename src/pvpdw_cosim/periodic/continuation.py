"""Pseudo-arclength continuation of k-period gaits in one model parameter.

The unknowns are z = (W, lam): the k-period BVP's W (collocation.py) and the parameter. A
step predicts along the unit tangent t and corrects with Newton on
    G(W, lam) = 0,   <t, z - z_pred> = 0,
one CasADi rootfinder built once per (parameter, k) (arclength.py: the weighted inner
product, the corrector and the bordered tangent).

Along the branch the test functions of stability.test_functions and the physical margins of
gait.MARGINS are watched; a sign change between two points is located to `tol` in lam by an
Illinois (safeguarded secant) iteration on the arclength from the earlier point. At a period
doubling the branch of twice the period is entered along the -1 eigenvector (switch_branch).
"""
from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from pvpdw_cosim import params as parameters
from pvpdw_cosim import presets
from pvpdw_cosim.errors import GaitNotFound, InputError
from pvpdw_cosim.progress import Progress

from . import stability
from .arclength import ArclengthSystem, arclength_weights
from .cascade import cascade
from .collocation import Scheme, periodic_residual, step_model
from .gait import PeriodicGait, doubling_direction, minimal_period, solve_from_simulation, solve_gait

DISCRETE = ("margin:early_strike", "margin:fall")   # on/off tests, located by bisection
MAX_DIRECT_PERIOD = 16   # solved directly; longer periods come from branch switching
# collocation points of one gait system (k x elements x degree): memory and time grow with
# them (measured: 2700, period 1 at 300 x 9, took 13 s and 572 MB on 2 shared cores)
MAX_GAIT_POINTS = 4000


# ---------------------------------------------------------------------------- the requests' rules
def check_period(k: object, most: int | None = MAX_DIRECT_PERIOD) -> int:
    """k as a gait period: a power of 2, at most `most` (a direct solve); InputError otherwise.
    The one rule of every periodic tool (solve, continuation, curves)."""
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)):
        raise InputError(f"a gait period is a whole number (1, 2, 4, ...), not {k!r}")
    k = int(k)
    if k < 1 or k & (k - 1):
        raise InputError(f"the period must be a power of 2 (1, 2, 4, ...), got {k}")
    if most is not None and k > most:
        raise InputError(f"period {k}: a direct solve goes up to period {most}; longer periods "
                         f"come from branch switching (continuation with max_period, "
                         f"`pvpdw continue --max-period K`)")
    return k


def collocation_parameters(overrides: Mapping[str, object] | None) -> dict[str, float | bool]:
    """Parameter overrides for the collocation solver, checked against the table
    (params.check). `tol`, the FMU solver's tolerance, has no meaning here and is refused
    rather than ignored."""
    values = parameters.check(overrides)
    if "tol" in values:
        raise InputError("tol is the FMU solver's tolerance; the collocation solver does not use it "
                         "(its accuracy is set by the scheme's elements and degree)")
    return values


def check_continued(name: object, need: str = "continue in a real model parameter") -> str:
    """`name` as a parameter to continue in: a real model parameter of the robot."""
    if not isinstance(name, str):
        raise InputError(f"a parameter name is a string, not {name!r}")
    var = parameters.variable(name.strip())
    if var.section != "parameter" or var.type != "Real":
        raise InputError(f"{var.name} is a {var.section} of type {var.type}; {need}")
    return var.name


def check_scheme(scheme: object, k: int = 1) -> Scheme:
    """`scheme` as a collocation Scheme (whose own checks bound it) whose k-period system
    is not too large: at most MAX_GAIT_POINTS collocation points (k x elements x degree)."""
    if not isinstance(scheme, Scheme):
        raise InputError(f"scheme must be a collocation Scheme, not {type(scheme).__name__}")
    n = k * scheme.elements * scheme.degree
    if n > MAX_GAIT_POINTS:
        raise InputError(f"the {k}-period gait with {scheme.elements} elements of degree "
                         f"{scheme.degree} has {n} collocation points; at most {MAX_GAIT_POINTS} "
                         f"(fewer elements, a lower degree or a shorter period)")
    return scheme


@dataclass
class BranchPoint:
    """A converged point: the gait, z = (W, lam) and the unit tangent there."""

    gait: PeriodicGait
    z: np.ndarray
    tangent: np.ndarray

    @property
    def param(self) -> float:
        return float(self.z[-1])

    @property
    def tests(self) -> dict[str, float]:
        return stability.test_functions(self.gait.monodromy)

    def record(self, name: str) -> dict:
        """JSON-ready summary of the point."""
        g = self.gait
        return {"param": self.param, "name": name, "period": g.k,
                "alpha": [s["alpha"] for s in g.steps], "T": [s["T"] for s in g.steps],
                "dX": [s["dX"] for s in g.steps], "dE": [s["dE"] for s in g.steps],
                "SR": [s["SR"] for s in g.steps], "v": g.cycle_v, "cycle_SR": g.cycle_SR,
                "cycle_T": g.period,
                "multipliers": [[float(m.real), float(m.imag)] for m in g.multipliers],
                "stable": g.stable, "valid": g.valid, "margins": g.margins}


@dataclass
class Bifurcation:
    """A located special point: PD, fold, NS, or 'invalid' (a margin reaching zero)."""

    type: str
    point: BranchPoint
    period: int
    branch: int
    detail: str = ""

    @property
    def param(self) -> float:
        return self.point.param

    def record(self, name: str) -> dict:
        return {"type": self.type, "param": self.param, "name": name, "period": self.period,
                "branch": self.branch, "detail": self.detail,
                "alpha": [s["alpha"] for s in self.point.gait.steps],
                "multipliers": [[float(m.real), float(m.imag)] for m in self.point.gait.multipliers]}


@dataclass
class Branch:
    """A traced branch of k-period gaits and why it ended."""

    period: int
    index: int
    points: list[BranchPoint] = field(default_factory=list)
    bifurcations: list[Bifurcation] = field(default_factory=list)
    end: str = ""
    parent: int | None = None


class BranchSystem(ArclengthSystem):
    """The k-period BVP with parameter `name` free: z = (W, lam), its corrector and tangents."""

    def __init__(self, name: str, k: int, scheme: Scheme = Scheme(), codegen: bool = False,
                 tol: float = 1e-10):
        self.name, self.k, self.index = name, k, parameters.index(name)
        self.step = step_model(scheme, codegen)
        self.n = k * self.step.layout.size
        npar = self.step.function.size1_in(1)
        z, pb = ca.MX.sym("z", self.n + 1), ca.MX.sym("pb", npar)
        p = ca.vertcat(pb[:self.index], z[self.n], pb[self.index + 1:])
        G = periodic_residual(self.step, k, z[:self.n], p)
        super().__init__("pvpdw_branch", z, pb, G,
                         arclength_weights(self.step.layout, k, self.n + 1, 1), tol)

    def p_of(self, pb: np.ndarray, lam: float) -> np.ndarray:
        p = np.array(pb, float)
        p[self.index] = lam
        return p

    def point(self, z: np.ndarray, pb: np.ndarray, t_prev: np.ndarray,
              info: dict | None = None) -> BranchPoint:
        gait = PeriodicGait(self.k, self.p_of(pb, z[-1]), z[:-1], self.step, info or {})
        return BranchPoint(gait, z, self.tangent(z, pb, t_prev))


_SYSTEMS: dict[tuple, BranchSystem] = {}


def branch_system(name: str, k: int, scheme: Scheme = Scheme(), codegen: bool = False) -> BranchSystem:
    """A BranchSystem, built once per process."""
    key = (name, k, scheme, codegen)
    if key not in _SYSTEMS:
        _SYSTEMS[key] = BranchSystem(name, k, scheme, codegen)
    return _SYSTEMS[key]


@dataclass
class Settings:
    """Step control and location tolerances."""

    ds: float = 0.01          # first step (weighted arclength)
    ds_min: float = 1e-6
    ds_max: float = 0.04
    max_points: int = 400
    tol: float = 1e-8         # location tolerance in the parameter
    min_cos: float = 0.95     # reject steps that turn the tangent more than this
    max_step_gain: float = 1e6    # end the branch where a step Jacobian's norm exceeds this


MAX_POINTS = 100_000   # points of a branch, or of one direction of a curve


def check_settings(settings: Settings) -> None:
    """Step sizes, tolerances and counts of `settings` (Settings or a subclass) that can be
    used: numbers within bounds, ordered steps, whole counts; InputError names the field."""
    bounds = {"ds": (0, 1), "ds_min": (0, 1), "ds_max": (0, 1), "tol": (0, 1e-3),
              "max_step_gain": (1, 1e12), "bracket": (0, 10), "min_cos": (-1, 1)}
    for name, (lo, hi) in bounds.items():
        if not hasattr(settings, name):
            continue
        v = getattr(settings, name)
        if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) \
                or not lo < v <= hi or (name == "min_cos" and v == 1):
            raise InputError(f"settings.{name} must be a number in ({lo:g}, {hi:g}]"
                             f"{' below 1' if name == 'min_cos' else ''}, got {v!r}")
    if not settings.ds_min <= settings.ds <= settings.ds_max:
        raise InputError(f"settings: need ds_min <= ds <= ds_max, got {settings.ds_min:g}, "
                         f"{settings.ds:g}, {settings.ds_max:g}")
    parameters.whole("settings.max_points", settings.max_points, 1, MAX_POINTS)


def _tests(pt: BranchPoint) -> dict[str, float]:
    """All watched scalars at a point: bifurcation tests and validity margins."""
    out = dict(pt.tests)
    out.update({f"margin:{m}": v for m, v in pt.gait.margins.items()})
    out["margin:early_strike"] = -1.0 if any(s["early_strike"] for s in pt.gait.steps) else 1.0
    out["margin:fall"] = -1.0 if any(s["fall"] for s in pt.gait.steps) else 1.0
    return out


def _ns_crossing(a: BranchPoint, b: BranchPoint) -> bool:
    """A complex pair crossed the unit circle between a and b (NS test alone also flags
    neutral saddles mu_i mu_j = 1)."""
    def outside(pt):
        return sum(1 for m in pt.gait.multipliers if abs(m.imag) > 1e-9 and abs(m) > 1)
    return outside(a) != outside(b)


def _param_distance(p: BranchPoint, q: BranchPoint) -> float:
    return abs(p.param - q.param)


def locate(system, pb: np.ndarray, a, b, fn: Callable, tol: float, discrete: bool = False,
           distance: Callable = _param_distance):
    """The point between a and b where fn changes sign, until `distance` between the
    bracket's ends is below `tol` (default: in the parameter).

    Points between a and b are corrected from a along a's tangent at arclength s, as b was;
    Illinois iteration on s (bisection for on/off tests, which then return the last point
    on a's side). Any ArclengthSystem with `point` will do: a branch here, a two-parameter
    curve in periodic.curves.
    """
    lo = (0.0, fn(a), a)
    hi = (system.inner(a.tangent, b.z - a.z), fn(b), b)
    side, best = 0, b
    for _ in range(80):
        if distance(hi[2], lo[2]) < tol:
            break
        s = 0.5 * (lo[0] + hi[0]) if discrete else hi[0] - hi[1] * (hi[0] - lo[0]) / (hi[1] - lo[1])
        if not min(lo[0], hi[0]) < s < max(lo[0], hi[0]):
            s = 0.5 * (lo[0] + hi[0])
        z, _ = system.correct(a.z + s * a.tangent, a.tangent, pb)
        if z is None:
            break
        best = system.point(z, pb, a.tangent)
        f = fn(best)
        if f == 0:
            break
        if np.sign(f) == np.sign(lo[1]):
            lo = (s, f, best)
            hi = (hi[0], hi[1] / 2, hi[2]) if side == -1 else hi
            side = -1
        else:
            hi = (s, f, best)
            lo = (lo[0], lo[1] / 2, lo[2]) if side == 1 else lo
            side = 1
    if discrete:
        return lo[2]
    return min((lo[2], hi[2], best), key=lambda pt: abs(fn(pt)))


def trace(system: BranchSystem, pb: np.ndarray, first: BranchPoint, bounds: tuple[float, float],
          settings: Settings = Settings(), index: int = 0, progress: Progress | None = None,
          label: str = "", detect: bool = True, sink: list[Branch] | None = None) -> Branch:
    """Follow the branch from `first` (its tangent gives the direction) within bounds.

    Located special points are inserted among the branch points; the branch ends on a bound
    of the parameter range, at loss of validity, or when the step size underflows. With
    detect=False nothing is located (used to carry a solution to a parameter value). The
    branch is appended to `sink` as soon as it starts, so an interruption keeps its points.
    """
    lo, hi = min(bounds), max(bounds)
    branch = Branch(system.k, index, [first])
    if sink is not None:
        sink.append(branch)
    ds, cur = settings.ds, first
    while not branch.end:
        if interrupt_requested():   # Ctrl-C, taken here between two points, not inside CasADi
            raise KeyboardInterrupt
        if len(branch.points) >= settings.max_points:
            branch.end = "max_points"
            break
        z, iters = system.correct(cur.z + ds * cur.tangent, cur.tangent, pb)
        nxt = None
        if z is not None:   # beyond the bounds (maybe outside the table's range): located back
            nxt = system.point(z, pb, cur.tangent, {"iterations": iters})
            if system.inner(nxt.tangent, cur.tangent) < settings.min_cos:
                nxt = None
        if nxt is None:
            ds /= 2
            if ds < settings.ds_min:
                branch.end = "step size underflow"
            continue
        if max(np.linalg.norm(s.A, 2) for s in nxt.gait.sensitivities) > settings.max_step_gain:
            # typically T growing without bound as the gait nears the upright equilibrium;
            # the IFT Jacobian (and every test function) is unreliable from here on
            branch.points.append(nxt)
            branch.end = (f"ill-conditioned step map (a step Jacobian's norm > "
                          f"{settings.max_step_gain:g}, T = {nxt.gait.period:.3g} s)")
            break
        if not lo <= nxt.param <= hi:
            bound = hi if nxt.param > hi else lo
            nxt = locate(system, pb, cur, nxt, lambda pt, bound=bound: pt.param - bound, settings.tol * 1e-3)
            branch.end = "reached the end of the parameter range"
        found, stop = _special_points(cur, nxt, system, pb, settings, index) if detect else ([], "")
        branch.bifurcations.extend(found)
        branch.points.extend(f.point for f in found)
        if stop:
            branch.end = stop
        else:
            branch.points.append(nxt)
        cur = branch.points[-1]
        if progress is not None:
            progress.update_fraction(0, (cur.param - bounds[0]) / (bounds[1] - bounds[0]),
                            f"{label}period {system.k} {system.name}={cur.param:.5f} "
                            f"points {len(branch.points)}")
        ds = min(ds * (1.5 if iters <= 3 else 1.0 if iters <= 6 else 0.6), settings.ds_max)
    return branch


def _special_points(a: BranchPoint, b: BranchPoint, system: BranchSystem, pb: np.ndarray,
                    settings: Settings, index: int) -> tuple[list[Bifurcation], str]:
    """Locate what changed sign between a and b, in arclength order; if the branch ends
    there (validity lost, or merging into a shorter period), also why, cutting the list."""
    ta, tb = _tests(a), _tests(b)
    found = []
    for key in ta:
        if np.sign(ta[key]) == np.sign(tb[key]) or (key == "NS" and not _ns_crossing(a, b)):
            continue
        fn = (lambda k: lambda pt: _tests(pt)[k])(key)
        pt = locate(system, pb, a, b, fn, settings.tol, discrete=key in DISCRETE)
        if key.startswith("margin:"):
            found.append(Bifurcation("invalid", pt, system.k, index, key.split(":", 1)[1]))
        elif abs(fn(pt)) > min(abs(ta[key]), abs(tb[key])):
            continue   # a pole, not a root: the map is singular there (e.g. a grazing strike)
        elif key == "fold" and system.k > 1 and minimal_period(pt.gait, 1e-5) < system.k:
            m = minimal_period(pt.gait, 1e-5)
            found.append(Bifurcation("PD", pt, m, index, f"merges into the {m}-period branch"))
        else:
            found.append(Bifurcation(key, pt, system.k, index))
    found.sort(key=lambda f: system.inner(a.tangent, f.point.z - a.z))
    for i, f in enumerate(found):
        if f.type == "invalid":
            return found[:i + 1], f"invalid: {f.detail}"
        if f.period < system.k:
            return found[:i + 1], f"merged into the {f.period}-period branch"
    return found, ""


@dataclass
class Analysis:
    """All branches traced in [start, stop] of parameter `name` and their special points."""

    name: str
    start: float
    stop: float
    base: dict[str, float]
    branches: list[Branch]
    interrupted: bool = False   # Ctrl-C: the branches traced so far, the last one cut short

    @property
    def bifurcations(self) -> list[Bifurcation]:
        return [b for br in self.branches for b in br.bifurcations]

    def to_dict(self) -> dict:
        return {"param": self.name, "from": self.start, "to": self.stop, "base": self.base,
                "interrupted": self.interrupted,
                "branches": [{"index": b.index, "period": b.period, "parent": b.parent,
                              "end": b.end, "n_points": len(b.points)} for b in self.branches],
                "points": [dict(pt.record(self.name), branch=b.index)
                           for b in self.branches for pt in b.points],
                "bifurcations": [f.record(self.name) for f in self.bifurcations],
                "cascade": cascade(self.bifurcations)}


def first_point(system: BranchSystem, gait: PeriodicGait, direction: float) -> BranchPoint:
    """A BranchPoint from a solved gait, its tangent pointing to increasing/decreasing lam."""
    z = np.append(gait.W, gait.p[system.index])
    e = np.zeros_like(z)
    e[-1] = direction
    return system.point(z, gait.p, e, gait.info)


_STOP = threading.Event()
_DEPTH = [0]   # nested stop_on_interrupt contexts (a curve's start continues a branch)


def interrupt_requested() -> bool:
    """Ctrl-C was pressed inside stop_on_interrupt: stop at the next point."""
    return _STOP.is_set()


@contextlib.contextmanager
def stop_on_interrupt():
    """While continuing, Ctrl-C (SIGINT) asks the loop to stop at the next point: a
    KeyboardInterrupt raised inside a CasADi call would come out as a RuntimeError, and the
    points traced so far are kept. Only in the main thread (where signals arrive); nested
    contexts share the outermost one's request, which is cleared when it ends."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    _DEPTH[0] += 1
    if _DEPTH[0] == 1:
        _STOP.clear()
        old = signal.getsignal(signal.SIGINT)
        signal.signal(signal.SIGINT, lambda signum, frame: _STOP.set())
    try:
        yield
    finally:
        _DEPTH[0] -= 1
        if _DEPTH[0] == 0:
            signal.signal(signal.SIGINT, old)
            _STOP.clear()


def analyse(name: str, start: float, stop: float, overrides: Mapping[str, float] | None = None, *,
            period: int = 1, max_period: int = 4, scheme: Scheme = Scheme(),
            codegen: bool = False, settings: Settings = Settings(), progress: bool = False,
            start_gait: PeriodicGait | None = None) -> Analysis:
    """Trace the `period`-period branch from start to stop and, at each doubling, the branch
    of twice the period (up to max_period) within the same range.

    The first gait is `start_gait` (its parameters are used; its value of `name` must be
    `start`) or solve_periodic_gait(period, overrides with name = start).
    """
    stack = contextlib.ExitStack()
    name = check_continued(name)
    start, stop = (float(parameters.convert(name, v)) for v in (start, stop))
    if start == stop:
        raise InputError(f"{name}: the range's ends are equal ({start}); give a range")
    check_period(period)
    check_period(max_period, None)
    check_scheme(scheme, period)
    parameters.flag("codegen", codegen)
    parameters.flag("progress", progress)
    if start_gait is not None and not isinstance(start_gait, PeriodicGait):
        raise InputError(f"start_gait must be a PeriodicGait, not {type(start_gait).__name__}")
    if not isinstance(settings, Settings):
        raise InputError(f"settings must be continuation Settings, not {type(settings).__name__}")
    check_settings(settings)
    base = collocation_parameters(overrides)
    base.pop(name, None)
    parameters.vector({**base, name: start})
    parameters.vector({**base, name: stop})
    if start_gait is not None:
        p0 = start_gait.p
        if p0[parameters.index(name)] != start:
            raise InputError(f"start_gait has {name} = {p0[parameters.index(name)]}, not {start}")
        names = parameters.names()
        defaults = parameters.vector()
        base = {n: float(v) for n, v, d in zip(names, p0, defaults) if v != d and n != name}
    else:
        p0 = parameters.vector({**base, name: start})
    bar = Progress(["continuation"], [1000], enabled=progress, interval=2.0, unit="‰")
    branches: list[Branch] = []
    try:
        stack.enter_context(stop_on_interrupt())
        gait = start_gait or solve_periodic_gait(period, {**base, name: start}, scheme=scheme, codegen=codegen)
        sys1 = branch_system(name, gait.k, scheme, codegen)
        first = first_point(sys1, gait, np.sign(stop - start))
        trace(sys1, p0, first, (start, stop), settings, 0, bar, "branch 0 ", sink=branches)
        queue = list(branches)
        while queue:
            br = queue.pop(0)
            for bif in br.bifurcations:
                if bif.type != "PD" or bif.period != br.period or 2 * br.period > max_period:
                    continue
                try:
                    check_scheme(scheme, 2 * br.period)
                    sysk = branch_system(name, 2 * br.period, scheme, codegen)
                    pt = switch_branch(sysk, bif, p0)
                except (GaitNotFound, InputError) as err:
                    bif.detail = str(err)
                    continue
                doubled = _doubled_point(sysk, bif, p0)   # the new branch starts on it (figure)
                new = trace(sysk, p0, pt, (start, stop), settings, len(branches), bar,
                            f"branch {len(branches)} ", sink=branches)
                new.parent = br.index
                new.points.insert(0, doubled)
                queue.append(new)
    except KeyboardInterrupt:
        if not branches:
            raise
        if not branches[-1].end:
            branches[-1].end = "interrupted"
        return Analysis(name, start, stop, base, branches, interrupted=True)
    finally:
        late = interrupt_requested()   # read before the context ends (it clears the request)
        stack.close()
        bar.finish(0, bar.text[0])   # a branch may end before the range does
        bar.close()
    if late:   # interrupted while the last branch was being finished
        return Analysis(name, start, stop, base, branches, interrupted=True)
    return Analysis(name, start, stop, base, branches)


def switch_branch(system: BranchSystem, bif: Bifurcation, pb: np.ndarray,
                  eps: float = 1e-3) -> BranchPoint:
    """First point of the 2k-period branch born at a period doubling of a k-period branch.

    `system` is the 2k-period BranchSystem. The doubled k-period solution is a point of it
    where its branch crosses the new one; the new branch leaves along
    d = (dw_j dy_j, -dw_j dy_j), dy the -1 eigenvector carried around the k steps
    (stability.critical_directions). Newton on <d, z - z_bif - eps d> = 0 lands on the new
    branch, eps away from the crossing (larger eps is tried if it falls back).
    """
    g = bif.point.gait
    z0 = np.concatenate([g.W, g.W, [bif.param]])
    d = np.append(doubling_direction(g), 0.0)
    d /= system.norm(d)
    for e in (eps, 3 * eps, 1e-2):
        z, _ = system.correct(z0 + e * d, d, pb)
        if z is None:
            continue
        pt = system.point(z, pb, d)
        if minimal_period(pt.gait, 1e-9) == system.k:
            return pt
    raise GaitNotFound(f"branch switching at the doubling at {bif.param:.8g} did not leave "
                       f"the {g.k}-period branch")


def carry(gait: PeriodicGait, name: str, value: float, scheme: Scheme = Scheme(),
          codegen: bool = False, settings: Settings = Settings(ds_max=0.05)) -> PeriodicGait:
    """The gait continued (no detection) from its value of `name` to `value`."""
    system = branch_system(name, gait.k, scheme, codegen)
    here = float(gait.p[system.index])
    if here == value:
        return gait
    first = first_point(system, gait, np.sign(value - here))
    br = trace(system, gait.p, first, (here, value), settings, detect=False)
    last = br.points[-1]
    if abs(last.param - value) > 1e-8:
        raise GaitNotFound(f"the {gait.k}-period gait at {name} = {here:g} does not continue to "
                           f"{value:g} ({br.end} at {name} = {last.param:.6g})")
    return solve_gait(gait.k, system.p_of(gait.p, value), last.z[:-1], scheme, codegen)


def solve_periodic_gait(k: int, overrides: Mapping[str, float] | None = None, *, scheme: Scheme = Scheme(),
                        codegen: bool = False, x_start: Sequence[float] | None = None) -> PeriodicGait:
    """The k-period gait at the given parameters (the routes: _solve_periodic_gait).

    The arguments are checked first (check_period, check_scheme, collocation_parameters).
    Ctrl-C is taken between the solves (inside CasADi it would look like a failed solve and
    the next route would run): KeyboardInterrupt.
    """
    k = check_period(k)
    check_scheme(scheme, k)
    parameters.flag("codegen", codegen)
    overrides = collocation_parameters(overrides)
    with stop_on_interrupt():
        try:
            gait = _solve_periodic_gait(k, overrides, scheme=scheme, codegen=codegen, x_start=x_start)
        except GaitNotFound:
            if interrupt_requested():
                raise KeyboardInterrupt from None
            raise
        if interrupt_requested():
            raise KeyboardInterrupt
    return gait


def _solve_periodic_gait(k: int, overrides: Mapping[str, float] | None = None, *, scheme: Scheme = Scheme(),
                         codegen: bool = False, x_start: Sequence[float] | None = None) -> PeriodicGait:
    """The k-period gait at the given parameters (solve_periodic_gait, its arguments checked).

    Tried in turn: for a 1-period passive walker (the nearest preset not table1) started from
    its preset's state (x_start None or that state), the preset's gait continued to the given
    values; a guess simulated from x_start
    (default: presets.start_state, the table's when the law is on); for k > 1, a simulation
    started on the k/2-period gait at the same parameters (found the same way), which leaves
    it along its most unstable direction; the k-period gait of the table's defaults carried
    to the given values one overridden parameter at a time.
    """
    overrides = dict(overrides or {})
    p = parameters.vector(overrides)
    errors = []
    walker = presets.nearest(parameters.robot(overrides))
    from_walker = x_start is None or tuple(map(float, x_start)) == walker.state
    if from_walker and walker.name != presets.DEFAULT and k == 1:
        # a passive walker away from its preset: the preset's gait continued to the values,
        # so the gait found lies on the walker's branch (a simulation there may have left it)
        changed = {n: float(v) for n, v in parameters.robot(overrides).items()
                   if n in walker.params and float(v) != float(walker.params[n])}
        try:
            gait = solve_from_simulation(k, p=parameters.vector(walker.params), scheme=scheme,
                                         codegen=codegen, x_start=np.asarray(walker.state, float))
            for name, value in changed.items():
                gait = carry(gait, name, value, scheme, codegen)
            return gait
        except GaitNotFound as err:
            errors.append(f"continued from the preset {walker.name}: {err}")
    try:
        return solve_from_simulation(k, p=p, scheme=scheme, codegen=codegen,
                                     x_start=None if x_start is None else np.asarray(x_start, float))
    except GaitNotFound as err:
        errors.append(str(err))
    if k > 1:
        try:
            half = solve_periodic_gait(k // 2, overrides, scheme=scheme, codegen=codegen, x_start=x_start)
            return solve_from_simulation(k, p=p, x_start=half.state_plus, scheme=scheme, codegen=codegen)
        except GaitNotFound as err:
            errors.append(f"from the {k // 2}-period gait: {err}")
    defaults = parameters.vector()
    if not np.array_equal(p, defaults):
        try:
            gait = solve_from_simulation(k, p=defaults, scheme=scheme, codegen=codegen)
            for name, value in overrides.items():
                gait = carry(gait, name, float(value), scheme, codegen)
            return gait
        except GaitNotFound as err:
            errors.append(f"continued from the defaults: {err}")
    rest = [e for e in errors if "no gait:" in e]
    if rest:   # the model has no gait here, whatever the route
        raise GaitNotFound(rest[0][rest[0].index("no gait:"):])
    raise GaitNotFound(errors[0] + (f" (and {len(errors) - 1} other route(s) failed)" if len(errors) > 1 else ""))


def _doubled_point(system: BranchSystem, bif: Bifurcation, pb: np.ndarray) -> BranchPoint:
    """The doubling point as a (degenerate) point of the 2k-period branch."""
    g = bif.point.gait
    z = np.concatenate([g.W, g.W, [bif.param]])
    gait = PeriodicGait(system.k, g.p, z[:-1], system.step, g.info)
    return BranchPoint(gait, z, np.zeros_like(z))
