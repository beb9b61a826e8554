"""The step rows: CPU time per heel-strike-to-heel-strike step at Table I, tolerance 1e-8.

  fmpy-sim      Simulator.run_steps (the package's harness), time.process_time
  c-loop        the same FMI calls in C (fmu_build/bench_loop.c, native.py) on the same
                binary, clock_gettime(CLOCK_PROCESS_CPUTIME_ID)
  scipy-*       solve_ivp RK45 with the heel strike as an event: the hand-written numpy model
                (baseline.py), biped's CasADi ode called as ode(x, u, p), and through
                Function.buffer()
  cvodes(-adams) casadi.integrator("cvodes") over one stance phase of fixed duration T

When fmpy-sim and c-loop run together their repeats are interleaved (one of each per round,
the order alternating), so a change of the machine's load hits both alike; the Python
overhead (a target) is the ratio of their medians, with the per-round ratios as its spread.

The accuracy check: alpha and T of the first steps, FMU against scipy-numpy, both against the
FMU at tolerance 1e-12.
"""
from __future__ import annotations

import time

import numpy as np

from pvpdw_cosim.bench import native
from pvpdw_cosim.bench.baseline import NumpyBiped, casadi_rhs, check_numpy_model
from pvpdw_cosim.bench.core import TOL, Context, Counting, Row, cpu_time, median, not_available
from pvpdw_cosim.params import default_state
from pvpdw_cosim.simulate import COMM_STEP_FRACTION

SIM = ("fmpy-sim", "FMU via fmpy: Simulator.run_steps")
C_LOOP = ("c-loop", "FMU from C: same calls, dlopen")


# ---------------------------------------------------------------------------- reference
def reference_run(ctx: Context) -> None:
    """The first steps at tolerance 1e-8 (what the step rows compute) and 1e-12 (the accuracy
    reference), for the accuracy check and the rows that compare with the FMU."""
    run = ctx.sim.run_steps(5, tol=TOL)
    ctx.results["fmu_run"] = [(s["alpha"], s["T"]) for s in run.steps]
    ctx.results["fmu_first"] = run.steps[0]
    ref = ctx.sim.run_steps(5, tol=1e-12)
    ctx.results["fmu_ref_run"] = [(s["alpha"], s["T"]) for s in ref.steps]
    ctx.results["fmu_ref"] = ctx.results["fmu_ref_run"][0]


def accuracy(ctx: Context) -> dict:
    """alpha and T of the first steps: FMU (1e-8) against scipy-numpy (1e-8), both against
    the FMU at 1e-12. The baseline must match the FMU to 1e-6."""
    fmu = ctx.results.get("fmu_run") or []
    sci = ctx.results.get("scipy-numpy_steps") or []
    ref = ctx.results.get("fmu_ref_run") or []
    n = min(len(fmu), len(sci), 3)
    out = {"steps_compared": n, "limit": 1e-6}
    if n == 0:
        out["passed"] = False
        return out
    d = max(max(abs(fmu[i][0] - sci[i][0]), abs(fmu[i][1] - sci[i][1])) for i in range(n))
    out["fmu_vs_scipy"] = d
    if ref:
        m = min(n, len(ref))
        out["fmu_error"] = max(max(abs(fmu[i][j] - ref[i][j]) for j in (0, 1)) for i in range(m))
        out["scipy_error"] = max(max(abs(sci[i][j] - ref[i][j]) for j in (0, 1)) for i in range(m))
    out["passed"] = bool(d < 1e-6)
    return out


# ---------------------------------------------------------------------------- through the FMU
def _sim_once(ctx: Context) -> float:
    """CPU seconds of one Simulator.run_steps(n) at TOL; checks that it walked."""
    n = ctx.sizes.fmu_steps
    t, run = cpu_time(lambda: ctx.sim.run_steps(n, tol=TOL))
    if run.fell or len(run.steps) != n:
        raise RuntimeError(f"the Table I run fell after {len(run.steps)} steps: {run.reason}")
    return t


def _c_runs(ctx: Context, repeats: int) -> dict:
    s = ctx.sizes
    out = native.run_loop(ctx.driver, ctx.sim, s.fmu_steps, repeats, s.warmup_steps, TOL)
    if out["fell"] or out["steps"] != s.fmu_steps:
        raise RuntimeError(f"the C loop's Table I run fell after {out['steps']} steps")
    return out


