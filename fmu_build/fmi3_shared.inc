/*
 * What the FMI 3.0 layers (fmi3_biped.c, fmi3_controller.c) do alike: the calls that do not
 * apply to either (types they have no variables of, clocks, configuration mode, scheduled
 * execution), logging, the count check of the getters and setters, and the FMI 3.0 names of
 * the FMU-state functions and the Real range check of fmu_state.inc (shared with FMI 2.0).
 * Included by them (after their helpers), not compiled on its own.
 *
 * The including layer defines before it what fmu_state.inc needs (INSTANCE, LAYER_TYPE,
 * STATE_BYTES, SERIAL_MAGIC, GLUE_*, CHECK_MODE, FAIL, ST_ANY, TYPE_OFFERED) and
 *   TYPES_OFFERED                 the interface types it offers, in words
 *   TERMINATE_FROM                the modes fmi3Terminate is allowed in
 *   set_defaults(m), the instance fields time and mode, the modes ST_INSTANTIATED, ST_TERMINATED
 *   logmsg, LOG_ERROR, CAT_NAMES  its logger and log categories
 */
/* ------------------------------------------------------------------ FMU state */
#define STATE_ALLOC(m, n) malloc(n)
#define STATE_FREE(m, p) free(p)
#include "fmu_state.inc"

fmi3Status fmi3GetFMUState(fmi3Instance c, fmi3FMUState *state) {
    return state_get((INSTANCE *)c, "fmi3GetFMUState", state);
}

fmi3Status fmi3SetFMUState(fmi3Instance c, fmi3FMUState state) {
    return state_set((INSTANCE *)c, "fmi3SetFMUState", state);
}

fmi3Status fmi3FreeFMUState(fmi3Instance c, fmi3FMUState *state) {
    return state_free((INSTANCE *)c, state);
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance c, fmi3FMUState state, size_t *size) {
    (void)state;
    return state_size((INSTANCE *)c, "fmi3SerializedFMUStateSize", size);
}

fmi3Status fmi3SerializeFMUState(fmi3Instance c, fmi3FMUState state, fmi3Byte bytes[], size_t size) {
    return state_serialize((INSTANCE *)c, "fmi3SerializeFMUState", state, bytes, size);
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance c, const fmi3Byte bytes[], size_t size, fmi3FMUState *state) {
    return state_deserialize((INSTANCE *)c, "fmi3DeserializeFMUState", bytes, size, state);
}

/* ------------------------------------------------------------------ instance */
const char *fmi3GetVersion(void) { return fmi3Version; }

/* An instance cannot be made: tell the importer's logger (there is no instance to log through). */
static void log_refusal(fmi3InstanceEnvironment env, fmi3LogMessageCallback log, const char *text) {
    if (log) log(env, fmi3Error, "logStatusError", text);
}

/* A new instance of interface type `kind` in its start state, or NULL (the reason logged). */
static INSTANCE *new_instance(fmi3String name, fmi3String token, fmi3Boolean loggingOn,
                              fmi3InstanceEnvironment env, fmi3LogMessageCallback log, int kind,
                              const char *fn) {
    INSTANCE *m;
    char buf[256];
    if (!token || strcmp(token, MODEL_GUID) != 0) {
        snprintf(buf, sizeof buf, "%s: instantiationToken %s does not match this binary's %s", fn,
                 token ? token : "(null)", MODEL_GUID);
        log_refusal(env, log, buf);
        return NULL;
    }
    m = (INSTANCE *)calloc(1, sizeof(INSTANCE));
    if (!m) {
        log_refusal(env, log, "out of memory");
        return NULL;
    }
    m->cb.env = env;
    m->cb.log = log;
    snprintf(m->instance_name, sizeof m->instance_name, "%s", name ? name : MODEL_IDENTIFIER_STR);
    m->type = kind;
    m->logging_on = loggingOn ? 1 : 0;
    set_defaults(m);
    m->mode = ST_INSTANTIATED;
    return m;
}


fmi3Instance fmi3InstantiateScheduledExecution(fmi3String name, fmi3String token, fmi3String resources,
                                               fmi3Boolean visible, fmi3Boolean loggingOn,
                                               fmi3InstanceEnvironment env, fmi3LogMessageCallback log,
                                               fmi3ClockUpdateCallback clockUpdate,
                                               fmi3LockPreemptionCallback lock,
                                               fmi3UnlockPreemptionCallback unlock) {
    (void)name; (void)token; (void)resources; (void)visible; (void)loggingOn;
    (void)clockUpdate; (void)lock; (void)unlock;
    log_refusal(env, log, "fmi3InstantiateScheduledExecution: " MODEL_IDENTIFIER_STR
                " offers " TYPES_OFFERED ", not scheduled execution");
    return NULL;
}

void fmi3FreeInstance(fmi3Instance c) { free(c); }


