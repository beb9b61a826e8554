/*
 * bench_loop3.c: the benchmark's C loop for an FMI 3.0 FMU (`pvpdw bench`, row c-loop-3): it
 * dlopens the binary and walks N heel strikes with the FMI 3 calls
 * pvpdw_cosim.simulate.Simulator makes for an FMU that keeps its heel-strike records in bulk
 * (strike_records, fmu_build/fmi3_biped.c): per fmi3DoStep (of at most `horizon` s, returning
 * early after strikes_per_return = min(rows, strikes still wanted) heel strikes) one
 * fmi3GetInt32 (strike_records_filled) and, when it is not 0, one fmi3GetFloat64 of the whole
 * array; strikes_per_return is set when it changes (and back to 1 after the run). No FMU state
 * is saved.
 * Built by src/pvpdw_cosim/bench/fmi3.py with the C compiler and fmpy's FMI 3 headers.
 *
 *     bench_loop3 lib guid steps repeats warmup tol horizon vr_tol vr_u1,vr_u2 vr_x(4) x(4)
 *                 vr_count vr_rhs vr_strikes,vr_filled,vr_per_return,rows,cols
 *                                                       lists comma-separated, vr_rhs -1: none
 *
 * CPU time is clock_gettime(CLOCK_PROCESS_CPUTIME_ID) around each run (reset, initialization,
 * the steps). Prints one JSON object {"steps", "fell", "do_steps", "n_rhs", "cpu": [...],
 * "first": [...]} (counts of the last run; "first": the first heel strike's record).
 * Exit code 0: done; 1: bad arguments; 2: the library or a symbol is missing; 3: an FMI
 * call failed.
 */
#define _POSIX_C_SOURCE 200809L
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "fmi3Functions.h"

#define MAX_REC 64
#define MAX_VALUES 4096
#define MAX_REPEATS 1000

static int list(const char *s, double *out, int cap) {
    int n = 0;
    while (*s && n < cap) {
        char *end;
        out[n++] = strtod(s, &end);
        if (end == s || (*end && *end != ',')) return -1;
        s = *end ? end + 1 : end;
    }
    return *s ? -1 : n;
}

