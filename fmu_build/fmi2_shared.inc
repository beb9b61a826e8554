/*
 * What the FMI 2.0 layers (fmi2_biped.c, fmi2_controller.c) do alike: the status calls and
 * the calls both answer the same way, and the FMI 2.0 names of the FMU-state functions and
 * the Real range check of fmu_state.inc (shared with the FMI 3.0 layers). Included by them
 * (after their helpers), not compiled on its own.
 *
 * The including layer defines before it:
 *   INSTANCE                      its instance type (a struct with `cb`, the callbacks)
 *   LAYER_TYPE, GLUE_STATUS, GLUE_OK, GLUE_ERROR   (fmu_state.inc)
 *   STATE_BYTES, SERIAL_MAGIC     the size of the state and the magic number
 *   CHECK_MODE(m, fn, allowed)    1 if the call is allowed now, else 0 (and a logged error)
 *   FAIL(m, ...)                  logs an error and is fmi2Error
 *   ST_ANY                        every mode (each one bit) an instance can be in
 *   TYPE_OFFERED(t), TYPES_OFFERED   whether it offers fmi2Type t; those types in words
 *   DO_STEP_STATUS(m), LAST_SUCCESSFUL_TIME(m), TERMINATED(m)   the status values
 *   set_defaults(m), logmsg, the instance fields mode, type, logging_on, cb, instance_name,
 *   r, bv, start_file (not part of the FMU state); REAL_*, BOOLEAN_* and MODEL_* (model_vars.h)
 *
 * Start values from the FMU's resources: resources/start_values.txt, if there, holds lines
 * "NAME VALUE" (a Real, or true/false for a Boolean; # starts a comment) that replace the
 * built-in start values of parameters, settings, start-state parameters, states and inputs,
 * at instantiation and at every reset. An SSP archive's copy of the FMU carries the system's
 * values so (pvpdw_cosim.systems.ssp): an importer that applies no parameter set (ecos's
 * plain init()) runs the system as it is. A bad line refuses the instance, naming it.
 */

/* ------------------------------------------------------------------ instance */
const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

/* An instance cannot be made: tell the importer's logger (there is no instance to log through). */
static fmi2Component refuse_instance(const fmi2CallbackFunctions *f, fmi2String name, const char *fmt, ...) {
    char buf[512];
    va_list ap;
    if (!f->logger) return NULL;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    f->logger(f->componentEnvironment, name ? name : "?", fmi2Error, "logStatusError", "fmi2Instantiate: %s", buf);
    return NULL;
}

static const char *real_check(int vr, double v, char *buf, size_t n);

/* The file `leaf` in the resources folder of `uri` (file:///path, file:/path, file://host/path;
 * percent-escapes decoded) into out; 0 if the URI is no file URI or too long. */
static int resource_file(const char *uri, const char *leaf, char *out, size_t n) {
    size_t k = 0;
    if (!uri || strncmp(uri, "file:", 5) != 0) return 0;
    uri += 5;
    if (uri[0] == '/' && uri[1] == '/') {
        uri += 2;
        while (*uri && *uri != '/') uri++;   /* the host (empty, or localhost) */
    }
    for (; *uri && k + 1 < n; k++) {
        unsigned hex;
        static const char HEX[] = "0123456789abcdefABCDEF";
        if (uri[0] == '%' && uri[1] && uri[2] && strchr(HEX, uri[1]) && strchr(HEX, uri[2]) &&
            sscanf(uri + 1, "%2x", &hex) == 1) { out[k] = (char)hex; uri += 3; }
        else out[k] = *uri++;
    }
    if (*uri) return 0;
    if (k > 2 && out[0] == '/' && out[2] == ':') {   /* file:///C:/... : the path is C:/... */
        memmove(out, out + 1, --k);
    }
    while (k > 0 && out[k - 1] == '/') k--;
    if ((size_t)snprintf(out + k, n - k, "/%s", leaf) >= n - k) return 0;
    return 1;
}

