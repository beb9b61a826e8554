/*
 * The PVPDW biped as both FMI layers (fmi2_biped.c, fmi3_biped.c) see it: everything that does
 * not depend on the FMI version. The instance data and its modes, the parameter and input
 * vectors, the CasADi calls (ode, indicators, outputs, heel strike, margins, descriptors),
 * the fall reasons, the consistency checks, the co-simulation solver glue over cosim_solver.c
 * the experiment set-up (tolerance rule, start of the first step) and the model-exchange calls.
 *
 * Included by a layer, not compiled on its own. The layer defines before it:
 *   LAYER_TYPE, LAYER_CALLBACKS   its interface-type enum and the callbacks it keeps
 *   GLUE_STATUS, GLUE_OK, GLUE_WARNING, GLUE_DISCARD, GLUE_ERROR   its status type and values
 *   SETREAL_NAME                  the name of its Real setter (for messages)
 * and after it layer_can_log and layer_log (the logger call).
 */
#define NX N_STATES
/* A layer may keep FMU state of its own (LAYER_STATE: struct members), fill it at each heel
 * strike (ON_HEEL_STRIKE(m): the per-step outputs just updated) and clear it with the
 * defaults (ON_DEFAULTS(m)); the FMI 3 layer keeps its strike_records there. */
#ifndef LAYER_STATE
#define LAYER_STATE
#endif
#ifndef ON_HEEL_STRIKE
#define ON_HEEL_STRIKE(m) ((void)0)
#endif
#ifndef ON_DEFAULTS
#define ON_DEFAULTS(m) ((void)0)
#endif
/* Value references are unique across types (model/variables.py): Reals 0 .. N_REAL - 1 index
 * m->r directly, the Integers and Booleans follow in blocks of their own. */
#define IV(vr) ((vr) - VR_INTEGER_BASE)   /* index into m->iv */
#define BV(vr) ((vr) - VR_BOOLEAN_BASE)   /* index into m->bv */

/* ------------------------------------------------------------------ instance */
typedef enum {
    ST_INSTANTIATED = 1 << 0,
    ST_INIT = 1 << 1,
    ST_EVENT = 1 << 2,       /* ME event mode */
    ST_CONT = 1 << 3,        /* ME continuous-time mode */
    ST_STEP_DONE = 1 << 4,   /* CS: ready for the next doStep */
    ST_STEP_FAILED = 1 << 5, /* CS: a doStep was discarded (a fall, a bad impact) */
    ST_TERMINATED = 1 << 6,
} ModelState;
#define ST_ANY (ST_INSTANTIATED | ST_INIT | ST_EVENT | ST_CONT | ST_STEP_DONE | ST_STEP_FAILED | ST_TERMINATED)
#define ST_RUNNING (ST_EVENT | ST_CONT | ST_STEP_DONE | ST_STEP_FAILED)

typedef struct {
    /* ---- everything from here on is the FMU state (copied by get/set FMU state) */
    int mode;
    LAYER_TYPE type;
    int logging_on;
    double time;
    double r[N_REAL];
    int iv[N_INTEGER];
    int bv[N_BOOLEAN];
    double x_foot;        /* discrete state: stance arc-centre offset along x */
    double t_step_start;  /* time of the heel strike that began the current step */
    double alpha_prev;    /* -theta1 just after that heel strike */
    int outputs_dirty;
    int vectors_dirty;    /* pv, uv must be rebuilt from r, bv */
    double pv[N_PARAMS], uv[N_INPUTS];
    int terminate_requested;
    double last_successful_time;
    int tol_explicit;          /* tol was set by the Real setter: it wins over the importer's tolerance */
    int tol_importer_defined;  /* the importer's experiment set-up came with a tolerance */
    double tol_importer;       /* that tolerance, clamped to tol's valid range */
    Integrator ig;
    LAYER_STATE
    /* ---- not part of the FMU state */
    char instance_name[128];
    char start_file[1024];   /* the FMI 2 layer's resources/start_values.txt (fmi2_shared.inc) */
    LAYER_CALLBACKS cb;
    const double *arg[SZ_ARG];
    double *res[SZ_RES];
    casadi_int iw[SZ_IW];
    double w[SZ_W];
} Model;

#define STATE_BYTES (offsetof(Model, instance_name))
#define SERIAL_MAGIC 0x50565044u /* "PVPD" */