fmi3Status fmi3SetDebugLogging(fmi3Instance c, fmi3Boolean loggingOn, size_t n, const fmi3String cats[]) {
    INSTANCE *m = (INSTANCE *)c;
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

static int counts_ok(INSTANCE *m, const char *fn, size_t nvr, size_t nv, const void *vr, const void *v) {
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

/* The types the model has none of: every access with a value reference is an error. */
#define NO_SUCH_TYPE(fn, what, sig)                                                         \
    fmi3Status fn sig {                                                                     \
        INSTANCE *m = (INSTANCE *)c;                                                              \
        if (!CHECK_MODE(m, #fn, ST_ANY)) return fmi3Error;                                       \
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
static fmi3Status not_provided(INSTANCE *m, const char *fn, const char *why) {
    if (!CHECK_MODE(m, fn, ST_ANY)) return fmi3Error;
    return FAIL(m, "%s: %s", fn, why);
}

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance c, fmi3ValueReference vr, size_t *n) {
    (void)vr; (void)n;
    return not_provided((INSTANCE *)c, "fmi3GetNumberOfVariableDependencies",
                        "not provided; the dependencies are in modelDescription.xml (ModelStructure)");
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance c, fmi3ValueReference dep, size_t ei[], fmi3ValueReference ind[],
                                       size_t eii[], fmi3DependencyKind kinds[], size_t n) {
    (void)dep; (void)ei; (void)ind; (void)eii; (void)kinds; (void)n;
    return not_provided((INSTANCE *)c, "fmi3GetVariableDependencies",
                        "not provided; the dependencies are in modelDescription.xml (ModelStructure)");
}

fmi3Status fmi3EnterConfigurationMode(fmi3Instance c) {
    return not_provided((INSTANCE *)c, "fmi3EnterConfigurationMode", "the model has no structural parameters");
}

fmi3Status fmi3ExitConfigurationMode(fmi3Instance c) {
    return not_provided((INSTANCE *)c, "fmi3ExitConfigurationMode", "the model has no structural parameters");
}

fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance c) {
    return not_provided((INSTANCE *)c, "fmi3EvaluateDiscreteStates", "the model has no clocks");
}

fmi3Status fmi3GetOutputDerivatives(fmi3Instance c, const fmi3ValueReference vr[], size_t n,
                                    const fmi3Int32 orders[], fmi3Float64 values[], size_t nv) {
    (void)vr; (void)orders; (void)values; (void)nv;
    if (n == 0) return CHECK_MODE((INSTANCE *)c, "fmi3GetOutputDerivatives", ST_ANY) ? fmi3OK : fmi3Error;
    return not_provided((INSTANCE *)c, "fmi3GetOutputDerivatives",
                        "output derivatives are not provided (maxOutputDerivativeOrder is 0)");
}

fmi3Status fmi3ActivateModelPartition(fmi3Instance c, fmi3ValueReference clock, fmi3Float64 t) {
    (void)clock; (void)t;
    return not_provided((INSTANCE *)c, "fmi3ActivateModelPartition",
                        "the FMU offers no scheduled execution (no model partitions)");
}


/* ------------------------------------------------------------------ alike in both layers */
fmi3Status fmi3Terminate(fmi3Instance c) {
    INSTANCE *m = (INSTANCE *)c;
    if (!CHECK_MODE(m, "fmi3Terminate", TERMINATE_FROM)) return fmi3Error;
    m->mode = ST_TERMINATED;
    return fmi3OK;
}

fmi3Status fmi3Reset(fmi3Instance c) {
    INSTANCE *m = (INSTANCE *)c;
    if (!m) return fmi3Error;
    set_defaults(m);
    m->mode = ST_INSTANTIATED;
    return fmi3OK;
}

/* fmi3DoStep's arguments: 1 if the step may go on (the flags then cleared), else 0 (logged). */
static int dostep_args_ok(INSTANCE *m, fmi3Float64 tc, fmi3Float64 h, fmi3Boolean *eventHandlingNeeded,
                          fmi3Boolean *terminate, fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime) {
    const char *fn = "fmi3DoStep";
    if (!eventHandlingNeeded || !terminate || !earlyReturn || !lastSuccessfulTime)
        logmsg(m, fmi3Error, LOG_ERROR, "%s: null pointer", fn);
    else if (!isfinite(h) || !(h > 0))
        logmsg(m, fmi3Error, LOG_ERROR, "%s: communicationStepSize = %g must be a finite number > 0", fn, h);
    else if (!isfinite(tc))
        logmsg(m, fmi3Error, LOG_ERROR, "%s: currentCommunicationPoint = %g is not finite", fn, tc);
    else if (fabs(tc - m->time) > 1e-9 * fmax(1.0, fabs(m->time)))
        logmsg(m, fmi3Error, LOG_ERROR, "%s: currentCommunicationPoint %.17g differs from the FMU's time %.17g",
               fn, tc, m->time);
    else {
        *eventHandlingNeeded = fmi3False;
        *terminate = fmi3False;
        *earlyReturn = fmi3False;
        return 1;
    }
    return 0;
}