/* Apply m->start_file (if any) to m; 0 with the reason in err if a line is not a start value. */
static int apply_start_values(INSTANCE *m, char *err, size_t n) {
    char line[512], name[256], text[128], why[400];
    int lineno = 0;
    FILE *f = m->start_file[0] ? fopen(m->start_file, "r") : NULL;
    if (!f) return 1;   /* none: the built-in start values */
    while (fgets(line, sizeof line, f)) {
        int vr = -1, kind, got = sscanf(line, "%255s %127s", name, text);
        lineno++;
        if (got < 1 || name[0] == '#') continue;
        for (int i = 0; i < N_REAL && vr < 0; i++) if (!strcmp(REAL_NAME[i], name)) vr = i;
        for (int i = 0; i < N_BOOLEAN && vr < 0; i++)
            if (!strcmp(BOOLEAN_NAME[i], name)) vr = VR_BOOLEAN_BASE + i;
        kind = vr >= 0 && vr < N_REAL ? REAL_KIND[vr] : -1;
        if (got < 2) snprintf(why, sizeof why, "%.200s has no value", name);
        else if (vr < 0) snprintf(why, sizeof why, "%.200s is not a Real or Boolean variable of %.60s", name,
                                  MODEL_IDENTIFIER_STR);
        else if (vr >= N_REAL) {
            if (strcmp(text, "true") && strcmp(text, "false"))
                snprintf(why, sizeof why, "%.200s = %.60s: a Boolean is true or false", name, text);
            else { m->bv[vr - VR_BOOLEAN_BASE] = !strcmp(text, "true"); continue; }
        } else if (kind != KIND_PARAMETER && kind != KIND_SETTING && kind != KIND_START && kind != KIND_STATE
                   && kind != KIND_INPUT) snprintf(why, sizeof why, "%.200s has no start value to set", name);
        else {
            char *end;
            double v = strtod(text, &end);
            if (*end || end == text) snprintf(why, sizeof why, "%.200s = %.60s is not a number", name, text);
            else if (!real_check(vr, v, why, sizeof why)) {
                m->r[vr] = v;
#if N_START > 0
                for (int i = 0; i < N_START; i++) if (START_PARAM_VR[i] == vr) m->r[START_STATE_VR[i]] = v;
#endif
                continue;
            }
        }
        snprintf(err, n, "%.500s line %d: %.400s", m->start_file, lineno, why);
        fclose(f);
        return 0;
    }
    fclose(f);
    return 1;
}

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String resources,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn) {
    INSTANCE *m;
    char err[1024];
    (void)visible;
    if (!functions) return NULL; /* no logger to tell */
    if (!functions->allocateMemory || !functions->freeMemory)
        return refuse_instance(functions, name, "the allocateMemory and freeMemory callbacks are required");
    if (!guid || strcmp(guid, MODEL_GUID) != 0)
        return refuse_instance(functions, name, "GUID %s does not match this binary's %s",
                               guid ? guid : "(null)", MODEL_GUID);
    if (!TYPE_OFFERED(type))
        return refuse_instance(functions, name, "fmuType %d refused: %s offers %s", (int)type,
                               MODEL_IDENTIFIER_STR, TYPES_OFFERED);
    m = (INSTANCE *)functions->allocateMemory(1, sizeof(INSTANCE));
    if (!m) return refuse_instance(functions, name, "out of memory");
    memset(m, 0, sizeof *m);
    m->cb = *functions;
    snprintf(m->instance_name, sizeof m->instance_name, "%s", name ? name : MODEL_IDENTIFIER_STR);
    m->type = type;
    m->logging_on = loggingOn ? 1 : 0;
    if (!resource_file(resources, "start_values.txt", m->start_file, sizeof m->start_file))
        m->start_file[0] = 0;   /* no resources folder to read: the built-in start values */
    set_defaults(m);
    if (!apply_start_values(m, err, sizeof err)) {
        functions->freeMemory(m);
        return refuse_instance(functions, name, "%s", err);
    }
    m->mode = ST_INSTANTIATED;
    return m;
}

void fmi2FreeInstance(fmi2Component c) {
    INSTANCE *m = (INSTANCE *)c;
    if (m) m->cb.freeMemory(m);
}

/* ------------------------------------------------------------------ FMU state */
#define STATE_ALLOC(m, n) ((m)->cb.allocateMemory(1, (n)))
#define STATE_FREE(m, p) ((m)->cb.freeMemory(p))
#include "fmu_state.inc"

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state) {
    return state_get((INSTANCE *)c, "fmi2GetFMUstate", state);
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state) {
    return state_set((INSTANCE *)c, "fmi2SetFMUstate", state);
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state) {
    return state_free((INSTANCE *)c, state);
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state, size_t *size) {
    (void)state;
    return state_size((INSTANCE *)c, "fmi2SerializedFMUstateSize", size);
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte bytes[], size_t size) {
    return state_serialize((INSTANCE *)c, "fmi2SerializeFMUstate", state, bytes, size);
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte bytes[], size_t size, fmi2FMUstate *state) {
    return state_deserialize((INSTANCE *)c, "fmi2DeSerializeFMUstate", bytes, size, state);
}

