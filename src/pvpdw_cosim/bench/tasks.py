"""The task rows: wall time of a whole job, with the process's CPU time and the work done.

  sweep-1p        steady.sweep.run_sweep, the l_T sweep for R = 0.3 in this process, at the
                  harness's default tolerance; sweep-1p-1e-08 the same at tol 1e-8
  sweep-2p        two sweeps over the two halves of that range, one process each
                  (steady.sweep.run_sweeps(jobs=2)): not the same work as sweep-1p
  fixed-point     periodic.gait.solve_from_simulation(1), the 1-period gait from a cold guess
  continuation    periodic.continuation.trace of the 1-period branch in l_T (-cg: codegen)

Every simulated step is counted (steady.sweep's own `n_steps` per value leaves out the steps
the first value spends walking there from Table I), so the sweeps' evaluations per step are
the FMU's RHS evaluations over all the steps.

A new row is a function `row(ctx) -> Row` here and one line in the registry
(`pvpdw_cosim.bench.ALL_ROWS`, and the CLI's `ROWS`).
"""
from __future__ import annotations

import tempfile
import time

from pvpdw_cosim.bench import native
from pvpdw_cosim.bench.core import Context, Counting, Row, Sizes, median, wall_repeats
from pvpdw_cosim.steady import sweep as steady_sweep

R_SWEEP = 0.3   # the sweep's fixed R


# ---------------------------------------------------------------------------- sweeps
def _spec(s: Sizes, start: float, stop: float, tol: float | None = None) -> steady_sweep.SweepSpec:
    kw = {} if tol is None else {"tol": tol}
    return steady_sweep.SweepSpec("l_T", start, stop, s.lt_step, fixed={"R": R_SWEEP}, transient=s.transient,
                                  record=s.recorded, **kw)


def _summary(records: list[dict]) -> str:
    walked = [r["value"] for r in records if not r["fell"]]
    fall = next((r["value"] for r in records if r["fell"]), None)
    return (f"{len(records)} values, walks {walked[0]:g} .. {walked[-1]:g}" if walked else
            f"{len(records)} values") + (f", falls at {fall:g}" if fall is not None else "")


def _transitions(records: list[dict]) -> list[tuple[float, str]]:
    """(value, what starts there) along the sweep: period changes and the fall."""
    out, last = [], None
    for r in records:
        what = "fell" if r["fell"] else str(r.get("period"))
        if what != last:
            out.append((r["value"], what))
            last = what
    return out


def _sweep_work(sim, spec) -> dict:
    """One run_sweep in this process, counting every simulated step and RHS evaluation, and
    those of the first value (which may walk there from Table I) apart."""
    first: dict = {}
    with tempfile.TemporaryDirectory() as out, Counting(sim) as count:
        def report(done, n, rec):
            if done == 1:
                first.update(steps=count.steps, rhs=count.rhs)
        t0, c0 = time.perf_counter(), time.process_time()
        records = steady_sweep.run_sweep(spec, out, sim=sim, report=report)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    own = records[0]["n_steps"] if records else 0    # the first value's own transient + record
    return {"records": records, "wall": wall, "cpu": cpu, "steps": count.steps, "rhs": count.n_rhs,
            "approach_steps": first.get("steps", 0) - own,
            "first_rhs": first.get("rhs") if count.available else None,
            "recorded_steps": sum(r["n_steps"] for r in records)}


def _work_text(w: dict, first: str = "the first value") -> str:
    """Steps, evaluations per step, and the share of the walk from Table I to `first`."""
    steps, rhs, appr = w["steps"], w["rhs"], w["approach_steps"]
    text = f"{steps:,} steps simulated"
    if rhs:
        text += f", {rhs / steps:,.0f} RHS evals/step"
    if appr:
        text += (f"; {appr:,} of them ({appr / steps * 100:.0f} %) walk from Table I to {first} "
                 f"(not in the records' n_steps)")
        if rhs and w["first_rhs"]:
            text += f"; the first value takes {w['first_rhs'] / rhs * 100:.0f} % of the RHS evals"
    return text


def _work_extra(w: dict) -> dict:
    return {"steps": w["steps"], "approach_steps": w["approach_steps"], "recorded_steps": w["recorded_steps"],
            "rhs_per_step": w["rhs"] / w["steps"] if w["rhs"] and w["steps"] else None}


