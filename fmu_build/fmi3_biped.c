/*
 * FMI 3.0 layer of the PVPDW biped: model exchange and co-simulation in one binary, over the
 * same model glue as the FMI 2.0 layer (biped_model.inc) and the same generated model C.
 *
 * Co-simulation: hasEventMode and mightReturnEarlyFromDoStep. An importer that allows early
 * return gets fmi3DoStep back at each heel strike (earlyReturn, lastSuccessfulTime = the
 * strike time). With event mode used as well, the step stops before the impact and asks for
 * event handling; the impact is applied in fmi3UpdateDiscreteStates. Without event mode the
 * impact is applied inside the step. A fall ends the run: terminateSimulation (status fmi3OK).
 * Heel-strike records in bulk: the Float64 array output strike_records [STRIKE_K][STRIKE_NREC]
 * holds the record of each heel strike of the last fmi3DoStep (row j: its j-th strike, in the
 * columns of STRIKE_COLUMN_VR), strike_records_filled counts them (cleared at each fmi3DoStep;
 * in model exchange it counts from initialization).
 * The tunable Int32 parameter strikes_per_return (1 .. STRIKE_K, start 1) is how many heel
 * strikes an fmi3DoStep with early return (and without event mode) goes through before it
 * returns early: 1 is a return at each strike; STRIKE_K lets one call span that many, and the
 * importer reads them in one fmi3GetFloat64. Without early return the rows wrap (row j % STRIKE_K).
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

/* The record of a heel strike, as pvpdw_cosim.simulate.RECORD_VARIABLES orders it (and
 * pvpdw_cosim.fmu.description.STRIKE_COLUMNS declares it). */
static const int STRIKE_COLUMN_VR[] = {
    VR_t_impact_last, VR_alpha_prev_last, VR_alpha_last, VR_T_last, VR_dX_last, VR_v_last, VR_dE_last,
    VR_abs_work_last, VR_SR_last, VR_impulse_x_last, VR_impulse_y_last, VR_liftoff_speed_last,
    VR_E_loss_last, VR_theta1_plus, VR_theta2_plus, VR_dtheta1_plus, VR_dtheta2_plus};
#define STRIKE_K 64
#define STRIKE_NREC ((int)(sizeof STRIKE_COLUMN_VR / sizeof *STRIKE_COLUMN_VR))
#define STRIKE_VALUES ((size_t)STRIKE_K * (size_t)STRIKE_NREC)
#define LAYER_STATE double strikes[STRIKE_K][sizeof STRIKE_COLUMN_VR / sizeof *STRIKE_COLUMN_VR]; \
    int strikes_filled, strikes_per_return;
#define ON_HEEL_STRIKE(m)                                                     \
    do {                                                                      \
        double *row_ = (m)->strikes[(m)->strikes_filled % STRIKE_K];          \
        for (int k_ = 0; k_ < STRIKE_NREC; k_++) row_[k_] = (m)->r[STRIKE_COLUMN_VR[k_]]; \
        (m)->strikes_filled++;                                                \
    } while (0)
#define ON_DEFAULTS(m) ((m)->strikes_filled = 0, (m)->strikes_per_return = 1)
#include "biped_model.inc"

static int layer_can_log(const Model *m) { return m->cb.log != NULL; }

static void layer_log(Model *m, fmi3Status status, const char *category, const char *text) {
    m->cb.log(m->cb.env, status, category, text);
}

/* Value references beyond the table's: the independent variable and the event indicators. */
#define VR_TIME ((unsigned)N_VR)
#define VR_INDICATOR(k) ((unsigned)N_VR + 1u + (unsigned)(k))
/* then the bulk records (description.fmi3_extra_references numbers them alike) */
#define VR_STRIKES VR_INDICATOR(N_INDICATORS)
#define VR_STRIKES_FILLED (VR_STRIKES + 1u)
#define VR_STRIKES_PER_RETURN (VR_STRIKES + 2u)

#define CHECK(m, fn, allowed) check_state((m), (fn), (allowed))