static double cpu_now(void) {
    struct timespec ts;
    clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
    return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

static void logger(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category, fmi3String message) {
    (void)env;
    if (status != fmi3OK) fprintf(stderr, "[%s] %s\n", category, message);
}

#define CHECK(call)                                                               \
    do {                                                                          \
        if ((call) > fmi3Warning) { fprintf(stderr, "bench_loop3: failed: " #call "\n"); return 3; } \
    } while (0)

static struct {
    fmi3ResetTYPE *Reset;
    fmi3SetFloat64TYPE *SetFloat64;
    fmi3SetInt32TYPE *SetInt32;
    fmi3GetFloat64TYPE *GetFloat64;
    fmi3GetInt32TYPE *GetInt32;
    fmi3EnterInitializationModeTYPE *EnterInit;
    fmi3ExitInitializationModeTYPE *ExitInit;
    fmi3DoStepTYPE *DoStep;
} F;

static struct {
    double tol, horizon, x0[4], first[MAX_REC];
    fmi3ValueReference vr_tol, vr_u[2], vr_x[4], vr_count, vr_rhs, vr_strikes, vr_filled, vr_per_return;
    int n_rec, rows, fell;
    long do_steps, steps;
} R;

/* Reset, initialize at the start state, walk n heel strikes. 0 or an exit code. */
static int walk(fmi3Instance c, long n) {
    static double rec[MAX_VALUES];
    const double u0[2] = {0, 0};
    double t = 0, t_last;
    long count = 0;
    fmi3Int32 filled, per = 1, want;
    fmi3Boolean event, terminate, early;
    CHECK(F.Reset(c));   /* strikes_per_return is 1 again */
    CHECK(F.SetFloat64(c, &R.vr_tol, 1, &R.tol, 1));
    CHECK(F.SetFloat64(c, R.vr_u, 2, u0, 2));
    CHECK(F.SetFloat64(c, R.vr_x, 4, R.x0, 4));
    CHECK(F.EnterInit(c, fmi3False, 0.0, 0.0, fmi3False, 0.0));
    CHECK(F.ExitInit(c));
    R.do_steps = 0;
    R.fell = 0;
    while (count < n) {
        want = (fmi3Int32)(n - count < R.rows ? n - count : R.rows);
        if (want != per) {
            CHECK(F.SetInt32(c, &R.vr_per_return, 1, &want, 1));
            per = want;
        }
        CHECK(F.DoStep(c, t, R.horizon, fmi3True, &event, &terminate, &early, &t_last));
        R.do_steps++;
        t = (early || terminate) ? t_last : t + R.horizon;
        CHECK(F.GetInt32(c, &R.vr_filled, 1, &filled, 1));
        if (filled > 0) {
            CHECK(F.GetFloat64(c, &R.vr_strikes, 1, rec, (size_t)R.rows * R.n_rec));
            if (count == 0) memcpy(R.first, rec, sizeof(double) * R.n_rec);
            count += filled;
        }
        if (terminate) { R.fell = 1; break; }
    }
    if (!R.fell && per != 1) {
        want = 1;
        CHECK(F.SetInt32(c, &R.vr_per_return, 1, &want, 1));
    }
    R.steps = count;
    return 0;
}

int main(int argc, char **argv) {
    double v[MAX_REC], cpu[MAX_REPEATS];
    long n_rhs = -1;
    if (argc != 15) { fprintf(stderr, "bench_loop3: needs 14 arguments (see bench_loop3.c)\n"); return 1; }
    long steps = atol(argv[3]), repeats = atol(argv[4]), warmup = atol(argv[5]);
    R.tol = atof(argv[6]);
    R.horizon = atof(argv[7]);
    R.vr_tol = (fmi3ValueReference)atol(argv[8]);
    if (steps < 1 || warmup < 0 || repeats < 1 || repeats > MAX_REPEATS || !(R.horizon > 0)) {
        fprintf(stderr, "bench_loop3: need steps >= 1, warmup >= 0, 1 <= repeats <= %d, horizon > 0\n", MAX_REPEATS);
        return 1;
    }
    if (list(argv[9], v, 2) != 2) return 1;
    for (int i = 0; i < 2; i++) R.vr_u[i] = (fmi3ValueReference)v[i];
    if (list(argv[10], v, 4) != 4) return 1;
    for (int i = 0; i < 4; i++) R.vr_x[i] = (fmi3ValueReference)v[i];
    if (list(argv[11], R.x0, 4) != 4) return 1;
    R.vr_count = (fmi3ValueReference)atol(argv[12]);
    long vr_rhs = atol(argv[13]);
    if (list(argv[14], v, 5) != 5 || v[3] < 1 || v[4] < 1 || v[4] > MAX_REC || v[3] * v[4] > MAX_VALUES) {
        fprintf(stderr, "bench_loop3: bad vr_strikes,vr_filled,vr_per_return,rows,cols\n");
        return 1;
    }
    R.vr_strikes = (fmi3ValueReference)v[0];
    R.vr_filled = (fmi3ValueReference)v[1];
    R.vr_per_return = (fmi3ValueReference)v[2];
    R.rows = (int)v[3];
    R.n_rec = (int)v[4];

    void *lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (!lib) { fprintf(stderr, "bench_loop3: %s\n", dlerror()); return 2; }
    fmi3InstantiateCoSimulationTYPE *instantiate = (fmi3InstantiateCoSimulationTYPE *)dlsym(lib, "fmi3InstantiateCoSimulation");
    fmi3FreeInstanceTYPE *free_instance = (fmi3FreeInstanceTYPE *)dlsym(lib, "fmi3FreeInstance");
    *(void **)&F.Reset = dlsym(lib, "fmi3Reset");
    *(void **)&F.SetFloat64 = dlsym(lib, "fmi3SetFloat64");
    *(void **)&F.SetInt32 = dlsym(lib, "fmi3SetInt32");
    *(void **)&F.GetFloat64 = dlsym(lib, "fmi3GetFloat64");
    *(void **)&F.GetInt32 = dlsym(lib, "fmi3GetInt32");
    *(void **)&F.EnterInit = dlsym(lib, "fmi3EnterInitializationMode");
    *(void **)&F.ExitInit = dlsym(lib, "fmi3ExitInitializationMode");
    *(void **)&F.DoStep = dlsym(lib, "fmi3DoStep");
    if (!instantiate || !free_instance || !F.Reset || !F.SetFloat64 || !F.SetInt32 || !F.GetFloat64 || !F.GetInt32 ||
        !F.EnterInit || !F.ExitInit || !F.DoStep) {
        fprintf(stderr, "bench_loop3: %s lacks an FMI 3 function\n", argv[1]);
        return 2;
    }
    /* event mode not used, early return allowed: as the Simulator instantiates */
    fmi3Instance c = instantiate("bench", argv[2], "", fmi3False, fmi3False, fmi3False, fmi3True, NULL, 0,
                                 NULL, logger, NULL);
    if (!c) { fprintf(stderr, "bench_loop3: fmi3InstantiateCoSimulation failed\n"); return 3; }
    int rc;
    if (warmup > 0 && (rc = walk(c, warmup)) != 0) return rc;
    for (long r = 0; r < repeats; r++) {
        double c0 = cpu_now();
        if ((rc = walk(c, steps)) != 0) return rc;
        cpu[r] = cpu_now() - c0;
        if (vr_rhs >= 0) {   /* the counter (since initialization), read after the clock stopped */
            fmi3ValueReference vr = (fmi3ValueReference)vr_rhs;
            fmi3Int32 rhs;
            if (F.GetInt32(c, &vr, 1, &rhs, 1) > fmi3Warning) return 3;
            n_rhs = rhs;
        }
        if (R.fell) { repeats = r + 1; break; }
    }
    printf("{\"steps\": %ld, \"fell\": %d, \"do_steps\": %ld, \"n_rhs\": %ld, \"cpu\": [", R.steps, R.fell,
           R.do_steps, n_rhs);
    for (long r = 0; r < repeats; r++) printf("%s%.9g", r ? ", " : "", cpu[r]);
    printf("], \"first\": [");
    for (int i = 0; i < R.n_rec; i++) printf("%s%.17g", i ? ", " : "", R.first[i]);
    printf("]}\n");
    free_instance(c);
    return 0;
}
