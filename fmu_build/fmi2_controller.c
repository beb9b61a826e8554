/*
 * A small FMI 2.0 co-simulation layer for a controller given as one CasADi function.
 *
 * The controller's equations are CasADi-generated C (controller_model.c: ctrl_output(u, p)
 * -> y, u the Real inputs, p the parameters, y the Real outputs) and its variables come from
 * the generated header model_vars.h (written from the controller's table, e.g.
 * model/controllers/step_control.toml). The layer knows neither controller:
 *
 *  - without Integer inputs the controller is direct feedthrough: y = output(u, p) at the
 *    current inputs, whenever outputs are read (the PVPDW law);
 *  - with Integer inputs they are triggers: at the start of a communication step
 *    (fmi2DoStep), if an Integer input differs from its value at the last update (or there
 *    was none yet), y = output(u, p) is evaluated and held until the next trigger (the
 *    step-to-step controller, triggered by the biped's step_count).
 *
 * Inputs may be non-finite before initialization ends (an importer propagating start values
 * of a plant that has none yet); afterwards they are refused, as parameters out of range are.
 * Co-simulation only: model-exchange calls are refused with fmi2Error and a message.
 */
#include <float.h>
#include <math.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "controller_model.h"
#include "fmi2Functions.h"
#include "model_vars.h"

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
    fmi2Type type;
    int logging_on;
    double time;
    double r[N_REAL];
    fmi2Integer iv[NI];
    fmi2Boolean bv[NB];
    fmi2Integer trigger_last[NT]; /* Integer inputs at the last update */
    int sampled;                  /* an update has happened */
    int outputs_dirty;            /* feedthrough: outputs must be evaluated again */
    /* ---- not part of the FMU state */
    char instance_name[128];
    char start_file[1024];        /* resources/start_values.txt (fmi2_shared.inc) */
    fmi2CallbackFunctions cb;
    const double *arg[SZ_ARG];
    double *res[SZ_RES];
    casadi_int iw[SZ_IW];
    double w[SZ_W];
} Ctrl;

#define STATE_BYTES (offsetof(Ctrl, instance_name))
#define SERIAL_MAGIC 0x50564354u /* "PVCT" */

static const char *CAT_NAMES[] = {"logEvents", "logStatusError", "logAll"};
enum { LOG_EVENTS, LOG_ERROR, LOG_ALL };

static void logmsg(Ctrl *m, fmi2Status status, int cat, const char *fmt, ...) {
    char buf[1024];
    va_list ap;
    if (!m || !m->cb.logger) return;
    if (!m->logging_on && status == fmi2OK) return;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    m->cb.logger(m->cb.componentEnvironment, m->instance_name, status, CAT_NAMES[cat], "%s", buf);
}

#define FAIL(m, ...) (logmsg((m), fmi2Error, LOG_ERROR, __VA_ARGS__), fmi2Error)

static const char *mode_name(int mode) {
    return mode == ST_INSTANTIATED ? "instantiated" : mode == ST_INIT ? "initialization mode" :
           mode == ST_STEP_DONE ? "step complete" : "terminated";
}

static int check_mode(Ctrl *m, const char *fn, int allowed) {
    if (!m) return 0;
    if (m->mode & allowed) return 1;
    logmsg(m, fmi2Error, LOG_ERROR, "%s: not allowed in the current state (%s)", fn, mode_name(m->mode));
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
            logmsg(m, fmi2Error, LOG_ERROR, "fmi2DoStep: input %s = %g is not finite at t = %.12g s",
                   REAL_NAME[INPUT_VR[i]], m->r[INPUT_VR[i]], m->time);
            return -1;
        }
    evaluate(m);
    for (int i = 0; i < N_INTEGER_INPUTS; i++) m->trigger_last[i] = m->iv[IV(INTEGER_INPUT_VR[i])];
    m->sampled = 1;
#ifdef VR_updates
    m->iv[IV(VR_updates)] += 1;