/* What fmi3_shared.inc (and fmu_state.inc) need: the instance, its modes and types. */
#undef SERIAL_MAGIC
#define SERIAL_MAGIC 0x50565033u /* "PVP3": an FMI 2.0 state of the same GUID is refused */
#define INSTANCE Model
#define CHECK_MODE(m, fn, allowed) check_state((m), (fn), (allowed))
#define TYPE_OFFERED(t) ((t) == KIND_ME || (t) == KIND_CS)
#define TYPES_OFFERED "model exchange and co-simulation"
#define TERMINATE_FROM ST_RUNNING
#include "fmi3_shared.inc"

/* ------------------------------------------------------------------ instance */
static fmi3Instance instantiate(fmi3String name, fmi3String token, fmi3Boolean loggingOn,
                                fmi3InstanceEnvironment env, fmi3LogMessageCallback log,
                                Fmi3Kind kind, int event_mode_used, int early_return_allowed,
                                const char *fn) {
    Model *m = new_instance(name, token, loggingOn, env, log, kind, fn);
    if (m) {
        m->cb.event_mode_used = event_mode_used;
        m->cb.early_return_allowed = early_return_allowed;
    }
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
        log_refusal(env, log, "fmi3InstantiateCoSimulation: the FMU has no intermediate variables "
                    "(providesIntermediateUpdate is false)");
        return NULL;
    }
    return instantiate(name, token, loggingOn, env, log, KIND_CS, eventModeUsed ? 1 : 0,
                       earlyReturnAllowed ? 1 : 0, "fmi3InstantiateCoSimulation");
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

/* ------------------------------------------------------------------ getters and setters */
static const char *const VT_NAME3[] = {"Float64", "Int32", "Boolean"};

static VarType vr_type3(fmi3ValueReference vr) {
    if (vr == VR_TIME || (vr >= VR_INDICATOR(0) && vr <= VR_STRIKES)) return VT_REAL;
    if (vr == VR_STRIKES_FILLED || vr == VR_STRIKES_PER_RETURN) return VT_INTEGER;
    return vr_type(vr);
}

static const char *vr_name3(fmi3ValueReference vr) {
    if (vr == VR_TIME) return "time";
    if (vr == VR_STRIKES) return "strike_records";
    if (vr == VR_STRIKES_FILLED) return "strike_records_filled";
    if (vr == VR_STRIKES_PER_RETURN) return "strikes_per_return";
    if (vr >= VR_INDICATOR(0) && vr < VR_STRIKES) return "an event indicator";
    return vr_name(vr);
}

static int vr_ok3(Model *m, const char *fn, fmi3ValueReference vr, VarType want) {
    VarType t = vr_type3(vr);
    if (t == want) return 1;
    if (t == VT_NONE)
        logmsg(m, fmi3Error, LOG_ERROR, "%s: unknown value reference %u", fn, (unsigned)vr);
    else
        logmsg(m, fmi3Error, LOG_ERROR, "%s: value reference %u is %s, a%s %s variable (use fmi3%s%s)", fn,
               (unsigned)vr, vr_name3(vr), t == VT_INTEGER ? "n" : "", VT_NAME3[t],
               strncmp(fn, "fmi3Get", 7) == 0 ? "Get" : "Set", VT_NAME3[t]);
    return 0;
}

fmi3Status fmi3GetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t n, fmi3Float64 value[], size_t nv) {
    Model *m = (Model *)c;
    double x[NX], z[N_INDICATORS];
    size_t want = 0, o = 0;
    if (!CHECK(m, "fmi3GetFloat64", ST_ANY)) return fmi3Error;
    if (n > 0 && (!vr || !value)) return FAIL(m, "fmi3GetFloat64: null array");
    for (size_t i = 0; i < n; i++) {
        if (!vr_ok3(m, "fmi3GetFloat64", vr[i], VT_REAL)) return fmi3Error;
        want += vr[i] == VR_STRIKES ? STRIKE_VALUES : 1;
    }
    if (nv != want)
        return FAIL(m, "fmi3GetFloat64: %zu values for %zu value references, expected %zu (strike_records "
                    "is an array of %d x %d, every other variable a scalar)", nv, n, want, STRIKE_K, STRIKE_NREC);
    update_outputs(m);
    get_x(m, x);
    indicators(m, x, z);
    for (size_t i = 0; i < n; i++) {
        if (vr[i] == VR_STRIKES) {
            memcpy(value + o, m->strikes, sizeof m->strikes);
            o += STRIKE_VALUES;
            continue;
        }
        if (vr[i] == VR_TIME) value[o] = m->time;
        else if (vr[i] >= VR_INDICATOR(0)) value[o] = z[vr[i] - VR_INDICATOR(0)];
        else value[o] = m->r[vr[i]];
        o++;
    }
    return fmi3OK;
}

