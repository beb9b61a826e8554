/*
 * Dormand-Prince 5(4) with dense output, event location and quadratures (see cosim_solver.h).
 *
 * Step-size control on a mixed absolute/relative error norm over the states that are not
 * quadratures, the FSAL stage reused, the 4th-order continuous extension of Hairer, Norsett
 * & Wanner (DOPRI5's dense output) for communication points, event location and the
 * quadratures between kinks, the Illinois method for the roots of guards and kink functions,
 * Gauss-Legendre quadrature between kinks.
 */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "cosim_solver.h"

#define NX SOLVER_NX
#define NG SOLVER_NG
#define NQ SOLVER_NQ
#define NK SOLVER_NK
#define NE SOLVER_NE
#define NS SOLVER_NS

/* ------------------------------------------------------------------ Dormand-Prince 5(4) */
static const double A21 = 1.0 / 5;
static const double A31 = 3.0 / 40, A32 = 9.0 / 40;
static const double A41 = 44.0 / 45, A42 = -56.0 / 15, A43 = 32.0 / 9;
static const double A51 = 19372.0 / 6561, A52 = -25360.0 / 2187, A53 = 64448.0 / 6561, A54 = -212.0 / 729;
static const double A61 = 9017.0 / 3168, A62 = -355.0 / 33, A63 = 46732.0 / 5247, A64 = 49.0 / 176,
                    A65 = -5103.0 / 18656;
static const double A71 = 35.0 / 384, A73 = 500.0 / 1113, A74 = 125.0 / 192, A75 = -2187.0 / 6784,
                    A76 = 11.0 / 84;
static const double E1 = 71.0 / 57600, E3 = -71.0 / 16695, E4 = 71.0 / 1920, E5 = -17253.0 / 339200,
                    E6 = 22.0 / 525, E7 = -1.0 / 40;
static const double D1 = -12715105075.0 / 11282082432.0, D3 = 87487479700.0 / 32700410799.0,
                    D4 = -10690763975.0 / 1880347072.0, D5 = 701980252875.0 / 199316789632.0,
                    D6 = -1453857185.0 / 822651844.0, D7 = 69997945.0 / 29380423.0;

/* 8-point Gauss-Legendre on [0, 1]: nodes 1/2 -+ GL_X[i], weights GL_W[i] (each twice) */
static const double GL_X[4] = {0.09171732124782489, 0.2627662049581645, 0.39833323870681336, 0.4801449282487681};
static const double GL_W[4] = {0.18134189168918083, 0.15685332293894344, 0.11119051722668721, 0.05061426814518853};

/* ------------------------------------------------------------------ dense output */
/* The polynomial of the last segment, all states (the quadratures' rows are the Runge-Kutta
 * method's, exact enough only on a segment without kinks). */
static void dense_poly(const Integrator *ig, double t, double *x) {
    const double s = (t - ig->t0) / ig->hs, s1 = 1.0 - s;
    for (int i = 0; i < NX; i++)
        x[i] = ig->r[0][i] + s * (ig->r[1][i] + s1 * (ig->r[2][i] + s * (ig->r[3][i] + s1 * ig->r[4][i])));
}

#if NQ > 0
/* Integral of the integrand over [a, b] on the dense output (no kink inside), added to q. */
static void gauss(const Integrator *ig, const OdeProblem *pb, double a, double b, double *q, long *count) {
    const double mid = 0.5 * (a + b), len = b - a;
    double x[NX], v[NQ];
    if (!(len > 0)) return;
    for (int k = 0; k < 4; k++)
        for (int side = -1; side <= 1; side += 2) {
            dense_poly(ig, mid + side * GL_X[k] * len, x);
            pb->integrand(pb->ctx, x, v);
            for (int j = 0; j < NQ; j++) q[j] += GL_W[k] * len * v[j];
        }
    if (count) *count += 8;
}