static const char *CAT_NAMES[] = {"logEvents", "logStatusWarning", "logStatusError", "logAll"};
enum { LOG_EVENTS, LOG_WARNING, LOG_ERROR, LOG_ALL };

/* The layer's logger call (defined by the including layer, after this file). */
static int layer_can_log(const Model *m);
static void layer_log(Model *m, GLUE_STATUS status, const char *category, const char *text);

static void logmsg(Model *m, GLUE_STATUS status, int cat, const char *fmt, ...) {
    char buf[1024];
    va_list ap;
    if (!m || !layer_can_log(m)) return;
    if (!m->logging_on && status == GLUE_OK) return;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    layer_log(m, status, CAT_NAMES[cat], buf);
}

#define FAIL(m, ...) (logmsg((m), GLUE_ERROR, LOG_ERROR, __VA_ARGS__), GLUE_ERROR)

static int check_state(Model *m, const char *fn, int allowed) {
    if (!m) return 0;
    if (m->mode & allowed) return 1;
    logmsg(m, GLUE_ERROR, LOG_ERROR, "%s: not allowed in the current state (%s)", fn,
           m->mode == ST_INSTANTIATED ? "instantiated" : m->mode == ST_INIT ? "initialization mode" :
           m->mode == ST_EVENT ? "event mode" : m->mode == ST_CONT ? "continuous-time mode" :
           m->mode == ST_STEP_DONE ? "step complete" : m->mode == ST_STEP_FAILED ? "step failed" :
           "terminated");
    return 0;
}

/* ------------------------------------------------------------------ model calls */
/* The parameter and input vectors the CasADi functions take, rebuilt only after a setter
 * changed them (every right-hand-side evaluation reads them). */
static void refresh_vectors(Model *m) {
    for (int i = 0; i < N_PARAMS; i++) m->pv[i] = PARAM_VR[i] >= 0 ? m->r[PARAM_VR[i]] : 0.0;
    for (int i = 0; i < N_BOOLEAN; i++)
        if (BOOLEAN_PARAM_INDEX[i] >= 0) m->pv[BOOLEAN_PARAM_INDEX[i]] = m->bv[i] ? 1.0 : 0.0;
    for (int i = 0; i < N_INPUTS; i++) m->uv[i] = m->r[INPUT_VR[i]];
    m->vectors_dirty = 0;
}

static const double *params(Model *m) {
    if (m->vectors_dirty) refresh_vectors(m);
    return m->pv;
}

static const double *inputs(Model *m) {
    if (m->vectors_dirty) refresh_vectors(m);
    return m->uv;
}

static void ode(Model *m, const double *x, double *xdot) {
    const double *p = params(m), *u = inputs(m);
    m->arg[0] = x; m->arg[1] = u; m->arg[2] = p;
    m->res[0] = xdot;
    pvpdw_ode(m->arg, m->res, m->iw, m->w, 0);
}

static void indicators(Model *m, const double *x, double *z) {
    const double *p = params(m);
    m->arg[0] = x; m->arg[1] = inputs(m); m->arg[2] = p;
    m->res[0] = z;
    pvpdw_indicators(m->arg, m->res, m->iw, m->w, 0);
}

static void get_x(const Model *m, double *x) {
    for (int i = 0; i < NX; i++) x[i] = m->r[STATE_VR[i]];
}

static void set_x(Model *m, const double *x) {
    for (int i = 0; i < NX; i++) m->r[STATE_VR[i]] = x[i];
    m->outputs_dirty = 1;
}

/* The per-step outputs before the first heel strike (step_count = 0), so that every output is
 * finite at all times: the start state counts as the state just after a heel strike at the
 * start time. t_impact_last is the start time, alpha_prev_last = alpha_last = -theta1 of the
 * start state, the *_plus outputs hold the start state, and the values of a completed step
 * (T_last ... E_loss_last) are 0. */
static void no_step_outputs(Model *m) {
    double x[NX];
    get_x(m, x);
    for (int i = 0; i < N_STEP_REAL; i++) m->r[STEP_REAL_VR[i]] = 0.0;
    m->r[VR_t_impact_last] = m->time;
    m->r[VR_alpha_prev_last] = -x[0];
    m->r[VR_alpha_last] = -x[0];
    m->r[VR_theta1_plus] = x[0];
    m->r[VR_theta2_plus] = x[1];
    m->r[VR_dtheta1_plus] = x[2];
    m->r[VR_dtheta2_plus] = x[3];
}