#endif
    logmsg(m, fmi2OK, LOG_EVENTS, "update at t = %.12g s: %s = %.10g", m->time,
           N_OUTPUTS ? REAL_NAME[OUTPUT_VR[0]] : "", N_OUTPUTS ? m->r[OUTPUT_VR[0]] : 0.0);
    return 0;
}

static void set_defaults(Ctrl *m) {
    for (int i = 0; i < N_REAL; i++) m->r[i] = REAL_START[i];
    for (int i = 0; i < N_OUTPUTS; i++) m->r[OUTPUT_VR[i]] = 0.0; /* held outputs: no command yet */
    for (int i = 0; i < N_INTEGER; i++) m->iv[i] = INTEGER_START[i];
    for (int i = 0; i < NB; i++) m->bv[i] = fmi2False;
    for (int i = 0; i < NT; i++) m->trigger_last[i] = 0;
    m->time = 0;
    m->sampled = 0;
    m->outputs_dirty = 1;
}

#define INSTANCE Ctrl
#define CHECK_MODE(m, fn, allowed) check_mode((m), (fn), (allowed))
#define DO_STEP_STATUS(m) fmi2OK
#define LAST_SUCCESSFUL_TIME(m) ((m)->time)
#define TERMINATED(m) 0
#define TYPE_OFFERED(t) ((t) == fmi2CoSimulation)
#define TYPES_OFFERED "co-simulation only"
#include "fmi2_shared.inc"

/* ------------------------------------------------------------------ FMI: common */
fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolDefined, fmi2Real tol, fmi2Real t0,
                               fmi2Boolean stopDefined, fmi2Real tStop) {
    Ctrl *m = (Ctrl *)c;
    (void)tolDefined; (void)tol; /* nothing to integrate */
    if (!check_mode(m, "fmi2SetupExperiment", ST_INSTANTIATED)) return fmi2Error;
    if (!isfinite(t0)) return FAIL(m, "fmi2SetupExperiment: startTime = %g is not finite", t0);
    if (stopDefined && !(tStop >= t0)) return FAIL(m, "fmi2SetupExperiment: stopTime %g before startTime %g", tStop, t0);
    m->time = t0;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Ctrl *m = (Ctrl *)c;
    if (!check_mode(m, "fmi2ExitInitializationMode", ST_INIT)) return fmi2Error;
    m->mode = ST_STEP_DONE;
    m->outputs_dirty = 1;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) {
    Ctrl *m = (Ctrl *)c;
    if (!check_mode(m, "fmi2Terminate", ST_STEP_DONE)) return fmi2Error;
    m->mode = ST_TERMINATED;
    return fmi2OK;
}