/* Quadratures at t in a segment with kinks: from the last kink before t (or t0). */
static void quad_at(const Integrator *ig, const OdeProblem *pb, double t, double *q, long *count) {
    int c = 0;
    while (c < ig->n_cut && ig->t_cut[c] <= t) c++;
    for (int j = 0; j < NQ; j++) q[j] = c ? ig->q_cut[c - 1][j] : ig->r[0][NE + j];
    gauss(ig, pb, c ? ig->t_cut[c - 1] : ig->t0, t, q, count);
}
#endif

SOLVER_API void solver_dense(const Integrator *ig, const OdeProblem *pb, double t, double *x) {
    dense_poly(ig, t, x);
#if NQ > 0
    if (ig->n_cut) quad_at(ig, pb, t, x + NE, NULL);
#else
    (void)pb;
#endif
}

SOLVER_API void solver_start(Integrator *ig, const OdeProblem *pb, double t, const double *x) {
    ig->t = t;
    memcpy(ig->x, x, sizeof ig->x);
    pb->rhs(pb->ctx, ig->x, ig->f);
    ig->n_rhs++;
    if (!(ig->h > 0)) ig->h = 1e-3;
    ig->valid = 1;
    ig->have_gk = 0;
    ig->have_seg = 0;
    ig->n_cut = 0;
    ig->pending = 0;
}

/* ------------------------------------------------------------------ roots */
enum { FN_GUARD, FN_KINK };

static double fn_value(Integrator *ig, const OdeProblem *pb, int kind, int which, double t) {
    double x[NX], v[SOLVER_DIM(NG > NK ? NG : NK)];
    dense_poly(ig, t, x);
    if (kind == FN_GUARD) pb->guards(pb->ctx, x, v);
    else { pb->kinks(pb->ctx, x, v); ig->n_quad++; }
    return v[which];
}

/* A sign change of function `which` in [a, b] ((fa < 0) != (fb < 0)): Illinois method on
 * the dense output. Returns the end of the last bracket on b's side, within 1e-13 s of the
 * root (for a guard, fb >= 0: a time where the guard is reached). */
static double locate(Integrator *ig, const OdeProblem *pb, int kind, int which, double a, double b,
                     double fa, double fb) {
    const int neg_b = fb < 0;
    int side = 0;
    for (int it = 0; it < 200 && b - a > 1e-13; it++) {
        double c = (a * fb - b * fa) / (fb - fa), fc;
        if (!(c > a && c < b)) c = 0.5 * (a + b);
        fc = fn_value(ig, pb, kind, which, c);
        if ((fc < 0) == neg_b) { b = c; fb = fc; if (side == 1) fa *= 0.5; side = 1; }
        else { a = c; fa = fc; if (side == -1) fb *= 0.5; side = -1; }
    }
    return b;
}

/* ------------------------------------------------------------------ after an accepted step */
/* Guards and kink functions are sampled together at NS + 1 points of the segment (its ends
 * at the integrator points themselves). Kinks found inside are located and the quadratures
 * integrated piecewise; then the earliest event is located. A crossing that `accept` turns
 * down is stepped over: its guard stays >= 0 until it turns negative again, so the next
 * upward crossing is the next candidate. */