def _fmu_rounds(ctx: Context) -> dict:
    """CPU seconds per step of fmpy-sim and c-loop (the ones in this run), measured once.

    Both: `repeats` rounds, each one Simulator run and one C run (after its own warm-up run),
    in alternating order. One alone: its repeats in a row."""
    if "fmu_rounds" in ctx.results:
        return ctx.results["fmu_rounds"]
    s, n = ctx.sizes, ctx.sizes.fmu_steps
    want_sim, want_c = SIM[0] in ctx.keys, C_LOOP[0] in ctx.keys
    sim_t: list[float] = []
    c_t: list[float] = []
    c_out: dict = {}
    if want_sim:
        ctx.sim.run_steps(s.warmup_steps, tol=TOL)
    if want_sim and want_c:
        for r in range(s.repeats):
            for who in (("sim", "c") if r % 2 == 0 else ("c", "sim")):
                if who == "sim":
                    sim_t.append(_sim_once(ctx) / n)
                else:
                    c_out = _c_runs(ctx, 1)
                    c_t.append(c_out["cpu"][0] / n)
    elif want_sim:
        sim_t = [_sim_once(ctx) / n for _ in range(s.repeats)]
    elif want_c:
        c_out = _c_runs(ctx, s.repeats)
        c_t = [t / n for t in c_out["cpu"]]
    out = {"sim": sim_t, "c": c_t, "c_out": c_out, "interleaved": want_sim and want_c}
    ctx.results["fmu_rounds"] = out
    return out


def _spread(times: list[float]) -> str:
    if len(times) < 2:
        return "1 repeat"
    return f"{len(times)} repeats {min(times) * 1e6:.1f} .. {max(times) * 1e6:.1f} us"


def fmpy_sim(ctx: Context) -> Row:
    """Simulator.run_steps(n, tol=1e-8) from the table's start state: CPU time per step."""
    m = _fmu_rounds(ctx)
    n = ctx.sizes.fmu_steps
    with Counting(ctx.sim) as count:                # untimed: the RHS evaluations of a run
        ctx.sim.run_steps(n, tol=TOL)
    extra = {}
    how = "interleaved with c-loop" if m["interleaved"] else "alone"
    if m["interleaved"]:
        ratios = [a / b - 1 for a, b in zip(m["sim"], m["c"])]
        extra["vs_c_loop"] = {"overhead": median(m["sim"]) / median(m["c"]) - 1, "rounds": ratios}
    return Row(*SIM, median(m["sim"]), "step", n_rhs=None if count.n_rhs is None else count.n_rhs / n,
               repeats=m["sim"], extra=extra,
               note=f"{n} steps/repeat, {_spread(m['sim'])} ({how}); comm. step {COMM_STEP_FRACTION} T "
                    "(the Simulator's rule)")


def c_loop(ctx: Context) -> Row:
    """The Simulator's FMI calls in C on the same binary: CPU time per step."""
    if ctx.driver is None:
        return not_available(*C_LOOP, "step", "the C loop was not built")
    m = _fmu_rounds(ctx)
    n, out = ctx.sizes.fmu_steps, m["c_out"]
    # the same calls on the same binary give the same numbers
    diff = max(abs(a - b) for a, b in zip(out["first_alpha_T"], ctx.results["fmu_run"][0]))
    same = "the same as the Simulator's" if diff == 0 else f"{diff:.1e} from the Simulator's"
    how = "interleaved with fmpy-sim, one process each" if m["interleaved"] else "one process"
    return Row(*C_LOOP, median(m["c"]), "step", n_rhs=None if out["n_rhs"] < 0 else out["n_rhs"] / n,
               repeats=m["c"], extra={"command": out["argv"]},   # to profile it (benchmarks/README.md)
               note=f"{n} steps/repeat, {_spread(m['c'])} ({how}); clock_gettime CPU; "
                    f"{out['do_steps'] / n:.2f} doStep/step, {out['redo']} redone; first step's alpha, T {same}")


