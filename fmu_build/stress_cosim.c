/*
 * stress_cosim.c: memory and isolation checks of the FMI layer, linked to the model library.
 * Built with -DPVPDW_BUILD_STRESS=ON; run by tests/test_memcheck.py (under valgrind and with
 * AddressSanitizer) and by src/pvpdw_cosim/export/memcheck.sh.
 *
 *     stress_cosim cycles N     N instantiate / initialize / simulate / free cycles, each with a
 *                               co-simulation and a model-exchange instance, FMU-state round
 *                               trips, refused calls and a wrong-GUID instantiation
 *     stress_cosim pair         two co-simulation instances in one thread, stepped in turn
 *     stress_cosim threads N    N instances, one per thread, all walking at the same time
 *
 * Every result is compared bit for bit with the same run on a lone instance, and every memory
 * block the FMU allocated must have been freed at the end. Exit code 0: all checks passed.
 */
#include <math.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "model_vars.h"

/* ------------------------------------------------------------------ callbacks */
static pthread_mutex_t lock = PTHREAD_MUTEX_INITIALIZER;
static long live_blocks = 0, n_errors_logged = 0;
static int verbose = 0; /* PVPDW_STRESS_VERBOSE=1: print every log message */

static void *allocate(size_t n, size_t size) {
    void *p = calloc(n, size);
    if (p) {
        pthread_mutex_lock(&lock);
        live_blocks++;
        pthread_mutex_unlock(&lock);
    }
    return p;
}

static void release(void *p) {
    if (p) {
        pthread_mutex_lock(&lock);
        live_blocks--;
        pthread_mutex_unlock(&lock);
    }
    free(p);
}

static void logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status,
                   fmi2String category, fmi2String message, ...) {
    char buf[1024];
    va_list ap;
    (void)env;
    va_start(ap, message);
    vsnprintf(buf, sizeof buf, message, ap);
    va_end(ap);
    pthread_mutex_lock(&lock);
    if (status == fmi2Error) n_errors_logged++;
    if (verbose)
        fprintf(stderr, "[%s] %d %s: %s\n", instance ? instance : "?", (int)status, category, buf);
    pthread_mutex_unlock(&lock);
}

static const fmi2CallbackFunctions callbacks = {logger, allocate, release, NULL, NULL};

