/*
 * FMI 2.0 layer of the PVPDW biped: model exchange and co-simulation in one binary.
 *
 * The model itself is not here. Its equations come from CasADi-generated C (pvpdw_model.c:
 * ode, jacobian, outputs, indicators, strike, impact, margins, conditions, descriptors) and
 * its variables from the generated header model_vars.h (written from model/variables.toml;
 * the indicator indices IND_*, the margins' and conditions' messages from model/hybrid.py).
 * The FMI-independent glue (instance data, heel strike, fall reasons, consistency checks,
 * co-simulation on the solver in cosim_solver.c) is biped_model.inc, shared with the FMI 3.0
 * layer fmi3_biped.c. This file holds only the FMI 2.0 functions: the state machine's calls,
 * setters and getters with checks, model exchange, co-simulation and (fmi2_shared.inc) the
 * FMU state.
 */
#include <float.h>
#include <math.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "cosim_solver.h"
#include "fmi2Functions.h"
#include "model_vars.h"
#include "pvpdw_model.h"


/* What biped_model.inc needs from this layer: FMI 2.0's types and status values. */
#define LAYER_TYPE fmi2Type
#define LAYER_CALLBACKS fmi2CallbackFunctions
#define GLUE_STATUS fmi2Status
#define GLUE_OK fmi2OK
#define GLUE_WARNING fmi2Warning
#define GLUE_DISCARD fmi2Discard
#define GLUE_ERROR fmi2Error
#define SETREAL_NAME "fmi2SetReal"
#include "biped_model.inc"

static int layer_can_log(const Model *m) { return m->cb.logger != NULL; }

static void layer_log(Model *m, fmi2Status status, const char *category, const char *text) {
    m->cb.logger(m->cb.componentEnvironment, m->instance_name, status, category, "%s", text);
}

#define INSTANCE Model
#define CHECK_MODE(m, fn, allowed) check_state((m), (fn), (allowed))
#define DO_STEP_STATUS(m) ((m)->mode == ST_STEP_FAILED ? fmi2Discard : fmi2OK)
#define LAST_SUCCESSFUL_TIME(m) ((m)->last_successful_time)
#define TERMINATED(m) ((m)->terminate_requested)
#define TYPE_OFFERED(t) ((t) == fmi2ModelExchange || (t) == fmi2CoSimulation)
#define TYPES_OFFERED "model exchange and co-simulation"
#include "fmi2_shared.inc"

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolDefined, fmi2Real tol, fmi2Real t0,
                               fmi2Boolean stopDefined, fmi2Real tStop) {
    Model *m = (Model *)c;
    if (!check_state(m, "fmi2SetupExperiment", ST_INSTANTIATED)) return fmi2Error;
    return setup_experiment(m, "fmi2SetupExperiment", tolDefined, tol, t0, stopDefined, tStop);
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Model *m = (Model *)c;
    if (!check_state(m, "fmi2ExitInitializationMode", ST_INIT)) return fmi2Error;
    if (leave_initialization(m, "fmi2ExitInitializationMode", "fmi2SetupExperiment") != fmi2OK) return fmi2Error;
    m->mode = m->type == fmi2ModelExchange ? ST_EVENT : ST_STEP_DONE;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) {
    Model *m = (Model *)c;
    if (!check_state(m, "fmi2Terminate", ST_RUNNING)) return fmi2Error;
    m->mode = ST_TERMINATED;
    return fmi2OK;
}

/* ------------------------------------------------------------------ FMI: getters and setters */
static const char *const VT_NAME[] = {"Real", "Integer", "Boolean"};

