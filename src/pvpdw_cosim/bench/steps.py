"""The step rows: CPU time per heel-strike-to-heel-strike step at Table I, tolerance 1e-8.

  fmpy-sim      Simulator.run_steps (the package's harness), time.process_time
  c-loop        the same FMI calls in C (fmu_build/bench_loop.c, native.py) on the same
                binary, clock_gettime(CLOCK_PROCESS_CPUTIME_ID)
  rk8-floor     the floor: a fixed-step 8th-order Runge-Kutta at alpha error ~1e-10 over 3
                steps (RK8_EVALS evaluations a step) x one call of the generated RHS in C
  c-loop-eq, fmpy-sim-eq   c-loop and fmpy-sim at EQ_TOL, the floor's accuracy
  scipy-*       solve_ivp RK45 with the heel strike as an event: the hand-written numpy model
                (baseline.py), biped's CasADi ode called as ode(x, u, p), and through
                Function.buffer()
  cvodes(-adams) casadi.integrator("cvodes") over one stance phase of fixed duration T

When fmpy-sim and c-loop run together their repeats are interleaved (one of each per round,
the order alternating), so a change of the machine's load hits both alike; the Python
overhead (a target) is the ratio of their medians, with the per-round ratios as its spread.
The floor and the two rows at its accuracy are interleaved likewise (three per round), and
their ratios to the floor are targets.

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
# The floor (issue 20): at alpha error ~1e-10 over 3 steps a fixed-step 8th-order Runge-Kutta
# needs RK8_EVALS right-hand-side evaluations per step; EQ_TOL is the loosest FMU tolerance
# (3 per decade) whose alpha error over 3 steps stays below 1e-10
# (benchmarks/solver_accuracy.py, the "alpha 1e-10" dop853 row); the rows print the error.
RK8_EVALS = 144
RK8_STEPS = RK8_EVALS // 12   # DOP853's formula: 11 stages and f at the new point a step
EQ_TOL = 2.2e-11
REF_TOL = 1e-14
FLOOR = ("rk8-floor", "floor: fixed-step RK8 loop in C, 12 steps of 12 RHS calls")
SIM_EQ = ("fmpy-sim-eq", "FMU via fmpy at the floor's accuracy")
C_EQ = ("c-loop-eq", "FMU from C at the floor's accuracy")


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
def _sim_once(ctx: Context, tol: float) -> float:
    """CPU seconds of one Simulator.run_steps(n) at tol; checks that it walked."""
    n = ctx.sizes.fmu_steps
    t, run = cpu_time(lambda: ctx.sim.run_steps(n, tol=tol))
    if run.fell or len(run.steps) != n:
        raise RuntimeError(f"the Table I run fell after {len(run.steps)} steps: {run.reason}")
    return t


def _c_runs(ctx: Context, repeats: int, tol: float) -> dict:
    s = ctx.sizes
    out = native.run_loop(ctx.driver, ctx.sim, s.fmu_steps, repeats, s.warmup_steps, tol)
    if out["fell"] or out["steps"] != s.fmu_steps:
        raise RuntimeError(f"the C loop's Table I run fell after {out['steps']} steps")
    return out


def _rk8(ctx: Context, repeats: int) -> dict:
    """The fixed-step RK8 loop in C over the first stance phase (its T from the FMU)."""
    stances = max(1, ctx.sizes.rhs_calls // RK8_EVALS)
    return native.run_rk8(ctx.driver, stances, repeats, RK8_STEPS, ctx.results["fmu_first"]["T"])


def _floor_once(ctx: Context) -> float:
    """CPU seconds per step of the floor: one stance of the fixed-step RK8 loop in C."""
    return _rk8(ctx, 1)["cpu"][0]


def _rounds(ctx: Context, sim_key: str, c_key: str, tol: float, floor_key: str | None = None) -> dict:
    """CPU seconds per step of the rows of one group that are in this run, measured once:
    the Simulator (sim_key), the C loop (c_key) at `tol`, and the floor (floor_key).

    Two or more: `repeats` rounds, one of each per round, the order rotating, so a change of
    the machine's load hits them alike. One alone: its repeats in a row."""
    cache = f"rounds {sim_key} {c_key} {floor_key}"
    if cache in ctx.results:
        return ctx.results[cache]
    s, n = ctx.sizes, ctx.sizes.fmu_steps
    names = {"sim": sim_key, "c": c_key, "floor": floor_key}
    parts = [k for k, key in names.items() if key in ctx.keys]
    times: dict[str, list[float]] = {"sim": [], "c": [], "floor": []}
    c_out: dict = {}
    if "sim" in parts:
        ctx.sim.run_steps(s.warmup_steps, tol=tol)
    if parts == ["c"]:
        c_out = _c_runs(ctx, s.repeats, tol)
        times["c"] = [t / n for t in c_out["cpu"]]
    else:
        for r in range(s.repeats):
            for who in parts[r % len(parts):] + parts[:r % len(parts)]:
                if who == "sim":
                    times["sim"].append(_sim_once(ctx, tol) / n)
                elif who == "c":
                    c_out = _c_runs(ctx, 1, tol)
                    times["c"].append(c_out["cpu"][0] / n)
                else:
                    times["floor"].append(_floor_once(ctx))
    out = {**times, "c_out": c_out, "interleaved": len(parts) > 1, "tol": tol,
           "with": {p: [names[q] for q in parts if q != p] for p in parts}}
    ctx.results[cache] = out
    return out


