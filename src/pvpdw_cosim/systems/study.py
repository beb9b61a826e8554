"""Measurements on the systems: the communication step, and what the step controller achieves.

communication_step   the `pvpdw` system (biped + PVPDW-law FMU) against the one-FMU biped
                     for a range of H: errors in heel-strike times, alpha and SR after n
                     steps, the observed order and the H for a given agreement
masters_agree        one system, one H, three masters: libcosim, this package's master in
                     Jacobi ordering (libcosim's algorithm) and in Gauss-Seidel ordering
hold                 the `stabilized` system started off the gait against the open loop
lT_range             for which l_T (R = 0.3) the controller holds the 1-period gait
impulse_rejection    the largest swing-leg torque pulse after which the gait is regained
"""
from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pvpdw_cosim.params import STATES
from pvpdw_cosim.records import replacing
from pvpdw_cosim.systems.catalog import make_system
from pvpdw_cosim.systems.libcosim_run import run_libcosim
from pvpdw_cosim.systems.master import Master
from pvpdw_cosim.systems.ssp import System, write_ssp

SECTION_IDX = [0, 2, 3]
Tally = Callable[[int], None]   # told the heel strikes each run simulated (a progress bar)


def _told(tally: Tally | None, n: int) -> None:
    if tally is not None:
        tally(n)


def deviation(state_plus: Sequence[float], s_star: Sequence[float]) -> float:
    """Max norm of the post-impact section state's deviation from the gait's."""
    return float(np.max(np.abs(np.asarray(state_plus, float)[SECTION_IDX] - np.asarray(s_star, float))))


# ---------------------------------------------------------------------------- communication step
@dataclass
class StepSizeResult:
    h: list[float]
    n_steps: int
    errors: dict[str, dict[str, list[float]]]      # ordering -> quantity -> error per h
    order: dict[str, dict[str, float]]              # ordering -> quantity -> fitted slope
    h_for: dict[str, dict[str, float]]              # ordering -> quantity -> H for `target`
    target: float
    h_fit_max: float
    seconds: dict[str, list[float]] = field(default_factory=dict)
    errors_step1: dict[str, list[float]] = field(default_factory=dict)   # ordering -> t_impact error, step 1
    params: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return self.__dict__.copy()


def _reference(system: System, n_steps: int, tally: Tally | None = None) -> list[dict]:
    """The one-FMU biped (its own PVPDW law) from the system's start state."""
    from pvpdw_cosim.simulate import Simulator
    biped = system.component("biped")
    params = {k: v for k, v in biped.parameters.items() if k not in STATES and k != "pvpdw_on"}
    state = [biped.parameters[n] for n in STATES]
    with Simulator(biped.fmu) as sim:
        run = sim.run_steps(n_steps, state=state, params=params)
    _told(tally, len(run.steps))
    if run.fell or len(run.steps) < n_steps:
        raise RuntimeError(f"the one-FMU reference fell: {run.reason}")
    return run.steps


def _errors(steps: list[dict], ref: list[dict], n: int) -> dict[str, float]:
    if len(steps) < n:
        return {"t_impact": math.inf, "alpha": math.inf, "SR": math.inf}
    t = np.array([s["t_impact"] for s in steps[:n]]) - np.array([s["t_impact"] for s in ref[:n]])
    return {"t_impact": float(np.max(np.abs(t))),
            "alpha": abs(steps[n - 1]["alpha"] - ref[n - 1]["alpha"]),
            "SR": abs(steps[n - 1]["SR"] - ref[n - 1]["SR"])}


def fit_order(h: Sequence[float], err: Sequence[float]) -> tuple[float | None, float | None]:
    """(p, C) of err = C h^p, least squares in log-log over the finite, nonzero errors;
    (None, None) with fewer than two such points."""
    h, err = np.asarray(h, float), np.asarray(err, float)
    ok = np.isfinite(err) & (err > 0)
    if ok.sum() < 2:
        return None, None
    p, logc = np.polyfit(np.log(h[ok]), np.log(err[ok]), 1)
    return float(p), float(math.exp(logc))


