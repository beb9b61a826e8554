/*
 * FMI 3.0 layer of the PVPDW biped: model exchange and co-simulation in one binary, over the
 * same model glue as the FMI 2.0 layer (biped_model.inc) and the same generated model C.
 *
 * Co-simulation: hasEventMode and mightReturnEarlyFromDoStep. An importer that allows early
 * return gets fmi3DoStep back at each heel strike (earlyReturn, lastSuccessfulTime = the
 * strike time). With event mode used as well, the step stops before the impact and asks for
 * event handling; the impact is applied in fmi3UpdateDiscreteStates. Without event mode the
 * impact is applied inside the step. A fall ends the run: terminateSimulation (status fmi3OK).
 * Model exchange: as in FMI 2.0, with the two event indicators as Float64 variables.
 * Every fmi3* function is exported; those that do not apply (clocks, configuration mode,
 * scheduled execution, types the model does not have) return fmi3Error with a message.
 */
#include <float.h>
#include <math.h>
#include <stdarg.h>
#include <stdbool.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "cosim_solver.h"
#include "fmi3Functions.h"
#include "model_vars.h"
#include "pvpdw_model.h"

typedef enum { KIND_ME = 1, KIND_CS = 2 } Fmi3Kind;
typedef struct {
    fmi3InstanceEnvironment env;
    fmi3LogMessageCallback log;
    int event_mode_used, early_return_allowed;
} Fmi3Callbacks;

#define LAYER_TYPE Fmi3Kind
#define LAYER_CALLBACKS Fmi3Callbacks
#define GLUE_STATUS fmi3Status
#define GLUE_OK fmi3OK
#define GLUE_WARNING fmi3Warning
#define GLUE_DISCARD fmi3Discard
#define GLUE_ERROR fmi3Error
#define SETREAL_NAME "fmi3SetFloat64"
#include "biped_model.inc"

static int layer_can_log(const Model *m) { return m->cb.log != NULL; }

static void layer_log(Model *m, fmi3Status status, const char *category, const char *text) {
    m->cb.log(m->cb.env, status, category, text);
}

/* Value references beyond the table's: the independent variable and the event indicators. */
#define VR_TIME ((unsigned)N_VR)
#define VR_INDICATOR(k) ((unsigned)N_VR + 1u + (unsigned)(k))
#define SERIAL_MAGIC3 0x50565033u /* "PVP3" */

#define CHECK(m, fn, allowed) check_state((m), (fn), (allowed))

/* ------------------------------------------------------------------ instance */
const char *fmi3GetVersion(void) { return fmi3Version; }

static fmi3Instance instantiate(fmi3String name, fmi3String token, fmi3Boolean loggingOn,
                                fmi3InstanceEnvironment env, fmi3LogMessageCallback log,
                                Fmi3Kind kind, int event_mode_used, int early_return_allowed,
                                const char *fn) {
    Model *m;
    if (!token || strcmp(token, MODEL_GUID) != 0) {
        if (log) {
            char buf[256];
            snprintf(buf, sizeof buf, "%s: instantiationToken %s does not match this binary's %s", fn,
                     token ? token : "(null)", MODEL_GUID);
            log(env, fmi3Error, "logStatusError", buf);
        }
        return NULL;
    }
    m = (Model *)calloc(1, sizeof(Model));
    if (!m) {
        if (log) log(env, fmi3Error, "logStatusError", "out of memory");
        return NULL;
    }
    m->cb.env = env;
    m->cb.log = log;
    m->cb.event_mode_used = event_mode_used;
    m->cb.early_return_allowed = early_return_allowed;
    snprintf(m->instance_name, sizeof m->instance_name, "%s", name ? name : MODEL_IDENTIFIER_STR);
    m->type = kind;
    m->logging_on = loggingOn ? 1 : 0;
    set_defaults(m);
    m->mode = ST_INSTANTIATED;
    return m;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String name, fmi3String token, fmi3String resources,
                                          fmi3Boolean visible, fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment env, fmi3LogMessageCallback log) {
    (void)resources; (void)visible;
    return instantiate(name, token, loggingOn, env, log, KIND_ME, 0, 0, "fmi3InstantiateModelExchange");
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String name, fmi3String token, fmi3String resources,
                                         fmi3Boolean visible, fmi3Boolean loggingOn,
                                         fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference required[], size_t nRequired,
                                         fmi3InstanceEnvironment env, fmi3LogMessageCallback log,
                                         fmi3IntermediateUpdateCallback update) {
    (void)resources; (void)visible; (void)required; (void)update;
    if (nRequired > 0) {
        if (log) log(env, fmi3Error, "logStatusError", "fmi3InstantiateCoSimulation: the FMU has no "
                     "intermediate variables (providesIntermediateUpdate is false)");
        return NULL;
    }
    return instantiate(name, token, loggingOn, env, log, KIND_CS, eventModeUsed ? 1 : 0,
                       earlyReturnAllowed ? 1 : 0, "fmi3InstantiateCoSimulation");
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String name, fmi3String token, fmi3String resources,
                                               fmi3Boolean visible, fmi3Boolean loggingOn,
                                               fmi3InstanceEnvironment env, fmi3LogMessageCallback log,
                                               fmi3ClockUpdateCallback clockUpdate,
                                               fmi3LockPreemptionCallback lock,
                                               fmi3UnlockPreemptionCallback unlock) {
    (void)name; (void)token; (void)resources; (void)visible; (void)loggingOn;
    (void)clockUpdate; (void)lock; (void)unlock;
    if (log) log(env, fmi3Error, "logStatusError", "fmi3InstantiateScheduledExecution: " MODEL_IDENTIFIER_STR
                 " offers model exchange and co-simulation, not scheduled execution");
    return NULL;
}