/* Derivatives and continuous outputs at the visible state; before initialization ends also
 * the per-step outputs, which follow the start values set so far. */
static void update_outputs(Model *m) {
    double x[NX], xdot[NX], y[N_OUTPUTS];
    if (!m->outputs_dirty) return;
    if (m->mode & (ST_INSTANTIATED | ST_INIT)) no_step_outputs(m);
    get_x(m, x);
    ode(m, x, xdot);
    m->arg[0] = x; m->arg[1] = inputs(m); m->arg[2] = params(m); m->arg[3] = &m->x_foot;
    m->res[0] = y;
    pvpdw_outputs(m->arg, m->res, m->iw, m->w, 0);
    for (int i = 0; i < NX; i++) m->r[DERIVATIVE_VR[i]] = xdot[i];
    for (int i = 0; i < N_OUTPUTS; i++) m->r[OUTPUT_VR[i]] = y[i];
    m->outputs_dirty = 0;
}

/* Is x (at the guard) a heel strike rather than the mid-stance scuffing crossing? The model
 * decides (hybrid.is_heel_strike). */
static int is_heel_strike(Model *m, const double *x) {
    double yes;
    m->arg[0] = x; m->arg[1] = inputs(m); m->arg[2] = params(m);
    m->res[0] = &yes;
    pvpdw_strike(m->arg, m->res, m->iw, m->w, 0);
    return yes != 0;
}

/* Apply the heel strike to x (pre-impact, at time t): update the per-step outputs and the
 * step bookkeeping, write the post-impact state to x. Returns 0, or 1 with `reason` filled
 * when the impact is not physical. */
static int heel_strike(Model *m, double t, double *x, char *reason, size_t n) {
    double xp[NX], imp[2], lift, eloss, dxf, desc[4], margin[N_MARGINS];
    double alpha = x[0], T = t - m->t_step_start;
    const double *p = params(m);
    m->arg[0] = x; m->arg[1] = p;
    m->res[0] = xp; m->res[1] = imp; m->res[2] = &lift; m->res[3] = &eloss; m->res[4] = &dxf;
    pvpdw_impact(m->arg, m->res, m->iw, m->w, 0);
    m->arg[0] = x; m->arg[1] = inputs(m); m->arg[2] = p;
    m->res[0] = margin;
    pvpdw_margins(m->arg, m->res, m->iw, m->w, 0);
    {
        double ap = m->alpha_prev, W = x[4], Wabs = x[5];
        m->arg[0] = &ap; m->arg[1] = &alpha; m->arg[2] = &T; m->arg[3] = &W; m->arg[4] = &Wabs;
        m->arg[5] = p;
        m->res[0] = &desc[0]; m->res[1] = &desc[1]; m->res[2] = &desc[2]; m->res[3] = &desc[3];
        pvpdw_descriptors(m->arg, m->res, m->iw, m->w, 0);
    }
    m->iv[IV(VR_step_count)] += 1;
    m->r[VR_t_impact_last] = t;
    m->r[VR_alpha_prev_last] = m->alpha_prev;
    m->r[VR_alpha_last] = alpha;
    m->r[VR_T_last] = T;
    m->r[VR_dX_last] = desc[0];
    m->r[VR_v_last] = desc[1];
    m->r[VR_dE_last] = desc[2];
    m->r[VR_abs_work_last] = x[5];
    m->r[VR_SR_last] = desc[3];
    m->r[VR_impulse_x_last] = imp[0];
    m->r[VR_impulse_y_last] = imp[1];
    m->r[VR_liftoff_speed_last] = lift;
    m->r[VR_E_loss_last] = eloss;
    m->r[VR_theta1_plus] = xp[0];
    m->r[VR_theta2_plus] = xp[1];
    m->r[VR_dtheta1_plus] = xp[2];
    m->r[VR_dtheta2_plus] = xp[3];
    ON_HEEL_STRIKE(m);   /* as step_count: a non-physical strike has its record too */
    logmsg(m, GLUE_OK, LOG_EVENTS, "heel strike %d at t = %.12g s: alpha = %.10g rad, T = %.10g s, "
           "dX = %.10g m, SR = %.10g, impulse = (%.6g, %.6g) N s", (int)m->iv[IV(VR_step_count)], t,
           alpha, T, desc[0], desc[3], imp[0], imp[1]);
    for (int k = 0; k < N_MARGINS; k++)   /* hybrid.MARGINS: each must be positive */
        if (!(margin[k] > 0)) {
            int w = snprintf(reason, n, "non-physical heel strike at t = %.12g s: ", t);
            if (w >= 0 && (size_t)w < n) snprintf(reason + w, n - (size_t)w, MARGIN_TEXT[k], margin[k]);
            return 1;
        }
    if (T < 1e-6) {
        snprintf(reason, n, "degenerate step at t = %.12g s: two heel strikes %.3g s apart", t, T);
        return 1;
    }
    memcpy(x, xp, sizeof xp);
    m->x_foot += dxf;
    m->t_step_start = t;
    m->alpha_prev = -xp[0];
    return 0;
}

