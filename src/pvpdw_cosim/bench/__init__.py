"""`pvpdw bench`: how fast a step, a sweep and a continuation run, against the usual baselines.

One run measures every row and prints a table (medians of repeats) with the number of
right-hand-side (RHS) evaluations each row used, so cost per evaluation and number of
evaluations can be told apart, then the targets with a pass/miss mark:

  step rows (CPU time per heel-strike-to-heel-strike step at Table I, tolerance 1e-8)
    fmpy-sim     Simulator.run_steps (the package's harness), time.process_time
    fmpy-bare    the same FMI call sequence from Python, straight on fmpy's ctypes functions
    c-loop       the same FMI call sequence in C (a driver compiled here with cc that dlopens
                 the extracted FMU binary), clock_gettime(CLOCK_PROCESS_CPUTIME_ID)
    scipy-numpy  solve_ivp (RK45, rtol = atol = 1e-8) with an event, the RHS and the heel
                 strike hand-written in numpy below -- the way a researcher would first write it
    scipy-casadi the same with biped's CasADi ode Function as the RHS (-buf: through
                 Function.buffer)
    cvodes       casadi.integrator (CVODES) on biped's ode over one stance phase of fixed
                 duration T (no event)
  task rows (wall time)
    sweep-1p/2p  the l_T sweep for R = 0.3 (l_T = -0.3 ... fall, 0.01 apart, 300 transient +
                 32 recorded steps per value), one process and two; and at tol 1e-8
    fixed-point  the 1-period gait from a cold guess (periodic package)
    continuation the 1-period branch in l_T, 80 points with multipliers (periodic package)

RHS evaluations of the FMU come from its diagnostic Integer output `rhs_evaluations`; the
work a rollback (fmi2SetFMUstate) undoes is read before the rollback and added back.
"""
from __future__ import annotations

import json
import math
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from ctypes import byref, c_double, c_int, c_uint, c_void_p
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pvpdw_cosim.simulate import COMM_STEP_FRACTION, FIRST_COMM_STEP, MIN_COMM_STEP

TOL = 1e-8                      # solver tolerance of every step row
TABLE_I = {"R": 0.3, "l_T": 0.3}
FLOAT_FMT = "{:.4g}"

# ============================================================================ C sources
# The Simulator's call sequence (simulate.Simulator.run without series), in C.
C_DRIVER = r"""
/* bench_loop.c: run N heel-strike-to-heel-strike steps through the FMU's co-simulation
 * interface with the same FMI calls as pvpdw_cosim.simulate.Simulator.run, and time it.
 * usage: bench_loop LIB GUID N_STEPS REPEATS TOL VR_RHS VR_TOL VR_U1 VR_U2
 *                   VR_X1..VR_X4 X1..X4 VR_STEP_COUNT I_T N_REC VR_REC...
 * VR_RHS: the Integer output counting RHS evaluations (< 0: none). Prints one JSON object. */
#define _POSIX_C_SOURCE 200809L
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include "fmi2Functions.h"

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                   fmi2String category, fmi2String message, ...) {
    (void)env; (void)name;
    if (status != fmi2OK) fprintf(stderr, "[%s] %s\n", category, message);
}

static double now(clockid_t id) {
    struct timespec ts;
    clock_gettime(id, &ts);
    return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

#define SYM(name) fmi2##name##TYPE *name = (fmi2##name##TYPE *)dlsym(lib, "fmi2" #name); \
    if (!name) { fprintf(stderr, "missing fmi2" #name "\n"); return 2; }
#define CHECK(call) do { if ((call) > fmi2Warning) { fprintf(stderr, "failed: " #call "\n"); return 3; } } while (0)

int main(int argc, char **argv) {
    int a = 1;
    if (argc < 22) { fprintf(stderr, "too few arguments\n"); return 1; }
    const char *path = argv[a++], *guid = argv[a++];
    long n_steps = atol(argv[a++]);
    int repeats = atoi(argv[a++]);
    double tol = atof(argv[a++]);
    long vr_rhs_arg = atol(argv[a++]);
    fmi2ValueReference vr_rhs = vr_rhs_arg >= 0 ? (fmi2ValueReference)vr_rhs_arg : 0;
    fmi2Integer rhs_now, rhs_back;
    fmi2ValueReference vr_tol = atoi(argv[a++]), vr_u[2], vr_x[4], vr_count;
    double x0[4], u0[2] = {0, 0};
    for (int i = 0; i < 2; i++) vr_u[i] = atoi(argv[a++]);
    for (int i = 0; i < 4; i++) vr_x[i] = atoi(argv[a++]);
    for (int i = 0; i < 4; i++) x0[i] = atof(argv[a++]);
    vr_count = atoi(argv[a++]);
    int i_T = atoi(argv[a++]), n_rec = atoi(argv[a++]);
    if (argc < a + n_rec) { fprintf(stderr, "too few value references\n"); return 1; }
    fmi2ValueReference vr_rec[64];
    double rec[64], first[64], x_end[4];
    for (int i = 0; i < n_rec && i < 64; i++) vr_rec[i] = atoi(argv[a++]);

    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) { fprintf(stderr, "%s\n", dlerror()); return 2; }
    SYM(Instantiate) SYM(FreeInstance) SYM(SetupExperiment) SYM(EnterInitializationMode)
    SYM(ExitInitializationMode) SYM(Reset) SYM(SetReal) SYM(GetReal) SYM(GetInteger) SYM(DoStep)
    SYM(GetFMUstate) SYM(SetFMUstate) SYM(FreeFMUstate)
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2Component c = Instantiate("bench", fmi2CoSimulation, guid, "", &cb, fmi2False, fmi2False);
    if (!c) { fprintf(stderr, "fmi2Instantiate failed\n"); return 3; }

    double cpu[1000], wall[1000];
    long n_do = 0, n_redo = 0, lost = 0, n_rhs = -1, n_done = 0;
    int fell = 0;
    if (repeats > 1000) repeats = 1000;
    for (int r = 0; r < repeats; r++) {
        double c0 = now(CLOCK_PROCESS_CPUTIME_ID), w0 = now(CLOCK_MONOTONIC);
        fmi2FMUstate saved = NULL;
        double t = 0, h_gait = FIRST_COMM_STEP;
        fmi2Integer count = 0, newc;
        if (r > 0) CHECK(Reset(c));
        CHECK(SetReal(c, &vr_tol, 1, &tol));
        CHECK(SetReal(c, vr_u, 2, u0));
        CHECK(SetReal(c, vr_x, 4, x0));
        CHECK(SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0));
        CHECK(EnterInitializationMode(c));
        CHECK(ExitInitializationMode(c));
        n_do = n_redo = lost = 0;
        fell = 0;
        while (count < n_steps) {
            double h = h_gait;
            CHECK(GetFMUstate(c, &saved));
            fmi2Status st = DoStep(c, t, h, fmi2True);
            n_do++;
            if (st == fmi2Discard) { fell = 1; break; }
            if (st > fmi2Warning) { fprintf(stderr, "fmi2DoStep failed\n"); return 3; }
            t += h;
            CHECK(GetInteger(c, &vr_count, 1, &newc));
            if (newc > count + 1) { /* two heel strikes in one step: redo in halves */
                if (vr_rhs_arg >= 0) CHECK(GetInteger(c, &vr_rhs, 1, &rhs_now));
                CHECK(SetFMUstate(c, saved));
                if (vr_rhs_arg >= 0) {
                    CHECK(GetInteger(c, &vr_rhs, 1, &rhs_back));
                    lost += rhs_now - rhs_back;
                }
                t -= h;
                h_gait = h / 2;
                n_redo++;
                continue;
            }
            if (newc > count) {
                CHECK(GetReal(c, vr_rec, n_rec, rec));
                if (count == 0) memcpy(first, rec, sizeof(double) * n_rec);
                count = newc;
                h_gait = COMM_STEP_FRACTION * rec[i_T] > MIN_COMM_STEP ? COMM_STEP_FRACTION * rec[i_T] : MIN_COMM_STEP;
            }
        }
        CHECK(GetReal(c, vr_x, 4, x_end));
        FreeFMUstate(c, &saved);
        cpu[r] = now(CLOCK_PROCESS_CPUTIME_ID) - c0;
        wall[r] = now(CLOCK_MONOTONIC) - w0;
        n_done = count;
        if (vr_rhs_arg >= 0) { /* the counter, read after the clock stopped */
            CHECK(GetInteger(c, &vr_rhs, 1, &rhs_now));
            n_rhs = rhs_now + lost;
        }
    }
    printf("{\"steps\": %ld, \"fell\": %d, \"do_steps\": %ld, \"redo\": %ld, \"n_rhs\": %ld, \"cpu\": [",
           n_done, fell, n_do, n_redo, n_rhs);
    for (int r = 0; r < repeats; r++) printf("%s%.9g", r ? ", " : "", cpu[r]);
    printf("], \"wall\": [");
    for (int r = 0; r < repeats; r++) printf("%s%.9g", r ? ", " : "", wall[r]);
    printf("], \"first\": [");
    for (int i = 0; i < n_rec; i++) printf("%s%.17g", i ? ", " : "", first[i]);
    printf("], \"x_end\": [%.17g, %.17g, %.17g, %.17g]}\n", x_end[0], x_end[1], x_end[2], x_end[3]);
    FreeInstance(c);
    return 0;
}
"""