void fmi3FreeInstance(fmi3Instance c) { free(c); }

fmi3Status fmi3SetDebugLogging(fmi3Instance c, fmi3Boolean loggingOn, size_t n, const fmi3String cats[]) {
    Model *m = (Model *)c;
    if (!m) return fmi3Error;
    for (size_t i = 0; i < n; i++) {
        int ok = 0;
        for (size_t k = 0; k < sizeof CAT_NAMES / sizeof *CAT_NAMES; k++)
            if (cats && cats[i] && strcmp(cats[i], CAT_NAMES[k]) == 0) ok = 1;
        if (!ok) return FAIL(m, "fmi3SetDebugLogging: unknown log category %s", cats && cats[i] ? cats[i] : "(null)");
    }
    m->logging_on = loggingOn ? 1 : 0;
    return fmi3OK;
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance c, fmi3Boolean tolDefined, fmi3Float64 tol,
                                       fmi3Float64 t0, fmi3Boolean stopDefined, fmi3Float64 tStop) {
    Model *m = (Model *)c;
    fmi3Status status;
    if (!CHECK(m, "fmi3EnterInitializationMode", ST_INSTANTIATED)) return fmi3Error;
    status = setup_experiment(m, "fmi3EnterInitializationMode", tolDefined, tol, t0, stopDefined, tStop);
    if (status <= fmi3Warning) m->mode = ST_INIT;
    return status;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance c) {
    Model *m = (Model *)c;
    if (!CHECK(m, "fmi3ExitInitializationMode", ST_INIT)) return fmi3Error;
    if (leave_initialization(m, "fmi3ExitInitializationMode", "fmi3EnterInitializationMode") != fmi3OK)
        return fmi3Error;
    m->mode = (m->type == KIND_ME || m->cb.event_mode_used) ? ST_EVENT : ST_STEP_DONE;
    return fmi3OK;
}

fmi3Status fmi3EnterEventMode(fmi3Instance c) {
    Model *m = (Model *)c;
    if (m && m->type == KIND_CS) {
        if (!CHECK(m, "fmi3EnterEventMode", ST_STEP_DONE | ST_EVENT)) return fmi3Error;
        if (!m->cb.event_mode_used)
            return FAIL(m, "fmi3EnterEventMode: the instance was made with eventModeUsed = false");
    } else if (!CHECK(m, "fmi3EnterEventMode", ST_EVENT | ST_CONT)) {
        return fmi3Error;
    }
    m->mode = ST_EVENT;
    return fmi3OK;
}

fmi3Status fmi3Terminate(fmi3Instance c) {
    Model *m = (Model *)c;
    if (!CHECK(m, "fmi3Terminate", ST_RUNNING)) return fmi3Error;
    m->mode = ST_TERMINATED;
    return fmi3OK;
}

fmi3Status fmi3Reset(fmi3Instance c) {
    Model *m = (Model *)c;
    if (!m) return fmi3Error;
    set_defaults(m);
    m->mode = ST_INSTANTIATED;
    return fmi3OK;
}

/* ------------------------------------------------------------------ getters and setters */
static const char *const VT_NAME3[] = {"Float64", "Int32", "Boolean"};

static int vr_ok3(Model *m, const char *fn, fmi3ValueReference vr, VarType want) {
    VarType t = vr_type(vr);
    if (t == want) return 1;
    if (t == VT_NONE)
        logmsg(m, fmi3Error, LOG_ERROR, "%s: unknown value reference %u", fn, (unsigned)vr);
    else
        logmsg(m, fmi3Error, LOG_ERROR, "%s: value reference %u is %s, a%s %s variable (use fmi3%s%s)", fn,
               (unsigned)vr, vr_name(vr), t == VT_INTEGER ? "n" : "", VT_NAME3[t],
               strncmp(fn, "fmi3Get", 7) == 0 ? "Get" : "Set", VT_NAME3[t]);
    return 0;
}

static int counts_ok(Model *m, const char *fn, size_t nvr, size_t nv, const void *vr, const void *v) {
    if (nvr != nv) {
        logmsg(m, fmi3Error, LOG_ERROR, "%s: %zu value references but %zu values (all variables are scalars)", fn, nvr, nv);
        return 0;
    }
    if (nvr > 0 && (!vr || !v)) {
        logmsg(m, fmi3Error, LOG_ERROR, "%s: null array", fn);
        return 0;
    }
    return 1;
}

