/*
 * FMI 3.0 co-simulation layer for a controller given as one CasADi function, over the same
 * controller glue as the FMI 2.0 layer (controller_core.inc) and the same generated C: the
 * same inputs give the same outputs, bit for bit.
 *
 * Co-simulation only, without event mode (hasEventMode = false): a triggered controller
 * updates at the start of the fmi3DoStep after its Integer input changed, as in FMI 2.0.
 * Float64, Int32 and Boolean variables (the table's Real, Integer, Boolean), an independent
 * `time` (value reference N_VR), FMU state with serialization. Every fmi3* function is
 * exported; those that do not apply (model exchange, event mode, clocks, derivatives,
 * scheduled execution, types the controller does not have) return fmi3Error with a message.
 */
#include <float.h>
#include <math.h>
#include <stdarg.h>
#include <stdbool.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "controller_model.h"
#include "fmi3Functions.h"
#include "model_vars.h"

typedef struct {
    fmi3InstanceEnvironment env;
    fmi3LogMessageCallback log;
} Fmi3Callbacks;
#define KIND_CS 2   /* the one interface type an instance can have */

/* What controller_core.inc needs from this layer: FMI 3.0's types and status values. */
#define LAYER_TYPE int
#define LAYER_CALLBACKS Fmi3Callbacks
#define GLUE_STATUS fmi3Status
#define GLUE_OK fmi3OK
#define GLUE_ERROR fmi3Error
#define DOSTEP_NAME "fmi3DoStep"
#include "controller_core.inc"

static int layer_can_log(const Ctrl *m) { return m->cb.log != NULL; }

static void layer_log(Ctrl *m, fmi3Status status, const char *category, const char *text) {
    m->cb.log(m->cb.env, status, category, text);
}

#define VR_TIME ((unsigned)N_VR)   /* the independent variable, after the table's references */

#undef SERIAL_MAGIC
#define SERIAL_MAGIC 0x50564333u /* "PVC3": an FMI 2.0 state of the same GUID is refused */
#define INSTANCE Ctrl
#define CHECK_MODE(m, fn, allowed) check_mode((m), (fn), (allowed))
#define TYPE_OFFERED(t) ((t) == KIND_CS)
#define TYPES_OFFERED "co-simulation only"
#define TERMINATE_FROM ST_STEP_DONE
#include "fmi3_shared.inc"

/* ------------------------------------------------------------------ instance */
fmi3Instance fmi3InstantiateModelExchange(fmi3String name, fmi3String token, fmi3String resources,
                                          fmi3Boolean visible, fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment env, fmi3LogMessageCallback log) {
    (void)name; (void)token; (void)resources; (void)visible; (void)loggingOn;
    log_refusal(env, log, "fmi3InstantiateModelExchange: " MODEL_IDENTIFIER_STR " offers co-simulation only");
    return NULL;
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String name, fmi3String token, fmi3String resources,
                                         fmi3Boolean visible, fmi3Boolean loggingOn,
                                         fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference required[], size_t nRequired,
                                         fmi3InstanceEnvironment env, fmi3LogMessageCallback log,
                                         fmi3IntermediateUpdateCallback update) {
    (void)resources; (void)visible; (void)required; (void)update;
    (void)earlyReturnAllowed;   /* a step never ends early: allowed or not, nothing changes */
    if (eventModeUsed) {
        log_refusal(env, log, "fmi3InstantiateCoSimulation: eventModeUsed = true, but " MODEL_IDENTIFIER_STR
                    " has no event mode (hasEventMode is false)");
        return NULL;
    }
    if (nRequired > 0) {
        log_refusal(env, log, "fmi3InstantiateCoSimulation: the FMU has no intermediate variables "
                    "(providesIntermediateUpdate is false)");
        return NULL;
    }
    return new_instance(name, token, loggingOn, env, log, KIND_CS, "fmi3InstantiateCoSimulation");
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance c, fmi3Boolean tolDefined, fmi3Float64 tol,
                                       fmi3Float64 t0, fmi3Boolean stopDefined, fmi3Float64 tStop) {
    Ctrl *m = (Ctrl *)c;
    (void)tolDefined; (void)tol; /* nothing to integrate */
    if (!check_mode(m, "fmi3EnterInitializationMode", ST_INSTANTIATED)) return fmi3Error;
    if (!isfinite(t0)) return FAIL(m, "fmi3EnterInitializationMode: startTime = %g is not finite", t0);
    if (stopDefined && !(tStop >= t0))
        return FAIL(m, "fmi3EnterInitializationMode: stopTime %g before startTime %g", tStop, t0);
    m->time = t0;
    m->mode = ST_INIT;
    return fmi3OK;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance c) {
    Ctrl *m = (Ctrl *)c;
    if (!check_mode(m, "fmi3ExitInitializationMode", ST_INIT)) return fmi3Error;
    m->mode = ST_STEP_DONE;
    m->outputs_dirty = 1;
    return fmi3OK;
}