fmi3Status fmi3GetInt32(fmi3Instance c, const fmi3ValueReference vr[], size_t n, fmi3Int32 value[], size_t nv) {
    Model *m = (Model *)c;
    if (!CHECK(m, "fmi3GetInt32", ST_ANY)) return fmi3Error;
    if (!counts_ok(m, "fmi3GetInt32", n, nv, vr, value)) return fmi3Error;
    for (size_t i = 0; i < n; i++) {
        if (!vr_ok3(m, "fmi3GetInt32", vr[i], VT_INTEGER)) return fmi3Error;
        value[i] = vr[i] == VR_STRIKES_FILLED ? m->strikes_filled :
                   vr[i] == VR_STRIKES_PER_RETURN ? m->strikes_per_return : m->iv[IV(vr[i])];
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

fmi3Status fmi3SetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const fmi3Float64 value[], size_t nv) {
    Model *m = (Model *)c;
    char buf[300];
    int input_changed = 0;
    if (!CHECK(m, "fmi3SetFloat64", ST_INSTANTIATED | ST_INIT | ST_EVENT | ST_CONT | ST_STEP_DONE)) return fmi3Error;
    if (!counts_ok(m, "fmi3SetFloat64", n, nv, vr, value)) return fmi3Error;
    for (size_t i = 0; i < n; i++) {   /* check everything first: a refused call changes nothing */
        int kind;
        if (!vr_ok3(m, "fmi3SetFloat64", vr[i], VT_REAL)) return fmi3Error;
        if (vr[i] >= (unsigned)N_REAL)
            return FAIL(m, "fmi3SetFloat64: %s cannot be set (not a parameter, state or input)", vr_name3(vr[i]));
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
        if (real_check(vr[i], value[i], buf, sizeof buf)) return FAIL(m, "fmi3SetFloat64: %s", buf);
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
    for (size_t i = 0; i < n; i++) {   /* check everything first: a refused call changes nothing */
        if (!vr_ok3(m, "fmi3SetInt32", vr[i], VT_INTEGER)) return fmi3Error;
        if (vr[i] != VR_STRIKES_PER_RETURN)
            return FAIL(m, "fmi3SetInt32: %s is an output and cannot be set", vr_name3(vr[i]));
        if (!(m->mode & (ST_INSTANTIATED | ST_INIT | ST_EVENT | ST_STEP_DONE)))
            return FAIL(m, "fmi3SetInt32: strikes_per_return can only be set before a step or in event mode");
        if (value[i] < 1 || value[i] > STRIKE_K)
            return FAIL(m, "fmi3SetInt32: strikes_per_return = %d is outside [1, %d] (the rows of strike_records)",
                        (int)value[i], STRIKE_K);
    }
    for (size_t i = 0; i < n; i++) m->strikes_per_return = value[i];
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
    double end;
    int stopped;
    (void)noSetPrior;
    if (!CHECK(m, "fmi3DoStep", ST_STEP_DONE)) return fmi3Error;
    if (m->type != KIND_CS) return FAIL(m, "fmi3DoStep: instance is not a co-simulation instance");
    if (!dostep_args_ok(m, tc, h, eventHandlingNeeded, terminate, earlyReturn, lastSuccessfulTime)) return fmi3Error;
    end = m->time + h;
    m->strikes_filled = 0;
    for (;;) {   /* each heel strike: return early, or apply it and go on (strikes_per_return) */
        stopped = 0;
        status = cs_advance(m, end, m->cb.early_return_allowed ? &stopped : NULL);
        if (status != fmi3OK || !stopped) break;
        if (m->cb.event_mode_used) {   /* the impact: fmi3UpdateDiscreteStates */
            *earlyReturn = fmi3True;
            *eventHandlingNeeded = fmi3True;
            break;
        }
        status = cs_event(m);
        if (status != fmi3OK || m->strikes_filled >= m->strikes_per_return) {
            *earlyReturn = fmi3True;
            break;
        }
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