# ---------------------------------------------------------------------------- scipy, CVODES
def _scipy(ctx: Context, key: str, label: str, rhs, note: str = "") -> Row:
    model = NumpyBiped()
    n, reps = ctx.sizes.scipy_steps, ctx.sizes.scipy_repeats
    model.steps(1, default_state(), rhs)               # warm up
    times, out = [], None
    for _ in range(reps):
        t, out = cpu_time(lambda: model.steps(n, default_state(), rhs))
        times.append(t / n)
    ctx.results[f"{key}_steps"] = out["steps"]
    return Row(key, label, median(times), "step", n_rhs=out["nfev"] / n, repeats=times,
               note=f"{n} steps/repeat, rtol = atol = {TOL:g}" + note)


def scipy_numpy(ctx: Context) -> Row:
    """solve_ivp RK45 on the hand-written numpy model (checked against biped.py first)."""
    model = NumpyBiped()
    worst = check_numpy_model(model)
    ctx.results["numpy_model_error"] = worst
    if worst > 1e-9:
        raise RuntimeError(f"the hand-written numpy model differs from biped.py by {worst:.3g}")
    return _scipy(ctx, "scipy-numpy", "scipy solve_ivp RK45 + numpy RHS", model.rhs,
                  f"; RHS = biped.py to {worst:.1e}")


def scipy_casadi(ctx: Context) -> Row:
    """solve_ivp RK45 on biped's CasADi ode, called as ode(x, u, p)."""
    return _scipy(ctx, "scipy-casadi", "scipy solve_ivp RK45 + CasADi ode", casadi_rhs()[0])


def scipy_casadi_buf(ctx: Context) -> Row:
    """solve_ivp RK45 on biped's CasADi ode through Function.buffer()."""
    rhs = casadi_rhs(buffer=True)[0]
    x = np.array([*default_state(), 0.0, 0.0])
    if np.max(np.abs(rhs(0, x) - casadi_rhs()[0](0, x))) > 1e-14:
        raise RuntimeError("the buffered CasADi call gives other numbers")
    return _scipy(ctx, "scipy-casadi-buf", "scipy solve_ivp RK45 + CasADi ode, Function.buffer", rhs)


def _cvodes(ctx: Context, method: str) -> Row:
    """casadi.integrator('cvodes') on biped's ode over [0, T] of the 1-period gait."""
    import casadi as ca

    from pvpdw_cosim import params as parameters
    from pvpdw_cosim.model import biped
    x, u, p, P = biped.symbols()
    xdot = biped.stance_rhs(x, u, P)
    first = ctx.results["fmu_first"]
    opts = {"abstol": TOL, "reltol": TOL}
    if method == "adams":
        opts |= {"linear_multistep_method": "adams", "nonlinear_solver_iteration": "functional"}
    F = ca.integrator("F", "cvodes", {"x": x, "p": ca.vertcat(u, p), "ode": xdot}, 0.0, float(first["T"]), opts)
    pv = np.concatenate([np.zeros(u.numel()), parameters.vector()])   # no external inputs
    x0 = np.array([*default_state(), 0.0, 0.0])
    F(x0=x0, p=pv)
    n = ctx.sizes.cvodes_calls
    times = []
    for _ in range(ctx.sizes.repeats):
        t0 = time.process_time()
        for _ in range(n):
            res = F(x0=x0, p=pv)
        times.append((time.process_time() - t0) / n)
    stats = F.stats()
    err = abs(float(np.asarray(res["xf"]).ravel()[0]) - first["alpha"])
    key = "cvodes" if method == "bdf" else "cvodes-adams"
    label = "casadi.integrator cvodes " + ("(BDF)" if method == "bdf" else "(Adams)")
    return Row(key, label, median(times), "step", n_rhs=stats.get("nfevals"), repeats=times,
               note=f"fixed T, no event; theta1(T) - alpha(FMU) = {err:.1e}; "
                    f"{stats.get('nsteps')} steps, {stats.get('nlinsetups', 0)} lin. setups",
               extra={"stats": {k: v for k, v in stats.items() if isinstance(v, (int, float))}})


def cvodes(ctx: Context) -> Row:
    return _cvodes(ctx, "bdf")


def cvodes_adams(ctx: Context) -> Row:
    return _cvodes(ctx, "adams")
