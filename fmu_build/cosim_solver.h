/*
 * The co-simulation solver: explicit Runge-Kutta pairs with dense output, event location and
 * quadratures. Two methods: DOP853 (Hairer's 8(5,3) pair with its 7th-order dense output)
 * and Dormand-Prince 5(4) (DOPRI5, 4th-order dense output).
 *
 * It knows nothing of the biped or of FMI. The FMI layer describes the problem per call
 * (right-hand side, guards, which guard crossings are events, the quadratures' integrand and
 * its kink functions) and keeps the Integrator inside its instance, so the solver's state is
 * part of the FMU state (no pointers are stored in it).
 *
 * Quadratures. The last SOLVER_NQ states are integrals x[NE + j]' = q_j(x) that nothing
 * depends on: the other rates, the guards, the kink functions and q itself do not read them.
 * They are left out of the error control. q may have a kink (a jump of its derivative, e.g.
 * |p(x)|) where one of the SOLVER_NK kink functions changes sign; on a segment where none
 * does, the quadratures are the Runge-Kutta method's (same order as the states); on a
 * segment where one does, the kinks are located on the dense output and the quadratures are
 * integrated piecewise between them by Gauss-Legendre quadrature on the dense output, so the
 * kink neither costs accuracy nor shortens the steps.
 */
#ifndef COSIM_SOLVER_H
#define COSIM_SOLVER_H

#include <stddef.h>

#include "model_sizes.h"

#define SOLVER_NX N_STATES
#define SOLVER_NG N_INDICATORS
#define SOLVER_NQ N_QUADRATURES          /* the last NQ states are quadratures */
#define SOLVER_NK N_KINKS                /* kink functions of the quadratures' integrand */
#define SOLVER_NE (SOLVER_NX - SOLVER_NQ) /* states under error control */
#define SOLVER_NS 4                      /* guard and kink samples per segment (sub-intervals) */
#define SOLVER_MAXCUT (SOLVER_NK * SOLVER_NS) /* kinks located per segment, at most */
#define SOLVER_NR 8                      /* dense-output coefficient vectors (DOP853: 8, DOPRI5: 5) */

/* C99 has no zero-length arrays */
#define SOLVER_DIM(n) ((n) > 0 ? (n) : 1)

/* unity builds (pvpdw_biped_all.c) make the solver's functions static */
#ifndef SOLVER_API
#define SOLVER_API
#endif

/* Integrator.method: the order of the method */
enum { SOLVER_DOPRI5 = 5, SOLVER_DOP853 = 8 };

typedef struct {
    void *ctx;
    void (*rhs)(void *ctx, const double *x, double *xdot);
    /* guard values at x; an event of guard i is an upward crossing of g[i] through 0 */
    void (*guards)(void *ctx, const double *x, double *g);
    /* is the crossing of guard i at x an event (or one to step over)? NULL: always */
    int (*accept)(void *ctx, int i, const double *x);
    /* the quadratures' integrand q(x) (SOLVER_NQ values: the last rows of rhs, usually
     * cheaper to evaluate); NULL only when SOLVER_NQ == 0 */
    void (*integrand)(void *ctx, const double *x, double *q);
    /* the SOLVER_NK kink functions: q is smooth where none of them changes sign; NULL when
     * SOLVER_NK == 0 (then q must be smooth) */
    void (*kinks)(void *ctx, const double *x, double *k);
} OdeProblem;

/* The solver runs ahead of the communication points on its own step sequence; the caller
 * reads states off the dense output of the last accepted segment. */
typedef struct {
    int method;                           /* SOLVER_DOP853 or SOLVER_DOPRI5 (the caller sets it) */
    double t, x[SOLVER_NX], f[SOLVER_NX]; /* integrator point and f(x) there (FSAL) */
    double h;                             /* next step size to try */
    int valid;                            /* 0: the caller must restart it */
    int have_gk;                          /* guards and kink functions at (t, x) are known: */
    double g_at[SOLVER_DIM(SOLVER_NG)], k_at[SOLVER_DIM(SOLVER_NK)];
    int have_seg;                         /* last accepted segment, dense coefficients r */
    int seg_method;                       /* the method that made it */
    double t0, hs, t1, r[SOLVER_NR][SOLVER_NX]; /* polynomial on [t0, t0 + hs], valid up to t1 */
    int dense_ready;                      /* r complete (DOP853: made on demand, see below) */
    double k_seg[13][SOLVER_NX];          /* DOP853: the segment's stages, for its dense output */
    int n_cut;                            /* kinks inside the segment (0: quadratures from r) */
    double t_cut[SOLVER_DIM(SOLVER_MAXCUT)];                      /* their times, increasing */
    double q_cut[SOLVER_DIM(SOLVER_MAXCUT)][SOLVER_DIM(SOLVER_NQ)]; /* quadratures there */
    int pending;                          /* 0, or 1 + index of the guard whose event ends the segment */
    double t_ev, x_ev[SOLVER_NX];         /* that event */
    long n_rhs, n_steps, n_rejected;      /* work done, for the diagnostic outputs */
    long n_quad;                          /* integrand and kink-function evaluations */
} Integrator;

/* Start (or restart after an event) at (t, x); keeps the method, the step size and the
 * counters. */
SOLVER_API void solver_start(Integrator *ig, const OdeProblem *pb, double t, const double *x);

/* One accepted step with the earliest event inside it located (ig->pending, ig->t_ev).
 * Returns 0, or -1 with `reason` filled when the step size underflows or the method is
 * unknown. */
SOLVER_API int solver_step(Integrator *ig, const OdeProblem *pb, double tol, char *reason, size_t n);

/* The state at t (t0 <= t <= t1) on the last accepted segment. DOP853's dense output costs 3
 * more right-hand-side evaluations; they are made when a segment first needs it (a guard
 * crossing, a kink, a communication point inside it), so the counters, never the results,
 * depend on the communication points. */
SOLVER_API void solver_dense(Integrator *ig, const OdeProblem *pb, double t, double *x);

#endif