def _sweep_one(ctx: Context, tol: float | None) -> Row:
    """The sweep in this process; `tol` None: the harness's default tolerance."""
    s, sim = ctx.sizes, ctx.sim
    spec = _spec(s, s.lt_start, s.lt_stop, tol)
    works = [_sweep_work(sim, spec) for _ in range(s.sweep_repeats)]
    w = works[-1]
    records = w["records"]
    times, cpu = [x["wall"] for x in works], [x["cpu"] for x in works]
    how = "steady.sweep.run_sweep"
    if tol is None:
        fell = [r["value"] for r in records if r["fell"]]
        ctx.results["sweep_fall"] = fell[0] if fell else None
        ctx.results["sweep_transitions"] = _transitions(records)
        ctx.results["sweep_steps"] = w["steps"]
        key, label = "sweep-1p", f"l_T sweep, R = {R_SWEEP:g}, 1 process"
    else:
        if "sweep_transitions" in ctx.results:
            same = _transitions(records) == ctx.results["sweep_transitions"]
            how += "; period changes " + ("the same as" if same else "DIFFER from") + " sweep-1p's"
        key, label = f"sweep-1p-{tol:g}", f"l_T sweep, R = {R_SWEEP:g}, 1 process, tol {tol:g}"
    return Row(key, label, median(times), "run", n_rhs=w["rhs"], repeats=times,
               note=f"{how}; {_summary(records)}; {_work_text(w)}; tol {spec.tol:g}; "
                    f"Simulator already open; CPU {median(cpu):.2f} s",
               extra={"cpu": median(cpu), "tol": spec.tol, **_work_extra(w)})


def sweep_1p(ctx: Context) -> Row:
    return _sweep_one(ctx, None)


def sweep_1p_1e8(ctx: Context) -> Row:
    return _sweep_one(ctx, 1e-8)


