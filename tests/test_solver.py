"""The co-simulation solver (fmu_build/cosim_solver.c) on problems with known solutions, and
the FMU's quadrature of abs_work against an independent computation.

The C tests compile cosim_solver.c on its own, with a model_sizes.h of their own, for the
oscillator x' = v, v' = -x (x = sin t) with the quadrature Q' = |x| (a kink at every zero of
x; kink function x) and the guard x - 1/2.
"""
from __future__ import annotations

import math
import shutil
import subprocess
from importlib import resources
from pathlib import Path

import numpy as np
import pytest

SIZES_H = """#define N_STATES 3
#define N_INDICATORS 1
#define N_QUADRATURES 1
#define N_KINKS 1
"""

DRIVER_C = r"""
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "cosim_solver.h"

typedef struct { int smooth, events; } Ctx;   /* smooth: Q' = x instead of |x| */

static void rhs(void *c, const double *x, double *f) {
    f[0] = x[1]; f[1] = -x[0]; f[2] = ((Ctx *)c)->smooth ? x[0] : fabs(x[0]);
}
static void integrand(void *c, const double *x, double *q) { q[0] = ((Ctx *)c)->smooth ? x[0] : fabs(x[0]); }
static void kinks(void *c, const double *x, double *k) { (void)c; k[0] = x[0]; }
static void guards(void *c, const double *x, double *g) { g[0] = ((Ctx *)c)->events ? x[0] - 0.5 : -1.0; }

/* integral of |sin| from 0 to t */
static double F(double t) { double k = floor(t / M_PI); return 2 * k + 1 - cos(t - k * M_PI); }

int main(int argc, char **argv) {
    /* method fixed|adaptive N|tol with_kinks smooth reads (dense output mid-step: 0 or 1)
     * offset (the problem shifted in time by it) */
    const int method = atoi(argv[1]), fixed = strcmp(argv[2], "fixed") == 0, reads = atoi(argv[6]);
    const double arg = atof(argv[3]), off = atof(argv[7]), t0 = 0.3 + off, T = 10.3 + off;
    Ctx ctx = {atoi(argv[5]), !fixed};
    OdeProblem pb = {&ctx, rhs, guards, NULL, integrand, atoi(argv[4]) ? kinks : NULL};
    static Integrator ig;
    double x0[3] = {sin(0.3), cos(0.3), 0}, x[3], e_dense = 0, e_event = 0;
    char reason[200];
    int n_events = 0;
    memset(&ig, 0, sizeof ig);
    ig.method = method;
    solver_start(&ig, &pb, t0, x0);
    while (ig.t < T - 1e-12) {
        if (fixed) ig.h = (T - t0) / arg;
        if (solver_step(&ig, &pb, fixed ? 1e3 : arg, reason, sizeof reason)) { printf("error %s\n", reason); return 1; }
        if (reads) {
            solver_dense(&ig, &pb, ig.t0 + 0.5 * ig.hs, x);
            e_dense = fmax(e_dense, fabs(x[0] - sin(ig.t0 + 0.5 * ig.hs - off)));
        }
        if (ig.pending) {   /* x = 1/2 rising: t = pi/6 + 2 k pi */
            double k = round((ig.t_ev - off - M_PI / 6) / (2 * M_PI));
            e_event = fmax(e_event, fabs(ig.t_ev - (off + M_PI / 6 + 2 * k * M_PI)));
            n_events++;
            memcpy(x, ig.x_ev, sizeof x);
            solver_start(&ig, &pb, ig.t_ev, x);   /* restart as after an impact */
        }
    }
    printf("t %.17g\n", ig.t);
    printf("x %.17g\n", ig.x[0]);
    printf("q %.17g\n", ig.x[2]);
    printf("e_x %.17g\n", fabs(ig.x[0] - sin(ig.t - off)));
    printf("e_q %.17g\n", fabs(ig.x[2] - (ctx.smooth ? cos(0.3) - cos(ig.t - off) : F(ig.t - off) - F(0.3))));
    printf("e_dense %.17g\n", e_dense);
    printf("e_event %.17g\n", e_event);
    printf("events %d\n", n_events);
    printf("steps %ld\nrejected %ld\nrhs %ld\nquad %ld\n", ig.n_steps, ig.n_rejected, ig.n_rhs, ig.n_quad);
    return 0;
}
"""


@pytest.fixture(scope="module")
def driver(tmp_path_factory) -> Path:
    cc = shutil.which("cc") or shutil.which("gcc")
    assert cc, "a C compiler is needed (the FMU build needs one too)"
    d = tmp_path_factory.mktemp("solver")
    (d / "model_sizes.h").write_text(SIZES_H)
    (d / "driver.c").write_text(DRIVER_C)
    src = Path(str(resources.files("pvpdw_cosim.fmu_build")))
    exe = d / "driver"
    subprocess.run([cc, "-O2", "-std=c99", "-D_DEFAULT_SOURCE", "-Wall", "-Werror", f"-I{d}", f"-I{src}",
                    str(d / "driver.c"), str(src / "cosim_solver.c"), "-lm", "-o", str(exe)], check=True)
    return exe