/* ------------------------------------------------------------------ FMI: getters and setters */
static int vr_ok(Ctrl *m, const char *fn, fmi2ValueReference vr, int base, int n) {
    if (vr >= (fmi2ValueReference)base && vr < (fmi2ValueReference)(base + n)) return 1;
    logmsg(m, fmi2Error, LOG_ERROR, "%s: unknown value reference %u", fn, (unsigned)vr);
    return 0;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real value[]) {
    Ctrl *m = (Ctrl *)c;
    if (!check_mode(m, "fmi2GetReal", ST_ANY)) return fmi2Error;
    if (n > 0 && (!vr || !value)) return FAIL(m, "fmi2GetReal: null array");
    for (size_t i = 0; i < n; i++)
        if (!vr_ok(m, "fmi2GetReal", vr[i], 0, N_REAL)) return fmi2Error;
    if (N_INTEGER_INPUTS == 0 && m->outputs_dirty) evaluate(m);
    for (size_t i = 0; i < n; i++) value[i] = m->r[vr[i]];
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer value[]) {
    Ctrl *m = (Ctrl *)c;
    if (!check_mode(m, "fmi2GetInteger", ST_ANY)) return fmi2Error;
    if (n > 0 && (!vr || !value)) return FAIL(m, "fmi2GetInteger: null array");
    for (size_t i = 0; i < n; i++)
        if (!vr_ok(m, "fmi2GetInteger", vr[i], VR_INTEGER_BASE, N_INTEGER)) return fmi2Error;
    for (size_t i = 0; i < n; i++) value[i] = m->iv[IV(vr[i])];
    return fmi2OK;
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean value[]) {
    Ctrl *m = (Ctrl *)c;
    if (!check_mode(m, "fmi2GetBoolean", ST_ANY)) return fmi2Error;
    if (n > 0 && (!vr || !value)) return FAIL(m, "fmi2GetBoolean: null array");
    for (size_t i = 0; i < n; i++)
        if (!vr_ok(m, "fmi2GetBoolean", vr[i], VR_BOOLEAN_BASE, N_BOOLEAN)) return fmi2Error;
    for (size_t i = 0; i < n; i++) value[i] = m->bv[BV(vr[i])];
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real value[]) {
    Ctrl *m = (Ctrl *)c;
    char buf[300];
    if (!check_mode(m, "fmi2SetReal", ST_INSTANTIATED | ST_INIT | ST_STEP_DONE)) return fmi2Error;
    if (n > 0 && (!vr || !value)) return FAIL(m, "fmi2SetReal: null array");
    for (size_t i = 0; i < n; i++) { /* check everything first: a refused call changes nothing */
        int kind;
        if (!vr_ok(m, "fmi2SetReal", vr[i], 0, N_REAL)) return fmi2Error;
        kind = REAL_KIND[vr[i]];
        if (kind == KIND_PARAMETER || kind == KIND_SETTING) {
            if (!(m->mode & (ST_INSTANTIATED | ST_INIT)))
                return FAIL(m, "fmi2SetReal: %s can only be set before initialization ends", REAL_NAME[vr[i]]);
            if (real_check(vr[i], value[i], buf, sizeof buf)) return FAIL(m, "fmi2SetReal: %s", buf);
        } else if (kind == KIND_INPUT) {
            if (m->mode == ST_STEP_DONE && real_check(vr[i], value[i], buf, sizeof buf))
                return FAIL(m, "fmi2SetReal: %s", buf);
        } else {
            return FAIL(m, "fmi2SetReal: %s is an output and cannot be set", REAL_NAME[vr[i]]);
        }
    }
    for (size_t i = 0; i < n; i++) m->r[vr[i]] = value[i];
    if (n) m->outputs_dirty = 1;
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer value[]) {
    Ctrl *m = (Ctrl *)c;
    if (!check_mode(m, "fmi2SetInteger", ST_INSTANTIATED | ST_INIT | ST_STEP_DONE)) return fmi2Error;
    if (n > 0 && (!vr || !value)) return FAIL(m, "fmi2SetInteger: null array");
    for (size_t i = 0; i < n; i++) {
        if (!vr_ok(m, "fmi2SetInteger", vr[i], VR_INTEGER_BASE, N_INTEGER)) return fmi2Error;
        if (INTEGER_KIND[IV(vr[i])] != KIND_INPUT)
            return FAIL(m, "fmi2SetInteger: %s is an output and cannot be set", INTEGER_NAME[IV(vr[i])]);
    }
    for (size_t i = 0; i < n; i++) m->iv[IV(vr[i])] = value[i];
    return fmi2OK;
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean value[]) {
    Ctrl *m = (Ctrl *)c;
    (void)value;
    if (!check_mode(m, "fmi2SetBoolean", ST_ANY)) return fmi2Error;
    if (n > 0 && !vr) return FAIL(m, "fmi2SetBoolean: null array");
    for (size_t i = 0; i < n; i++)
        if (!vr_ok(m, "fmi2SetBoolean", vr[i], VR_BOOLEAN_BASE, N_BOOLEAN)) return fmi2Error;
    if (n > 0) return FAIL(m, "fmi2SetBoolean: the model has no Boolean variables to set");
    return fmi2OK;
}