/* Hip height at x (the y_hip output). */
static double hip_height(Model *m, const double *x) {
    double y[N_OUTPUTS];
    m->arg[0] = x; m->arg[1] = inputs(m); m->arg[2] = params(m); m->arg[3] = &m->x_foot;
    m->res[0] = y;
    pvpdw_outputs(m->arg, m->res, m->iw, m->w, 0);
    return y[REAL_INDEX[VR_y_hip]];
}

/* Which of the fall conditions (the terms of biped.fall_indicator: hip above y_hip_min, each
 * leg within pi/2 of the vertical) x violates, in words: those at or below zero, or, at a
 * located event where the indicator is a rounding error above zero, the smallest. */
static void fall_conditions(Model *m, const double *x, char *buf, size_t n) {
    const double y_hip = hip_height(m, x), y_min = m->r[VR_y_hip_min];
    const double half_pi = 1.5707963267948966;
    const double margin[3] = {y_hip - y_min, half_pi - fabs(x[0]), half_pi - fabs(x[1])};
    double lowest = fmin(margin[0], fmin(margin[1], margin[2]));
    double limit = fmax(lowest, 0.0);
    size_t used = 0;
    buf[0] = 0;
    for (int k = 0; k < 3 && used < n; k++) {
        int w;
        if (!(margin[k] <= limit)) continue;
        if (k == 0)
            w = snprintf(buf + used, n - used, "%sthe hip is at y_hip = %.6g m, not above y_hip_min = %g m",
                         used ? " and " : "", y_hip, y_min);
        else
            w = snprintf(buf + used, n - used, "%sthe %s leg is past horizontal (|theta%d| = %.6g rad >= pi/2)",
                         used ? " and " : "", k == 1 ? "stance" : "swing", k, fabs(x[k - 1]));
        if (w < 0) break;
        used += (size_t)w;
    }
    if (!buf[0]) snprintf(buf, n, "the fall indicator is not positive");   /* a non-finite state */
}

static void fall_reason(Model *m, double t, const double *x, char *reason, size_t n) {
    char what[256];
    fall_conditions(m, x, what, sizeof what);
    snprintf(reason, n, "the biped fell at t = %.12g s: %s (theta1 = %.6g, theta2 = %.6g rad)",
             t, what, x[0], x[1]);
}

/* ------------------------------------------------------------------ parameter checks */
/* Conditions that involve more than one parameter, or the start state. */
static const char *consistency_check(Model *m, char *buf, size_t n) {
    double l = m->r[VR_a] + m->r[VR_b], x[NX], z[N_INDICATORS], cond[N_CONDITIONS];
    m->arg[0] = params(m);
    m->res[0] = cond;
    pvpdw_conditions(m->arg, m->res, m->iw, m->w, 0);
    for (int k = 0; k < N_CONDITIONS; k++)   /* hybrid.CONDITIONS: each must be positive */
        if (!(cond[k] > 0)) {
            snprintf(buf, n, CONDITION_TEXT[k], cond[k]);
            return buf;
        }
    if (!(l > m->r[VR_y_hip_min])) {
        snprintf(buf, n, "the leg length l = a + b = %g m is not above y_hip_min = %g m: the hip "
                 "(at most l high) can never be above it, every state counts as fallen", l, m->r[VR_y_hip_min]);
        return buf;
    }
    get_x(m, x);
    for (int i = 0; i < NX; i++)
        if (!isfinite(x[i])) {
            snprintf(buf, n, "start value %s = %g is not finite", REAL_NAME[STATE_VR[i]], x[i]);
            return buf;
        }
    indicators(m, x, z);
    if (!(z[IND_fall] > 0)) {
        char what[256];
        fall_conditions(m, x, what, sizeof what);
        snprintf(buf, n, "the start state has already fallen: %s (theta1 = %g, theta2 = %g rad)",
                 what, x[0], x[1]);
        return buf;
    }
    return NULL;
}

