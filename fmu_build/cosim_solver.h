/*
 * The co-simulation solver: Dormand-Prince 5(4) with dense output and event location.
 *
 * It knows nothing of the biped or of FMI. The FMI layer describes the problem per call
 * (right-hand side, guards, which guard crossings are events, an optional kink function)
 * and keeps the Integrator inside its instance, so the solver's state is part of the FMU
 * state (no pointers are stored in it).
 */
#ifndef COSIM_SOLVER_H
#define COSIM_SOLVER_H

#include <stddef.h>

#include "model_sizes.h"

#define SOLVER_NX N_STATES
#define SOLVER_NG N_INDICATORS

/* unity builds (pvpdw_biped_all.c) make the solver's functions static */
#ifndef SOLVER_API
#define SOLVER_API
#endif

typedef struct {
    void *ctx;
    void (*rhs)(void *ctx, const double *x, double *xdot);
    /* guard values at x; an event of guard i is an upward crossing of g[i] through 0 */
    void (*guards)(void *ctx, const double *x, double *g);
    /* is the crossing of guard i at x an event (or one to step over)? NULL: always */
    int (*accept)(void *ctx, int i, const double *x);
    /* its sign changes where the right-hand side has a kink (NULL: none); a rejected try
     * across one is shortened to end just past it */
    double (*kink)(void *ctx, const double *x);
} OdeProblem;

/* The solver runs ahead of the communication points on its own step sequence; the caller
 * reads states off the dense output of the last accepted segment. */
typedef struct {
    double t, x[SOLVER_NX], f[SOLVER_NX]; /* integrator point and f(x) there (FSAL) */
    double h;                             /* next step size to try */
    int valid;                            /* 0: the caller must restart it */
    int have_seg;                         /* last accepted segment, dense coefficients r */
    double t0, hs, t1, r[5][SOLVER_NX];   /* polynomial on [t0, t0 + hs], valid up to t1 */
    int pending;                          /* 0, or 1 + index of the guard whose event ends the segment */
    double t_ev, x_ev[SOLVER_NX];         /* that event */
    long n_rhs, n_steps, n_rejected;      /* work done, for the diagnostic outputs */
} Integrator;

/* Start (or restart after an event) at (t, x); keeps the step size and the counters. */
SOLVER_API void solver_start(Integrator *ig, const OdeProblem *pb, double t, const double *x);

/* One accepted step with the earliest event inside it located (ig->pending, ig->t_ev).
 * Returns 0, or -1 with `reason` filled when the step size underflows. */
SOLVER_API int solver_step(Integrator *ig, const OdeProblem *pb, double tol, char *reason, size_t n);

/* The state at t on the last accepted segment. */
SOLVER_API void solver_dense(const Integrator *ig, double t, double *x);

#endif