/* ------------------------------------------------------------------ getters and setters */
enum { T_FLOAT64, T_INT32, T_BOOLEAN, T_NONE };
static const char *const TYPE_NAME[] = {"Float64", "Int32", "Boolean"};

static int type_of(fmi3ValueReference vr) {
    if (vr < (fmi3ValueReference)N_REAL) return T_FLOAT64;
    if (vr >= VR_INTEGER_BASE && vr < (fmi3ValueReference)(VR_INTEGER_BASE + N_INTEGER)) return T_INT32;
    if (vr >= VR_BOOLEAN_BASE && vr < (fmi3ValueReference)(VR_BOOLEAN_BASE + N_BOOLEAN)) return T_BOOLEAN;
    return T_NONE;
}

/* Is every vr of type `want`? If not, log why (unknown, or a variable of another type). */
static int vrs_ok(Ctrl *m, const char *fn, const fmi3ValueReference vr[], size_t n, int want) {
    for (size_t i = 0; i < n; i++) {
        int t = type_of(vr[i]);
        if (t == want || (want == T_FLOAT64 && vr[i] == VR_TIME)) continue;
        if (t == T_NONE)
            logmsg(m, fmi3Error, LOG_ERROR, "%s: unknown value reference %u", fn, (unsigned)vr[i]);
        else
            logmsg(m, fmi3Error, LOG_ERROR, "%s: value reference %u is a%s %s variable (use fmi3%s%s)", fn,
                   (unsigned)vr[i], t == T_INT32 ? "n" : "", TYPE_NAME[t],
                   strncmp(fn, "fmi3Get", 7) == 0 ? "Get" : "Set", TYPE_NAME[t]);
        return 0;
    }
    return 1;
}

fmi3Status fmi3GetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t n, fmi3Float64 value[], size_t nv) {
    Ctrl *m = (Ctrl *)c;
    if (!check_mode(m, "fmi3GetFloat64", ST_ANY)) return fmi3Error;
    if (!counts_ok(m, "fmi3GetFloat64", n, nv, vr, value) || !vrs_ok(m, "fmi3GetFloat64", vr, n, T_FLOAT64))
        return fmi3Error;
    if (N_INTEGER_INPUTS == 0 && m->outputs_dirty) evaluate(m);
    for (size_t i = 0; i < n; i++) value[i] = vr[i] == VR_TIME ? m->time : m->r[vr[i]];
    return fmi3OK;
}

fmi3Status fmi3GetInt32(fmi3Instance c, const fmi3ValueReference vr[], size_t n, fmi3Int32 value[], size_t nv) {
    Ctrl *m = (Ctrl *)c;
    if (!check_mode(m, "fmi3GetInt32", ST_ANY)) return fmi3Error;
    if (!counts_ok(m, "fmi3GetInt32", n, nv, vr, value) || !vrs_ok(m, "fmi3GetInt32", vr, n, T_INT32))
        return fmi3Error;
    for (size_t i = 0; i < n; i++) value[i] = m->iv[IV(vr[i])];
    return fmi3OK;
}