def sweep_2p(ctx: Context) -> Row:
    """Two sweeps, the range split in two, one process each; the second half starts from the
    table's start state (walking there from Table I when that falls), not from the first
    half's last state: other work than sweep-1p, and possibly other gaits."""
    s = ctx.sizes
    key, label = "sweep-2p", f"l_T sweep split in two sweeps, R = {R_SWEEP:g}, 2 processes"
    fall = ctx.results.get("sweep_fall")
    end = fall if fall is not None else s.lt_stop
    # split so both halves have about as many values
    n_vals = int(round((end - s.lt_start) / s.lt_step)) + 1
    mid = round(s.lt_start + ((n_vals - 1) // 2) * s.lt_step, 12)
    second = round(mid + s.lt_step, 12)
    if n_vals < 2 or s.lt_stop - second < s.lt_step * (1 - 1e-9):
        return Row(key, label, None, "run", note="n/a: too few values to split")
    specs = [_spec(s, s.lt_start, mid), _spec(s, second, s.lt_stop)]
    times = []
    for _ in range(s.sweep_repeats):
        with tempfile.TemporaryDirectory() as out:
            t0 = time.perf_counter()
            recs = steady_sweep.run_sweeps(specs, out, jobs=2, progress=False, fmu_path=str(ctx.fmu_path))
            times.append(time.perf_counter() - t0)
    # the same work in this process, untimed, for the counts
    halves = [_sweep_work(ctx.sim, spec) for spec in specs]
    w = {k: sum(h[k] for h in halves) if all(h[k] is not None for h in halves) else None
         for k in ("steps", "rhs", "approach_steps", "recorded_steps")}
    w["first_rhs"] = None
    records = recs[0] + recs[1]
    note = (f"steady.sweep.run_sweeps(jobs=2) on two sweeps, {s.lt_start:g} .. {mid:g} and {second:g} .. "
            f"(run_sweeps gives each sweep a process; it never splits one); the second starts from the "
            f"table's start state, not from the first's last state; {_summary(records)}; "
            + _work_text(w, "the first value of each"))
    if "sweep_steps" in ctx.results:
        note += f" (sweep-1p: {ctx.results['sweep_steps']:,})"
    if "sweep_transitions" in ctx.results:
        same = _transitions(records) == ctx.results["sweep_transitions"]
        note += "; period changes " + ("the same as" if same else "DIFFER from") + " sweep-1p's"
    return Row(key, label, median(times), "run", n_rhs=w["rhs"], repeats=times,
               note=note + "; includes process start-up", extra=_work_extra(w))


# ---------------------------------------------------------------------------- periodic gaits
class _CountOde:
    """Counts the guess simulation's ode calls (periodic.model_functions.buffered_rhs)."""

    def __enter__(self):
        from pvpdw_cosim.periodic import model_functions
        self._calls = model_functions.rhs_calls
        self._start = self._calls()
        return self

    def __exit__(self, *exc) -> None:
        self.calls = self._calls() - self._start


def _colloc_points(k: int = 1) -> int:
    from pvpdw_cosim.periodic import gait
    sch = gait.periodic_bvp(k).step.layout.scheme
    return k * sch.elements * sch.degree


def fixed_point(ctx: Context) -> Row:
    """The 1-period gait from a cold guess (a short simulation) by collocation and Newton."""
    from pvpdw_cosim.periodic import gait
    t0 = time.perf_counter()
    g = gait.solve_from_simulation(1)                   # first call: builds the BVP and its solver
    first = time.perf_counter() - t0
    times, cpu, g = wall_repeats(lambda: gait.solve_from_simulation(1), ctx.sizes.periodic_repeats)
    with _CountOde() as c:                              # untimed: the guess simulation's RHS calls
        g = gait.solve_from_simulation(1)
    iters = int(g.info.get("iterations") or 0)
    n_col = _colloc_points()
    ref = ctx.results.get("fmu_ref")
    err = f"; |alpha - FMU(1e-12)| = {abs(g.steps[0]['alpha'] - ref[0]):.1e}" if ref else ""
    mult = ", ".join(f"{m.real:.3f}" for m in g.multipliers)
    ctx.results["periodic_gait"] = g
    return Row("fixed-point", "1-period gait, cold guess (BVP)", median(times), "run",
               n_rhs=c.calls + iters * n_col, repeats=times,
               note=f"periodic.gait.solve_from_simulation(1): guess by simulation ({c.calls} ode calls) + "
                    f"{iters} Newton its x {n_col} colloc. pts; multipliers {mult}{err}; "
                    f"first call {first:.2f} s (builds the solver); CPU of this process {median(cpu):.2f} s",
               extra={"cpu": median(cpu)})


def _continuation(ctx: Context, codegen: bool) -> Row:
    from pvpdw_cosim.periodic import continuation as cont
    from pvpdw_cosim.periodic import gait
    key = "continuation" + ("-cg" if codegen else "")
    label = f"1-period branch in l_T, {ctx.sizes.branch_points} points" + (" (codegen)" if codegen else "")
    g = ctx.results.get("periodic_gait") or gait.solve_from_simulation(1)
    settings = cont.Settings(max_points=ctx.sizes.branch_points, ds_max=0.0075)
    t0 = time.perf_counter()
    system = cont.branch_system("l_T", 1, codegen=codegen)   # built (and compiled) once per process
    if codegen:
        gait.solve_from_simulation(1, codegen=True)
    build = time.perf_counter() - t0
    iters = [0]
    correct = system.correct

    def counted_correct(*a, **kw):
        z, it = correct(*a, **kw)
        iters[0] += it
        return z, it

    def trace_once():
        first = cont.first_point(system, g, -1.0)
        br = cont.trace(system, g.p, first, (0.3, -0.3), settings)
        # multipliers of every point (computed by trace's test functions; read them here)
        mults = [pt.gait.multipliers for pt in br.points]
        return br, mults

    times, cpu, _ = wall_repeats(trace_once, ctx.sizes.periodic_repeats)
    system.correct = counted_correct                     # untimed: the Newton iterations
    try:
        br, _ = trace_once()
    finally:
        del system.correct
    n_col = _colloc_points()
    pts = len(br.points)
    bifs = ", ".join(f"{b.type} at {b.param:.4f}" for b in br.bifurcations) or "none"
    return Row(key, label, median(times), "run", n_rhs=iters[0] * n_col + pts * n_col, repeats=times,
               note=f"periodic.continuation.trace from Table I toward l_T = -0.3, ds_max 0.0075: {pts} points "
                    f"to l_T = {br.points[-1].param:.3f} ({br.end}), {iters[0]} Newton its; "
                    f"bifurcations: {bifs}; system built in {build:.2f} s (not timed); "
                    f"CPU of this process {median(cpu):.2f} s",
               extra={"cpu": median(cpu)})


def continuation(ctx: Context) -> Row:
    return _continuation(ctx, codegen=False)


def continuation_cg(ctx: Context) -> Row:
    return _continuation(ctx, codegen=True)


def pd_curve(ctx: Context) -> Row:
    """50 points of the period-1 doubling curve in (l_T, R), with codegen (issue 12's target)."""
    from pvpdw_cosim.periodic.curves import bench_pd_curve
    points = ctx.sizes.curve_points
    bench_pd_curve(points=2, codegen=True)   # the one-off build and compilation, not timed
    runs = [bench_pd_curve(points=points, codegen=True) for _ in range(ctx.sizes.periodic_repeats)]
    times = [r["seconds"] for r in runs]
    r = runs[0]
    return Row("pd-curve", f"period-1 doubling curve in (l_T, R), {points} points (codegen)",
               median(times), "run", repeats=times,
               note=f"periodic.curves from l_T = 0.19, R = 0.3 upward: {r['points']} points, "
                    f"R {r['R_range'][0]:.4f} .. {r['R_range'][1]:.4f}, {r['newton_iterations']} Newton "
                    f"its; locating the start {median([x['start_seconds'] for x in runs]):.2f} s and "
                    f"the build not timed; critical multiplier within {r['worst_critical_deviation']:.1e} "
                    "of -1",
               extra={"points": r["points"], "start_seconds": [x["start_seconds"] for x in runs]})


def atlas(ctx: Context) -> Row:
    """The n x n (l_T, R) atlas at tol 1e-10 on a LocalCluster of 2 workers, against the same
    map serially and on 1 worker, in one run (issue 11's target: 100 x 100 in <= 60 s)."""
    from pvpdw_cosim.atlas.bench import bench_atlas
    n = ctx.sizes.atlas_n
    b = bench_atlas(n=n, workers=2)
    w2, w1, ser = b["workers_2"], b["workers_1"], b["serial"]
    share = _c_share(ctx, w2, b["tol"])
    b["c_loop_share"] = share
    c_text = "n/a (no C loop)" if share is None else (
        f"{100 * share['of_total']:.1f} % of the 2 workers' end-to-end wall time "
        f"({100 * share['of_map']:.1f} % of the map's) is the C loop's time for its RHS evaluations "
        f"({1e9 * share['c_s_per_rhs']:.0f} ns each at tol {b['tol']:g}, c-loop's Table I walk)")
    return Row("atlas", f"(l_T, R) atlas {n} x {n}, tol 1e-10, 2 Dask workers",
               w2["total_s"], "run", n_rhs=w2["rhs_per_step"] * w2["steps"], repeats=[w2["total_s"]],
               note=f"end to end (cluster start, first gait, store); serial in one process "
                    f"{ser['total_s']:.1f} s, 1 worker {w1['total_s']:.1f} s, 2 workers "
                    f"{w2['total_s']:.1f} s (map alone {w2['map_s']:.1f} s): efficiency 1 -> 2 "
                    f"workers {b['efficiency_1_to_n']:.2f} (map), {b['efficiency_1_to_n_total']:.2f} "
                    f"(end to end); {w2['cells']} cells, {w2['steps_per_cell']} steps per cell "
                    f"(early settling; a sweep's cell takes {b['steps_per_cell_fixed']}), "
                    f"{w2['rhs_per_step']} RHS evaluations per step; Dask per task "
                    f"{1e3 * b['dask_task_overhead_s']:.1f} ms, per row {w2['per_row_overhead_s']} s; "
                    f"load {w2['load_before']} -> {w2['load_after']}; {c_text}",
               extra={"bench_atlas": b})


def _c_share(ctx: Context, run: dict, tol: float) -> dict | None:
    """The share of the workers' wall time the FMU's C loop would need for the map's RHS
    evaluations: evaluations x the C loop's seconds per evaluation at the map's tol (measured
    now, on the Table I walk) over workers x wall time. None without the C loop."""
    if ctx.driver is None:
        return None
    s = ctx.sizes
    out = native.run_loop(ctx.driver, ctx.sim, s.fmu_steps, s.repeats, s.warmup_steps, tol)
    per_rhs = median(out["cpu"]) / out["n_rhs"]
    c_s = per_rhs * run["rhs_per_step"] * run["steps"]
    return {"c_s_per_rhs": per_rhs, "c_s": c_s, "of_total": c_s / (run["workers"] * run["total_s"]),
            "of_map": c_s / (run["workers"] * run["map_s"])}