fmi3Status fmi3GetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t n, fmi3Float64 value[], size_t nv) {
    Model *m = (Model *)c;
    double x[NX], z[N_INDICATORS];
    if (!CHECK(m, "fmi3GetFloat64", ST_ANY)) return fmi3Error;
    if (!counts_ok(m, "fmi3GetFloat64", n, nv, vr, value)) return fmi3Error;
    for (size_t i = 0; i < n; i++)
        if (vr[i] != VR_TIME && !(vr[i] >= VR_INDICATOR(0) && vr[i] < VR_INDICATOR(N_INDICATORS)) &&
            !vr_ok3(m, "fmi3GetFloat64", vr[i], VT_REAL))
            return fmi3Error;
    update_outputs(m);
    get_x(m, x);
    indicators(m, x, z);
    for (size_t i = 0; i < n; i++) {
        if (vr[i] == VR_TIME) value[i] = m->time;
        else if (vr[i] >= VR_INDICATOR(0)) value[i] = z[vr[i] - VR_INDICATOR(0)];
        else value[i] = m->r[vr[i]];
    }
    return fmi3OK;
}

fmi3Status fmi3GetInt32(fmi3Instance c, const fmi3ValueReference vr[], size_t n, fmi3Int32 value[], size_t nv) {
    Model *m = (Model *)c;
    if (!CHECK(m, "fmi3GetInt32", ST_ANY)) return fmi3Error;
    if (!counts_ok(m, "fmi3GetInt32", n, nv, vr, value)) return fmi3Error;
    for (size_t i = 0; i < n; i++) {
        if (!vr_ok3(m, "fmi3GetInt32", vr[i], VT_INTEGER)) return fmi3Error;
        value[i] = m->iv[IV(vr[i])];
    }
    return fmi3OK;
}

fmi3Status fmi3GetBoolean(fmi3Instance c, const fmi3ValueReference vr[], size_t n, fmi3Boolean value[], size_t nv) {
    Model *m = (Model *)c;
    if (!CHECK(m, "fmi3GetBoolean", ST_ANY)) return fmi3Error;
    if (!counts_ok(m, "fmi3GetBoolean", n, nv, vr, value)) return fmi3Error;
    for (size_t i = 0; i < n; i++) {
        if (!vr_ok3(m, "fmi3GetBoolean", vr[i], VT_BOOLEAN)) return fmi3Error;
        value[i] = m->bv[BV(vr[i])] ? fmi3True : fmi3False;
    }
    return fmi3OK;
}

/* The range check of a Real value (as fmi2_shared.inc's, with the same message). */
static const char *real_check3(int vr, double v, char *buf, size_t n) {
    const double lo = REAL_MIN[vr], hi = REAL_MAX[vr];
    if (!isfinite(v)) {
        snprintf(buf, n, "%s = %g is not a finite number", REAL_NAME[vr], v);
        return buf;
    }
    if ((!isnan(lo) && (REAL_MIN_EXCL[vr] ? v <= lo : v < lo)) ||
        (!isnan(hi) && (REAL_MAX_EXCL[vr] ? v >= hi : v > hi))) {
        snprintf(buf, n, "%s = %g is outside its valid range %c%g, %g%c", REAL_NAME[vr], v,
                 REAL_MIN_EXCL[vr] ? '(' : '[', lo, hi, REAL_MAX_EXCL[vr] ? ')' : ']');
        return buf;
    }
    return NULL;
}

fmi3Status fmi3SetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const fmi3Float64 value[], size_t nv) {
    Model *m = (Model *)c;
    char buf[300];
    int input_changed = 0;
    if (!CHECK(m, "fmi3SetFloat64", ST_INSTANTIATED | ST_INIT | ST_EVENT | ST_CONT | ST_STEP_DONE)) return fmi3Error;
    if (!counts_ok(m, "fmi3SetFloat64", n, nv, vr, value)) return fmi3Error;
    for (size_t i = 0; i < n; i++) {   /* check everything first: a refused call changes nothing */
        int kind;
        if (!vr_ok3(m, "fmi3SetFloat64", vr[i], VT_REAL)) return fmi3Error;
        kind = REAL_KIND[vr[i]];
        if (kind == KIND_STATE && m->type == KIND_ME && (m->mode & (ST_EVENT | ST_CONT))) {
            /* as fmi3SetContinuousStates */
        } else if (is_start_value_kind(kind)) {
            if (!(m->mode & (ST_INSTANTIATED | ST_INIT)))
                return FAIL(m, "fmi3SetFloat64: %s can only be set before initialization ends", REAL_NAME[vr[i]]);
        } else if (kind != KIND_INPUT) {
            return FAIL(m, "fmi3SetFloat64: %s is %s and cannot be set", REAL_NAME[vr[i]],
                        kind == KIND_DERIVATIVE ? "a derivative" : "an output");
        }
        if (real_check3(vr[i], value[i], buf, sizeof buf)) return FAIL(m, "fmi3SetFloat64: %s", buf);
    }
    for (size_t i = 0; i < n; i++) {
        if (REAL_KIND[vr[i]] == KIND_INPUT && m->r[vr[i]] != value[i]) input_changed = 1;
        store_real(m, vr[i], value[i]);
    }
    if (input_changed) m->ig.valid = 0;
    m->outputs_dirty = 1;
    m->vectors_dirty = 1;
    return fmi3OK;
}