/* ------------------------------------------------------------------ co-simulation solver glue */
/* The biped as cosim_solver.c sees it: built on the stack for each call, so the FMU state
 * holds no function pointers. */
static void rhs_cb(void *ctx, const double *x, double *xdot) { ode((Model *)ctx, x, xdot); }

static void guards_cb(void *ctx, const double *x, double *g) {
    double z[N_INDICATORS];
    indicators((Model *)ctx, x, z);
    g[IND_heel_strike] = z[IND_heel_strike];   /* heel strike: the indicator rises through 0 */
    g[IND_fall] = -z[IND_fall];                /* fall: the indicator drops through 0 */
}

static int accept_cb(void *ctx, int which, const double *x) {
    return which != IND_heel_strike || is_heel_strike((Model *)ctx, x); /* step over the scuffing crossing */
}

/* work and abs_work are quadratures; |p1| + |p2| has kinks where a joint power changes sign */
static void integrand_cb(void *ctx, const double *x, double *q) {
    Model *m = (Model *)ctx;
    const double *p = params(m), *u = inputs(m);
    m->arg[0] = x; m->arg[1] = u; m->arg[2] = p;
    m->res[0] = q;
    pvpdw_integrand(m->arg, m->res, m->iw, m->w, 0);
}

static void kinks_cb(void *ctx, const double *x, double *k) {
    Model *m = (Model *)ctx;
    const double *p = params(m), *u = inputs(m);
    m->arg[0] = x; m->arg[1] = u; m->arg[2] = p;
    m->res[0] = k;
    pvpdw_kinks(m->arg, m->res, m->iw, m->w, 0);
}

static OdeProblem problem(Model *m) {
    OdeProblem pb = {m, rhs_cb, guards_cb, accept_cb, integrand_cb, kinks_cb};
    return pb;
}

static void ig_restart(Model *m) {
    double x[NX];
    OdeProblem pb = problem(m);
    get_x(m, x);
    m->ig.method = m->bv[BV(VR_dop853)] ? SOLVER_DOP853 : SOLVER_DOPRI5;
    solver_start(&m->ig, &pb, m->time, x);
}

/* A run-ending failure at time t (state x): log it, keep the time, refuse further steps. */
static GLUE_STATUS step_failure(Model *m, double t, const double *x, const char *reason) {
    m->time = t;
    set_x(m, x);
    m->last_successful_time = t;
    m->terminate_requested = 1;
    m->mode = ST_STEP_FAILED;
    logmsg(m, GLUE_DISCARD, LOG_WARNING, "%s", reason);
    return GLUE_DISCARD;
}

static int clamp_count(long n) { return n > 2147483647L ? 2147483647 : (int)n; }

/* Publish the solver counters as the diagnostic outputs. */
static void update_counters(Model *m) {
    m->iv[IV(VR_rhs_evaluations)] = clamp_count(m->ig.n_rhs);
    m->iv[IV(VR_solver_steps)] = clamp_count(m->ig.n_steps);
    m->iv[IV(VR_rejected_steps)] = clamp_count(m->ig.n_rejected);
    m->iv[IV(VR_quadrature_evaluations)] = clamp_count(m->ig.n_quad);
}

/* Handle the located event the solver holds (ig.pending): a fall ends the run, a heel strike
 * is applied and the solver restarts after the impact, at the event time. */
static GLUE_STATUS cs_event(Model *m) {
    Integrator *ig = &m->ig;
    const OdeProblem pb = problem(m);
    char reason[512];
    double x[NX];
    memcpy(x, ig->x_ev, sizeof x);
    if (ig->pending == IND_fall + 1) {
        fall_reason(m, ig->t_ev, x, reason, sizeof reason);
        return step_failure(m, ig->t_ev, x, reason);
    }
    if (heel_strike(m, ig->t_ev, x, reason, sizeof reason))
        return step_failure(m, ig->t_ev, ig->x_ev, reason);
    solver_start(ig, &pb, ig->t_ev, x); /* after the impact, as from a new start */
    m->time = ig->t_ev;
    set_x(m, x);
    return GLUE_OK;
}