/* Is vr a variable of type `want`? If not, log why (unknown, or a variable of another type). */
static int vr_ok(Model *m, const char *fn, fmi2ValueReference vr, VarType want) {
    VarType t = vr_type(vr);
    if (t == want) return 1;
    if (t == VT_NONE)
        logmsg(m, fmi2Error, LOG_ERROR, "%s: unknown value reference %u", fn, (unsigned)vr);
    else
        logmsg(m, fmi2Error, LOG_ERROR, "%s: value reference %u is %s, a%s %s variable, not a%s %s (use fmi2%s%s)",
               fn, (unsigned)vr, vr_name(vr), t == VT_INTEGER ? "n" : "", VT_NAME[t],
               want == VT_INTEGER ? "n" : "", VT_NAME[want], strncmp(fn, "fmi2Get", 7) == 0 ? "Get" : "Set", VT_NAME[t]);
    return 0;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real value[]) {
    Model *m = (Model *)c;
    if (!check_state(m, "fmi2GetReal", ST_ANY)) return fmi2Error;
    if (n > 0 && (!vr || !value)) return FAIL(m, "fmi2GetReal: null array");
    /* Any variable can be read as a Real: value references are unique across types, so the
     * read is unambiguous, and Integer and Boolean values convert to double exactly. CasADi's
     * FMU import (3.8) reads all outputs, Integers included, in one fmi2GetReal call. Every
     * other cross-type access is refused (vr_ok). */
    for (size_t i = 0; i < n; i++)
        if (vr_type(vr[i]) == VT_NONE) {
            logmsg(m, fmi2Error, LOG_ERROR, "fmi2GetReal: unknown value reference %u", (unsigned)vr[i]);
            return fmi2Error;
        }
    update_outputs(m);
    for (size_t i = 0; i < n; i++) {
        switch (vr_type(vr[i])) {
        case VT_INTEGER: value[i] = (fmi2Real)m->iv[IV(vr[i])]; break;
        case VT_BOOLEAN: value[i] = m->bv[BV(vr[i])] ? 1.0 : 0.0; break;
        default: value[i] = m->r[vr[i]]; break;
        }
    }
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer value[]) {
    Model *m = (Model *)c;
    if (!check_state(m, "fmi2GetInteger", ST_ANY)) return fmi2Error;
    if (n > 0 && (!vr || !value)) return FAIL(m, "fmi2GetInteger: null array");
    for (size_t i = 0; i < n; i++) {
        if (!vr_ok(m, "fmi2GetInteger", vr[i], VT_INTEGER)) return fmi2Error;
        value[i] = m->iv[IV(vr[i])];
    }
    return fmi2OK;
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean value[]) {
    Model *m = (Model *)c;
    if (!check_state(m, "fmi2GetBoolean", ST_ANY)) return fmi2Error;
    if (n > 0 && (!vr || !value)) return FAIL(m, "fmi2GetBoolean: null array");
    for (size_t i = 0; i < n; i++) {
        if (!vr_ok(m, "fmi2GetBoolean", vr[i], VT_BOOLEAN)) return fmi2Error;
        value[i] = m->bv[BV(vr[i])];
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real value[]) {
    Model *m = (Model *)c;
    char buf[300];
    int input_changed = 0;
    if (!check_state(m, "fmi2SetReal", ST_INSTANTIATED | ST_INIT | ST_EVENT | ST_CONT | ST_STEP_DONE)) return fmi2Error;
    if (n > 0 && (!vr || !value)) return FAIL(m, "fmi2SetReal: null array");
    /* check everything first: a refused call changes nothing */
    for (size_t i = 0; i < n; i++) {
        int kind;
        if (!vr_ok(m, "fmi2SetReal", vr[i], VT_REAL)) return fmi2Error;
        kind = REAL_KIND[vr[i]];
        if (kind == KIND_STATE && m->type == fmi2ModelExchange && (m->mode & (ST_EVENT | ST_CONT))) {
            /* accepted as fmi2SetContinuousStates would be: CasADi's FMU import (DaeBuilder)
             * evaluates the right-hand side by setting the states with fmi2SetReal */
        } else if (is_start_value_kind(kind)) {
            if (!(m->mode & (ST_INSTANTIATED | ST_INIT)))
                return FAIL(m, "fmi2SetReal: %s can only be set before initialization ends", REAL_NAME[vr[i]]);
        } else if (kind != KIND_INPUT) {
            return FAIL(m, "fmi2SetReal: %s is %s and cannot be set", REAL_NAME[vr[i]],
                        kind == KIND_DERIVATIVE ? "a derivative" : "an output");
        }
        if (real_check(vr[i], value[i], buf, sizeof buf)) return FAIL(m, "fmi2SetReal: %s", buf);
    }
    for (size_t i = 0; i < n; i++) {
        if (REAL_KIND[vr[i]] == KIND_INPUT && m->r[vr[i]] != value[i]) input_changed = 1;
        store_real(m, vr[i], value[i]); /* tol wins over the importer's; NAME_start sets NAME */
    }
    if (input_changed) m->ig.valid = 0; /* the solver restarts from the current state */
    m->outputs_dirty = 1;
    m->vectors_dirty = 1;
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer value[]) {
    Model *m = (Model *)c;
    (void)value;
    if (!check_state(m, "fmi2SetInteger", ST_ANY)) return fmi2Error;
    for (size_t i = 0; i < n; i++) {
        if (!vr) return FAIL(m, "fmi2SetInteger: null array");
        if (!vr_ok(m, "fmi2SetInteger", vr[i], VT_INTEGER)) return fmi2Error;
        return FAIL(m, "fmi2SetInteger: %s is an output and cannot be set", INTEGER_NAME[IV(vr[i])]);
    }
    return fmi2OK;
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean value[]) {
    Model *m = (Model *)c;
    if (!check_state(m, "fmi2SetBoolean", ST_ANY)) return fmi2Error;
    if (n > 0 && (!vr || !value)) return FAIL(m, "fmi2SetBoolean: null array");
    for (size_t i = 0; i < n; i++) {
        if (!vr_ok(m, "fmi2SetBoolean", vr[i], VT_BOOLEAN)) return fmi2Error;
        if (!(m->mode & (ST_INSTANTIATED | ST_INIT)))
            return FAIL(m, "fmi2SetBoolean: %s can only be set before initialization ends", BOOLEAN_NAME[BV(vr[i])]);
    }
    for (size_t i = 0; i < n; i++) m->bv[BV(vr[i])] = value[i] ? fmi2True : fmi2False;
    m->outputs_dirty = 1;
    m->vectors_dirty = 1;
    return fmi2OK;
}

/* ------------------------------------------------------------------ FMI: FMU state */
/* The header guards against bytes of another model or build; the checksum against bytes that
 * were changed on the way (a corrupted file must be refused, never restored). */
/* A state an instance can resume from: one known mode, a known interface type. Reads the two
 * fields byte-wise, so the state may sit at any alignment (inside a serialized buffer). */


/* ------------------------------------------------------------------ FMI: directional derivatives */
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vU[], size_t nU,
                                        const fmi2ValueReference vK[], size_t nK, const fmi2Real dvK[],
                                        fmi2Real dvU[]) {
    enum { NROW = JAC_ROWS };
    Model *m = (Model *)c;
    double J[JAC_ROWS * JAC_COLS];
    if (!check_state(m, "fmi2GetDirectionalDerivative", ST_INIT | ST_RUNNING)) return fmi2Error;
    if ((nU && (!vU || !dvU)) || (nK && (!vK || !dvK))) return FAIL(m, "fmi2GetDirectionalDerivative: null array");
    for (size_t k = 0; k < nK; k++) {
        if (col_of(vK[k]) < 0)
            return FAIL(m, "fmi2GetDirectionalDerivative: value reference %u is not a state or an input", (unsigned)vK[k]);
        if (!isfinite(dvK[k])) return FAIL(m, "fmi2GetDirectionalDerivative: seed %g is not finite", dvK[k]);
    }
    for (size_t i = 0; i < nU; i++)
        if (row_of(vU[i]) < 0)
            return FAIL(m, "fmi2GetDirectionalDerivative: value reference %u is not a derivative or a continuous output", (unsigned)vU[i]);
    jacobian(m, J);
    for (size_t i = 0; i < nU; i++) {
        int r = row_of(vU[i]);
        dvU[i] = 0;
        for (size_t k = 0; k < nK; k++) dvU[i] += J[r + NROW * col_of(vK[k])] * dvK[k]; /* column-major */
    }
    return fmi2OK;
}