fmi3Status fmi3SetInt32(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const fmi3Int32 value[], size_t nv) {
    Model *m = (Model *)c;
    if (!CHECK(m, "fmi3SetInt32", ST_ANY)) return fmi3Error;
    if (!counts_ok(m, "fmi3SetInt32", n, nv, vr, value)) return fmi3Error;
    for (size_t i = 0; i < n; i++) {
        if (!vr_ok3(m, "fmi3SetInt32", vr[i], VT_INTEGER)) return fmi3Error;
        return FAIL(m, "fmi3SetInt32: %s is an output and cannot be set", INTEGER_NAME[IV(vr[i])]);
    }
    return fmi3OK;
}

fmi3Status fmi3SetBoolean(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const fmi3Boolean value[], size_t nv) {
    Model *m = (Model *)c;
    if (!CHECK(m, "fmi3SetBoolean", ST_ANY)) return fmi3Error;
    if (!counts_ok(m, "fmi3SetBoolean", n, nv, vr, value)) return fmi3Error;
    for (size_t i = 0; i < n; i++) {
        if (!vr_ok3(m, "fmi3SetBoolean", vr[i], VT_BOOLEAN)) return fmi3Error;
        if (!(m->mode & (ST_INSTANTIATED | ST_INIT)))
            return FAIL(m, "fmi3SetBoolean: %s can only be set before initialization ends", BOOLEAN_NAME[BV(vr[i])]);
    }
    for (size_t i = 0; i < n; i++) m->bv[BV(vr[i])] = value[i] ? 1 : 0;
    m->outputs_dirty = 1;
    m->vectors_dirty = 1;
    return fmi3OK;
}

/* The types the model has none of: every access with a value reference is an error. */
#define NO_SUCH_TYPE(fn, what, sig)                                                         \
    fmi3Status fn sig {                                                                     \
        Model *m = (Model *)c;                                                              \
        if (!CHECK(m, #fn, ST_ANY)) return fmi3Error;                                       \
        if (n == 0) return fmi3OK;                                                          \
        return FAIL(m, #fn ": the model has no " what " variables (value reference %u)",    \
                    vr ? (unsigned)vr[0] : 0u);                                             \
    }
#define GETSIG(T) (fmi3Instance c, const fmi3ValueReference vr[], size_t n, T value[], size_t nv)
#define SETSIG(T) (fmi3Instance c, const fmi3ValueReference vr[], size_t n, const T value[], size_t nv)
NO_SUCH_TYPE(fmi3GetFloat32, "Float32", GETSIG(fmi3Float32))
NO_SUCH_TYPE(fmi3GetInt8, "Int8", GETSIG(fmi3Int8))
NO_SUCH_TYPE(fmi3GetUInt8, "UInt8", GETSIG(fmi3UInt8))
NO_SUCH_TYPE(fmi3GetInt16, "Int16", GETSIG(fmi3Int16))
NO_SUCH_TYPE(fmi3GetUInt16, "UInt16", GETSIG(fmi3UInt16))
NO_SUCH_TYPE(fmi3GetUInt32, "UInt32", GETSIG(fmi3UInt32))
NO_SUCH_TYPE(fmi3GetInt64, "Int64", GETSIG(fmi3Int64))
NO_SUCH_TYPE(fmi3GetUInt64, "UInt64", GETSIG(fmi3UInt64))
NO_SUCH_TYPE(fmi3GetString, "String", GETSIG(fmi3String))
NO_SUCH_TYPE(fmi3SetFloat32, "Float32", SETSIG(fmi3Float32))
NO_SUCH_TYPE(fmi3SetInt8, "Int8", SETSIG(fmi3Int8))
NO_SUCH_TYPE(fmi3SetUInt8, "UInt8", SETSIG(fmi3UInt8))
NO_SUCH_TYPE(fmi3SetInt16, "Int16", SETSIG(fmi3Int16))
NO_SUCH_TYPE(fmi3SetUInt16, "UInt16", SETSIG(fmi3UInt16))
NO_SUCH_TYPE(fmi3SetUInt32, "UInt32", SETSIG(fmi3UInt32))
NO_SUCH_TYPE(fmi3SetInt64, "Int64", SETSIG(fmi3Int64))
NO_SUCH_TYPE(fmi3SetUInt64, "UInt64", SETSIG(fmi3UInt64))
NO_SUCH_TYPE(fmi3SetString, "String", SETSIG(fmi3String))
NO_SUCH_TYPE(fmi3GetBinary, "Binary",
             (fmi3Instance c, const fmi3ValueReference vr[], size_t n, size_t sizes[], fmi3Binary value[], size_t nv))
NO_SUCH_TYPE(fmi3SetBinary, "Binary",
             (fmi3Instance c, const fmi3ValueReference vr[], size_t n, const size_t sizes[], const fmi3Binary value[], size_t nv))
NO_SUCH_TYPE(fmi3GetClock, "Clock", (fmi3Instance c, const fmi3ValueReference vr[], size_t n, fmi3Clock value[]))
NO_SUCH_TYPE(fmi3SetClock, "Clock", (fmi3Instance c, const fmi3ValueReference vr[], size_t n, const fmi3Clock value[]))
NO_SUCH_TYPE(fmi3GetIntervalDecimal, "Clock",
             (fmi3Instance c, const fmi3ValueReference vr[], size_t n, fmi3Float64 i[], fmi3IntervalQualifier q[]))
NO_SUCH_TYPE(fmi3GetIntervalFraction, "Clock",
             (fmi3Instance c, const fmi3ValueReference vr[], size_t n, fmi3UInt64 k[], fmi3UInt64 r[], fmi3IntervalQualifier q[]))
NO_SUCH_TYPE(fmi3GetShiftDecimal, "Clock", (fmi3Instance c, const fmi3ValueReference vr[], size_t n, fmi3Float64 s[]))
NO_SUCH_TYPE(fmi3GetShiftFraction, "Clock",
             (fmi3Instance c, const fmi3ValueReference vr[], size_t n, fmi3UInt64 k[], fmi3UInt64 r[]))
NO_SUCH_TYPE(fmi3SetIntervalDecimal, "Clock", (fmi3Instance c, const fmi3ValueReference vr[], size_t n, const fmi3Float64 i[]))
NO_SUCH_TYPE(fmi3SetIntervalFraction, "Clock",
             (fmi3Instance c, const fmi3ValueReference vr[], size_t n, const fmi3UInt64 k[], const fmi3UInt64 r[]))
NO_SUCH_TYPE(fmi3SetShiftDecimal, "Clock", (fmi3Instance c, const fmi3ValueReference vr[], size_t n, const fmi3Float64 s[]))
NO_SUCH_TYPE(fmi3SetShiftFraction, "Clock",
             (fmi3Instance c, const fmi3ValueReference vr[], size_t n, const fmi3UInt64 k[], const fmi3UInt64 r[]))

/* A call that does not apply to this FMU: fmi3Error with a message saying why. */
static fmi3Status not_provided(Model *m, const char *fn, const char *why) {
    if (!CHECK(m, fn, ST_ANY)) return fmi3Error;
    return FAIL(m, "%s: %s", fn, why);
}

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance c, fmi3ValueReference vr, size_t *n) {
    (void)vr; (void)n;
    return not_provided((Model *)c, "fmi3GetNumberOfVariableDependencies",
                        "not provided; the dependencies are in modelDescription.xml (ModelStructure)");
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance c, fmi3ValueReference dep, size_t ei[], fmi3ValueReference ind[],
                                       size_t eii[], fmi3DependencyKind kinds[], size_t n) {
    (void)dep; (void)ei; (void)ind; (void)eii; (void)kinds; (void)n;
    return not_provided((Model *)c, "fmi3GetVariableDependencies",
                        "not provided; the dependencies are in modelDescription.xml (ModelStructure)");
}

fmi3Status fmi3EnterConfigurationMode(fmi3Instance c) {
    return not_provided((Model *)c, "fmi3EnterConfigurationMode", "the model has no structural parameters");
}

fmi3Status fmi3ExitConfigurationMode(fmi3Instance c) {
    return not_provided((Model *)c, "fmi3ExitConfigurationMode", "the model has no structural parameters");
}

fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance c) {
    return not_provided((Model *)c, "fmi3EvaluateDiscreteStates", "the model has no clocks");
}