# ============================================================================ small helpers
@dataclass
class Row:
    """One line of the table."""

    key: str
    label: str
    seconds: float | None           # median of the repeats (per step for step rows)
    unit: str                       # "step" (CPU time per step) or "run" (wall time)
    n_rhs: float | None = None      # RHS evaluations per unit (None: not known)
    repeats: list[float] = field(default_factory=list)
    note: str = ""
    extra: dict = field(default_factory=dict)

    @property
    def per_rhs(self) -> float | None:
        if self.seconds is None or not self.n_rhs:
            return None
        return self.seconds / self.n_rhs


def median(values: list[float]) -> float:
    return float(statistics.median(values))


def cpu_repeats(fn: Callable[[], object], repeats: int) -> tuple[list[float], object]:
    """CPU seconds (time.process_time) of `repeats` calls of fn, and the last result."""
    times, out = [], None
    for _ in range(repeats):
        t0 = time.process_time()
        out = fn()
        times.append(time.process_time() - t0)
    return times, out


LAST_CPU: list[float] = []   # CPU seconds of this process in the last wall_repeats


def wall_repeats(fn: Callable[[], object], repeats: int) -> tuple[list[float], object]:
    """Wall seconds of `repeats` calls of fn, and the last result (CPU times in LAST_CPU)."""
    times, out = [], None
    LAST_CPU.clear()
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        times.append(time.perf_counter() - t0)
        LAST_CPU.append(time.process_time() - c0)
    return times, out


def _cpu_note() -> str:
    return f"; CPU of this process {median(LAST_CPU):.2f} s" if LAST_CPU else ""


def _compiler() -> str | None:
    import shutil
    return shutil.which(os.environ.get("CC", "cc"))


def _run(cmd: list[str], **kw) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, capture_output=True, text=True, **kw)


# ============================================================================ the FMU's counters
COUNTERS = ("rhs_evaluations", "solver_steps", "rejected_steps")   # diagnostic outputs


def fmu_counters(sim) -> tuple[int, int, int] | None:
    """(RHS evaluations, accepted, rejected solver steps) since initialization, or None when the
    FMU does not publish them."""
    if not all(n in sim.vr for n in COUNTERS):
        return None
    return tuple(sim.fmu.getInteger([sim.vr[n] for n in COUNTERS]))   # type: ignore[return-value]


@dataclass
class Native:
    """The C driver, compiled here against the FMI headers."""

    workdir: Path
    driver: Path | None = None
    problems: list[str] = field(default_factory=list)


def build_native(workdir: Path) -> Native:
    """Compile the C driver (bench_loop.c) with the system C compiler."""
    import fmpy
    nat = Native(workdir)
    cc = _compiler()
    if cc is None:
        nat.problems.append("no C compiler (cc or $CC)")
        return nat
    workdir.mkdir(parents=True, exist_ok=True)
    rule = (f"#define FIRST_COMM_STEP {FIRST_COMM_STEP!r}\n#define COMM_STEP_FRACTION {COMM_STEP_FRACTION!r}\n"
            f"#define MIN_COMM_STEP {MIN_COMM_STEP!r}\n")
    (workdir / "bench_loop.c").write_text(rule + C_DRIVER)
    exe = workdir / "bench_loop"
    headers = Path(fmpy.__file__).parent / "c-code"
    r = _run([cc, "-O2", "-I", str(headers), "-o", str(exe), str(workdir / "bench_loop.c"), "-ldl"])
    if r.returncode == 0:
        nat.driver = exe
    else:
        nat.problems.append("could not compile the C driver: " + r.stderr.strip()[-300:])
    return nat


# ============================================================================ sizes
@dataclass
class Sizes:
    """How much each row does; `quick` is for the smoke test."""

    repeats: int = 5
    fmu_steps: int = 1000          # steps per repeat, fmpy rows
    c_steps: int = 1000            # steps per repeat, C driver
    scipy_steps: int = 20          # steps per repeat, scipy rows
    scipy_repeats: int = 3
    cvodes_calls: int = 20
    lt_start: float = -0.3
    lt_step: float = 0.01
    lt_stop: float = 1.0           # the sweep stops at the first fall before this
    transient: int = 300
    recorded: int = 32
    sweep_repeats: int = 3
    branch_points: int = 80
    periodic_repeats: int = 3

    @classmethod
    def quick(cls) -> Sizes:
        return cls(repeats=1, fmu_steps=5, c_steps=5, scipy_steps=2, scipy_repeats=1, cvodes_calls=1,
                   lt_start=0.28, lt_stop=0.31, transient=3, recorded=2, sweep_repeats=1,
                   branch_points=3, periodic_repeats=1)


@dataclass
class Context:
    sizes: Sizes
    fmu_path: Path
    sim: object                     # simulate.Simulator
    native: Native
    log: Callable[[str], None]
    results: dict = field(default_factory=dict)   # shared values between rows (reference gait, ...)