def communication_step(hs: Sequence[float], n_steps: int = 20,
                       orderings: Sequence[str] = ("jacobi", "gauss-seidel"),
                       overrides: Mapping[str, object] | None = None,
                       target: float = 1e-6, h_fit_max: float = 2e-3,
                       tally: Tally | None = None) -> StepSizeResult:
    """The `pvpdw` system against the one-FMU biped for each H in hs; the order is fitted
    over H <= h_fit_max (the asymptotic range), or over all H if fewer than two are."""
    import time
    system, _ = make_system("pvpdw", overrides)
    ref = _reference(system, n_steps, tally)
    errors = {o: {q: [] for q in ("t_impact", "alpha", "SR")} for o in orderings}
    seconds = {o: [] for o in orderings}
    first = {o: [] for o in orderings}
    for o in orderings:
        with Master(system, o) as m:
            for h in hs:
                t0 = time.perf_counter()
                run = m.run(h, steps=n_steps)
                _told(tally, len(run.steps))
                seconds[o].append(time.perf_counter() - t0)
                first[o].append(_errors(run.steps, ref, 1)["t_impact"])
                for q, e in _errors(run.steps, ref, n_steps).items():
                    errors[o][q].append(e)
    order, h_for = {}, {}
    for o in orderings:
        order[o], h_for[o] = {}, {}
        small = [i for i, h in enumerate(hs) if h <= h_fit_max]
        small = small if len(small) >= 2 else list(range(len(hs)))
        for q, e in errors[o].items():
            p, c = fit_order([hs[i] for i in small], [e[i] for i in small])
            order[o][q] = p
            h_for[o][q] = (target / c) ** (1.0 / p) if p else None
    return StepSizeResult(list(map(float, hs)), n_steps, errors, order, h_for, target, h_fit_max,
                          seconds, first, dict(overrides or {}))


def masters_agree(name: str = "pvpdw", h: float = 0.01, n_steps: int = 20,
                  perturb: float | None = None, out_dir: str | Path | None = None,
                  tally: Tally | None = None) -> dict:
    """Heel-strike times of one system at one H from libcosim and the package's master in
    both orderings; the largest differences between them."""
    import tempfile
    system, _ = make_system(name)
    with tempfile.TemporaryDirectory() as tmp:
        path = write_ssp(system, out_dir or tmp)
        runs = {"libcosim": run_libcosim(path, h, steps=n_steps, perturb=perturb)}
        for o in ("jacobi", "gauss-seidel"):
            with Master(system, o) as m:
                runs[o] = m.run(h, steps=n_steps, perturb=perturb)
    for r in runs.values():
        _told(tally, len(r.steps))
    t = {k: np.array(r.column("t_impact")) for k, r in runs.items()}
    n = min(len(v) for v in t.values())
    diff = {f"{a} - {b}": float(np.max(np.abs(t[a][:n] - t[b][:n])))
            for a, b in (("libcosim", "jacobi"), ("jacobi", "gauss-seidel"), ("libcosim", "gauss-seidel"))}
    return {"system": name, "h": h, "steps": n, "max_abs_difference_t_impact": diff,
            "t_impact": {k: v[:n].tolist() for k, v in t.items()}}