fmi3Status fmi3GetOutputDerivatives(fmi3Instance c, const fmi3ValueReference vr[], size_t n,
                                    const fmi3Int32 orders[], fmi3Float64 values[], size_t nv) {
    (void)vr; (void)orders; (void)values; (void)nv;
    if (n == 0) return CHECK((Model *)c, "fmi3GetOutputDerivatives", ST_ANY) ? fmi3OK : fmi3Error;
    return not_provided((Model *)c, "fmi3GetOutputDerivatives",
                        "output derivatives are not provided (maxOutputDerivativeOrder is 0)");
}

fmi3Status fmi3ActivateModelPartition(fmi3Instance c, fmi3ValueReference clock, fmi3Float64 t) {
    (void)clock; (void)t;
    return not_provided((Model *)c, "fmi3ActivateModelPartition",
                        "the FMU offers no scheduled execution (no model partitions)");
}

/* ------------------------------------------------------------------ FMU state */
/* As fmi2_shared.inc: a state is a copy of the first STATE_BYTES bytes of the instance;
 * serialized with a header (magic, size, GUID, checksum) so foreign or changed bytes are refused. */
typedef struct { unsigned magic, bytes; char guid[48]; unsigned long long checksum; } SerialHeader3;

static int state_plausible3(const void *state) {
    int mode;
    Fmi3Kind type;
    memcpy(&mode, (const char *)state + offsetof(Model, mode), sizeof mode);
    memcpy(&type, (const char *)state + offsetof(Model, type), sizeof type);
    return mode > 0 && (mode & (mode - 1)) == 0 && (mode & ST_ANY) == mode && (type == KIND_ME || type == KIND_CS);
}

static unsigned long long fnv1a3(const unsigned char *p, size_t n) {
    unsigned long long h = 1469598103934665603ULL;
    for (size_t i = 0; i < n; i++) h = (h ^ p[i]) * 1099511628211ULL;
    return h;
}