# ============================================================================ step rows: FMU
def _record_layout(sim) -> tuple[list[int], int, int]:
    """Value references of the per-step record (as Simulator._record), index of T and alpha."""
    from pvpdw_cosim.simulate import PLUS, STEP_FIELDS
    vrs = [sim.vr[f] for f in STEP_FIELDS.values()] + [sim.vr[p] for p in PLUS]
    keys = list(STEP_FIELDS)
    return vrs, keys.index("T"), keys.index("alpha")


def row_fmpy_sim(ctx: Context) -> Row:
    """Simulator.run_steps(n, tol=1e-8) from the Table I state: CPU time per step."""
    sim, n = ctx.sim, ctx.sizes.fmu_steps
    sim.run_steps(min(n, 20), tol=TOL)                         # warm up
    times, run = cpu_repeats(lambda: sim.run_steps(n, tol=TOL), ctx.sizes.repeats)
    if run.fell or len(run.steps) != n:
        raise RuntimeError(f"the Table I run fell after {len(run.steps)} steps: {run.reason}")
    counts = _sim_rhs_count(ctx, n)
    ctx.results["fmu_first"] = run.steps[0]
    ctx.results["fmu_run"] = [(s["alpha"], s["T"]) for s in run.steps[:5]]
    return Row("fmpy-sim", "FMU via fmpy: Simulator.run_steps", median(times) / n, "step",
               n_rhs=None if counts is None else counts / n, repeats=[t / n for t in times],
               note=f"{n} steps/repeat, comm. step {COMM_STEP_FRACTION} T (the Simulator's rule)")


def _sim_rhs_count(ctx: Context, n: int) -> int | None:
    """RHS evaluations of Simulator.run_steps(n) (an untimed run), rolled-back work included."""
    sim = ctx.sim
    fmu = sim.fmu
    if fmu_counters(sim) is None:
        return None
    lost = [0]
    original = fmu.setFMUstate

    def counting_set(state):
        now = fmu_counters(sim)[0]
        original(state)
        lost[0] += now - fmu_counters(sim)[0]

    fmu.setFMUstate = counting_set
    try:
        ctx.sim.run_steps(n, tol=TOL)
    finally:
        fmu.setFMUstate = original
    return fmu_counters(sim)[0] + lost[0]


def bare_fmpy_run(sim, n: int, tol: float, count_rhs: bool = False) -> dict:
    """The Simulator's FMI call sequence straight on fmpy's ctypes functions (no wrappers,
    arrays allocated once). Returns the first step's record and call counts."""
    from pvpdw_cosim.params import STATES, default_state
    fmu = sim.fmu
    F = fmu._functions
    comp = fmu.component
    do_step, get_int, get_real, set_real = F["fmi2DoStep"], F["fmi2GetInteger"], F["fmi2GetReal"], F["fmi2SetReal"]
    get_state, set_state, free_state = F["fmi2GetFMUstate"], F["fmi2SetFMUstate"], F["fmi2FreeFMUstate"]
    vrs, i_T, _ = _record_layout(sim)
    n_rec = len(vrs)
    vr_rec, rec = (c_uint * n_rec)(*vrs), (c_double * n_rec)()
    vr_count, count_val = (c_uint * 1)(sim.vr["step_count"]), (c_int * 1)()
    vr_tol, tol_val = (c_uint * 1)(sim.vr["tol"]), (c_double * 1)(tol)
    vr_u, u_val = (c_uint * 2)(sim.vr["u1_ext"], sim.vr["u2_ext"]), (c_double * 2)(0.0, 0.0)
    vr_x, x_val = (c_uint * 4)(*[sim.vr[s] for s in STATES]), (c_double * 4)(*default_state())
    saved = c_void_p()
    if not sim._fresh:
        F["fmi2Reset"](comp)
    sim._fresh = False
    set_real(comp, vr_tol, 1, tol_val)
    set_real(comp, vr_u, 2, u_val)
    set_real(comp, vr_x, 4, x_val)
    F["fmi2SetupExperiment"](comp, 0, 0.0, 0.0, 0, 0.0)
    F["fmi2EnterInitializationMode"](comp)
    F["fmi2ExitInitializationMode"](comp)
    t, h_gait, count, first, n_do, n_redo, lost = 0.0, FIRST_COMM_STEP, 0, None, 0, 0, 0
    while count < n:
        h = h_gait
        get_state(comp, byref(saved))
        status = do_step(comp, t, h, 1)
        n_do += 1
        if status > 1:
            raise RuntimeError(f"fmi2DoStep returned {status} at t = {t}")
        t += h
        get_int(comp, vr_count, 1, count_val)
        new = count_val[0]
        if new > count + 1:
            if count_rhs:
                now = fmu_counters(sim)[0]
                set_state(comp, saved)
                lost += now - fmu_counters(sim)[0]
            else:
                set_state(comp, saved)
            t -= h
            h_gait = h / 2
            n_redo += 1
            continue
        if new > count:
            get_real(comp, vr_rec, n_rec, rec)
            if first is None:
                first = list(rec)
            count = new
            h_gait = max(COMM_STEP_FRACTION * rec[i_T], MIN_COMM_STEP)
    free_state(comp, byref(saved))
    return {"first": first, "do_steps": n_do, "redo": n_redo, "lost": lost}


def row_fmpy_bare(ctx: Context) -> Row:
    sim, n = ctx.sim, ctx.sizes.fmu_steps
    bare_fmpy_run(sim, min(n, 20), TOL)
    times, out = cpu_repeats(lambda: bare_fmpy_run(sim, n, TOL), ctx.sizes.repeats)
    counted = bare_fmpy_run(sim, n, TOL, count_rhs=True)
    c = fmu_counters(sim)
    n_rhs = None if c is None else (c[0] + counted["lost"]) / n
    ctx.results["do_steps_per_step"] = out["do_steps"] / n
    return Row("fmpy-bare", "FMU via fmpy: bare fmi2* loop", median(times) / n, "step", n_rhs=n_rhs,
               repeats=[t / n for t in times],
               note=f"same calls as the Simulator; {out['do_steps'] / n:.2f} doStep/step, "
                    f"{out['redo']} redone")


def row_c_loop(ctx: Context) -> Row:
    nat, sim, n = ctx.native, ctx.sim, ctx.sizes.c_steps
    if nat.driver is None:
        return Row("c-loop", "FMU from C: same calls, dlopen", None, "step", note="n/a: " + "; ".join(nat.problems))
    from pvpdw_cosim.params import STATES, default_state
    vrs, i_T, i_alpha = _record_layout(sim)
    lib = Path(sim._unzip) / "binaries" / _platform() / (sim.md.coSimulation.modelIdentifier + _ext())
    argv = [str(nat.driver), str(lib), sim.md.guid, str(n), str(ctx.sizes.repeats + 1), repr(TOL),
            str(sim.vr.get("rhs_evaluations", -1)), str(sim.vr["tol"]),
            str(sim.vr["u1_ext"]), str(sim.vr["u2_ext"]), *[str(sim.vr[s]) for s in STATES],
            *[repr(v) for v in default_state()], str(sim.vr["step_count"]), str(i_T), str(len(vrs)),
            *map(str, vrs)]
    r = _run(argv)
    if r.returncode != 0:
        return Row("c-loop", "FMU from C: same calls, dlopen", None, "step",
                   note=f"n/a: the driver failed ({r.returncode}): {r.stderr.strip()[-200:]}")
    out = json.loads(r.stdout)
    if out["fell"] or out["steps"] != n:
        raise RuntimeError("the C driver's run fell")
    cpu = out["cpu"][1:]                      # the first repeat warms up
    ctx.results["c_first"] = (out["first"][i_alpha], out["first"][i_T])
    return Row("c-loop", "FMU from C: same calls, dlopen", median(cpu) / n, "step",
               n_rhs=None if out["n_rhs"] < 0 else out["n_rhs"] / n, repeats=[t / n for t in cpu],
               note=f"clock_gettime CPU; {out['do_steps'] / n:.2f} doStep/step")