static int failures = 0;
#define EXPECT(cond, ...)                                                      \
    do {                                                                       \
        if (!(cond)) {                                                         \
            pthread_mutex_lock(&lock);                                         \
            failures++;                                                        \
            fprintf(stderr, "FAILED %s:%d: %s: ", __FILE__, __LINE__, #cond);  \
            fprintf(stderr, __VA_ARGS__);                                      \
            fputc('\n', stderr);                                               \
            pthread_mutex_unlock(&lock);                                       \
        }                                                                      \
    } while (0)
#define OK(call) EXPECT((call) == fmi2OK, "%s", #call)

/* ------------------------------------------------------------------ one walk */
#define MAX_STEPS 16
typedef struct {
    int n, fell;
    double t_end;
    double t[MAX_STEPS], alpha[MAX_STEPS], T[MAX_STEPS], dX[MAX_STEPS], SR[MAX_STEPS];
} Walk;

typedef struct {
    fmi2Component c;
    double t, h;
    int target, done;
    fmi2Integer last;
    Walk w;
} Walker;

static int walker_start(Walker *k, const char *name, double phi, int n_steps, double h) {
    const fmi2ValueReference vr = VR_phi;
    memset(k, 0, sizeof *k);
    k->h = h;
    k->target = n_steps;
    k->c = fmi2Instantiate(name, fmi2CoSimulation, MODEL_GUID, "", &callbacks, fmi2False, fmi2False);
    EXPECT(k->c != NULL, "instantiate %s", name);
    if (!k->c) return 1;
    OK(fmi2SetupExperiment(k->c, fmi2False, 0, 0.0, fmi2False, 0));
    OK(fmi2EnterInitializationMode(k->c));
    OK(fmi2SetReal(k->c, &vr, 1, &phi));
    OK(fmi2ExitInitializationMode(k->c));
    return 0;
}

/* One communication step; records a heel strike when there was one. Returns 1 when done. */
static int walker_step(Walker *k) {
    static const fmi2ValueReference count_vr = VR_step_count;
    static const fmi2ValueReference vr[] = {VR_t_impact_last, VR_alpha_last, VR_T_last, VR_dX_last, VR_SR_last};
    fmi2Integer count;
    fmi2Status s;
    if (k->done) return 1;
    s = fmi2DoStep(k->c, k->t, k->h, fmi2True);
    if (s == fmi2Discard) {
        k->w.fell = 1;
        fmi2GetRealStatus(k->c, fmi2LastSuccessfulTime, &k->w.t_end);
        k->done = 1;
        return 1;
    }
    EXPECT(s == fmi2OK, "doStep at t = %g", k->t);
    if (s != fmi2OK) { k->done = 1; return 1; }
    k->t += k->h;
    k->w.t_end = k->t;
    OK(fmi2GetInteger(k->c, &count_vr, 1, &count));
    if (count != k->last && k->w.n < MAX_STEPS) {
        double v[5];
        OK(fmi2GetReal(k->c, vr, 5, v));
        k->w.t[k->w.n] = v[0]; k->w.alpha[k->w.n] = v[1]; k->w.T[k->w.n] = v[2];
        k->w.dX[k->w.n] = v[3]; k->w.SR[k->w.n] = v[4];
        k->w.n++;
        k->last = count;
    }
    if (k->w.n >= k->target || k->t > 3.0 * k->target) k->done = 1;
    return k->done;
}

static void walker_end(Walker *k) {
    if (!k->c) return;
    OK(fmi2Terminate(k->c));
    fmi2FreeInstance(k->c);
    k->c = NULL;
}

static Walk walk_alone(double phi, int n_steps, double h) {
    Walker k;
    if (walker_start(&k, "alone", phi, n_steps, h) == 0) {
        while (!walker_step(&k)) {}
        walker_end(&k);
    }
    return k.w;
}

static int same_walk(const Walk *a, const Walk *b) {
    return a->n == b->n && a->fell == b->fell && memcmp(&a->t_end, &b->t_end, sizeof a->t_end) == 0 &&
           memcmp(a->t, b->t, sizeof a->t) == 0 && memcmp(a->alpha, b->alpha, sizeof a->alpha) == 0 &&
           memcmp(a->T, b->T, sizeof a->T) == 0 && memcmp(a->dX, b->dX, sizeof a->dX) == 0 &&
           memcmp(a->SR, b->SR, sizeof a->SR) == 0;
}

static void print_walk(const char *label, const Walk *w) {
    printf("%s n=%d fell=%d", label, w->n, w->fell);
    if (w->n) printf(" t_first=%.17g t_last=%.17g alpha_last=%.17g", w->t[0], w->t[w->n - 1], w->alpha[w->n - 1]);
    printf("\n");
}

/* ------------------------------------------------------------------ cycles */
static void me_cycle(int k) {
    fmi2Component c = fmi2Instantiate("me", fmi2ModelExchange, MODEL_GUID, "", &callbacks, fmi2False, k % 2);
    fmi2EventInfo info;
    fmi2Real x[N_STATES], dx[N_STATES], z[N_INDICATORS], t = 0, dt = 0.01, dv;
    fmi2Boolean enter, term;
    const fmi2ValueReference unknown = VR_der_dtheta1, known = VR_theta1;
    const fmi2Real seed = 1.0;
    EXPECT(c != NULL, "ME instantiate");
    if (!c) return;
    OK(fmi2SetupExperiment(c, fmi2True, 1e-8, 0.0, fmi2False, 0));
    OK(fmi2EnterInitializationMode(c));
    OK(fmi2ExitInitializationMode(c));
    OK(fmi2NewDiscreteStates(c, &info));
    OK(fmi2EnterContinuousTimeMode(c));
    for (int i = 0; i < 50; i++) { /* explicit Euler, enough to touch every ME call */
        OK(fmi2GetContinuousStates(c, x, N_STATES));
        OK(fmi2GetDerivatives(c, dx, N_STATES));
        for (int j = 0; j < N_STATES; j++) x[j] += dt * dx[j];
        t += dt;
        OK(fmi2SetTime(c, t));
        OK(fmi2SetContinuousStates(c, x, N_STATES));
        OK(fmi2GetEventIndicators(c, z, N_INDICATORS));
        OK(fmi2CompletedIntegratorStep(c, fmi2True, &enter, &term));
    }
    OK(fmi2GetDirectionalDerivative(c, &unknown, 1, &known, 1, &seed, &dv));
    EXPECT(isfinite(dv), "directional derivative %g", dv);
    OK(fmi2EnterEventMode(c));
    OK(fmi2NewDiscreteStates(c, &info));
    OK(fmi2Terminate(c));
    fmi2FreeInstance(c);
}

static void cs_cycle(int k) {
    static const fmi2String cats[] = {"logEvents", "logStatusError"};
    const fmi2ValueReference phi_vr = VR_phi, tol_vr = VR_tol, y_vr = VR_y_hip, count_vr = VR_step_count;
    const fmi2Real phi = 0.01 + 1e-4 * (k % 5), tol = 1e-9;
    fmi2Component c = fmi2Instantiate("cycle", fmi2CoSimulation, MODEL_GUID, "", &callbacks, fmi2False, k % 2);
    fmi2FMUstate s1 = NULL, s2 = NULL;
    fmi2Real t = 0, h = 0.05, y1, y2, y3, bad = NAN, count_real = -1, tol_used = 0;
    fmi2Integer count = 0, not_int = 0;
    size_t size = 0;
    fmi2Byte *bytes;
    long errors_before;
    EXPECT(c != NULL, "CS instantiate");
    if (!c) return;
    OK(fmi2SetDebugLogging(c, k % 2, 2, cats));
    OK(fmi2SetupExperiment(c, fmi2False, 0, 0.0, fmi2True, 10.0));
    OK(fmi2SetReal(c, &tol_vr, 1, &tol));
    OK(fmi2EnterInitializationMode(c));
    OK(fmi2SetReal(c, &phi_vr, 1, &phi));
    OK(fmi2ExitInitializationMode(c));
    while (t < 1.5 - 1e-9) { /* through the first heel strike */
        OK(fmi2DoStep(c, t, h, fmi2True));
        t += h;
    }
    OK(fmi2GetInteger(c, &count_vr, 1, &count));
    EXPECT(count == 1, "%d heel strikes by t = 1.5 s", (int)count);
    OK(fmi2GetReal(c, &count_vr, 1, &count_real)); /* any variable reads as a Real */
    EXPECT(count_real == 1.0, "step_count read as a Real: %g", count_real);
    /* FMU state: save, step, restore, step again: the same result */
    OK(fmi2GetFMUstate(c, &s1));
    OK(fmi2DoStep(c, t, h, fmi2True));
    OK(fmi2GetReal(c, &y_vr, 1, &y1));
    OK(fmi2SetFMUstate(c, s1));
    OK(fmi2DoStep(c, t, h, fmi2True));
    OK(fmi2GetReal(c, &y_vr, 1, &y2));
    EXPECT(y1 == y2, "restored state gives %.17g, then %.17g", y1, y2);
    /* serialized round trip */
    OK(fmi2SerializedFMUstateSize(c, s1, &size));
    bytes = (fmi2Byte *)malloc(size);
    OK(fmi2SerializeFMUstate(c, s1, bytes, size));
    OK(fmi2DeSerializeFMUstate(c, bytes, size, &s2));
    bytes[size / 2] ^= 0x5a; /* a corrupted copy must be refused */
    EXPECT(fmi2DeSerializeFMUstate(c, bytes, size, &s2) == fmi2Error, "corrupted bytes accepted");
    free(bytes);
    OK(fmi2SetFMUstate(c, s2));
    OK(fmi2DoStep(c, t, h, fmi2True));
    OK(fmi2GetReal(c, &y_vr, 1, &y3));
    EXPECT(y1 == y3, "deserialized state gives %.17g, not %.17g", y3, y1);
    OK(fmi2FreeFMUstate(c, &s1));
    OK(fmi2FreeFMUstate(c, &s2));
    /* refused calls are errors with a message and change nothing */
    errors_before = n_errors_logged;
    EXPECT(fmi2SetReal(c, &phi_vr, 1, &phi) == fmi2Error, "phi set after initialization");
    EXPECT(fmi2DoStep(c, t + 1.0, h, fmi2True) == fmi2Error, "doStep from the wrong time");
    EXPECT(fmi2DoStep(c, t, 0.0, fmi2True) == fmi2Error, "a zero-length doStep accepted");
    EXPECT(fmi2GetInteger(c, &tol_vr, 1, &not_int) == fmi2Error, "a Real read as an Integer");
    OK(fmi2DoStep(c, t + h, h, fmi2True));
    pthread_mutex_lock(&lock);
    EXPECT(n_errors_logged == errors_before + 4, "%ld error messages for 4 errors", n_errors_logged - errors_before);
    pthread_mutex_unlock(&lock);
    /* reset and a second, shorter run on the same instance */
    OK(fmi2Reset(c));
    EXPECT(fmi2SetReal(c, &tol_vr, 1, &bad) == fmi2Error, "NaN tolerance accepted");
    /* the importer's tolerance, clamped to tol's range, is used: reset cleared the set tol */
    EXPECT(fmi2SetupExperiment(c, fmi2True, 1.0, 0.0, fmi2False, 0) == fmi2Warning, "tolerance 1 not clamped");
    OK(fmi2EnterInitializationMode(c));
    OK(fmi2ExitInitializationMode(c));
    OK(fmi2GetReal(c, &tol_vr, 1, &tol_used));
    EXPECT(tol_used == 1e-2, "tolerance after reset %g, not the clamped 1e-2", tol_used);
    OK(fmi2DoStep(c, 0.0, 0.3, fmi2False));
    OK(fmi2Terminate(c));
    fmi2FreeInstance(c);
}

static int cycles(int n) {
    for (int k = 0; k < n; k++) {
        cs_cycle(k);
        me_cycle(k);
        if (k % 10 == 0) { /* a wrong GUID: NULL and an error message */
            long before = n_errors_logged;
            fmi2Component c = fmi2Instantiate("wrong", fmi2CoSimulation, "{not-this-model}", "", &callbacks, fmi2False, fmi2False);
            EXPECT(c == NULL, "wrong GUID accepted");
            EXPECT(n_errors_logged == before + 1, "no message for a wrong GUID");
            if (c) fmi2FreeInstance(c);
        }
    }
    printf("cycles %d\n", n);
    return 0;
}

/* ------------------------------------------------------------------ isolation */
static int pair(void) {
    const double phi_a = 0.01, phi_b = 0.011, h = 0.01;
    Walk lone_a = walk_alone(phi_a, 10, h), lone_b = walk_alone(phi_b, 10, h);
    Walker a, b;
    walker_start(&a, "a", phi_a, 10, h);
    walker_start(&b, "b", phi_b, 10, h);
    while (!(a.done && b.done)) {
        walker_step(&a);
        walker_step(&b);
    }
    walker_end(&a);
    walker_end(&b);
    print_walk("lone_a", &lone_a);
    print_walk("pair_a", &a.w);
    print_walk("lone_b", &lone_b);
    print_walk("pair_b", &b.w);
    EXPECT(lone_a.n == 10 && lone_b.n == 10, "lone runs took %d and %d steps", lone_a.n, lone_b.n);
    EXPECT(same_walk(&a.w, &lone_a), "instance a differs from its lone run");
    EXPECT(same_walk(&b.w, &lone_b), "instance b differs from its lone run");
    EXPECT(!same_walk(&lone_a, &lone_b), "the two parameter sets gave the same walk");
    return 0;
}

typedef struct {
    int id, repeat;
    double phi;
    Walk w[4];
    pthread_barrier_t *barrier;
} ThreadJob;

static void *thread_main(void *arg) {
    ThreadJob *job = (ThreadJob *)arg;
    char name[32];
    snprintf(name, sizeof name, "thread%d", job->id);
    pthread_barrier_wait(job->barrier);
    for (int r = 0; r < job->repeat; r++) {
        Walker k;
        if (walker_start(&k, name, job->phi, 10, 0.01) == 0) {
            while (!walker_step(&k)) {}
            walker_end(&k);
        }
        job->w[r] = k.w;
    }
    return NULL;
}

static int threads(int n) {
    enum { REPEAT = 3 };
    ThreadJob *jobs = (ThreadJob *)calloc((size_t)n, sizeof *jobs);
    pthread_t *tid = (pthread_t *)calloc((size_t)n, sizeof *tid);
    Walk *lone = (Walk *)calloc((size_t)n, sizeof *lone);
    pthread_barrier_t barrier;
    int mismatches = 0;
    for (int i = 0; i < n; i++) lone[i] = walk_alone(0.009 + 3e-4 * (i % 8), 10, 0.01);
    pthread_barrier_init(&barrier, NULL, (unsigned)n);
    for (int i = 0; i < n; i++) {
        jobs[i].id = i;
        jobs[i].repeat = REPEAT;
        jobs[i].phi = 0.009 + 3e-4 * (i % 8);
        jobs[i].barrier = &barrier;
        EXPECT(pthread_create(&tid[i], NULL, thread_main, &jobs[i]) == 0, "pthread_create %d", i);
    }
    for (int i = 0; i < n; i++) pthread_join(tid[i], NULL);
    pthread_barrier_destroy(&barrier);
    for (int i = 0; i < n; i++)
        for (int r = 0; r < REPEAT; r++)
            if (!same_walk(&jobs[i].w[r], &lone[i])) {
                mismatches++;
                print_walk("lone", &lone[i]);
                print_walk("thread", &jobs[i].w[r]);
            }
    EXPECT(mismatches == 0, "%d of %d threaded runs differ from their lone runs", mismatches, n * REPEAT);
    EXPECT(n < 2 || !same_walk(&lone[0], &lone[1]), "different parameters gave the same walk");
    printf("threads %d runs %d mismatches %d\n", n, n * REPEAT, mismatches);
    free(jobs);
    free(tid);
    free(lone);
    return 0;
}

/* ------------------------------------------------------------------ main */
int main(int argc, char **argv) {
    const char *mode = argc > 1 ? argv[1] : "";
    int n = argc > 2 ? atoi(argv[2]) : 0;
    verbose = getenv("PVPDW_STRESS_VERBOSE") != NULL;
    if (strcmp(mode, "cycles") == 0 && n > 0) cycles(n);
    else if (strcmp(mode, "pair") == 0) pair();
    else if (strcmp(mode, "threads") == 0 && n > 0) threads(n);
    else {
        fprintf(stderr, "usage: %s cycles N | pair | threads N\n", argv[0]);
        return 2;
    }
    EXPECT(live_blocks == 0, "%ld memory blocks of the FMU not freed", live_blocks);
    printf("live_blocks %ld failures %d\n", live_blocks, failures);
    return failures ? 1 : 0;
}