/* Is a heel strike located and not yet applied? (the visible state is then the pre-impact one) */
static int cs_strike_pending(const Model *m) { return m->ig.pending == IND_heel_strike + 1; }

/* Advance the co-simulation to `target`; the visible state is read off the dense output.
 * With `stop` non-null it stops at a located heel strike instead, before applying it: the
 * time and the visible state are those of the event, *stop is set, and cs_event applies it. */
static GLUE_STATUS cs_advance(Model *m, double target, int *stop) {
    Integrator *ig = &m->ig;
    const OdeProblem pb = problem(m);
    char reason[512];
    double x[NX];
    long guard_steps = 0;
    if (!ig->valid) ig_restart(m);
    for (;;) {
        if (ig->pending && ig->t_ev <= target) {
            GLUE_STATUS status;
            if (stop && cs_strike_pending(m)) {
                m->time = ig->t_ev;
                set_x(m, ig->x_ev);
                m->last_successful_time = ig->t_ev;
                *stop = 1;
                return GLUE_OK;
            }
            status = cs_event(m);
            if (status != GLUE_OK) return status;
            continue;
        }
        if ((ig->have_seg && target <= ig->t1) || (!ig->have_seg && target <= ig->t)) break;
        if (++guard_steps > 10000000L) {
            snprintf(reason, sizeof reason, "more than 1e7 solver steps in one communication step at t = %.12g s", ig->t);
            return step_failure(m, ig->t, ig->x, reason);
        }
        if (solver_step(ig, &pb, m->r[VR_tol], reason, sizeof reason) < 0)
            return step_failure(m, ig->t, ig->x, reason);
    }
    if (ig->have_seg) solver_dense(ig, &pb, target, x);
    else memcpy(x, ig->x, sizeof x);
    set_x(m, x);
    m->time = target;
    m->last_successful_time = target;
    return GLUE_OK;
}

/* ------------------------------------------------------------------ instance set-up */
static void set_defaults(Model *m) {
    for (int i = 0; i < N_REAL; i++) m->r[i] = REAL_START[i];
    for (int i = 0; i < N_INTEGER; i++) m->iv[i] = 0;
    for (int i = 0; i < N_BOOLEAN; i++) m->bv[i] = BOOLEAN_START[i];
    m->time = 0;
    m->x_foot = 0;
    no_step_outputs(m); /* no step yet: finite values, step_count = 0 says so */
    m->outputs_dirty = 1;
    m->vectors_dirty = 1;
    m->terminate_requested = 0;
    m->last_successful_time = 0;
    m->tol_explicit = 0;
    m->tol_importer_defined = 0;
    m->tol_importer = 0;
    memset(&m->ig, 0, sizeof m->ig);
    ON_DEFAULTS(m);
}


/* A Real the layer's setter has accepted (value reference, range and mode checked): stored,
 * with what it implies. A tol set so wins over the importer's tolerance; a start-state
 * parameter (NAME_start, variables.toml's section start) sets its state too, so an importer
 * that applies parameters only sets the start state. The state stays settable itself: the
 * later write wins. */
static void store_real(Model *m, unsigned vr, double value) {
    if (vr == VR_tol) m->tol_explicit = 1;
    m->r[vr] = value;
    for (int i = 0; i < N_START; i++)
        if ((unsigned)START_PARAM_VR[i] == vr) m->r[START_STATE_VR[i]] = value;
}

/* Kinds of Real a setter accepts only before initialization ends. */
static int is_start_value_kind(int kind) {
    return kind == KIND_PARAMETER || kind == KIND_SETTING || kind == KIND_STATE || kind == KIND_START;
}

/* The state after a heel strike is where a step starts: at initialization, step 0 starts. */
static void begin_first_step(Model *m) {
    double x[NX];
    get_x(m, x);
    m->t_step_start = m->time;
    m->alpha_prev = -x[0];
    no_step_outputs(m);
    m->outputs_dirty = 1;
    m->ig.valid = 0;
}

/* ------------------------------------------------------------------ experiment set-up */
/* The tolerance rule. The co-simulation solver's tolerance is the parameter tol. A tol set by
 * the Real setter wins over the tolerance an importer passes with the experiment set-up,
 * whichever call comes first; without one the importer's tolerance is used, clamped to tol's
 * valid range [REAL_MIN, REAL_MAX] (a warning when it is clamped); without either, tol keeps
 * its start value. The flags are part of the FMU state and a reset clears them. */
