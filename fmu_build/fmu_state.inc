/*
 * What every FMI layer (2.0 and 3.0; the biped and the controllers) does alike, whatever the
 * FMI version: the FMU state and its serialization, and the range check of a Real value.
 * Included by fmi2_shared.inc and fmi3_shared.inc, not compiled on its own. The FMI functions
 * themselves (their names and types differ by version) are thin calls of these.
 *
 * An FMU state is a copy of the first STATE_BYTES bytes of the instance (everything that
 * changes while it runs; no pointers). Serialized, it carries a header with a magic number,
 * the size, the GUID and a checksum, so bytes of another build, truncated or changed bytes
 * are refused.
 *
 * The including layer defines before it:
 *   INSTANCE                      its instance type (fields mode and type first)
 *   LAYER_TYPE                    the type of the instance's `type` field
 *   STATE_BYTES, SERIAL_MAGIC     the size of the state and the magic number
 *   STATE_ALLOC(m, n), STATE_FREE(m, p)   memory for a state (the importer's or malloc)
 *   GLUE_STATUS, GLUE_OK, GLUE_ERROR   its status type and values
 *   CHECK_MODE(m, fn, allowed)    1 if the call is allowed now, else 0 (and a logged error)
 *   FAIL(m, ...)                  logs an error and is the error status
 *   ST_ANY                        every mode (each one bit) an instance can be in
 *   TYPE_OFFERED(t)               whether it offers the interface type t
 *   REAL_* and MODEL_GUID (model_vars.h)
 */
typedef struct { unsigned magic, bytes; char guid[48]; unsigned long long checksum; } SerialHeader;

/* Whether bytes can be a state of this layer: its mode is one of the modes, its type offered. */
static int state_plausible(const void *state) {
    int mode;
    LAYER_TYPE type;
    memcpy(&mode, (const char *)state + offsetof(INSTANCE, mode), sizeof mode);
    memcpy(&type, (const char *)state + offsetof(INSTANCE, type), sizeof type);
    return mode > 0 && (mode & (mode - 1)) == 0 && (mode & ST_ANY) == mode && TYPE_OFFERED(type);
}

static unsigned long long fnv1a(const unsigned char *p, size_t n) {
    unsigned long long h = 1469598103934665603ULL;
    for (size_t i = 0; i < n; i++) h = (h ^ p[i]) * 1099511628211ULL;
    return h;
}

static void guid_field(char *guid, size_t n) {
    memset(guid, 0, n); /* the whole field, zero padding included */
    snprintf(guid, n, "%s", MODEL_GUID);
}

static GLUE_STATUS state_get(INSTANCE *m, const char *fn, void **state) {
    if (!CHECK_MODE(m, fn, ST_ANY)) return GLUE_ERROR;
    if (!state) return FAIL(m, "%s: null pointer", fn);
    if (!*state) *state = STATE_ALLOC(m, STATE_BYTES);
    if (!*state) return FAIL(m, "%s: out of memory", fn);
    memcpy(*state, m, STATE_BYTES);
    return GLUE_OK;
}

static GLUE_STATUS state_set(INSTANCE *m, const char *fn, const void *state) {
    if (!CHECK_MODE(m, fn, ST_ANY)) return GLUE_ERROR;
    if (!state) return FAIL(m, "%s: null state", fn);
    if (!state_plausible(state)) return FAIL(m, "%s: not a state of this FMU", fn);
    if (((const INSTANCE *)state)->type != m->type) return FAIL(m, "%s: state of another interface type", fn);
    memcpy(m, state, STATE_BYTES);
    return GLUE_OK;
}

static GLUE_STATUS state_free(INSTANCE *m, void **state) {
    if (!m) return GLUE_ERROR;
    if (state && *state) {
        STATE_FREE(m, *state);
        *state = NULL;
    }
    return GLUE_OK;
}

static GLUE_STATUS state_size(INSTANCE *m, const char *fn, size_t *size) {
    if (!CHECK_MODE(m, fn, ST_ANY)) return GLUE_ERROR;
    if (!size) return FAIL(m, "%s: null pointer", fn);
    *size = sizeof(SerialHeader) + STATE_BYTES;
    return GLUE_OK;
}

static GLUE_STATUS state_serialize(INSTANCE *m, const char *fn, const void *state, void *bytes, size_t size) {
    SerialHeader h;
    if (!CHECK_MODE(m, fn, ST_ANY)) return GLUE_ERROR;
    if (!state || !bytes) return FAIL(m, "%s: null pointer", fn);
    if (size < sizeof h + STATE_BYTES) return FAIL(m, "%s: buffer of %zu bytes is too small", fn, size);
    memset(&h, 0, sizeof h);
    h.magic = SERIAL_MAGIC;
    h.bytes = (unsigned)STATE_BYTES;
    guid_field(h.guid, sizeof h.guid);
    h.checksum = fnv1a((const unsigned char *)state, STATE_BYTES);
    memcpy(bytes, &h, sizeof h);
    memcpy((char *)bytes + sizeof h, state, STATE_BYTES);
    return GLUE_OK;
}

static GLUE_STATUS state_deserialize(INSTANCE *m, const char *fn, const void *bytes, size_t size, void **state) {
    SerialHeader h;
    char guid[sizeof h.guid];
    const unsigned char *body = (const unsigned char *)bytes + sizeof h;
    if (!CHECK_MODE(m, fn, ST_ANY)) return GLUE_ERROR;
    if (!bytes || !state) return FAIL(m, "%s: null pointer", fn);
    if (size != sizeof h + STATE_BYTES) return FAIL(m, "%s: %zu bytes is not a state of this FMU", fn, size);
    memcpy(&h, bytes, sizeof h);
    guid_field(guid, sizeof guid);
    if (h.magic != SERIAL_MAGIC || h.bytes != STATE_BYTES || memcmp(h.guid, guid, sizeof guid) != 0)
        return FAIL(m, "%s: the bytes are not a state of this FMU (GUID %s)", fn, MODEL_GUID);
    if (h.checksum != fnv1a(body, STATE_BYTES) || !state_plausible(body))
        return FAIL(m, "%s: the bytes are corrupted (checksum or content does not match)", fn);
    if (!*state) *state = STATE_ALLOC(m, STATE_BYTES);
    if (!*state) return FAIL(m, "%s: out of memory", fn);
    memcpy(*state, body, STATE_BYTES);
    return GLUE_OK;
}

/* The range check of a Real value: NULL if v is valid for vr, else the reason (in buf). */
static const char *real_check(int vr, double v, char *buf, size_t n) {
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
