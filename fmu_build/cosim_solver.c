/*
 * Dormand-Prince 5(4) with dense output and event location (see cosim_solver.h).
 *
 * Step-size control on a mixed absolute/relative error norm, the FSAL stage reused, the
 * 4th-order continuous extension of Hairer, Norsett & Wanner (DOPRI5's dense output) for
 * communication points and event location, and the Illinois method for the roots.
 */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "cosim_solver.h"

#define NX SOLVER_NX
#define NG SOLVER_NG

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

SOLVER_API void solver_dense(const Integrator *ig, double t, double *x) {
    const double s = (t - ig->t0) / ig->hs, s1 = 1.0 - s;
    for (int i = 0; i < NX; i++)
        x[i] = ig->r[0][i] + s * (ig->r[1][i] + s1 * (ig->r[2][i] + s * (ig->r[3][i] + s1 * ig->r[4][i])));
}

SOLVER_API void solver_start(Integrator *ig, const OdeProblem *pb, double t, const double *x) {
    ig->t = t;
    memcpy(ig->x, x, sizeof ig->x);
    pb->rhs(pb->ctx, ig->x, ig->f);
    ig->n_rhs++;
    if (!(ig->h > 0)) ig->h = 1e-3;
    ig->valid = 1;
    ig->have_seg = 0;
    ig->pending = 0;
}

static double guard(const OdeProblem *pb, const double *x, int which) {
    double g[NG];
    pb->guards(pb->ctx, x, g);
    return g[which];
}

/* Upward crossing of guard `which` in [a, b] (fa < 0 <= fb): Illinois method on the dense
 * output. Returns a time where the guard is reached (>= 0), within 1e-13 s of the root. */
static double locate(const Integrator *ig, const OdeProblem *pb, int which, double a, double b,
                     double fa, double fb) {
    double x[NX];
    int side = 0;
    for (int it = 0; it < 200 && b - a > 1e-13; it++) {
        double c = (a * fb - b * fa) / (fb - fa), fc;
        if (!(c > a && c < b)) c = 0.5 * (a + b);
        solver_dense(ig, c, x);
        fc = guard(pb, x, which);
        if (fc >= 0) { b = c; fb = fc; if (side == 1) fa *= 0.5; side = 1; }
        else { a = c; fa = fc; if (side == -1) fb *= 0.5; side = -1; }
    }
    return b;
}

/* The earliest event inside the accepted segment, if any. All guards are sampled together
 * at NS + 1 points of the dense output; a crossing between two samples is then located.
 * A crossing that `accept` turns down is stepped over: its guard stays >= 0 until it turns
 * negative again, so the next upward crossing is the next candidate. */
static void scan_events(Integrator *ig, const OdeProblem *pb) {
    enum { NS = 4 };
    double ts[NS + 1], g[NS + 1][NG], x[NX], t_best = INFINITY;
    int best = -1;
    for (int k = 0; k <= NS; k++) {
        ts[k] = k == NS ? ig->t1 : ig->t0 + ig->hs * k / NS;
        solver_dense(ig, ts[k], x);
        pb->guards(pb->ctx, x, g[k]);
    }
    for (int i = 0; i < NG; i++)
        for (int k = 1; k <= NS; k++)
            if (g[k - 1][i] < 0 && g[k][i] >= 0 && ts[k - 1] < t_best) {
                double tr = locate(ig, pb, i, ts[k - 1], ts[k], g[k - 1][i], g[k][i]);
                solver_dense(ig, tr, x);
                if (!pb->accept || pb->accept(pb->ctx, i, x)) {
                    if (tr < t_best || (tr == t_best && i < best)) { t_best = tr; best = i; }
                    break;
                }
            }
    if (best >= 0) {
        ig->pending = 1 + best;
        ig->t_ev = t_best;
        solver_dense(ig, t_best, ig->x_ev);
        ig->t1 = t_best; /* the segment is valid up to the event */
    }
}