def run(exe: Path, method: int, mode: str, arg: float, kinks: bool = True, smooth: bool = False,
        reads: bool = True, offset: float = 0.0) -> dict:
    out = subprocess.run([str(exe), str(method), mode, repr(arg), str(int(kinks)), str(int(smooth)),
                          str(int(reads)), repr(offset)],
                         capture_output=True, text=True, check=True).stdout
    return {k: float(v) for k, v in (line.split() for line in out.splitlines())}


def orders(exe, method, key, ns, **kw):
    e = [run(exe, method, "fixed", n, **kw)[key] for n in ns]
    return [math.log2(a / b) for a, b in zip(e, e[1:])], e


@pytest.mark.parametrize("method,order,ns", [(8, 8, (10, 20, 40)), (5, 5, (40, 80, 160))])
def test_fixed_steps_converge_at_the_order_of_the_method(driver, method, order, ns):
    """Halving the step divides the error at t = 10.3 by 2^order (state and quadrature), and
    the dense output between the steps converges at least at its own order (DOP853: 7,
    DOPRI5: 4)."""
    p_x, e_x = orders(driver, method, "e_x", ns)
    p_q, _ = orders(driver, method, "e_q", ns)
    p_d, _ = orders(driver, method, "e_dense", ns)
    assert all(order - 0.5 < p < order + 0.7 for p in p_x), (p_x, e_x)
    # the quadrature has a kink in 3 of the steps and is integrated piecewise there
    assert all(p > order - 0.7 for p in p_q), p_q
    assert all(p > order - 1 - 0.5 for p in p_d), p_d


def test_without_the_kink_function_the_quadrature_loses_its_order(driver):
    """The same runs with the kink function left out: the Runge-Kutta weights across each
    kink of |x| make an O(h^2) error (its constant depends on where the kink falls in the
    step), which the piecewise quadrature above removes."""
    for n in (20, 40, 80):
        without = run(driver, 8, "fixed", n, kinks=False)["e_q"]
        with_kinks = run(driver, 8, "fixed", n)["e_q"]
        assert without > 1e-3 / n ** 2, (n, without)
        assert with_kinks < 1e-5 * without, (n, with_kinks, without)


@pytest.mark.parametrize("method", [8, 5])
def test_adaptive_run_keeps_quadratures_out_of_the_error_control(driver, method):
    """tol 1e-10: Q = int |x| to 3e-9 through 3 kinks, and the step sequence is exactly that
    of the smooth integrand Q' = x, since the quadrature takes no part in choosing steps."""
    kinked = run(driver, method, "adaptive", 1e-10)
    smooth = run(driver, method, "adaptive", 1e-10, smooth=True)
    assert kinked["e_x"] < 1e-9 and kinked["e_q"] < 3e-9 and smooth["e_q"] < 3e-9
    assert kinked["steps"] == smooth["steps"] and kinked["rejected"] == smooth["rejected"]
    assert kinked["rhs"] == smooth["rhs"]


@pytest.mark.parametrize("method", [8, 5])
def test_reading_the_dense_output_changes_the_counters_only(driver, method):
    """DOP853 makes its dense output (3 evaluations) only for a segment that needs it; a read
    in the middle of every step makes it everywhere, with results identical to the bit.
    DOPRI5's dense output is free."""
    read = run(driver, method, "adaptive", 1e-10)
    unread = run(driver, method, "adaptive", 1e-10, reads=False)
    for key in ("t", "x", "q", "events", "steps", "rejected"):
        assert read[key] == unread[key], key
    extra = read["rhs"] - unread["rhs"]
    if method == 8:   # the segments with the 3 kinks made it anyway
        assert extra % 3 == 0 and 0 < extra <= 3 * (read["steps"] - 3), (extra, read["steps"])
    else:
        assert extra == 0


def test_roots_late_in_a_run_stop_at_the_resolution_of_the_time(driver):
    """The same problem 2000 s later, where the doubles are 2.3e-13 s apart: the kink and
    event searches stop at 4 units of the last place instead of iterating to their limit
    for a 1e-13 s bracket that cannot exist (the kink-function evaluations show it)."""
    early = run(driver, 8, "adaptive", 1e-13)
    late = run(driver, 8, "adaptive", 1e-13, offset=2000.0)
    assert late["events"] == early["events"] == 2
    assert late["e_event"] < 4e-12 and late["e_q"] < 1e-11
    assert late["quad"] < early["quad"] + 20, (late["quad"], early["quad"])