fmi3Status fmi3GetBoolean(fmi3Instance c, const fmi3ValueReference vr[], size_t n, fmi3Boolean value[], size_t nv) {
    Ctrl *m = (Ctrl *)c;
    if (!check_mode(m, "fmi3GetBoolean", ST_ANY)) return fmi3Error;
    if (!counts_ok(m, "fmi3GetBoolean", n, nv, vr, value) || !vrs_ok(m, "fmi3GetBoolean", vr, n, T_BOOLEAN))
        return fmi3Error;
    for (size_t i = 0; i < n; i++) value[i] = m->bv[BV(vr[i])] ? fmi3True : fmi3False;
    return fmi3OK;
}

fmi3Status fmi3SetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const fmi3Float64 value[], size_t nv) {
    Ctrl *m = (Ctrl *)c;
    char buf[300];
    if (!check_mode(m, "fmi3SetFloat64", ST_INSTANTIATED | ST_INIT | ST_STEP_DONE)) return fmi3Error;
    if (!counts_ok(m, "fmi3SetFloat64", n, nv, vr, value)) return fmi3Error;
    for (size_t i = 0; i < n; i++) {   /* check everything first: a refused call changes nothing */
        int kind;
        if (vr[i] == VR_TIME) return FAIL(m, "fmi3SetFloat64: time is the independent variable and cannot be set");
        if (!vrs_ok(m, "fmi3SetFloat64", &vr[i], 1, T_FLOAT64)) return fmi3Error;
        kind = REAL_KIND[vr[i]];
        if (kind == KIND_PARAMETER || kind == KIND_SETTING) {
            if (!(m->mode & (ST_INSTANTIATED | ST_INIT)))
                return FAIL(m, "fmi3SetFloat64: %s can only be set before initialization ends", REAL_NAME[vr[i]]);
            if (real_check(vr[i], value[i], buf, sizeof buf)) return FAIL(m, "fmi3SetFloat64: %s", buf);
        } else if (kind == KIND_INPUT) {
            if (m->mode == ST_STEP_DONE && real_check(vr[i], value[i], buf, sizeof buf))
                return FAIL(m, "fmi3SetFloat64: %s", buf);
        } else {
            return FAIL(m, "fmi3SetFloat64: %s is an output and cannot be set", REAL_NAME[vr[i]]);
        }
    }
    for (size_t i = 0; i < n; i++) m->r[vr[i]] = value[i];
    if (n) m->outputs_dirty = 1;
    return fmi3OK;
}

fmi3Status fmi3SetInt32(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const fmi3Int32 value[], size_t nv) {
    Ctrl *m = (Ctrl *)c;
    if (!check_mode(m, "fmi3SetInt32", ST_INSTANTIATED | ST_INIT | ST_STEP_DONE)) return fmi3Error;
    if (!counts_ok(m, "fmi3SetInt32", n, nv, vr, value) || !vrs_ok(m, "fmi3SetInt32", vr, n, T_INT32))
        return fmi3Error;
    for (size_t i = 0; i < n; i++)
        if (INTEGER_KIND[IV(vr[i])] != KIND_INPUT)
            return FAIL(m, "fmi3SetInt32: %s is an output and cannot be set", INTEGER_NAME[IV(vr[i])]);
    for (size_t i = 0; i < n; i++) m->iv[IV(vr[i])] = value[i];
    return fmi3OK;
}

fmi3Status fmi3SetBoolean(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const fmi3Boolean value[], size_t nv) {
    Ctrl *m = (Ctrl *)c;
    if (!check_mode(m, "fmi3SetBoolean", ST_ANY)) return fmi3Error;
    if (!counts_ok(m, "fmi3SetBoolean", n, nv, vr, value) || !vrs_ok(m, "fmi3SetBoolean", vr, n, T_BOOLEAN))
        return fmi3Error;
    if (n > 0) return FAIL(m, "fmi3SetBoolean: the model has no Boolean variables to set");
    return fmi3OK;
}

/* ------------------------------------------------------------------ co-simulation */
fmi3Status fmi3DoStep(fmi3Instance c, fmi3Float64 tc, fmi3Float64 h, fmi3Boolean noSetPrior,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminate, fmi3Boolean *earlyReturn,
                      fmi3Float64 *lastSuccessfulTime) {
    Ctrl *m = (Ctrl *)c;
    (void)noSetPrior;
    if (!check_mode(m, "fmi3DoStep", ST_STEP_DONE)) return fmi3Error;
    if (!dostep_args_ok(m, tc, h, eventHandlingNeeded, terminate, earlyReturn, lastSuccessfulTime)) return fmi3Error;
    if (triggered(m) && update(m)) return fmi3Error;
    m->time += h;
    *lastSuccessfulTime = m->time;
    return fmi3OK;
}

