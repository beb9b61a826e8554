/*
 * example_cosim.c: drive the PVPDW biped through the FMI 2.0 co-simulation calls, with the
 * model library linked directly (no FMU unzipping, no dlopen).
 *
 *     example_cosim [N_STEPS [H [PHI]]]
 *
 * runs the Table I gait (from the table's post-impact start state) with communication step
 * H (default 0.01 s) until N_STEPS heel strikes (default 10), and prints one line per heel
 * strike with the per-step descriptors:
 *
 *     step 1 t_impact_last=1.27406554243247 alpha_prev_last=0.2486345211 alpha_last=...
 *
 * PHI (rad) overrides the virtual slope angle. Log messages of the FMU go to stderr.
 * The exit code is 0 when N_STEPS heel strikes were seen, 1 on a fall, 2 on an error.
 */
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "model_vars.h" /* value references and the GUID, generated from variables.toml */

/* ------------------------------------------------------------------ callbacks */
static const char *status_name(fmi2Status s) {
    switch (s) {
    case fmi2OK: return "ok";
    case fmi2Warning: return "warning";
    case fmi2Discard: return "discard";
    case fmi2Error: return "error";
    case fmi2Fatal: return "fatal";
    case fmi2Pending: return "pending";
    default: return "?";
    }
}

/* The FMU formats nothing itself beyond its message: message is a printf format. */
static void logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status,
                   fmi2String category, fmi2String message, ...) {
    va_list ap;
    (void)env;
    fprintf(stderr, "[%s] %s %s: ", instance ? instance : "?", status_name(status),
            category ? category : "");
    va_start(ap, message);
    vfprintf(stderr, message, ap);
    va_end(ap);
    fputc('\n', stderr);
}

/* Memory callbacks that count, so the example also shows that nothing leaks. */
static long live_blocks = 0;

static void *allocate(size_t n, size_t size) {
    void *p = calloc(n, size);
    if (p) live_blocks++;
    return p;
}

static void release(void *p) {
    if (p) live_blocks--;
    free(p);
}

/* ------------------------------------------------------------------ the run */
#define CHECK(call)                                                           \
    do {                                                                      \
        fmi2Status s_ = (call);                                               \
        if (s_ > fmi2Warning) {                                               \
            fprintf(stderr, "%s returned %s\n", #call, status_name(s_));      \
            goto fail;                                                        \
        }                                                                     \
    } while (0)

int main(int argc, char **argv) {
    static const fmi2ValueReference step_vr[] = {
        VR_t_impact_last, VR_alpha_prev_last, VR_alpha_last, VR_T_last, VR_dX_last, VR_v_last,
        VR_dE_last, VR_abs_work_last, VR_SR_last, VR_impulse_x_last, VR_impulse_y_last,
        VR_liftoff_speed_last, VR_E_loss_last, VR_theta1_plus, VR_theta2_plus, VR_dtheta1_plus,
        VR_dtheta2_plus};
    static const char *step_name[] = {
        "t_impact_last", "alpha_prev_last", "alpha_last", "T_last", "dX_last", "v_last",
        "dE_last", "abs_work_last", "SR_last", "impulse_x_last", "impulse_y_last",
        "liftoff_speed_last", "E_loss_last", "theta1_plus", "theta2_plus", "dtheta1_plus",
        "dtheta2_plus"};
    enum { N_DESC = sizeof step_vr / sizeof step_vr[0] };
    const fmi2CallbackFunctions callbacks = {logger, allocate, release, NULL, NULL};
    const fmi2ValueReference count_vr = VR_step_count, phi_vr = VR_phi;
    int n_steps = argc > 1 ? atoi(argv[1]) : 10;
    double h = argc > 2 ? atof(argv[2]) : 0.01, t = 0.0, t_max;
    fmi2Integer count = 0, last = 0;
    fmi2Real desc[N_DESC];
    fmi2Component c;
    int rc = 2;

    if (n_steps < 1 || !(h > 0)) {
        fprintf(stderr, "usage: %s [N_STEPS >= 1 [H > 0 [PHI]]]\n", argv[0]);
        return 2;
    }
    t_max = 10.0 * n_steps; /* a walking step takes about 1.3 s: far more than enough */

    c = fmi2Instantiate("example", fmi2CoSimulation, MODEL_GUID, "", &callbacks, fmi2False, fmi2False);
    if (!c) {
        fprintf(stderr, "fmi2Instantiate failed\n");
        return 2;
    }
    printf("# %s %s, FMI %s co-simulation, communication step %g s\n", MODEL_IDENTIFIER_STR,
           MODEL_GUID, fmi2GetVersion(), h);
    CHECK(fmi2SetupExperiment(c, fmi2False, 0.0, t, fmi2False, 0.0));
    CHECK(fmi2EnterInitializationMode(c));
    if (argc > 3) {
        fmi2Real phi = atof(argv[3]);
        CHECK(fmi2SetReal(c, &phi_vr, 1, &phi));
    }
    CHECK(fmi2ExitInitializationMode(c));

    while (last < n_steps && t < t_max) {
        fmi2Status s = fmi2DoStep(c, t, h, fmi2True);
        if (s == fmi2Discard) { /* a fall or a non-physical impact: the log says which */
            fmi2Real t_end = t;
            fmi2GetRealStatus(c, fmi2LastSuccessfulTime, &t_end);
            printf("fell t=%.17g\n", t_end);
            rc = 1;
            break;
        }
        CHECK(s);
        t += h;
        CHECK(fmi2GetInteger(c, &count_vr, 1, &count));
        if (count != last) {
            if (count > last + 1)
                fprintf(stderr, "%d heel strikes in one communication step: use a smaller H\n",
                        (int)(count - last));
            CHECK(fmi2GetReal(c, step_vr, N_DESC, desc));
            printf("step %d", (int)count);
            for (int i = 0; i < N_DESC; i++) printf(" %s=%.17g", step_name[i], desc[i]);
            printf("\n");
            last = count;
        }
    }
    if (last >= n_steps) rc = 0;
    CHECK(fmi2Terminate(c));
    fmi2FreeInstance(c);
    printf("# memory blocks still allocated: %ld\n", live_blocks);
    return live_blocks == 0 ? rc : 2;

fail:
    fmi2FreeInstance(c);
    return 2;
}