fmi3Status fmi3GetFMUState(fmi3Instance c, fmi3FMUState *state) {
    Model *m = (Model *)c;
    if (!CHECK(m, "fmi3GetFMUState", ST_ANY)) return fmi3Error;
    if (!state) return FAIL(m, "fmi3GetFMUState: null pointer");
    if (!*state) *state = malloc(STATE_BYTES);
    if (!*state) return FAIL(m, "fmi3GetFMUState: out of memory");
    memcpy(*state, m, STATE_BYTES);
    return fmi3OK;
}

fmi3Status fmi3SetFMUState(fmi3Instance c, fmi3FMUState state) {
    Model *m = (Model *)c;
    if (!CHECK(m, "fmi3SetFMUState", ST_ANY)) return fmi3Error;
    if (!state) return FAIL(m, "fmi3SetFMUState: null state");
    if (!state_plausible3(state)) return FAIL(m, "fmi3SetFMUState: not a state of this FMU");
    if (((const Model *)state)->type != m->type) return FAIL(m, "fmi3SetFMUState: state of another interface type");
    memcpy(m, state, STATE_BYTES);
    return fmi3OK;
}

fmi3Status fmi3FreeFMUState(fmi3Instance c, fmi3FMUState *state) {
    if (!c) return fmi3Error;
    if (state && *state) {
        free(*state);
        *state = NULL;
    }
    return fmi3OK;
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance c, fmi3FMUState state, size_t *size) {
    Model *m = (Model *)c;
    (void)state;
    if (!CHECK(m, "fmi3SerializedFMUStateSize", ST_ANY)) return fmi3Error;
    if (!size) return FAIL(m, "fmi3SerializedFMUStateSize: null pointer");
    *size = sizeof(SerialHeader3) + STATE_BYTES;
    return fmi3OK;
}

static void guid_field(char *guid, size_t n) {
    memset(guid, 0, n); /* the whole field, zero padding included */
    snprintf(guid, n, "%s", MODEL_GUID);
}

fmi3Status fmi3SerializeFMUState(fmi3Instance c, fmi3FMUState state, fmi3Byte bytes[], size_t size) {
    Model *m = (Model *)c;
    SerialHeader3 h;
    if (!CHECK(m, "fmi3SerializeFMUState", ST_ANY)) return fmi3Error;
    if (!state || !bytes) return FAIL(m, "fmi3SerializeFMUState: null pointer");
    if (size < sizeof h + STATE_BYTES) return FAIL(m, "fmi3SerializeFMUState: buffer of %zu bytes is too small", size);
    memset(&h, 0, sizeof h);
    h.magic = SERIAL_MAGIC3;
    h.bytes = (unsigned)STATE_BYTES;
    guid_field(h.guid, sizeof h.guid);
    h.checksum = fnv1a3((const unsigned char *)state, STATE_BYTES);
    memcpy(bytes, &h, sizeof h);
    memcpy(bytes + sizeof h, state, STATE_BYTES);
    return fmi3OK;
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance c, const fmi3Byte bytes[], size_t size, fmi3FMUState *state) {
    Model *m = (Model *)c;
    SerialHeader3 h;
    char guid[sizeof h.guid];
    if (!CHECK(m, "fmi3DeserializeFMUState", ST_ANY)) return fmi3Error;
    if (!bytes || !state) return FAIL(m, "fmi3DeserializeFMUState: null pointer");
    if (size != sizeof h + STATE_BYTES) return FAIL(m, "fmi3DeserializeFMUState: %zu bytes is not a state of this FMU", size);
    memcpy(&h, bytes, sizeof h);
    guid_field(guid, sizeof guid);
    if (h.magic != SERIAL_MAGIC3 || h.bytes != STATE_BYTES || memcmp(h.guid, guid, sizeof guid) != 0)
        return FAIL(m, "fmi3DeserializeFMUState: the bytes are not a state of this FMU (GUID %s)", MODEL_GUID);
    if (h.checksum != fnv1a3(bytes + sizeof h, STATE_BYTES) || !state_plausible3(bytes + sizeof h))
        return FAIL(m, "fmi3DeserializeFMUState: the bytes are corrupted (checksum or content does not match)");
    if (!*state) *state = malloc(STATE_BYTES);
    if (!*state) return FAIL(m, "fmi3DeserializeFMUState: out of memory");
    memcpy(*state, bytes + sizeof h, STATE_BYTES);
    return fmi3OK;
}

/* ------------------------------------------------------------------ partial derivatives */
/* Both from the full Jacobian CasADi generates: forward J * seed, adjoint seed^T * J. */
static int derivative_args(Model *m, const char *fn, const fmi3ValueReference vU[], size_t nU,
                           const fmi3ValueReference vK[], size_t nK, const double *seed, size_t nSeed,
                           const double *sens, size_t nSens, size_t want_seed, size_t want_sens) {
    if (!CHECK(m, fn, ST_INIT | ST_RUNNING)) return 0;
    if ((nU && (!vU || !sens)) || (nK && (!vK || !seed))) {
        logmsg(m, fmi3Error, LOG_ERROR, "%s: null array", fn);
        return 0;
    }
    if (nSeed != want_seed || nSens != want_sens) {
        logmsg(m, fmi3Error, LOG_ERROR, "%s: %zu seeds and %zu sensitivities, expected %zu and %zu", fn,
               nSeed, nSens, want_seed, want_sens);
        return 0;
    }
    for (size_t k = 0; k < nK; k++)
        if (col_of(vK[k]) < 0) {
            logmsg(m, fmi3Error, LOG_ERROR, "%s: value reference %u is not a state or an input", fn, (unsigned)vK[k]);
            return 0;
        }
    for (size_t i = 0; i < nU; i++)
        if (row_of(vU[i]) < 0) {
            logmsg(m, fmi3Error, LOG_ERROR, "%s: value reference %u is not a derivative or a continuous output",
                   fn, (unsigned)vU[i]);
            return 0;
        }
    for (size_t k = 0; k < nSeed; k++)
        if (!isfinite(seed[k])) {
            logmsg(m, fmi3Error, LOG_ERROR, "%s: seed %g is not finite", fn, seed[k]);
            return 0;
        }
    return 1;
}