def _platform() -> str:
    import fmpy
    return fmpy.platform


def _ext() -> str:
    import fmpy
    return fmpy.sharedLibraryExtension


# ============================================================================ step rows: baselines
class NumpyBiped:
    """The biped as a researcher would first write it: numpy, by hand, from CONVENTIONS.md.

    Stance dynamics in q = (theta1, theta2) as M(q) q'' + sum_i m_i J_i^T (Jdot_i q' + g e_y)
    = Q (d'Alembert form of the Lagrange equations) with the 2x2 mass matrix written out,
    states x = (theta1, theta2, dtheta1, dtheta2, work, abs_work), the PVPDW law (Eq. 20),
    the heel strike as a terminal event and the inelastic impact in floating-base
    coordinates. Shares no code with biped.py.
    """

    def __init__(self, params: dict[str, float] | None = None) -> None:
        from pvpdw_cosim.model.variables import load
        p = {v.name: float(v.start) for v in load().model_parameters} | dict(params or {})
        self.p = p
        self.m, self.mT, self.a, self.b, self.lT = p["m"], p["m_T"], p["a"], p["b"], p["l_T"]
        self.I, self.IT, self.R, self.psi, self.g = p["I"], p["I_T"], p["R"], p["psi"], p["g"]
        self.l = self.a + self.b
        self.M = 2 * self.m + self.mT
        self.ku = p["pvpdw_on"] * self.M * self.g * math.tan(p["phi"])
        self.u_ext = (0.0, 0.0)

    def rhs(self, t, x):
        m, mT, b, lT, R, g = self.m, self.mT, self.b, self.lT, self.R, self.g
        th1, th2, w1, w2 = x[0], x[1], x[2], x[3]
        th3 = 0.5 * (th1 + th2) + self.psi
        w3 = 0.5 * (w1 + w2)
        s1, c1, s2, c2, s3, c3 = np.sin(th1), np.cos(th1), np.sin(th2), np.cos(th2), np.sin(th3), np.cos(th3)
        lR, aR = self.l - R, self.a - R
        # velocity Jacobians (column 1: d/dtheta1', column 2: d/dtheta2')
        j1x, j1y = R + aR * c1, -aR * s1                 # stance-leg CoM (column 1 only)
        hx, hy = R + lR * c1, -lR * s1                   # hip (column 1 only)
        t1x, t1y = hx + 0.5 * lT * c3, hy - 0.5 * lT * s3   # torso CoM, column 1
        t2x, t2y = 0.5 * lT * c3, -0.5 * lT * s3            # torso CoM, column 2
        # swing-leg CoM: column 1 = hip, column 2 = (-b c2, b s2)
        M11 = m * (j1x**2 + j1y**2) + m * (hx**2 + hy**2) + mT * (t1x**2 + t1y**2) + self.I + 0.25 * self.IT
        M12 = m * (-b * c2 * hx + b * s2 * hy) + mT * (t1x * t2x + t1y * t2y) + 0.25 * self.IT
        M22 = m * b * b + mT * (t2x**2 + t2y**2) + self.I + 0.25 * self.IT
        # bias accelerations Jdot q' (+ g upward for gravity)
        ahx, ahy = -lR * s1 * w1**2, -lR * c1 * w1**2
        a1x, a1y = -aR * s1 * w1**2, -aR * c1 * w1**2 + g
        a2x, a2y = ahx + b * s2 * w2**2, ahy + b * c2 * w2**2 + g
        a3x, a3y = ahx - lT * s3 * w3**2, ahy - lT * c3 * w3**2 + g
        h1 = m * (j1x * a1x + j1y * a1y) + m * (hx * a2x + hy * a2y) + mT * (t1x * a3x + t1y * a3y)
        h2 = m * (-b * c2 * a2x + b * s2 * a2y) + mT * (t2x * a3x + t2y * a3y)
        u1 = self.ku * (R + lR * np.cos(0.5 * (th1 - th2))) + self.u_ext[0]
        u2 = self.u_ext[1]
        r1, r2 = 0.5 * (u1 - u2) - h1, 0.5 * (u2 - u1) - h2
        det = M11 * M22 - M12 * M12
        dd1, dd2 = (M22 * r1 - M12 * r2) / det, (M11 * r2 - M12 * r1) / det
        p1, p2 = u1 * (w1 - w3), u2 * (w2 - w3)
        return np.array([w1, w2, dd1, dd2, p1 + p2, abs(p1) + abs(p2)])

    def impact(self, x):
        """Post-impact state (relabelled) and the ground impulse on the new stance foot."""
        m, mT, b, lT, R = self.m, self.mT, self.b, self.lT, self.R
        th1, th2, w1, w2 = x[0], x[1], x[2], x[3]
        th3 = 0.5 * (th1 + th2) + self.psi
        lR = self.l - R
        # floating base qe = (x_H, y_H, theta1, theta2): body CoMs relative to the hip
        J1 = np.array([[1, 0, -b * np.cos(th1), 0], [0, 1, b * np.sin(th1), 0]])
        J2 = np.array([[1, 0, 0, -b * np.cos(th2)], [0, 1, 0, b * np.sin(th2)]])
        c = 0.5 * lT
        J3 = np.array([[1, 0, c * np.cos(th3), c * np.cos(th3)], [0, 1, -c * np.sin(th3), -c * np.sin(th3)]])
        Me = m * J1.T @ J1 + m * J2.T @ J2 + mT * J3.T @ J3
        Me[2, 2] += self.I
        Me[3, 3] += self.I
        Me[2:, 2:] += 0.25 * self.IT
        dqe = np.array([(R + lR * np.cos(th1)) * w1, -lR * np.sin(th1) * w1, w1, w2])
        Jc = np.array([[1, 0, 0, -lR * np.cos(th2) - R], [0, 1, 0, lR * np.sin(th2)]])
        K = np.block([[Me, -Jc.T], [Jc, np.zeros((2, 2))]])
        sol = np.linalg.solve(K, np.concatenate([Me @ dqe, [0, 0]]))
        v = sol[:4]
        return np.array([th2, th1, v[3], v[2], 0.0, 0.0]), sol[4:]

    def steps(self, n: int, state, rhs=None, rtol=TOL, atol=TOL, method="RK45") -> dict:
        """n steps from a post-impact state with solve_ivp; (alpha, T) per step, nfev."""
        from scipy.integrate import solve_ivp
        x = np.array([*state, 0.0, 0.0])
        out, nfev = [], 0
        for _ in range(n):
            sol = solve_ivp(rhs or self.rhs, (0.0, 10.0), x, method=method, rtol=rtol, atol=atol,
                            events=heel_strike_event)
            nfev += sol.nfev
            if sol.status != 1:
                raise RuntimeError(f"no heel strike within 10 s ({sol.message})")
            T, x_minus = sol.t_events[0][0], sol.y_events[0][0]
            out.append((x_minus[0], T))
            x, lam = self.impact(x_minus)
            if not lam[1] > 0:
                raise RuntimeError("non-physical heel strike")
        return {"steps": out, "nfev": nfev}