static void apply_tolerance_rule(Model *m) {
    if (!m->tol_explicit && m->tol_importer_defined) {
        m->r[VR_tol] = m->tol_importer;
        m->vectors_dirty = 1;
    }
}

static const char *tolerance_source(const Model *m, const char *fn) {
    static char buf[96];
    if (m->tol_explicit) return "set by " SETREAL_NAME;
    if (m->tol_importer_defined) {
        snprintf(buf, sizeof buf, "the importer's tolerance from %s", fn);
        return buf;
    }
    return "the start value of tol";
}

/* The experiment: start time, stop time, tolerance (fn names the FMI call, for messages). */
static GLUE_STATUS setup_experiment(Model *m, const char *fn, int tolDefined, double tol, double t0,
                                    int stopDefined, double tStop) {
    GLUE_STATUS status = GLUE_OK;
    double used = tol;
    if (!isfinite(t0)) return FAIL(m, "%s: startTime = %g is not finite", fn, t0);
    if (stopDefined && !(tStop >= t0)) return FAIL(m, "%s: stopTime %g before startTime %g", fn, tStop, t0);
    if (tolDefined) {
        const double lo = REAL_MIN[VR_tol], hi = REAL_MAX[VR_tol];
        if (!isfinite(tol) || !(tol > 0))
            return FAIL(m, "%s: tolerance %g is not a positive finite number", fn, tol);
        used = fmin(fmax(tol, lo), hi);
        if (used != tol) {
            logmsg(m, GLUE_WARNING, LOG_WARNING, "%s: tolerance %g is outside the valid range "
                   "[%g, %g] of tol; clamped to %g%s", fn, tol, lo, hi, used,
                   m->tol_explicit ? " (not used: tol was set by " SETREAL_NAME ", which wins)" : "");
            status = GLUE_WARNING;
        }
    }
    m->tol_importer_defined = tolDefined ? 1 : 0;
    m->tol_importer = tolDefined ? used : 0.0;
    apply_tolerance_rule(m);
    m->time = t0;
    m->outputs_dirty = 1; /* t_impact_last follows the start time */
    return status;
}

/* The end of initialization: the consistency checks, the tolerance in the log, step 0 begins.
 * `setup_fn` names the call that brought the importer's tolerance. */
static GLUE_STATUS leave_initialization(Model *m, const char *fn, const char *setup_fn) {
    char buf[600];
    if (consistency_check(m, buf, sizeof buf)) return FAIL(m, "%s: %s", fn, buf);
    if (m->tol_explicit && m->tol_importer_defined && m->tol_importer != m->r[VR_tol])
        logmsg(m, GLUE_OK, LOG_EVENTS, "tolerance: tol = %g set by " SETREAL_NAME " wins over the importer's "
               "tolerance %g from %s", m->r[VR_tol], m->tol_importer, setup_fn);
    else
        logmsg(m, GLUE_OK, LOG_EVENTS, "tolerance: tol = %g (%s)", m->r[VR_tol], tolerance_source(m, setup_fn));
    begin_first_step(m);
    return GLUE_OK;
}

/* ------------------------------------------------------------------ value references */
/* The type of a value reference: each one names one variable of one type. */
typedef enum { VT_REAL, VT_INTEGER, VT_BOOLEAN, VT_NONE } VarType;

static VarType vr_type(unsigned vr) {
    if (vr < (unsigned)N_REAL) return VT_REAL;
    if (vr >= (unsigned)VR_INTEGER_BASE && vr < (unsigned)(VR_INTEGER_BASE + N_INTEGER)) return VT_INTEGER;
    if (vr >= (unsigned)VR_BOOLEAN_BASE && vr < (unsigned)(VR_BOOLEAN_BASE + N_BOOLEAN)) return VT_BOOLEAN;
    return VT_NONE;
}

static const char *vr_name(unsigned vr) {
    switch (vr_type(vr)) {
    case VT_REAL: return REAL_NAME[vr];
    case VT_INTEGER: return INTEGER_NAME[IV(vr)];
    case VT_BOOLEAN: return BOOLEAN_NAME[BV(vr)];
    default: return "?";
    }
}

/* Jacobian rows (derivatives, then continuous outputs) and columns (states, then inputs). */
static int row_of(unsigned vr) {
    for (int i = 0; i < NX; i++) if ((int)vr == DERIVATIVE_VR[i]) return i;
    for (int i = 0; i < N_OUTPUTS; i++) if ((int)vr == OUTPUT_VR[i]) return NX + i;
    return -1;
}