def _fmu_rounds(ctx: Context) -> dict:
    """fmpy-sim and c-loop at TOL."""
    return _rounds(ctx, SIM[0], C_LOOP[0], TOL)


def _eq_rounds(ctx: Context) -> dict:
    """The floor and the two FMU paths at equal accuracy (EQ_TOL)."""
    return _rounds(ctx, SIM_EQ[0], C_EQ[0], EQ_TOL, FLOOR[0])


def _spread(times: list[float]) -> str:
    if len(times) < 2:
        return "1 repeat"
    return f"{len(times)} repeats {min(times) * 1e6:.1f} .. {max(times) * 1e6:.1f} us"


def _sim_row(ctx: Context, key_label: tuple[str, str], m: dict, with_c: str) -> Row:
    """The Simulator's row from its rounds `m` (its ratio to the C loop when `with_c` ran)."""
    n, tol = ctx.sizes.fmu_steps, m["tol"]
    with Counting(ctx.sim) as count:                # untimed: the RHS evaluations of a run
        ctx.sim.run_steps(n, tol=tol)
    extra: dict = {"tol": tol}
    how = f"interleaved with {', '.join(m['with']['sim'])}" if m["with"]["sim"] else "alone"
    if m["c"]:
        ratios = [a / b - 1 for a, b in zip(m["sim"], m["c"])]
        extra["vs_c_loop"] = {"overhead": median(m["sim"]) / median(m["c"]) - 1, "rounds": ratios}
    return Row(*key_label, median(m["sim"]), "step", n_rhs=None if count.n_rhs is None else count.n_rhs / n,
               repeats=m["sim"], extra=extra,
               note=f"{n} steps/repeat at tol {tol:g}, {_spread(m['sim'])} ({how}); comm. step "
                    f"{COMM_STEP_FRACTION} T (the Simulator's rule)")


def _c_row(ctx: Context, key_label: tuple[str, str], m: dict) -> Row:
    """The C loop's row from its rounds `m`; checks its first step against the Simulator's."""
    n, out, tol = ctx.sizes.fmu_steps, m["c_out"], m["tol"]
    # the same calls on the same binary give the same numbers
    first = ctx.sim.run_steps(1, tol=tol).steps[0]
    diff = max(abs(a - b) for a, b in zip(out["first_alpha_T"], (first["alpha"], first["T"])))
    same = "the same as the Simulator's" if diff == 0 else f"{diff:.1e} from the Simulator's"
    how = f"interleaved with {', '.join(m['with']['c'])}, one process each" if m["with"]["c"] else "one process"
    return Row(*key_label, median(m["c"]), "step", n_rhs=None if out["n_rhs"] < 0 else out["n_rhs"] / n,
               repeats=m["c"], extra={"command": out["argv"], "tol": tol},   # to profile it (README)
               note=f"{n} steps/repeat at tol {tol:g}, {_spread(m['c'])} ({how}); clock_gettime CPU; "
                    f"{out['do_steps'] / n:.2f} doStep/step, {out['redo']} redone; first step's alpha, T {same}")