static void finish_segment(Integrator *ig, const OdeProblem *pb, const double *x0) {
    double ts[NS + 1], g[NS + 1][SOLVER_DIM(NG)], kv[NS + 1][SOLVER_DIM(NK)] = {{0}}, x[NX], t_best = INFINITY;
    int best = -1, i, k;
    for (k = 0; k <= NS; k++) {
        ts[k] = k == NS ? ig->t1 : ig->t0 + ig->hs * k / NS;
        if (k == 0 && ig->have_gk) {
            memcpy(g[0], ig->g_at, sizeof g[0]);
            memcpy(kv[0], ig->k_at, sizeof kv[0]);
            continue;
        }
        if (k == 0) memcpy(x, x0, sizeof x);
        else if (k == NS) memcpy(x, ig->x, sizeof x);
        else dense_poly(ig, ts[k], x);
        pb->guards(pb->ctx, x, g[k]);
        if (NK > 0 && pb->kinks) { pb->kinks(pb->ctx, x, kv[k]); ig->n_quad++; }
    }
    memcpy(ig->g_at, g[NS], sizeof ig->g_at);
    memcpy(ig->k_at, kv[NS], sizeof ig->k_at);
    ig->have_gk = 1;
#if NQ > 0 && NK > 0
    if (pb->kinks) {
        int n = 0;
        for (i = 0; i < NK; i++)
            for (k = 1; k <= NS; k++)
                if ((kv[k - 1][i] < 0) != (kv[k][i] < 0)) {
                    double tc = locate(ig, pb, FN_KINK, i, ts[k - 1], ts[k], kv[k - 1][i], kv[k][i]);
                    if (tc > ig->t0 && tc < ig->t1 && n < SOLVER_MAXCUT) { /* insertion sort */
                        int p = n++;
                        while (p > 0 && ig->t_cut[p - 1] > tc) { ig->t_cut[p] = ig->t_cut[p - 1]; p--; }
                        ig->t_cut[p] = tc;
                    }
                }
        ig->n_cut = 0;
        if (n) {
            double q[NQ];
            for (int j = 0; j < NQ; j++) q[j] = x0[NE + j];
            for (int c = 0; c < n; c++) {
                gauss(ig, pb, c ? ig->t_cut[c - 1] : ig->t0, ig->t_cut[c], q, &ig->n_quad);
                memcpy(ig->q_cut[c], q, sizeof q);
            }
            gauss(ig, pb, ig->t_cut[n - 1], ig->t1, q, &ig->n_quad);
            memcpy(ig->x + NE, q, sizeof q); /* the step ends with the piecewise integral */
            ig->n_cut = n;
        }
    }
#endif
    for (i = 0; i < NG; i++)
        for (k = 1; k <= NS; k++)
            if (g[k - 1][i] < 0 && g[k][i] >= 0 && ts[k - 1] < t_best) {
                double tr = locate(ig, pb, FN_GUARD, i, ts[k - 1], ts[k], g[k - 1][i], g[k][i]);
                dense_poly(ig, tr, x);
                if (!pb->accept || pb->accept(pb->ctx, i, x)) {
                    if (tr < t_best || (tr == t_best && i < best)) { t_best = tr; best = i; }
                    break;
                }
            }
    if (best >= 0) {
        ig->pending = 1 + best;
        ig->t_ev = t_best;
        dense_poly(ig, t_best, ig->x_ev);
#if NQ > 0
        if (ig->n_cut) quad_at(ig, pb, t_best, ig->x_ev + NE, &ig->n_quad);
#endif
        ig->t1 = t_best; /* the segment is valid up to the event */
        ig->have_gk = 0;
    }
}

/* ------------------------------------------------------------------ one try */
/* A try computes x1 and the stages and returns the error norm; on acceptance the caller
 * asks for the dense coefficients. */
static double err_scale(double tol, double a, double b) { return tol + tol * fmax(fabs(a), fabs(b)); }