/* ------------------------------------------------------------------ FMI: model exchange */
fmi2Status fmi2EnterEventMode(fmi2Component c) {
    Model *m = (Model *)c;
    if (!check_state(m, "fmi2EnterEventMode", ST_EVENT | ST_CONT)) return fmi2Error;
    m->mode = ST_EVENT;
    return fmi2OK;
}

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *info) {
    Model *m = (Model *)c;
    int terminate, changed;
    if (!check_state(m, "fmi2NewDiscreteStates", ST_EVENT)) return fmi2Error;
    if (!info) return FAIL(m, "fmi2NewDiscreteStates: null eventInfo");
    memset(info, 0, sizeof *info);
    me_event_update(m, &terminate, &changed);
    info->terminateSimulation = terminate ? fmi2True : fmi2False;
    info->valuesOfContinuousStatesChanged = changed ? fmi2True : fmi2False;
    return fmi2OK;
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) {
    Model *m = (Model *)c;
    if (!check_state(m, "fmi2EnterContinuousTimeMode", ST_EVENT)) return fmi2Error;
    m->mode = ST_CONT;
    return fmi2OK;
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSetPrior, fmi2Boolean *enterEvent,
                                       fmi2Boolean *terminate) {
    Model *m = (Model *)c;
    (void)noSetPrior;
    if (!check_state(m, "fmi2CompletedIntegratorStep", ST_CONT)) return fmi2Error;
    if (!enterEvent || !terminate) return FAIL(m, "fmi2CompletedIntegratorStep: null pointer");
    *enterEvent = fmi2False;
    *terminate = m->terminate_requested ? fmi2True : fmi2False;
    m->last_successful_time = m->time;
    return fmi2OK;
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real t) {
    return me_set_time((Model *)c, "fmi2SetTime", t);
}

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx) {
    return me_set_states((Model *)c, "fmi2SetContinuousStates", x, nx);
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real dx[], size_t nx) {
    return me_get((Model *)c, "fmi2GetDerivatives", 1, dx, nx);
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real z[], size_t ni) {
    return me_get((Model *)c, "fmi2GetEventIndicators", 3, z, ni);
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
    return me_get((Model *)c, "fmi2GetContinuousStates", 0, x, nx);
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
    return me_get((Model *)c, "fmi2GetNominalsOfContinuousStates", 2, x, nx);
}