def fmpy_sim(ctx: Context) -> Row:
    """Simulator.run_steps(n, tol=1e-8) from the table's start state: CPU time per step."""
    return _sim_row(ctx, SIM, _fmu_rounds(ctx), C_LOOP[0])


def c_loop(ctx: Context) -> Row:
    """The Simulator's FMI calls in C on the same binary: CPU time per step."""
    if ctx.driver is None:
        return not_available(*C_LOOP, "step", "the C loop was not built")
    return _c_row(ctx, C_LOOP, _fmu_rounds(ctx))


# ---------------------------------------------------------------------------- the floor
def _alpha_error(ctx: Context, tol: float) -> float:
    """The largest alpha error over the first 3 steps at tol, against the FMU at REF_TOL."""
    if "floor_ref" not in ctx.results:
        ctx.results["floor_ref"] = [s["alpha"] for s in ctx.sim.run_steps(3, tol=REF_TOL).steps]
    run = [s["alpha"] for s in ctx.sim.run_steps(3, tol=tol).steps]
    return max(abs(a - b) for a, b in zip(run, ctx.results["floor_ref"]))


def rk8_floor(ctx: Context) -> Row:
    """The floor: a fixed-step 8th-order Runge-Kutta at equal accuracy, run in C over the
    first stance phase (RK8_STEPS steps); beside it RK8_EVALS x one call of the generated
    RHS, the floor without the Runge-Kutta's own arithmetic."""
    if ctx.driver is None:
        return not_available(*FLOOR, "step", "the C loop was not built")
    m = _eq_rounds(ctx)
    rk = _rk8(ctx, 1)
    err = max(abs(a - b) for a, b in zip(rk["x_end"][:4], rk["x_ref"][:4]))
    per_call = median(native.run_rhs(ctx.driver, ctx.sizes.rhs_calls, ctx.sizes.repeats)["cpu"])
    calls = RK8_EVALS * per_call
    return Row(*FLOOR, median(m["floor"]), "step", n_rhs=rk["n_rhs"], repeats=m["floor"],
               extra={"rhs_call_s": per_call, "rhs_calls_s": calls, "stance_error": err},
               note=f"DOP853's 8th-order formula, {RK8_STEPS} fixed steps over the first stance "
                    f"(T = {ctx.results['fmu_first']['T']:.4f} s; no event location, no dense output), "
                    f"{_spread(m['floor'])} (interleaved with {', '.join(m['with']['floor']) or 'nothing'}); "
                    f"end-state error {err:.1e} against {16 * RK8_STEPS} steps; "
                    f"{RK8_EVALS} x one pvpdw_ode call ({per_call * 1e9:.1f} ns) = {calls * 1e6:.2f} us, "
                    f"the loop is {median(m['floor']) / calls:.2f}x that")


def fmpy_sim_eq(ctx: Context) -> Row:
    """fmpy-sim at EQ_TOL, the floor's accuracy."""
    row = _sim_row(ctx, SIM_EQ, _eq_rounds(ctx), C_EQ[0])
    err = _alpha_error(ctx, EQ_TOL)
    row.extra["alpha_error_3_steps"] = err
    row.note += f"; alpha error over 3 steps {err:.1e} (against tol {REF_TOL:g})"
    return row


def c_loop_eq(ctx: Context) -> Row:
    """c-loop at EQ_TOL, the floor's accuracy."""
    if ctx.driver is None:
        return not_available(*C_EQ, "step", "the C loop was not built")
    return _c_row(ctx, C_EQ, _eq_rounds(ctx))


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
