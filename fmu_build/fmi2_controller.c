/*
 * A small FMI 2.0 co-simulation layer for a controller given as one CasADi function.
 *
 * The controller itself (instance, evaluation, trigger rule: direct feedthrough without
 * Integer inputs, a held update at each change of an Integer input with them) is
 * controller_core.inc, shared with the FMI 3.0 layer fmi3_controller.c; the FMU state is
 * fmu_state.inc (through fmi2_shared.inc).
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

/* What controller_core.inc needs from this layer: FMI 2.0's types and status values. */
#define LAYER_TYPE fmi2Type
#define LAYER_CALLBACKS fmi2CallbackFunctions
#define GLUE_STATUS fmi2Status
#define GLUE_OK fmi2OK
#define GLUE_ERROR fmi2Error
#define DOSTEP_NAME "fmi2DoStep"
#include "controller_core.inc"

static int layer_can_log(const Ctrl *m) { return m->cb.logger != NULL; }

static void layer_log(Ctrl *m, fmi2Status status, const char *category, const char *text) {
    m->cb.logger(m->cb.componentEnvironment, m->instance_name, status, category, "%s", text);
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