# ---------------------------------------------------------------------------- the controller
def hold(overrides: Mapping[str, object] | None = None, perturb: float = 1e-3, n_steps: int = 200,
         h: float = 0.01, ordering: str = "jacobi", window: tuple[int, int] = (100, 200),
         system: System | None = None, info: dict | None = None, libcosim_path=None,
         tally: Tally | None = None) -> dict:
    """Closed loop (stabilized system) and open loop (the biped alone) from the gait's state
    offset by `perturb`: deviations per step, the worst over `window`, SR."""
    from pvpdw_cosim.simulate import Simulator
    if system is None:
        system, info = make_system("stabilized", overrides)
    ctrl = info["controller"]
    s_star = ctrl["s_star"]
    if libcosim_path is not None:
        closed = run_libcosim(libcosim_path, h, steps=n_steps, perturb=perturb)
    else:
        with Master(system, ordering) as m:
            closed = m.run(h, steps=n_steps, perturb=perturb)
    biped = system.component("biped")
    params = {k: v for k, v in biped.parameters.items() if k not in STATES}
    with Simulator(biped.fmu) as sim:
        open_run = sim.run_steps(n_steps, state=closed.start_state, params=params)
    _told(tally, len(closed.steps) + len(open_run.steps))
    dev_c = [deviation(s["state_plus"], s_star) for s in closed.steps]
    dev_o = [deviation(s["state_plus"], s_star) for s in open_run.steps]
    a, b = window
    leaves = next((k + 1 for k, d in enumerate(dev_o) if d > 10 * perturb), None)
    return {"params": dict(overrides or {}), "perturb": perturb, "h": h, "ordering": closed.ordering,
            "steps_closed": len(closed.steps), "fell_closed": closed.fell,
            "steps_open": len(open_run.steps), "fell_open": open_run.fell,
            "max_deviation_closed_window": max(dev_c[a - 1:b]) if len(dev_c) >= b else math.inf,
            "window": [a, b], "open_loop_leaves_at_step": leaves,
            "max_abs_dphi": max(abs(s.get("dphi", 0.0)) for s in closed.steps) if closed.steps else None,
            "SR_closed_last": closed.steps[-1]["SR"] if closed.steps else None,
            "cycle_SR_held_gait": info["cycle_SR"],
            "alpha_closed": [s["alpha"] for s in closed.steps],
            "alpha_open": [s["alpha"] for s in open_run.steps],
            "dphi_closed": [s.get("dphi", 0.0) for s in closed.steps],
            "deviation_closed": dev_c, "deviation_open": dev_o,
            "alpha_star": float(info["controller"]["s_star"][0] * -1)}


def open_loop_attractor(overrides: Mapping[str, object] | None, state: Sequence[float],
                        transient: int = 300, record: int = 32, tally: Tally | None = None) -> dict:
    """The open-loop attractor from `state` by simulation: period and cycle SR."""
    from pvpdw_cosim.simulate import Simulator
    from pvpdw_cosim.steady.gait import settle
    with Simulator() as sim:
        g = settle(sim, dict(overrides or {}), state, transient, record)
    _told(tally, g.n_steps)
    return {"period": g.period, "cycle_SR": g.cycle["cycle_SR"], "fell": g.fell}


def lT_range(values: Sequence[float], R: float = 0.3, perturb: float = 1e-3, dphi_max: float = 0.01,
             n_steps: int = 200, h: float = 0.01, tol: float = 1e-6, tally: Tally | None = None) -> list[dict]:
    """For each l_T: is the 1-period gait held (within `tol` over steps 100-200 from
    `perturb` off, |dphi| <= dphi_max); its SR and the open-loop attractor's cycle SR."""
    out = []
    for lT in values:
        over = {"R": R, "l_T": float(lT)}
        row = {"l_T": float(lT), "R": R}
        try:
            system, info = make_system("stabilized", over, dphi_max=dphi_max)
        except Exception as e:   # no 1-period gait or no gain at this l_T
            out.append(row | {"held": False, "reason": f"{type(e).__name__}: {str(e).splitlines()[0]}"})
            continue
        r = hold(over, perturb, n_steps, h, system=system, info=info, tally=tally)
        held = (not r["fell_closed"]) and r["max_deviation_closed_window"] < tol
        att = open_loop_attractor(over, info["state_plus"], tally=tally)
        mu = info["controller"]["open_loop_multipliers"]
        out.append(row | {"held": bool(held), "max_deviation": r["max_deviation_closed_window"],
                          "max_abs_dphi": r["max_abs_dphi"], "SR_held": info["cycle_SR"],
                          "open_period": att["period"], "open_cycle_SR": att["cycle_SR"],
                          "open_fell": att["fell"], "max_abs_multiplier": max(math.hypot(*m) for m in mu),
                          "K": info["controller"]["K"]})
    return out