SOLVER_API int solver_step(Integrator *ig, const OdeProblem *pb, double tol, char *reason, size_t n) {
    double k2[NX], k3[NX], k4[NX], k5[NX], k6[NX], k7[NX], xs[NX], x1[NX];
    int accepted = 0;
    for (int attempt = 0; attempt < 100 && !accepted; attempt++) {
        const double h = ig->h, *k1 = ig->f, *x = ig->x;
        double err = 0;
        int i;
        if (!(ig->t + h > ig->t)) { /* below the resolution of t (t huge, h tiny or not finite) */
            snprintf(reason, n, "step size %g underflows at t = %.12g s", h, ig->t);
            return -1;
        }
        for (i = 0; i < NX; i++) xs[i] = x[i] + h * A21 * k1[i];
        pb->rhs(pb->ctx, xs, k2);
        for (i = 0; i < NX; i++) xs[i] = x[i] + h * (A31 * k1[i] + A32 * k2[i]);
        pb->rhs(pb->ctx, xs, k3);
        for (i = 0; i < NX; i++) xs[i] = x[i] + h * (A41 * k1[i] + A42 * k2[i] + A43 * k3[i]);
        pb->rhs(pb->ctx, xs, k4);
        for (i = 0; i < NX; i++) xs[i] = x[i] + h * (A51 * k1[i] + A52 * k2[i] + A53 * k3[i] + A54 * k4[i]);
        pb->rhs(pb->ctx, xs, k5);
        for (i = 0; i < NX; i++)
            xs[i] = x[i] + h * (A61 * k1[i] + A62 * k2[i] + A63 * k3[i] + A64 * k4[i] + A65 * k5[i]);
        pb->rhs(pb->ctx, xs, k6);
        for (i = 0; i < NX; i++)
            x1[i] = x[i] + h * (A71 * k1[i] + A73 * k3[i] + A74 * k4[i] + A75 * k5[i] + A76 * k6[i]);
        pb->rhs(pb->ctx, x1, k7);
        ig->n_rhs += 6;
        for (i = 0; i < NX; i++) {
            double e = h * (E1 * k1[i] + E3 * k3[i] + E4 * k4[i] + E5 * k5[i] + E6 * k6[i] + E7 * k7[i]);
            double sc = tol + tol * fmax(fabs(x[i]), fabs(x1[i]));
            err += (e / sc) * (e / sc);
        }
        err = sqrt(err / NX);
        if (!isfinite(err)) err = 1e10;
        if (err <= 1.0) {
            for (i = 0; i < NX; i++) {
                double d = x1[i] - x[i];
                ig->r[0][i] = x[i];
                ig->r[1][i] = d;
                ig->r[2][i] = h * k1[i] - d;
                ig->r[3][i] = d - h * k7[i] - ig->r[2][i];
                ig->r[4][i] = h * (D1 * k1[i] + D3 * k3[i] + D4 * k4[i] + D5 * k5[i] + D6 * k6[i] + D7 * k7[i]);
            }
            ig->t0 = ig->t;
            ig->hs = h;
            ig->t1 = ig->t + h;
            ig->have_seg = 1;
            ig->t += h;
            memcpy(ig->x, x1, sizeof x1);
            memcpy(ig->f, k7, sizeof k7);
            ig->n_steps++;
            ig->h = h * fmin(5.0, fmax(0.2, 0.9 * pow(fmax(err, 1e-10), -0.2)));
            accepted = 1;
            break;
        }
        ig->n_rejected++;
        ig->h = h * fmax(0.1, 0.9 * pow(err, -0.2));
        if (pb->kink) {
            /* a kink inside the try: end the next one just past it, not blindly shorter */
            const double k0 = pb->kink(pb->ctx, x), kend = pb->kink(pb->ctx, x1);
            if (k0 * kend < 0) {
                const double frac = k0 / (k0 - kend);
                ig->h = fmax(ig->h, h * fmin(0.9, frac * 1.001 + 1e-12));
            }
        }
        if (ig->h < 1e-14 * fmax(1.0, fabs(ig->t))) {
            snprintf(reason, n, "step size underflow at t = %.12g s (the motion is singular or not finite)", ig->t);
            return -1;
        }
    }
    if (!accepted) {
        snprintf(reason, n, "no accepted step at t = %.12g s after 100 tries", ig->t);
        return -1;
    }
    scan_events(ig, pb);
    return 0;
}

/* the unity build includes fmi2_biped.c next, which has its own NX */
#undef NX
#undef NG