/* ------------------------------------------------------------------ status */
fmi2Status fmi2CancelStep(fmi2Component c) {
    INSTANCE *m = (INSTANCE *)c;
    if (!CHECK_MODE(m, "fmi2CancelStep", ST_ANY)) return fmi2Error;
    return FAIL(m, "fmi2CancelStep: fmi2DoStep is never asynchronous here, there is nothing to cancel");
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    INSTANCE *m = (INSTANCE *)c;
    if (!CHECK_MODE(m, "fmi2GetStatus", ST_ANY)) return fmi2Error;
    if (!value) return FAIL(m, "fmi2GetStatus: null pointer");
    if (s == fmi2DoStepStatus) {
        *value = DO_STEP_STATUS(m);
        return fmi2OK;
    }
    return FAIL(m, "fmi2GetStatus: status kind %d is not provided", (int)s);
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    INSTANCE *m = (INSTANCE *)c;
    if (!CHECK_MODE(m, "fmi2GetRealStatus", ST_ANY)) return fmi2Error;
    if (!value) return FAIL(m, "fmi2GetRealStatus: null pointer");
    if (s == fmi2LastSuccessfulTime) {
        *value = LAST_SUCCESSFUL_TIME(m);
        return fmi2OK;
    }
    return FAIL(m, "fmi2GetRealStatus: status kind %d is not a Real status", (int)s);
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    INSTANCE *m = (INSTANCE *)c;
    (void)value;
    if (!CHECK_MODE(m, "fmi2GetIntegerStatus", ST_ANY)) return fmi2Error;
    return FAIL(m, "fmi2GetIntegerStatus: status kind %d is not provided", (int)s);
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    INSTANCE *m = (INSTANCE *)c;
    if (!CHECK_MODE(m, "fmi2GetBooleanStatus", ST_ANY)) return fmi2Error;
    if (!value) return FAIL(m, "fmi2GetBooleanStatus: null pointer");
    if (s == fmi2Terminated) {
        *value = TERMINATED(m) ? fmi2True : fmi2False;
        return fmi2OK;
    }
    return FAIL(m, "fmi2GetBooleanStatus: status kind %d is not a Boolean status", (int)s);
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    INSTANCE *m = (INSTANCE *)c;
    (void)value;
    if (!CHECK_MODE(m, "fmi2GetStringStatus", ST_ANY)) return fmi2Error;
    return FAIL(m, "fmi2GetStringStatus: status kind %d is not provided", (int)s);
}

/* ------------------------------------------------------------------ alike in both layers */
fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    INSTANCE *m = (INSTANCE *)c;
    if (!CHECK_MODE(m, "fmi2EnterInitializationMode", ST_INSTANTIATED)) return fmi2Error;
    m->mode = ST_INIT;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    INSTANCE *m = (INSTANCE *)c;
    char err[1024];
    if (!m) return fmi2Error;
    set_defaults(m);
    if (!apply_start_values(m, err, sizeof err)) return FAIL(m, "fmi2Reset: %s", err);
    m->mode = ST_INSTANTIATED;
    return fmi2OK;
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t n, const fmi2String cats[]) {
    INSTANCE *m = (INSTANCE *)c;
    if (!m) return fmi2Error;
    for (size_t i = 0; i < n; i++) {
        int ok = 0;
        for (size_t k = 0; k < sizeof CAT_NAMES / sizeof *CAT_NAMES; k++)
            if (cats && cats[i] && strcmp(cats[i], CAT_NAMES[k]) == 0) ok = 1;
        if (!ok) return FAIL(m, "fmi2SetDebugLogging: unknown log category %s", cats && cats[i] ? cats[i] : "(null)");
    }
    m->logging_on = loggingOn ? 1 : 0;
    return fmi2OK;
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String value[]) {
    INSTANCE *m = (INSTANCE *)c;
    (void)value;
    if (!CHECK_MODE(m, "fmi2GetString", ST_ANY)) return fmi2Error;
    if (n > 0) return FAIL(m, "fmi2GetString: the model has no String variables (value reference %u)", vr ? (unsigned)vr[0] : 0u);
    return fmi2OK;
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String value[]) {
    INSTANCE *m = (INSTANCE *)c;
    (void)value;
    if (!CHECK_MODE(m, "fmi2SetString", ST_ANY)) return fmi2Error;
    if (n > 0) return FAIL(m, "fmi2SetString: the model has no String variables (value reference %u)", vr ? (unsigned)vr[0] : 0u);
    return fmi2OK;
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    INSTANCE *m = (INSTANCE *)c;
    (void)vr; (void)order; (void)value;
    if (!CHECK_MODE(m, "fmi2SetRealInputDerivatives", ST_ANY)) return fmi2Error;
    if (n == 0) return fmi2OK;
    return FAIL(m, "fmi2SetRealInputDerivatives: inputs are held constant over a step (canInterpolateInputs is false)");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                        const fmi2Integer order[], fmi2Real value[]) {
    INSTANCE *m = (INSTANCE *)c;
    (void)vr; (void)order; (void)value;
    if (!CHECK_MODE(m, "fmi2GetRealOutputDerivatives", ST_ANY)) return fmi2Error;
    if (n == 0) return fmi2OK;
    return FAIL(m, "fmi2GetRealOutputDerivatives: output derivatives are not provided (maxOutputDerivativeOrder is 0)");
}