/* ------------------------------------------------------------------ FMI: FMU state */


/* ------------------------------------------------------------------ FMI: co-simulation */
fmi2Status fmi2DoStep(fmi2Component c, fmi2Real tc, fmi2Real h, fmi2Boolean noSetPrior) {
    Ctrl *m = (Ctrl *)c;
    (void)noSetPrior;
    if (!check_mode(m, "fmi2DoStep", ST_STEP_DONE)) return fmi2Error;
    if (!isfinite(tc) || !isfinite(h) || !(h > 0))
        return FAIL(m, "fmi2DoStep: communication step from %g with size %g is not a finite forward step", tc, h);
    if (fabs(tc - m->time) > 1e-9 * fmax(1.0, fabs(m->time)))
        return FAIL(m, "fmi2DoStep: currentCommunicationPoint %.17g differs from the FMU's time %.17g", tc, m->time);
    if (triggered(m) && update(m)) return fmi2Error;
    m->time += h;
    return fmi2OK;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vU[], size_t nU,
                                        const fmi2ValueReference vK[], size_t nK, const fmi2Real dvK[],
                                        fmi2Real dvU[]) {
    Ctrl *m = (Ctrl *)c;
    (void)vU; (void)nU; (void)vK; (void)nK; (void)dvK; (void)dvU;
    if (!check_mode(m, "fmi2GetDirectionalDerivative", ST_ANY)) return fmi2Error;
    return FAIL(m, "fmi2GetDirectionalDerivative: not provided (providesDirectionalDerivative is false)");
}

/* ------------------------------------------------------------------ FMI: model exchange (not offered) */
#define CS_ONLY(fn) FAIL(m, fn ": %s offers co-simulation only", MODEL_IDENTIFIER_STR)

fmi2Status fmi2EnterEventMode(fmi2Component c) {
    Ctrl *m = (Ctrl *)c;
    if (!m) return fmi2Error;
    return CS_ONLY("fmi2EnterEventMode");
}

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *info) {
    Ctrl *m = (Ctrl *)c;
    (void)info;
    if (!m) return fmi2Error;
    return CS_ONLY("fmi2NewDiscreteStates");
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) {
    Ctrl *m = (Ctrl *)c;
    if (!m) return fmi2Error;
    return CS_ONLY("fmi2EnterContinuousTimeMode");
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSetPrior, fmi2Boolean *enterEvent,
                                       fmi2Boolean *terminate) {
    Ctrl *m = (Ctrl *)c;
    (void)noSetPrior; (void)enterEvent; (void)terminate;
    if (!m) return fmi2Error;
    return CS_ONLY("fmi2CompletedIntegratorStep");
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real t) {
    Ctrl *m = (Ctrl *)c;
    (void)t;
    if (!m) return fmi2Error;
    return CS_ONLY("fmi2SetTime");
}

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx) {
    Ctrl *m = (Ctrl *)c;
    (void)x; (void)nx;
    if (!m) return fmi2Error;
    return CS_ONLY("fmi2SetContinuousStates");
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real dx[], size_t nx) {
    Ctrl *m = (Ctrl *)c;
    (void)dx; (void)nx;
    if (!m) return fmi2Error;
    return CS_ONLY("fmi2GetDerivatives");
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real z[], size_t ni) {
    Ctrl *m = (Ctrl *)c;
    (void)z; (void)ni;
    if (!m) return fmi2Error;
    return CS_ONLY("fmi2GetEventIndicators");
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
    Ctrl *m = (Ctrl *)c;
    (void)x; (void)nx;
    if (!m) return fmi2Error;
    return CS_ONLY("fmi2GetContinuousStates");
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
    Ctrl *m = (Ctrl *)c;
    (void)x; (void)nx;
    if (!m) return fmi2Error;
    return CS_ONLY("fmi2GetNominalsOfContinuousStates");
}
