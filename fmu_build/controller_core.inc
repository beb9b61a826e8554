/*
 * A controller given as one CasADi function, as both FMI layers (fmi2_controller.c,
 * fmi3_controller.c) see it: the instance data and its modes, the evaluation of the
 * controller and its trigger rule. Everything here is independent of the FMI version.
 *
 * The controller's equations are CasADi-generated C (controller_model.c: ctrl_output(u, p)
 * -> y, u the Real inputs, p the parameters, y the Real outputs) and its variables come from
 * the generated header model_vars.h (written from the controller's table, e.g.
 * model/controllers/step_control.toml). The layer knows neither controller:
 *
 *  - without Integer inputs the controller is direct feedthrough: y = output(u, p) at the
 *    current inputs, whenever outputs are read (the PVPDW law);
 *  - with Integer inputs they are triggers: at the start of a communication step, if an
 *    Integer input differs from its value at the last update (or there was none yet),
 *    y = output(u, p) is evaluated and held until the next trigger (the step-to-step
 *    controller, triggered by the biped's step_count).
 *
 * Included by a layer, not compiled on its own. The layer defines before it:
 *   LAYER_TYPE, LAYER_CALLBACKS   its interface-type enum and the callbacks it keeps
 *   GLUE_STATUS, GLUE_OK, GLUE_ERROR   its status type and values
 *   DOSTEP_NAME                   the name of its doStep (for messages)
 * and after it layer_can_log and layer_log (the logger call).
 */
#define NU (N_INPUTS > 0 ? N_INPUTS : 1)
#define NY (N_OUTPUTS > 0 ? N_OUTPUTS : 1)
#define NP (N_PARAMS > 0 ? N_PARAMS : 1)
/* Value references are unique across types (model_vars.h): Reals 0 .. N_REAL - 1, then a
 * block of Integers from VR_INTEGER_BASE and one of Booleans from VR_BOOLEAN_BASE. */
#define IV(vr) ((vr) - VR_INTEGER_BASE)   /* index into m->iv */
#define BV(vr) ((vr) - VR_BOOLEAN_BASE)   /* index into m->bv */

#define NI (N_INTEGER > 0 ? N_INTEGER : 1)
#define NB (N_BOOLEAN > 0 ? N_BOOLEAN : 1)
#define NT (N_INTEGER_INPUTS > 0 ? N_INTEGER_INPUTS : 1)

typedef enum {
    ST_INSTANTIATED = 1 << 0,
    ST_INIT = 1 << 1,
    ST_STEP_DONE = 1 << 2,
    ST_TERMINATED = 1 << 3,
} Mode;
#define ST_ANY (ST_INSTANTIATED | ST_INIT | ST_STEP_DONE | ST_TERMINATED)

typedef struct {
    /* ---- the FMU state (copied by get/set FMU state) */
    int mode;
    LAYER_TYPE type;
    int logging_on;
    double time;
    double r[N_REAL];
    int iv[NI];
    int bv[NB];
    int trigger_last[NT]; /* Integer inputs at the last update */
    int sampled;                  /* an update has happened */
    int outputs_dirty;            /* feedthrough: outputs must be evaluated again */
    /* ---- not part of the FMU state */
    char instance_name[128];
    char start_file[1024];        /* the FMI 2 layer's resources/start_values.txt (fmi2_shared.inc) */
    LAYER_CALLBACKS cb;
    const double *arg[SZ_ARG];
    double *res[SZ_RES];
    casadi_int iw[SZ_IW];
    double w[SZ_W];
} Ctrl;

#define STATE_BYTES (offsetof(Ctrl, instance_name))
#define SERIAL_MAGIC 0x50564354u /* "PVCT" */

static const char *CAT_NAMES[] = {"logEvents", "logStatusError", "logAll"};
enum { LOG_EVENTS, LOG_ERROR, LOG_ALL };

/* The layer's logger call (defined by the including layer, after this file). */
static int layer_can_log(const Ctrl *m);
static void layer_log(Ctrl *m, GLUE_STATUS status, const char *category, const char *text);

static void logmsg(Ctrl *m, GLUE_STATUS status, int cat, const char *fmt, ...) {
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

static const char *mode_name(int mode) {
    return mode == ST_INSTANTIATED ? "instantiated" : mode == ST_INIT ? "initialization mode" :
           mode == ST_STEP_DONE ? "step complete" : "terminated";
}

static int check_mode(Ctrl *m, const char *fn, int allowed) {
    if (!m) return 0;
    if (m->mode & allowed) return 1;
    logmsg(m, GLUE_ERROR, LOG_ERROR, "%s: not allowed in the current state (%s)", fn, mode_name(m->mode));
    return 0;
}

/* ------------------------------------------------------------------ the controller */
static void evaluate(Ctrl *m) {
    double u[NU], p[NP], y[NY];
    for (int i = 0; i < N_INPUTS; i++) u[i] = m->r[INPUT_VR[i]];
    for (int i = 0; i < N_PARAMS; i++) p[i] = PARAM_VR[i] >= 0 ? m->r[PARAM_VR[i]] : 0.0;
    m->arg[0] = u; m->arg[1] = p;
    m->res[0] = y;
    ctrl_output(m->arg, m->res, m->iw, m->w, 0);
    for (int i = 0; i < N_OUTPUTS; i++) m->r[OUTPUT_VR[i]] = y[i];
    m->outputs_dirty = 0;
}

static int triggered(const Ctrl *m) {
    if (N_INTEGER_INPUTS == 0) return 0;
    if (!m->sampled) return 1;
    for (int i = 0; i < N_INTEGER_INPUTS; i++)
        if (m->iv[IV(INTEGER_INPUT_VR[i])] != m->trigger_last[i]) return 1;
    return 0;
}

/* A triggered update at the current inputs; 0, or -1 (with a message) on non-finite inputs. */
static int update(Ctrl *m) {
    for (int i = 0; i < N_INPUTS; i++)
        if (!isfinite(m->r[INPUT_VR[i]])) {
            logmsg(m, GLUE_ERROR, LOG_ERROR, DOSTEP_NAME ": input %s = %g is not finite at t = %.12g s",
                   REAL_NAME[INPUT_VR[i]], m->r[INPUT_VR[i]], m->time);
            return -1;
        }
    evaluate(m);
    for (int i = 0; i < N_INTEGER_INPUTS; i++) m->trigger_last[i] = m->iv[IV(INTEGER_INPUT_VR[i])];
    m->sampled = 1;
#ifdef VR_updates
    m->iv[IV(VR_updates)] += 1;
#endif
    logmsg(m, GLUE_OK, LOG_EVENTS, "update at t = %.12g s: %s = %.10g", m->time,
           N_OUTPUTS ? REAL_NAME[OUTPUT_VR[0]] : "", N_OUTPUTS ? m->r[OUTPUT_VR[0]] : 0.0);
    return 0;
}

static void set_defaults(Ctrl *m) {
    for (int i = 0; i < N_REAL; i++) m->r[i] = REAL_START[i];
    for (int i = 0; i < N_OUTPUTS; i++) m->r[OUTPUT_VR[i]] = 0.0; /* held outputs: no command yet */
    for (int i = 0; i < N_INTEGER; i++) m->iv[i] = INTEGER_START[i];
    for (int i = 0; i < NB; i++) m->bv[i] = 0;
    for (int i = 0; i < NT; i++) m->trigger_last[i] = 0;
    m->time = 0;
    m->sampled = 0;
    m->outputs_dirty = 1;
}