static int col_of(unsigned vr) {
    for (int i = 0; i < NX; i++) if ((int)vr == STATE_VR[i]) return i;
    for (int i = 0; i < N_INPUTS; i++) if ((int)vr == INPUT_VR[i]) return NX + i;
    return -1;
}

enum { JAC_ROWS = NX + N_OUTPUTS, JAC_COLS = NX + N_INPUTS };

/* The full Jacobian (column-major, JAC_ROWS x JAC_COLS) at the visible state. */
static void jacobian(Model *m, double *J) {
    double x[NX];
    get_x(m, x);
    m->arg[0] = x; m->arg[1] = inputs(m); m->arg[2] = params(m); m->arg[3] = &m->x_foot;
    m->res[0] = J;
    pvpdw_jacobian(m->arg, m->res, m->iw, m->w, 0);
}

/* ------------------------------------------------------------------ model exchange */
/* Both layers' model-exchange calls; `fn` names the FMI call in messages. */

/* The event update at an event the importer located: a fall ends the run (*terminate); a
 * heel strike (the indicator changed sign) is applied (*changed: the states jumped). */
static void me_event_update(Model *m, int *terminate, int *changed) {
    double x[NX], z[N_INDICATORS];
    char reason[512];
    *terminate = *changed = 0;
    get_x(m, x);
    indicators(m, x, z);
    if (!(z[IND_fall] > 0)) {
        fall_reason(m, m->time, x, reason, sizeof reason);
        logmsg(m, GLUE_WARNING, LOG_WARNING, "%s", reason);
        m->terminate_requested = 1;
        m->last_successful_time = m->time;
        *terminate = 1;
        return;
    }
    /* the importer located a sign change of the heel-strike indicator */
    if (m->time > m->t_step_start && z[IND_heel_strike] >= -1e-6 && is_heel_strike(m, x)) {
        if (heel_strike(m, m->time, x, reason, sizeof reason)) {
            logmsg(m, GLUE_WARNING, LOG_WARNING, "%s", reason);
            m->terminate_requested = 1;
            m->last_successful_time = m->time;
            *terminate = 1;
            return;
        }
        set_x(m, x);
        *changed = 1;
    }
}

#define ME_READABLE (ST_INIT | ST_EVENT | ST_CONT | ST_TERMINATED)

static GLUE_STATUS me_set_time(Model *m, const char *fn, double t) {
    if (!check_state(m, fn, ST_EVENT | ST_CONT)) return GLUE_ERROR;
    if (!isfinite(t)) return FAIL(m, "%s: time %g is not finite", fn, t);
    m->time = t;
    m->outputs_dirty = 1;
    return GLUE_OK;
}

static GLUE_STATUS me_set_states(Model *m, const char *fn, const double x[], size_t nx) {
    if (!check_state(m, fn, ST_EVENT | ST_CONT)) return GLUE_ERROR;
    if (nx != NX || !x) return FAIL(m, "%s: expected %d states, got %zu", fn, NX, nx);
    for (size_t i = 0; i < nx; i++)
        if (!isfinite(x[i])) return FAIL(m, "%s: %s = %g is not finite", fn, REAL_NAME[STATE_VR[i]], x[i]);
    set_x(m, x);
    return GLUE_OK;
}

/* what: 0 the states, 1 their derivatives, 2 their nominals (1), 3 the event indicators */
static GLUE_STATUS me_get(Model *m, const char *fn, int what, double v[], size_t n) {
    static const char *const NOUN[] = {"states", "derivatives", "states", "indicators"};
    const size_t want = what == 3 ? N_INDICATORS : NX;
    double x[NX];
    if (!check_state(m, fn, what == 2 ? ST_ANY : ME_READABLE)) return GLUE_ERROR;
    if (n != want || !v) return FAIL(m, "%s: expected %d %s, got %zu", fn, (int)want, NOUN[what], n);
    if (what == 0) get_x(m, v);
    if (what == 1) {
        update_outputs(m);
        for (int i = 0; i < NX; i++) v[i] = m->r[DERIVATIVE_VR[i]];
    }
    if (what == 2) for (size_t i = 0; i < n; i++) v[i] = 1.0;
    if (what == 3) {
        get_x(m, x);
        indicators(m, x, v);
    }
    return GLUE_OK;
}