def heel_strike_event(t, x):
    """Zero at heel strike, negative during the step (biped's indicator, written again)."""
    return min(x[0] + x[1], x[0] - x[1])


heel_strike_event.terminal = True
heel_strike_event.direction = 1


def casadi_rhs(params: dict[str, float] | None = None, buffer: bool = False):
    """solve_ivp-style RHS calling biped's CasADi ode Function from Python.

    buffer: call it through Function.buffer() on preallocated numpy arrays (no conversion of
    arguments and results on each call) instead of ode(x, u, p)."""
    from pvpdw_cosim.model import biped
    from pvpdw_cosim.model.variables import load
    ode = biped.functions()["ode"]
    p = np.array([float(v.start) for v in load().model_parameters])
    names = [v.name for v in load().model_parameters]
    for k, v in (params or {}).items():
        p[names.index(k)] = v
    u = np.zeros(ode.size1_in(1))   # no external inputs
    if buffer:
        from pvpdw_cosim.periodic.model_functions import buffered_rhs
        return buffered_rhs(p, u), ode, p

    def rhs(t, x):
        return np.asarray(ode(x, u, p)).ravel()
    return rhs, ode, p


def check_numpy_model(model: NumpyBiped, rng=np.random.default_rng(1)) -> float:
    """Largest difference of the hand-written RHS and impact from biped's at random states."""
    rhs, ode, p = casadi_rhs(model.p)
    from pvpdw_cosim.model import biped
    imp = biped.functions()["impact"]
    worst = 0.0
    for _ in range(20):
        x = np.concatenate([rng.uniform(-0.6, 0.6, 2), rng.uniform(-2, 2, 2), [0, 0]])
        worst = max(worst, float(np.max(np.abs(model.rhs(0, x) - rhs(0, x)))))
        xp, lam = model.impact(x)
        ref = imp(x, p)
        worst = max(worst, float(np.max(np.abs(xp - np.asarray(ref[0]).ravel()))),
                    float(np.max(np.abs(lam - np.asarray(ref[1]).ravel()))))
    return worst


def row_scipy(ctx: Context, kind: str) -> Row:
    from pvpdw_cosim.simulate import default_state
    model = NumpyBiped()
    n, reps = ctx.sizes.scipy_steps, ctx.sizes.scipy_repeats
    if kind == "numpy":
        worst = check_numpy_model(model)
        ctx.results["numpy_model_error"] = worst
        if worst > 1e-9:
            raise RuntimeError(f"the hand-written numpy model differs from biped.py by {worst:.3g}")
        rhs, key, label = model.rhs, "scipy-numpy", "scipy solve_ivp RK45 + numpy RHS"
    elif kind == "casadi":
        rhs, key, label = casadi_rhs()[0], "scipy-casadi", "scipy solve_ivp RK45 + CasADi ode"
    else:
        rhs, key, label = (casadi_rhs(buffer=True)[0], "scipy-casadi-buf",
                           "scipy solve_ivp RK45 + CasADi ode, Function.buffer")
        x = np.array([*default_state(), 0.0, 0.0])
        if np.max(np.abs(rhs(0, x) - casadi_rhs()[0](0, x))) > 1e-14:
            raise RuntimeError("the buffered CasADi call gives other numbers")
    model.steps(1, default_state(), rhs)
    times, out = cpu_repeats(lambda: model.steps(n, default_state(), rhs), reps)
    ctx.results[f"{key}_steps"] = out["steps"]
    note = f"{n} steps/repeat, rtol = atol = {TOL:g}"
    if kind == "numpy":
        note += f"; RHS = biped.py to {worst:.1e}"
    return Row(key, label, median(times) / n, "step", n_rhs=out["nfev"] / n,
               repeats=[t / n for t in times], note=note)


def row_cvodes(ctx: Context, method: str = "bdf") -> Row:
    """casadi.integrator('cvodes') on biped's ode over [0, T] of the 1-period gait."""
    import casadi as ca

    from pvpdw_cosim.model import biped
    from pvpdw_cosim.model.variables import load
    from pvpdw_cosim.simulate import default_state
    x, u, p, _ = biped.symbols()
    xdot = biped.stance_rhs(x, u, _)
    T = float(ctx.results.get("fmu_first", {}).get("T", 1.2740655428))
    opts = {"abstol": TOL, "reltol": TOL}
    if method == "adams":
        opts |= {"linear_multistep_method": "adams", "nonlinear_solver_iteration": "functional"}
    F = ca.integrator("F", "cvodes", {"x": x, "p": ca.vertcat(u, p), "ode": xdot}, 0.0, T, opts)
    pv = np.concatenate([np.zeros(u.numel()), [float(v.start) for v in load().model_parameters]])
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
    xf = np.asarray(res["xf"]).ravel()
    alpha = ctx.results.get("fmu_first", {}).get("alpha")
    err = abs(xf[0] - alpha) if alpha is not None else float("nan")
    nfev = stats.get("nfevals")
    key = "cvodes" if method == "bdf" else "cvodes-adams"
    label = "casadi.integrator cvodes " + ("(BDF)" if method == "bdf" else "(Adams)")
    return Row(key, label, median(times), "step", n_rhs=nfev, repeats=times,
               note=f"fixed T, no event; theta1(T) - alpha(FMU) = {err:.1e}; "
                    f"{stats.get('nsteps')} steps, {stats.get('nlinsetups', 0)} lin. setups",
               extra={"stats": {k: v for k, v in stats.items() if isinstance(v, (int, float))}})


# ============================================================================ task rows: sweeps
class CountingSim:
    """Adds up the FMU's RHS evaluations over every run of a Simulator (rolled-back work too).

    Patches the instance's `run` and its FMU's `setFMUstate` (one integer read per run, and
    per rare rollback), so it can stay on while timing.
    """

    def __init__(self, sim) -> None:
        self.sim, self.total, self.runs = sim, 0, 0
        self.available = fmu_counters(sim) is not None

    def __enter__(self) -> CountingSim:
        sim = self.sim
        if not self.available:
            return self
        run, set_state = sim.run, sim.fmu.setFMUstate

        def counted_run(*a, **kw):
            try:
                return run(*a, **kw)
            finally:
                self.total += fmu_counters(sim)[0]
                self.runs += 1

        def counted_set(state):
            now = fmu_counters(sim)[0]
            set_state(state)
            self.total += now - fmu_counters(sim)[0]

        sim.run, sim.fmu.setFMUstate = counted_run, counted_set
        return self

    def __exit__(self, *exc) -> None:
        self.sim.__dict__.pop("run", None)
        self.sim.fmu.__dict__.pop("setFMUstate", None)