/* Forward (sens = J seed, over the unknowns) or adjoint (sens = seed^T J, over the knowns). */
static fmi3Status derivative(Model *m, const char *fn, int adjoint, const fmi3ValueReference vU[], size_t nU,
                             const fmi3ValueReference vK[], size_t nK, const double *seed, size_t nSeed,
                             double *sens, size_t nSens) {
    double J[JAC_ROWS * JAC_COLS];
    if (!derivative_args(m, fn, vU, nU, vK, nK, seed, nSeed, sens, nSens, adjoint ? nU : nK, adjoint ? nK : nU))
        return fmi3Error;
    jacobian(m, J);
    for (size_t o = 0; o < nSens; o++) sens[o] = 0;
    for (size_t i = 0; i < nU; i++)
        for (size_t k = 0; k < nK; k++) {
            const double Jik = J[row_of(vU[i]) + JAC_ROWS * col_of(vK[k])];   /* column-major */
            if (adjoint) sens[k] += Jik * seed[i];
            else sens[i] += Jik * seed[k];
        }
    return fmi3OK;
}

fmi3Status fmi3GetDirectionalDerivative(fmi3Instance c, const fmi3ValueReference vU[], size_t nU,
                                        const fmi3ValueReference vK[], size_t nK, const fmi3Float64 seed[],
                                        size_t nSeed, fmi3Float64 sens[], size_t nSens) {
    return derivative((Model *)c, "fmi3GetDirectionalDerivative", 0, vU, nU, vK, nK, seed, nSeed, sens, nSens);
}

fmi3Status fmi3GetAdjointDerivative(fmi3Instance c, const fmi3ValueReference vU[], size_t nU,
                                    const fmi3ValueReference vK[], size_t nK, const fmi3Float64 seed[],
                                    size_t nSeed, fmi3Float64 sens[], size_t nSens) {
    /* here the seed is over the unknowns and the sensitivity over the knowns */
    return derivative((Model *)c, "fmi3GetAdjointDerivative", 1, vU, nU, vK, nK, seed, nSeed, sens, nSens);
}

/* ------------------------------------------------------------------ event mode */
static void set_flag(fmi3Boolean *p, bool v) { if (p) *p = v; }

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance c, fmi3Boolean *needUpdate, fmi3Boolean *terminate,
                                    fmi3Boolean *nominalsChanged, fmi3Boolean *valuesChanged,
                                    fmi3Boolean *nextDefined, fmi3Float64 *nextTime) {
    Model *m = (Model *)c;
    int stop, changed;
    if (!CHECK(m, "fmi3UpdateDiscreteStates", ST_EVENT)) return fmi3Error;
    set_flag(needUpdate, false); set_flag(terminate, false); set_flag(nominalsChanged, false);
    set_flag(valuesChanged, false); set_flag(nextDefined, false);
    if (nextTime) *nextTime = 0;
    if (m->type == KIND_CS) {   /* the heel strike fmi3DoStep stopped at (not one located ahead) */
        if (cs_strike_pending(m) && m->ig.t_ev <= m->time) {
            fmi3Status s = cs_event(m);
            update_counters(m);
            if (s != fmi3OK) { set_flag(terminate, true); m->mode = ST_EVENT; }
            else set_flag(valuesChanged, true);
        }
        return fmi3OK;
    }
    me_event_update(m, &stop, &changed);
    set_flag(terminate, stop);
    set_flag(valuesChanged, changed);
    return fmi3OK;
}

/* ------------------------------------------------------------------ model exchange */
static int is_me(Model *m, const char *fn) {
    if (!m) return 0;
    if (m->type == KIND_ME) return 1;
    logmsg(m, fmi3Error, LOG_ERROR, "%s: instance is not a model exchange instance", fn);
    return 0;
}

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance c) {
    Model *m = (Model *)c;
    if (!CHECK(m, "fmi3EnterContinuousTimeMode", ST_EVENT) || !is_me(m, "fmi3EnterContinuousTimeMode")) return fmi3Error;
    m->mode = ST_CONT;
    return fmi3OK;
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance c, fmi3Boolean noSetPrior, fmi3Boolean *enterEvent,
                                       fmi3Boolean *terminate) {
    Model *m = (Model *)c;
    (void)noSetPrior;
    if (!CHECK(m, "fmi3CompletedIntegratorStep", ST_CONT)) return fmi3Error;
    if (!enterEvent || !terminate) return FAIL(m, "fmi3CompletedIntegratorStep: null pointer");
    *enterEvent = fmi3False;
    *terminate = m->terminate_requested ? fmi3True : fmi3False;
    m->last_successful_time = m->time;
    return fmi3OK;
}