def impulse_rejection(overrides: Mapping[str, object] | None = None, duration: float = 0.1,
                      t0: float = 13.0, h: float = 0.01, n_steps: int = 80, settle_from: int = 50,
                      tol: float = 1e-6, u_max: float = 200.0, iters: int = 14,
                      tally: Tally | None = None) -> dict:
    """The largest torque pulse u2_ext = U over [t0, t0 + duration) (on the swing leg,
    against the torso) after which the closed loop is back within `tol` of the gait over
    steps settle_from..n_steps, for U > 0 and U < 0 (bisection on |U|); and the same pulse's
    effect on the open loop (does it fall?)."""
    from pvpdw_cosim.simulate import Simulator
    system, info = make_system("stabilized", overrides)
    s_star = info["controller"]["s_star"]
    biped = system.component("biped")
    params = {k: v for k, v in biped.parameters.items() if k not in STATES}
    state = [biped.parameters[n] for n in STATES]

    def pulse(U):
        return lambda t: {("biped", "u2_ext"): U if t0 - 1e-9 <= t < t0 + duration - 1e-9 else 0.0}

    def closed_ok(U: float, m: Master) -> bool:
        r = m.run(h, steps=n_steps, schedule=pulse(U))
        _told(tally, len(r.steps))
        if r.fell or len(r.steps) < n_steps:
            return False
        return max(deviation(s["state_plus"], s_star) for s in r.steps[settle_from - 1:]) < tol

    def open_ok(U: float, sim: Simulator) -> bool:
        sim.start(state, params)
        # the same pulse, through the one-FMU biped: steps of h, u2_ext held over each
        t = 0.0
        k = 0
        count = 0
        while count < n_steps:
            sim.set_inputs({"u2_ext": pulse(U)(t)[("biped", "u2_ext")]})
            if not sim.advance(h):
                _told(tally, count)
                return False
            k += 1
            t = k * h
            count = sim.step_count
        _told(tally, count)
        return True

    result = {"duration": duration, "t0": t0, "h": h, "tol": tol, "settle_from": settle_from,
              "n_steps": n_steps}
    with Master(system, "jacobi") as m, Simulator(biped.fmu) as sim:
        for sign, key in ((1.0, "positive"), (-1.0, "negative")):
            checks = (("closed", lambda U: closed_ok(U, m)), ("open_no_fall", lambda U: open_ok(U, sim)))
            for label, ok in checks:
                lo, hi = 0.0, u_max
                if ok(sign * hi):
                    result[f"{label}_{key}_U"] = f">= {hi}"
                    continue
                for _ in range(iters):
                    mid = 0.5 * (lo + hi)
                    lo, hi = (mid, hi) if ok(sign * mid) else (lo, mid)
                result[f"{label}_{key}_U"] = sign * lo
                result[f"{label}_{key}_impulse"] = sign * lo * duration
    return result


def open_loop_doubling(R: float = 0.3, lo: float = 0.15, hi: float = 0.25) -> float | None:
    """l_T of the open loop's first period doubling at R in [lo, hi], by continuation (the
    dashed line of the l_T figure); None if there is none."""
    from pvpdw_cosim.periodic.continuation import analyse
    an = analyse("l_T", lo, hi, {"R": R}, max_period=1)
    return next((b.param for b in an.bifurcations if b.type == "PD" and b.period == 1), None)


def refine_edge(lo: float, hi: float, R: float = 0.3, iters: int = 6, **kw) -> tuple[float, float]:
    """Bisect between a held l_T (lo) and one not held (hi)."""
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        if lT_range([mid], R, **kw)[0]["held"]:
            lo = mid
        else:
            hi = mid
    return lo, hi


FULL_HS = (0.1, 0.05, 0.02, 0.01, 0.005, 0.002, 0.001, 5e-4, 2e-4, 1e-4)
FULL_POINTS = 56     # l_T from -0.30 to 0.80 m every 0.02 m
EDGE_ITERS, PULSE_ITERS = 6, 12
HOLD_STEPS, ATTRACTOR_STEPS, PULSE_STEPS, COMM_STEPS = 200, 332, 80, 20