def _harness_sweep():
    """The harness's sweep module, if it has the API this benchmark uses."""
    try:
        from pvpdw_cosim.steady import sweep
    except ImportError:
        return None
    if all(hasattr(sweep, n) for n in ("SweepSpec", "run_sweep", "run_sweeps")):
        return sweep
    return None


def _sweep_spec(sweep, s: Sizes, start: float, stop: float, tol: float | None = None):
    kw = {} if tol is None else {"tol": tol}
    return sweep.SweepSpec("l_T", start, stop, s.lt_step, fixed={"R": 0.3}, transient=s.transient,
                           record=s.recorded, **kw)


def _minimal_sweep(sim, s: Sizes, start: float, stop: float, tol: float) -> list[dict]:
    """The sweep as a plain loop over Simulator.run_steps, carrying the post-impact state."""
    records, state = [], None
    n = int(math.floor((stop - start) / s.lt_step + 1e-9)) + 1
    for i in range(n):
        lt = round(start + i * s.lt_step, 12)
        r = sim.run_steps(s.transient + s.recorded, state=state, params={"R": 0.3, "l_T": lt}, tol=tol)
        records.append({"value": lt, "fell": r.fell, "steps": r.steps[-s.recorded:]})
        if r.fell:
            break
        state = r.steps[-1]["state_plus"]
    return records


def _sweep_summary(records: list[dict]) -> str:
    walked = [r["value"] for r in records if not r["fell"]]
    fall = next((r["value"] for r in records if r["fell"]), None)
    return (f"{len(records)} values, walks {walked[0]:g} .. {walked[-1]:g}" if walked else
            f"{len(records)} values") + (f", falls at {fall:g}" if fall is not None else "")


def row_sweep_one(ctx: Context, tol: float | None = None) -> Row:
    """The sweep in this process; `tol` None: the harness's default tolerance."""
    s, sim = ctx.sizes, ctx.sim
    sweep = _harness_sweep()
    stop = s.lt_stop
    default_tol = _harness_tol(sweep)
    times, cpu, n_rhs, records = [], [], None, []
    for _rep in range(s.sweep_repeats):
        with tempfile.TemporaryDirectory() as out, CountingSim(sim) as counter:
            t0, c0 = time.perf_counter(), time.process_time()
            if sweep is not None:
                records = sweep.run_sweep(_sweep_spec(sweep, s, s.lt_start, stop, tol), out, sim=sim)
            else:
                records = _minimal_sweep(sim, s, s.lt_start, stop, tol or default_tol)
            times.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
        if counter.available:
            n_rhs = counter.total
    fell = [r["value"] for r in records if r["fell"]]
    n_steps = len(records) * (s.transient + s.recorded)
    how = ("harness.sweep.run_sweep" if sweep is not None else
           "minimal loop over Simulator.run_steps (no harness sweep API)")
    if tol is None:
        ctx.results["sweep_fall"] = fell[0] if fell else None
        ctx.results["sweep_transitions"] = _transitions(records)
        key, label, tol = "sweep-1p", "l_T sweep, R = 0.3, 1 process", default_tol
    else:
        same = _transitions(records) == ctx.results.get("sweep_transitions")
        how += "; period changes " + ("the same as" if same else "DIFFER from") + " at the default tol"
        key, label = f"sweep-1p-{tol:g}", f"l_T sweep, R = 0.3, 1 process, tol {tol:g}"
    return Row(key, label, median(times), "run", n_rhs=n_rhs,
               repeats=times, note=f"{how}; {_sweep_summary(records)}; ~{n_steps} steps, tol {tol:g}; "
                                   f"Simulator already open; CPU {median(cpu):.2f} s",
               extra={"harness": sweep is not None, "cpu": median(cpu)})


def _transitions(records: list[dict]) -> list[tuple[float, str]]:
    """(value, what starts there) along the sweep: period changes and the fall."""
    out, last = [], None
    for r in records:
        what = "fell" if r["fell"] else str(r.get("period"))
        if what != last:
            out.append((r["value"], what))
            last = what
    return out


def _harness_tol(sweep) -> float:
    if sweep is None:
        return 1e-10
    return float(getattr(sweep, "SIM_TOL", 1e-10))