/* ------------------------------------------------------------------ calls that do not apply */
#define CS_ONLY(fn) not_provided((Ctrl *)c, fn, MODEL_IDENTIFIER_STR " offers co-simulation only")
#define NO_EVENT_MODE(fn) not_provided((Ctrl *)c, fn, MODEL_IDENTIFIER_STR " has no event mode (hasEventMode is false)")

fmi3Status fmi3EnterEventMode(fmi3Instance c) { return NO_EVENT_MODE("fmi3EnterEventMode"); }

fmi3Status fmi3EnterStepMode(fmi3Instance c) { return NO_EVENT_MODE("fmi3EnterStepMode"); }

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance c, fmi3Boolean *needUpdate, fmi3Boolean *terminate,
                                    fmi3Boolean *nominalsChanged, fmi3Boolean *valuesChanged,
                                    fmi3Boolean *nextDefined, fmi3Float64 *nextTime) {
    (void)needUpdate; (void)terminate; (void)nominalsChanged; (void)valuesChanged; (void)nextDefined; (void)nextTime;
    return NO_EVENT_MODE("fmi3UpdateDiscreteStates");
}

fmi3Status fmi3GetDirectionalDerivative(fmi3Instance c, const fmi3ValueReference vU[], size_t nU,
                                        const fmi3ValueReference vK[], size_t nK, const fmi3Float64 seed[],
                                        size_t nSeed, fmi3Float64 sens[], size_t nSens) {
    (void)vU; (void)nU; (void)vK; (void)nK; (void)seed; (void)nSeed; (void)sens; (void)nSens;
    return not_provided((Ctrl *)c, "fmi3GetDirectionalDerivative",
                        "not provided (providesDirectionalDerivatives is false)");
}

fmi3Status fmi3GetAdjointDerivative(fmi3Instance c, const fmi3ValueReference vU[], size_t nU,
                                    const fmi3ValueReference vK[], size_t nK, const fmi3Float64 seed[],
                                    size_t nSeed, fmi3Float64 sens[], size_t nSens) {
    (void)vU; (void)nU; (void)vK; (void)nK; (void)seed; (void)nSeed; (void)sens; (void)nSens;
    return not_provided((Ctrl *)c, "fmi3GetAdjointDerivative", "not provided (providesAdjointDerivatives is false)");
}

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance c) { return CS_ONLY("fmi3EnterContinuousTimeMode"); }

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance c, fmi3Boolean noSetPrior, fmi3Boolean *enterEvent,
                                       fmi3Boolean *terminate) {
    (void)noSetPrior; (void)enterEvent; (void)terminate;
    return CS_ONLY("fmi3CompletedIntegratorStep");
}

fmi3Status fmi3SetTime(fmi3Instance c, fmi3Float64 t) {
    (void)t;
    return CS_ONLY("fmi3SetTime");
}

fmi3Status fmi3SetContinuousStates(fmi3Instance c, const fmi3Float64 x[], size_t nx) {
    (void)x; (void)nx;
    return CS_ONLY("fmi3SetContinuousStates");
}

#define ME_GET(fn)                                   \
    fmi3Status fn(fmi3Instance c, fmi3Float64 v[], size_t n) { \
        (void)v; (void)n;                            \
        return CS_ONLY(#fn);                         \
    }
ME_GET(fmi3GetContinuousStateDerivatives)
ME_GET(fmi3GetEventIndicators)
ME_GET(fmi3GetContinuousStates)
ME_GET(fmi3GetNominalsOfContinuousStates)

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance c, size_t *n) {
    (void)n;
    return CS_ONLY("fmi3GetNumberOfEventIndicators");
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance c, size_t *n) {
    (void)n;
    return CS_ONLY("fmi3GetNumberOfContinuousStates");
}