@dataclass(frozen=True)
class StudySize:
    """How large each scan of the study is: `points` (N) values of l_T, at most N step sizes
    (from 0.01 s down, all 10 for N >= 10) and at most N bisection steps."""

    points: int = FULL_POINTS

    def __post_init__(self) -> None:
        if isinstance(self.points, bool) or not isinstance(self.points, int) or not 1 <= self.points <= 10_000:
            from pvpdw_cosim.errors import InputError
            raise InputError(f"points must be a whole number from 1 to 10000, got {self.points!r}")

    @property
    def hs(self) -> list[float]:
        first = min(3, max(0, len(FULL_HS) - self.points))
        return list(FULL_HS[first:first + self.points])

    @property
    def lT(self) -> np.ndarray:
        return np.round(np.linspace(-0.30, 0.80, self.points), 4)

    @property
    def edge_iters(self) -> int:
        return min(self.points, EDGE_ITERS)

    @property
    def pulse_iters(self) -> int:
        return min(self.points, PULSE_ITERS)

    def parts(self) -> dict[str, int]:
        """Each part's heel strikes, as planned (a fall makes a part shorter)."""
        per_lT = 2 * HOLD_STEPS + ATTRACTOR_STEPS
        return {"communication step": 2 * COMM_STEPS * (1 + 2 * len(self.hs)),
                "masters": 2 * 3 * COMM_STEPS, "hold": 3 * 2 * HOLD_STEPS + ATTRACTOR_STEPS,
                "l_T range": self.points * per_lT, "l_T edge": self.edge_iters * per_lT,
                "torque pulses": 4 * (1 + self.pulse_iters) * PULSE_STEPS, "doubling": 0}