static double dopri5_try(Integrator *ig, const OdeProblem *pb, double h, double tol, double k[][NX],
                         double *x1) {
    const double *k1 = ig->f, *x = ig->x;
    double *k2 = k[1], *k3 = k[2], *k4 = k[3], *k5 = k[4], *k6 = k[5], *k7 = k[6], xs[NX], err = 0;
    int i;
    memcpy(xs, x, sizeof xs); /* the quadratures of the stage states are never read */
    for (i = 0; i < NE; i++) xs[i] = x[i] + h * A21 * k1[i];
    pb->rhs(pb->ctx, xs, k2);
    for (i = 0; i < NE; i++) xs[i] = x[i] + h * (A31 * k1[i] + A32 * k2[i]);
    pb->rhs(pb->ctx, xs, k3);
    for (i = 0; i < NE; i++) xs[i] = x[i] + h * (A41 * k1[i] + A42 * k2[i] + A43 * k3[i]);
    pb->rhs(pb->ctx, xs, k4);
    for (i = 0; i < NE; i++) xs[i] = x[i] + h * (A51 * k1[i] + A52 * k2[i] + A53 * k3[i] + A54 * k4[i]);
    pb->rhs(pb->ctx, xs, k5);
    for (i = 0; i < NE; i++)
        xs[i] = x[i] + h * (A61 * k1[i] + A62 * k2[i] + A63 * k3[i] + A64 * k4[i] + A65 * k5[i]);
    pb->rhs(pb->ctx, xs, k6);
    for (i = 0; i < NX; i++)
        x1[i] = x[i] + h * (A71 * k1[i] + A73 * k3[i] + A74 * k4[i] + A75 * k5[i] + A76 * k6[i]);
    pb->rhs(pb->ctx, x1, k7);
    ig->n_rhs += 6;
    for (i = 0; i < NE; i++) {
        double e = h * (E1 * k1[i] + E3 * k3[i] + E4 * k4[i] + E5 * k5[i] + E6 * k6[i] + E7 * k7[i]);
        double sc = err_scale(tol, x[i], x1[i]);
        err += (e / sc) * (e / sc);
    }
    return sqrt(err / NE);
}

static void dopri5_dense(Integrator *ig, double h, double k[][NX], const double *x1) {
    const double *k1 = ig->f, *x = ig->x;
    for (int i = 0; i < NX; i++) {
        double d = x1[i] - x[i];
        ig->r[0][i] = x[i];
        ig->r[1][i] = d;
        ig->r[2][i] = h * k1[i] - d;
        ig->r[3][i] = d - h * k[6][i] - ig->r[2][i];
        ig->r[4][i] = h * (D1 * k1[i] + D3 * k[2][i] + D4 * k[3][i] + D5 * k[4][i] + D6 * k[5][i] + D7 * k[6][i]);
    }
}

SOLVER_API int solver_step(Integrator *ig, const OdeProblem *pb, double tol, char *reason, size_t n) {
    double k[7][NX], x1[NX], x0[NX];
    for (int attempt = 0; attempt < 100; attempt++) {
        const double h = ig->h;
        double err;
        if (!(ig->t + h > ig->t)) { /* below the resolution of t (t huge, h tiny or not finite) */
            snprintf(reason, n, "step size %g underflows at t = %.12g s", h, ig->t);
            return -1;
        }
        err = dopri5_try(ig, pb, h, tol, k, x1);
        if (!isfinite(err)) err = 1e10;
        if (err <= 1.0) {
            dopri5_dense(ig, h, k, x1);
            memcpy(ig->f, k[6], sizeof ig->f);
            memcpy(x0, ig->x, sizeof x0);
            ig->t0 = ig->t;
            ig->hs = h;
            ig->t1 = ig->t + h;
            ig->have_seg = 1;
            ig->n_cut = 0;
            ig->t += h;
            memcpy(ig->x, x1, sizeof x1);
            ig->n_steps++;
            ig->h = h * fmin(5.0, fmax(0.2, 0.9 * pow(fmax(err, 1e-10), -0.2)));
            finish_segment(ig, pb, x0);
            return 0;
        }
        ig->n_rejected++;
        ig->h = h * fmax(0.1, 0.9 * pow(err, -0.2));
        if (ig->h < 1e-14 * fmax(1.0, fabs(ig->t))) {
            snprintf(reason, n, "step size underflow at t = %.12g s (the motion is singular or not finite)", ig->t);
            return -1;
        }
    }
    snprintf(reason, n, "no accepted step at t = %.12g s after 100 tries", ig->t);
    return -1;
}

/* the unity build includes fmi2_biped.c next, which has its own NX */
#undef NX
#undef NG
#undef NQ
#undef NK
#undef NE
#undef NS