fmi3Status fmi3SetTime(fmi3Instance c, fmi3Float64 t) {
    if (!is_me((Model *)c, "fmi3SetTime")) return fmi3Error;
    return me_set_time((Model *)c, "fmi3SetTime", t);
}

fmi3Status fmi3SetContinuousStates(fmi3Instance c, const fmi3Float64 x[], size_t nx) {
    if (!is_me((Model *)c, "fmi3SetContinuousStates")) return fmi3Error;
    return me_set_states((Model *)c, "fmi3SetContinuousStates", x, nx);
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance c, fmi3Float64 dx[], size_t nx) {
    return me_get((Model *)c, "fmi3GetContinuousStateDerivatives", 1, dx, nx);
}

fmi3Status fmi3GetEventIndicators(fmi3Instance c, fmi3Float64 z[], size_t ni) {
    return me_get((Model *)c, "fmi3GetEventIndicators", 3, z, ni);
}

fmi3Status fmi3GetContinuousStates(fmi3Instance c, fmi3Float64 x[], size_t nx) {
    return me_get((Model *)c, "fmi3GetContinuousStates", 0, x, nx);
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance c, fmi3Float64 x[], size_t nx) {
    return me_get((Model *)c, "fmi3GetNominalsOfContinuousStates", 2, x, nx);
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance c, size_t *n) {
    Model *m = (Model *)c;
    if (!CHECK(m, "fmi3GetNumberOfEventIndicators", ST_ANY)) return fmi3Error;
    if (!n) return FAIL(m, "fmi3GetNumberOfEventIndicators: null pointer");
    *n = N_INDICATORS;
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance c, size_t *n) {
    Model *m = (Model *)c;
    if (!CHECK(m, "fmi3GetNumberOfContinuousStates", ST_ANY)) return fmi3Error;
    if (!n) return FAIL(m, "fmi3GetNumberOfContinuousStates: null pointer");
    *n = NX;
    return fmi3OK;
}

/* ------------------------------------------------------------------ co-simulation */
fmi3Status fmi3EnterStepMode(fmi3Instance c) {
    Model *m = (Model *)c;
    if (!CHECK(m, "fmi3EnterStepMode", ST_EVENT)) return fmi3Error;
    if (m->type != KIND_CS) return FAIL(m, "fmi3EnterStepMode: instance is not a co-simulation instance");
    if (cs_strike_pending(m) && m->ig.t_ev <= m->time)
        return FAIL(m, "fmi3EnterStepMode: the heel strike at t = %.12g s is not handled yet (call "
                    "fmi3UpdateDiscreteStates first)", m->ig.t_ev);
    m->mode = m->terminate_requested ? ST_STEP_FAILED : ST_STEP_DONE;
    return fmi3OK;
}

fmi3Status fmi3DoStep(fmi3Instance c, fmi3Float64 tc, fmi3Float64 h, fmi3Boolean noSetPrior,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminate, fmi3Boolean *earlyReturn,
                      fmi3Float64 *lastSuccessfulTime) {
    Model *m = (Model *)c;
    fmi3Status status;
    int stopped = 0;
    (void)noSetPrior;
    if (!CHECK(m, "fmi3DoStep", ST_STEP_DONE)) return fmi3Error;
    if (m->type != KIND_CS) return FAIL(m, "fmi3DoStep: instance is not a co-simulation instance");
    if (!eventHandlingNeeded || !terminate || !earlyReturn || !lastSuccessfulTime)
        return FAIL(m, "fmi3DoStep: null pointer");
    if (!isfinite(h) || !(h > 0))
        return FAIL(m, "fmi3DoStep: communicationStepSize = %g must be a finite number > 0", h);
    if (!isfinite(tc)) return FAIL(m, "fmi3DoStep: currentCommunicationPoint = %g is not finite", tc);
    if (fabs(tc - m->time) > 1e-9 * fmax(1.0, fabs(m->time)))
        return FAIL(m, "fmi3DoStep: currentCommunicationPoint %.17g differs from the FMU's time %.17g", tc, m->time);
    *eventHandlingNeeded = fmi3False;
    *terminate = fmi3False;
    *earlyReturn = fmi3False;
    status = cs_advance(m, m->time + h, m->cb.early_return_allowed ? &stopped : NULL);
    if (status == fmi3OK && stopped) {
        *earlyReturn = fmi3True;
        if (m->cb.event_mode_used) *eventHandlingNeeded = fmi3True;   /* the impact: fmi3UpdateDiscreteStates */
        else status = cs_event(m);
    }
    update_counters(m);
    *lastSuccessfulTime = m->last_successful_time;
    if (status == fmi3Discard) {   /* a fall or a bad impact ends the run: tell the importer to stop */
        *terminate = fmi3True;
        *earlyReturn = m->cb.early_return_allowed ? fmi3True : fmi3False;
        return fmi3OK;
    }
    return status;
}