def run_all(out_dir: str | Path, points: int | None = None, progress: bool = True,
            report: Callable[[str], None] | None = None) -> dict:
    """Every measurement of docs/systems.md: JSON (systems_study.json) and three figures.
    A progress bar (stderr) counts the heel strikes simulated; `report` gets one line per
    part (what it found, how long it took)."""
    import json
    import os
    import time

    from pvpdw_cosim.plots.systems import communication_step_figure, hold_figure, lT_figure
    from pvpdw_cosim.progress import Progress
    size = StudySize(FULL_POINTS if points is None else points)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    plan = size.parts()
    labels = list(plan)
    bar = Progress(labels, list(plan.values()), enabled=progress, unit="step")
    res: dict = {"size": {"points": size.points, "hs": size.hs, "lT_values": len(size.lT),
                          "edge_iters": size.edge_iters, "pulse_iters": size.pulse_iters},
                 "machine": {"cpus": os.cpu_count(), "load_average_at_start": list(os.getloadavg())},
                 "seconds": {}}
    figures = {}
    t0 = time.perf_counter()

    def part(label: str, work: Callable[[Tally], str]) -> None:
        i, done = labels.index(label), [0]
        bar.update(i, 0, "running")
        start = time.perf_counter()

        def tally(n: int) -> None:
            done[0] += n
            bar.update(i, done[0], "running")
        line = work(tally)
        res["seconds"][label] = round(time.perf_counter() - start, 1)
        bar.finish(i, "done")
        if report is not None:
            report(f"{label}: {line} ({res['seconds'][label]:.0f} s)")

    def comm(tally: Tally) -> str:
        res["communication_step"] = [communication_step(size.hs, COMM_STEPS, tally=tally).to_dict(),
                                     communication_step(size.hs, COMM_STEPS, tally=tally,
                                                        overrides={"R": 0.3, "l_T": 0.1}).to_dict()]
        o = res["communication_step"][0]["order"]
        fit = ", ".join(f"{k} {v:.2f}" if v is not None else f"{k} -" for k, v in o["jacobi"].items())
        return (f"{len(size.hs)} step sizes {min(size.hs):g} .. {max(size.hs):g} s; "
                f"observed order at Table I (Jacobi): {fit}")

    def masters(tally: Tally) -> str:
        res["masters"] = [masters_agree("pvpdw", 0.01, COMM_STEPS, tally=tally),
                          masters_agree("stabilized", 0.01, COMM_STEPS, perturb=1e-3, tally=tally)]
        d = [m["max_abs_difference_t_impact"] for m in res["masters"]]
        return ("heel-strike times libcosim - Jacobi " + ", ".join(f"{x['libcosim - jacobi']:.1e}" for x in d)
                + " s, Jacobi - Gauss-Seidel " + ", ".join(f"{x['jacobi - gauss-seidel']:.1e}" for x in d)
                + " s (pvpdw, stabilized)")

    def holding(tally: Tally) -> str:
        import tempfile
        system, info = make_system("stabilized")
        holds = {o: hold(ordering=o, system=system, info=info, tally=tally) for o in ("jacobi", "gauss-seidel")}
        with tempfile.TemporaryDirectory() as tmp:
            holds["libcosim"] = hold(system=system, info=info, libcosim_path=write_ssp(system, tmp), tally=tally)
        att = open_loop_attractor({}, info["state_plus"], tally=tally)
        res["hold"] = {o: {k: v for k, v in r.items() if not isinstance(v, list)} for o, r in holds.items()}
        res["hold_table_I"] = {"SR_held": info["cycle_SR"], "open_loop_attractor": att,
                               "saving": 1 - info["cycle_SR"] / att["cycle_SR"] if att["cycle_SR"] else None}
        for o, r in holds.items():
            dev = np.array(r["deviation_open"])
            above = np.flatnonzero(dev > 0.05)
            res["hold"][o]["open_loop_first_step_above_0.05"] = int(above[0] + 1) if len(above) else None
        figures["hold"] = holds["jacobi"]
        worst = ", ".join(f"{o} {r['max_deviation_closed_window']:.1e}" for o, r in res["hold"].items())
        saving = res["hold_table_I"]["saving"]
        return (f"Table I held, worst deviation over steps 100-200: {worst}; energy saved against "
                f"the open loop: " + (f"{saving:.1%}" if saving is not None else "-"))

    def lT_part(tally: Tally) -> str:
        rows = lT_range(size.lT, tally=tally)
        res["lT_range"] = rows
        held = [r["l_T"] for r in rows if r["held"]]
        return (f"held at {len(held)} of {len(rows)} values of l_T" +
                (f", {min(held):.2f} .. {max(held):.2f} m" if held else ""))

    def edge(tally: Tally) -> str:
        rows = res["lT_range"]
        held = [r["l_T"] for r in rows if r["held"]]
        above = [r["l_T"] for r in rows if held and r["l_T"] > max(held)]
        if not above:
            return "no edge in the range"
        res["lT_upper_edge"] = refine_edge(max(held), min(above), iters=size.edge_iters, tally=tally)
        return "held at l_T = {:.5f} m, not at {:.5f} m".format(*res["lT_upper_edge"])

    def pulses(tally: Tally) -> str:
        res["impulse"] = r = impulse_rejection(iters=size.pulse_iters, tally=tally)
        def u(key: str) -> str:
            return f"{r[key]:.1f}" if isinstance(r[key], float) else str(r[key])
        return (f"closed loop back on the gait for U from {u('closed_negative_U')} to "
                f"{u('closed_positive_U')} N m; open loop survives {u('open_no_fall_negative_U')} to "
                f"{u('open_no_fall_positive_U')} N m")

    def doubling(tally: Tally) -> str:
        res["open_loop_doubling_lT"] = x = open_loop_doubling()
        return f"open-loop 1 -> 2 doubling at l_T = {x:.8f} m" if x is not None else "none found"

    try:
        for label, work in (("communication step", comm), ("masters", masters), ("hold", holding),
                            ("l_T range", lT_part), ("l_T edge", edge), ("torque pulses", pulses),
                            ("doubling", doubling)):
            part(label, work)
    finally:
        bar.close()
    res["seconds"]["total"] = round(time.perf_counter() - t0, 1)
    with replacing(out_dir / "systems_study.json") as tmp:
        tmp.write_text(json.dumps(res, indent=1, default=float))
    res["figures"] = [str(communication_step_figure(res["communication_step"], out_dir / "systems_commstep.png")),
                      str(hold_figure(figures["hold"], out_dir / "systems_hold.png")),
                      str(lT_figure(res["lT_range"], out_dir / "systems_lT.png",
                                    doubling=res["open_loop_doubling_lT"]))]
    return res