@pytest.mark.parametrize("method", [8, 5])
def test_adaptive_run_locates_events_to_the_accuracy_of_the_solution(driver, method):
    """x = 1/2 rising (twice in [0.3, 10.3], each followed by a restart) at tol 1e-13: the
    event times are exact to 1e-12 s (the root on the dense output is found to 1e-13 s)."""
    r = run(driver, method, "adaptive", 1e-13)
    assert r["events"] == 2
    assert r["e_event"] < 1e-12 and r["e_x"] < 1e-12


def test_dop853_needs_fewer_evaluations_than_dopri5_at_tight_tolerance(driver):
    """On the oscillator at tol 1e-10 DOP853 reaches at least DOPRI5's accuracy with fewer
    right-hand-side evaluations."""
    a, b = run(driver, 8, "adaptive", 1e-10), run(driver, 5, "adaptive", 1e-10)
    assert a["e_x"] <= 2 * b["e_x"]
    assert a["rhs"] < 0.6 * b["rhs"]


# ---------------------------------------------------------------------------- FMU: abs_work
def _reference_step(state, params: dict, u: tuple[float, float]):
    """One step by scipy (DOP853, rtol = atol = 1e-13, 4 mechanical states) and the
    integral of the model's integrand (p1 + p2, |p1| + |p2|) on its dense output, split where
    p1 or p2 changes sign (brentq), by composite Gauss-Legendre (10 points, 20 panels per
    piece). Returns T, (work, abs_work), the number of kinks."""
    from scipy.integrate import solve_ivp
    from scipy.optimize import brentq

    from pvpdw_cosim import params as prm
    from pvpdw_cosim.model import biped
    fns = biped.functions()
    ode, kinks, integrand = fns["ode"], fns["kinks"], fns["integrand"]
    p = prm.vector(params)
    u = np.r_[u, np.zeros(ode.size1_in(1) - len(u))]   # the torques; other inputs (dphi) 0

    def f(t, x):
        return np.array(ode(np.r_[x, 0, 0], u, p)).ravel()[:4]

    def strike(t, x):
        return x[0] + x[1] if x[0] - x[1] > 0.05 else -1.0
    strike.terminal, strike.direction = True, 1
    sol = solve_ivp(f, [0, 5], np.array(state, float), method="DOP853", events=strike,
                    rtol=1e-13, atol=1e-13, dense_output=True)
    T = float(sol.t_events[0][0])

    def k(t, i):
        return float(kinks(np.r_[sol.sol(t), 0, 0], u, p)[i])
    grid = np.linspace(0, T, 2001)
    cuts = [0.0, T]
    for i in range(2):
        v = np.array([k(t, i) for t in grid])
        cuts += [brentq(k, grid[j], grid[j + 1], args=(i,), xtol=1e-15)
                 for j in np.flatnonzero((v[:-1] < 0) != (v[1:] < 0))]
    cuts = np.unique(cuts)
    gx, gw = np.polynomial.legendre.leggauss(10)
    Q = np.zeros(2)
    for a, b in zip(cuts[:-1], cuts[1:]):
        edges = np.linspace(a, b, 21)
        for c, d in zip(edges[:-1], edges[1:]):
            ts = (c + d) / 2 + (d - c) / 2 * gx
            vals = np.array([np.array(integrand(np.r_[sol.sol(t), 0, 0], u, p)).ravel() for t in ts])
            Q += (d - c) / 2 * gw @ vals
    return T, Q, len(cuts) - 2


@pytest.mark.parametrize("params,u,n_kinks", [
    ({}, (0.0, 0.0), 2),                      # theta_H' changes sign twice
    ({"l_T": 0.25, "R": 0.35}, (0.0, 0.0), 2),
    ({}, (-1.945, 0.3), 5),                   # u1 changes sign too; p2 = u2 (theta2' - theta3')
])
@pytest.mark.parametrize("dop853", [True, False])
def test_abs_work_agrees_with_an_independent_quadrature(sim, params, u, n_kinks, dop853):
    """The FMU's abs_work and work of one step from the table's start state, at tol 1e-12,
    against the scipy step integrated piecewise between the kinks: 1e-10 relative."""
    from pvpdw_cosim.params import default_state
    T, Q, kinks = _reference_step(default_state(), params, u)
    assert kinks == n_kinks                   # the case each row is about
    run = sim.run_steps(1, tol=1e-12, params={**params, "dop853": dop853}, u_ext=u)
    s = run.steps[0]
    assert s["T"] == pytest.approx(T, abs=1e-11)
    assert s["abs_work"] == pytest.approx(Q[1], rel=1e-10)
    assert s["dE"] == pytest.approx(Q[0], rel=1e-10)