def row_sweep_two(ctx: Context) -> Row:
    """Two processes: the range split in two sweeps, the second from the table's start state."""
    s = ctx.sizes
    sweep = _harness_sweep()
    fall = ctx.results.get("sweep_fall")
    end = fall if fall is not None else s.lt_stop
    # split so both halves have about as many values (the first half carries its state)
    n_vals = int(round((end - s.lt_start) / s.lt_step)) + 1
    mid = round(s.lt_start + ((n_vals - 1) // 2) * s.lt_step, 12)
    second = round(mid + s.lt_step, 12)
    if sweep is None or n_vals < 2 or s.lt_stop - second < s.lt_step * (1 - 1e-9):
        return Row("sweep-2p", "l_T sweep, R = 0.3, 2 processes", None, "run",
                   note="n/a: needs the harness's run_sweeps (independent sweeps in processes)"
                   if sweep is None else "n/a: too few values to split")
    specs = [_sweep_spec(sweep, s, s.lt_start, mid), _sweep_spec(sweep, s, second, s.lt_stop)]
    times = []
    for _ in range(s.sweep_repeats):
        with tempfile.TemporaryDirectory() as out:
            t0 = time.perf_counter()
            recs = sweep.run_sweeps(specs, out, jobs=2, progress=False, fmu_path=str(ctx.fmu_path))
            times.append(time.perf_counter() - t0)
    # the same work in this process, untimed, for the RHS count
    n_rhs = None
    with tempfile.TemporaryDirectory() as out, CountingSim(ctx.sim) as counter:
        for spec in specs:
            sweep.run_sweep(spec, out, sim=ctx.sim)
    if counter.available:
        n_rhs = counter.total
    records = recs[0] + recs[1]
    return Row("sweep-2p", "l_T sweep, R = 0.3, 2 processes", median(times), "run", n_rhs=n_rhs,
               repeats=times,
               note=f"harness.sweep.run_sweeps(jobs=2): {s.lt_start:g} .. {mid:g} and {second:g} .. "
                    f"(2nd from the table's start state); {_sweep_summary(records)}; "
                    "includes process start-up")


# ============================================================================ task rows: periodic
def _periodic():
    """The periodic package's modules, if they have the API this benchmark uses."""
    try:
        from pvpdw_cosim.periodic import continuation, gait
        from pvpdw_cosim.periodic import model_functions as model
    except ImportError:
        return None
    need = {gait: ("solve_from_simulation", "periodic_bvp"),
            continuation: ("branch_system", "first_point", "trace", "Settings"), model: ("functions", "rhs_calls")}
    if all(hasattr(mod, n) for mod, names in need.items() for n in names):
        return gait, continuation, model
    return None


class _CountOde:
    """Counts the guess simulation's ode calls (periodic.model.buffered_rhs) inside the block."""

    def __init__(self, model) -> None:
        self.model, self.calls = model, 0

    def __enter__(self):
        self._start = self.model.rhs_calls()
        return self

    def __exit__(self, *exc) -> None:
        self.calls = self.model.rhs_calls() - self._start


def _colloc_points(gait_mod, k: int = 1) -> int:
    sch = gait_mod.periodic_bvp(k).step.layout.scheme
    return k * sch.elements * sch.degree


def row_fixed_point(ctx: Context) -> Row:
    mods = _periodic()
    if mods is None:
        return Row("fixed-point", "1-period gait, cold guess (BVP)", None, "run",
                   note="n/a: the periodic package is not there (or lacks solve_from_simulation)")
    gait_mod, _, model = mods
    t0 = time.perf_counter()
    g = gait_mod.solve_from_simulation(1)                   # first call: builds the BVP and its solver
    first = time.perf_counter() - t0
    times, g = wall_repeats(lambda: gait_mod.solve_from_simulation(1), ctx.sizes.periodic_repeats)
    with _CountOde(model) as c:                 # untimed: the guess simulation's RHS calls
        g = gait_mod.solve_from_simulation(1)
    iters = int(g.info.get("iterations") or 0)
    n_col = _colloc_points(gait_mod)
    ref = ctx.results.get("fmu_ref")
    err = ""
    if ref:
        err = f"; |alpha - FMU(1e-12)| = {abs(g.steps[0]['alpha'] - ref[0]):.1e}"
    mult = ", ".join(f"{m.real:.3f}" for m in g.multipliers)
    ctx.results["periodic_gait"] = g
    return Row("fixed-point", "1-period gait, cold guess (BVP)", median(times), "run",
               n_rhs=c.calls + iters * n_col, repeats=times,
               note=f"periodic.gait.solve_from_simulation(1): guess by simulation ({c.calls} ode calls) + "
                    f"{iters} Newton its x {n_col} colloc. pts; multipliers {mult}{err}; "
                    f"first call {first:.2f} s (builds the solver){_cpu_note()}")


def row_continuation(ctx: Context, codegen: bool = False) -> Row:
    key = "continuation" + ("-cg" if codegen else "")
    label = f"1-period branch in l_T, {ctx.sizes.branch_points} points" + (" (codegen)" if codegen else "")
    mods = _periodic()
    if mods is None:
        return Row(key, label, None, "run", note="n/a: the periodic package is not there")
    gait_mod, cont, _ = mods
    g = ctx.results.get("periodic_gait") or gait_mod.solve_from_simulation(1)
    n_pts = ctx.sizes.branch_points
    settings = cont.Settings(max_points=n_pts, ds_max=0.0075)
    t0 = time.perf_counter()
    system = cont.branch_system("l_T", 1, codegen=codegen)   # built (and compiled) once per process
    if codegen:
        gait_mod.solve_from_simulation(1, codegen=True)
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

    times, (br, mults) = wall_repeats(trace_once, ctx.sizes.periodic_repeats)
    cpu_note = _cpu_note()
    cpu = median(LAST_CPU)
    system.correct = counted_correct
    try:
        br, mults = trace_once()
    finally:
        del system.correct
    n_col = _colloc_points(gait_mod)
    pts = len(br.points)
    bifs = ", ".join(f"{b.type} at {b.param:.4f}" for b in br.bifurcations) or "none"
    return Row(key, label, median(times), "run", n_rhs=iters[0] * n_col + pts * n_col, repeats=times,
               note=f"periodic.continuation.trace from Table I toward l_T = -0.3, ds_max 0.0075: {pts} points "
                    f"to l_T = {br.points[-1].param:.3f} ({br.end}), {iters[0]} Newton its; "
                    f"bifurcations: {bifs}; system built in {build:.2f} s (not timed){cpu_note}",
               extra={"cpu": cpu})


# ============================================================================ accuracy check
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


def reference_run(ctx: Context) -> None:
    """The first steps at tolerance 1e-12 (the accuracy reference)."""
    run = ctx.sim.run_steps(5, tol=1e-12)
    ctx.results["fmu_ref_run"] = [(s["alpha"], s["T"]) for s in run.steps]
    ctx.results["fmu_ref"] = ctx.results["fmu_ref_run"][0]


# ============================================================================ table and targets
STEP_ROWS = ("fmpy-sim", "fmpy-bare", "c-loop", "scipy-numpy", "scipy-casadi", "scipy-casadi-buf", "cvodes",
             "cvodes-adams")
TASK_ROWS = ("sweep-1p", "sweep-2p", "fixed-point", "continuation", "continuation-cg")


def _time_text(row: Row) -> str:
    if row.seconds is None:
        return "n/a"
    if row.unit == "step":
        return f"{row.seconds * 1e6:,.1f} us/step"
    return f"{row.seconds:.3f} s"


def _rhs_text(row: Row) -> str:
    if not row.n_rhs:
        return "n/a"
    return f"{row.n_rhs:,.0f}" + ("/step" if row.unit == "step" else "")


def _per_rhs_text(row: Row) -> str:
    v = row.per_rhs
    return "n/a" if v is None else f"{v * 1e9:,.0f} ns"


def ratio(rows: dict[str, Row], a: str, b: str) -> float | None:
    ra, rb = rows.get(a), rows.get(b)
    if ra is None or rb is None or not ra.seconds or not rb.seconds:
        return None
    return ra.seconds / rb.seconds


def targets(rows: dict[str, Row], acc: dict) -> list[tuple[str, str, bool | None]]:
    """(target, where it stands, passed) for the issue's goals."""
    out = []
    r = rows.get("fmpy-sim")
    out.append(("step through fmpy (Simulator) <= 0.1 ms CPU",
                "n/a" if not r or r.seconds is None else f"{r.seconds * 1e3:.4f} ms",
                None if not r or r.seconds is None else r.seconds <= 1e-4))
    x = ratio(rows, "scipy-numpy", "fmpy-sim")
    eq = acc.get("passed")
    out.append((">= 150x faster than scipy solve_ivp + numpy at equal accuracy",
                "n/a" if x is None else f"{x:.0f}x" + ("" if eq else " (accuracy check failed)"),
                None if x is None else bool(x >= 150 and eq)))
    o = ratio(rows, "fmpy-sim", "c-loop")
    ob = ratio(rows, "fmpy-bare", "c-loop")
    out.append(("Python overhead on top of the C loop <= 20 %",
                "n/a" if o is None else f"Simulator +{(o - 1) * 100:.0f} %"
                + ("" if ob is None else f" (bare fmi2* loop +{(ob - 1) * 100:.0f} %)"),
                None if o is None else o - 1 <= 0.2))
    s1, s2 = rows.get("sweep-1p"), rows.get("sweep-2p")
    s3 = rows.get("sweep-1p-1e-08")
    best = min((r for r in (s1, s2) if r and r.seconds), key=lambda r: r.seconds, default=None)
    text = " / ".join(f"{r.seconds:.2f} s ({r.key[6:]}" + (f", CPU {r.extra['cpu']:.2f} s" if "cpu" in r.extra else "")
                      + ")" for r in (s1, s2, s3) if r and r.seconds)
    out.append(("R = 0.3 l_T sweep < 2 s (at the harness's default tol)", text or "n/a",
                None if best is None else best.seconds < 2.0))
    c = rows.get("continuation")
    cg = rows.get("continuation-cg")
    out.append(("continuation, 80 points with multipliers < 5 s",
                "n/a" if not c or c.seconds is None else f"{c.seconds:.2f} s (CPU {c.extra.get('cpu', math.nan):.2f} s)"
                + ("" if not cg or cg.seconds is None else f"; codegen {cg.seconds:.2f} s"),
                None if not c or c.seconds is None else c.seconds < 5.0))
    return out


def machine() -> dict[str, str]:
    import casadi
    import fmpy
    import scipy
    cpu = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        cpu = platform.processor() or "unknown"
    cc = _compiler()
    cc_version = _run([cc, "--version"]).stdout.splitlines()[0] if cc else "none"
    try:
        load = " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        load = "n/a"
    return {"nproc": str(os.cpu_count()), "cpu": cpu, "load average (1/5/15 min, at the end)": load,
            "os": platform.platform(),
            "python": platform.python_version(), "casadi": casadi.__version__,
            "fmpy": fmpy.__version__, "numpy": np.__version__, "scipy": scipy.__version__,
            "cc": cc_version}


def format_table(rows: list[Row], markdown: bool = False) -> str:
    by = {r.key: r for r in rows}
    base = by.get("fmpy-sim")
    head = ["row", "what", "median", "RHS evals", "per eval", "vs fmpy-sim"]
    lines = []
    for r in rows:
        if r.unit == "step" and base is not None and base.seconds and r.seconds:
            rel = f"{r.seconds / base.seconds:.3g}x"
        else:
            rel = ""
        lines.append([r.key, r.label, _time_text(r), _rhs_text(r), _per_rhs_text(r), rel])
    if markdown:
        out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        out += ["| " + " | ".join(line) + " |" for line in lines]
        return "\n".join(out)
    widths = [max(len(h), *(len(line[i]) for line in lines)) for i, h in enumerate(head)]
    fmt = lambda cells: "  ".join(c.ljust(w) if i < 2 else c.rjust(w)           # noqa: E731
                                  for i, (c, w) in enumerate(zip(cells, widths)))
    return "\n".join([fmt(head), fmt(["-" * w for w in widths])] + [fmt(line) for line in lines])


def report(rows: list[Row], acc: dict, info: dict, markdown: bool = False, quick: bool = False) -> str:
    by = {r.key: r for r in rows}
    parts = ["quick sizes (a smoke test): the figures are not measurements and the targets are "
             "not judged", ""] if quick else []
    parts += [format_table(rows, markdown), ""]
    parts.append("notes:")
    parts += [f"  {r.key}: {r.note}" for r in rows if r.note]
    parts.append("")
    if "fmu_vs_scipy" in acc:
        line = (f"accuracy check (first {acc['steps_compared']} steps, alpha and T): "
                f"|scipy-numpy - FMU| = {acc['fmu_vs_scipy']:.1e} (limit 1e-6): "
                + ("PASSED" if acc["passed"] else "FAILED"))
        if "fmu_error" in acc:
            line += (f"; errors against the FMU at tol 1e-12: FMU {acc['fmu_error']:.1e}, "
                     f"scipy {acc['scipy_error']:.1e}")
        parts.append(line)
    else:
        parts.append("accuracy check: not run")
    parts.append("")
    parts.append("targets:")
    for what, where, ok in targets(by, acc):
        mark = "n/a " if ok is None else "----" if quick else ("pass" if ok else "MISS")
        parts.append(f"  [{mark}] {what}: {where}")
    parts.append("")
    parts.append("machine: " + ", ".join(f"{k} {v}" for k, v in info.items()))
    return "\n".join(parts)


# ============================================================================ running it
ALL_ROWS = {
    "fmpy-sim": row_fmpy_sim, "fmpy-bare": row_fmpy_bare, "c-loop": row_c_loop,
    "scipy-numpy": lambda c: row_scipy(c, "numpy"), "scipy-casadi": lambda c: row_scipy(c, "casadi"),
    "scipy-casadi-buf": lambda c: row_scipy(c, "buffer"),
    "cvodes": row_cvodes, "cvodes-adams": lambda c: row_cvodes(c, "adams"),
    "sweep-1p": row_sweep_one, "sweep-2p": row_sweep_two,
    "sweep-1p-1e-08": lambda c: row_sweep_one(c, tol=1e-8),
    "fixed-point": row_fixed_point, "continuation": row_continuation,
    "continuation-cg": lambda c: row_continuation(c, codegen=True),
}
QUICK_SKIP = ("continuation-cg",)   # its first run compiles the BVP (~15 s)


def run(sizes: Sizes, only: list[str] | None = None, skip: list[str] | None = None,
        log: Callable[[str], None] = lambda s: print(s, file=sys.stderr, flush=True),
        quick: bool = False, fmu: str | Path | None = None) -> tuple[list[Row], dict, dict]:
    """Measure the rows; return them, the accuracy check and the machine description."""
    from pvpdw_cosim.fmu.build import ensure_fmu
    from pvpdw_cosim.simulate import Simulator
    keys = [k for k in ALL_ROWS if (not only or k in only) and k not in (skip or [])
            and not (quick and k in QUICK_SKIP)]
    unknown = [k for k in (only or []) + (skip or []) if k not in ALL_ROWS]
    if unknown:
        raise ValueError(f"unknown row(s) {', '.join(unknown)}; rows are: {', '.join(ALL_ROWS)}")
    path = Path(fmu) if fmu else ensure_fmu()
    if not path.exists():
        raise FileNotFoundError(f"no FMU at {path}")
    rows: list[Row] = []
    with tempfile.TemporaryDirectory(prefix="pvpdw-bench-") as work, Simulator(path) as sim:
        ctx = Context(sizes, path, sim, build_native(Path(work)), log)
        reference_run(ctx)
        for k in keys:
            log(f"bench: {k} ...")
            t0 = time.perf_counter()
            row = ALL_ROWS[k](ctx)
            log(f"bench: {k} {_time_text(row)} ({time.perf_counter() - t0:.1f} s)")
            rows.append(row)
        acc = accuracy(ctx)
    info = machine()
    info["fmu"] = f"{path.parent.name}/{path.name} (GUID {sim.md.guid})"
    return rows, acc, info


def to_json(rows: list[Row], acc: dict, info: dict) -> dict:
    by = {r.key: r for r in rows}
    return {"rows": [{"key": r.key, "label": r.label, "seconds": r.seconds, "unit": r.unit,
                      "n_rhs": r.n_rhs, "seconds_per_rhs": r.per_rhs, "repeats": r.repeats,
                      "note": r.note} for r in rows],
            "accuracy": acc, "machine": info,
            "targets": [{"target": t, "value": v, "passed": ok} for t, v, ok in targets(by, acc)]}