/* ------------------------------------------------------------------ FMI: co-simulation */
fmi2Status fmi2DoStep(fmi2Component c, fmi2Real tc, fmi2Real h, fmi2Boolean noSetPrior) {
    Model *m = (Model *)c;
    (void)noSetPrior;
    if (!check_state(m, "fmi2DoStep", ST_STEP_DONE)) return fmi2Error;
    if (m->type != fmi2CoSimulation) return FAIL(m, "fmi2DoStep: instance is not a co-simulation instance");
    /* FMI 2.0, fmi2DoStep: communicationStepSize "must be > 0.0"; an illegal argument is fmi2Error */
    if (!isfinite(h) || !(h > 0))
        return FAIL(m, "fmi2DoStep: communicationStepSize = %g must be a finite number > 0 (FMI 2.0)", h);
    if (!isfinite(tc))
        return FAIL(m, "fmi2DoStep: currentCommunicationPoint = %g is not finite", tc);
    if (fabs(tc - m->time) > 1e-9 * fmax(1.0, fabs(m->time)))
        return FAIL(m, "fmi2DoStep: currentCommunicationPoint %.17g differs from the FMU's time %.17g", tc, m->time);
    {
        fmi2Status status = cs_advance(m, m->time + h, NULL);
        update_counters(m);
        return status;
    }
}

