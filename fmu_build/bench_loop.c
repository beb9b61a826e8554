/*
 * bench_loop.c: the benchmark's C loop (`pvpdw bench`, row c-loop). It dlopens an FMU's
 * binary and walks N heel-strike-to-heel-strike steps through the co-simulation interface
 * with the FMI calls pvpdw_cosim.simulate.Simulator.run makes, and times each run.
 * Built with -DPVPDW_BUILD_BENCH=ON (src/pvpdw_cosim/bench/native.py builds and runs it).
 *
 *     bench_loop NAME=VALUE ...      lists are comma-separated; every name is required
 *
 *   lib, guid             the FMU's shared library and its GUID
 *   steps, repeats        heel strikes per run, timed runs
 *   warmup                heel strikes of one untimed run first (0: none)
 *   tol                   the FMU's solver tolerance (parameter `tol`)
 *   first_comm_step, comm_step_fraction, min_comm_step
 *                         the gait-following communication step: the first is
 *                         first_comm_step, then comm_step_fraction of the last step period,
 *                         at least min_comm_step (the Simulator's rule: the caller passes
 *                         simulate.py's constants, so there is one definition of it)
 *   vr_tol, vr_u, vr_x    value references of `tol`, the two inputs, the four states
 *   x                     the post-impact start state (four numbers)
 *   vr_count              value reference of `step_count`
 *   vr_rhs                the Integer output counting RHS evaluations (-1: none)
 *   vr_rec, i_T           the per-step record read at each heel strike; index of T in it
 *
 * A communication step that holds two heel strikes is redone in halves from the FMU state
 * saved before it (as the Simulator does). CPU time is clock_gettime(CLOCK_PROCESS_CPUTIME_ID)
 * around each run (reset, initialization and the steps); the RHS counter is read after the
 * clock stops, and the work a rollback undoes is added back. Prints one JSON object:
 * {"steps", "fell", "do_steps", "redo", "n_rhs", "cpu": [...], "wall": [...], "first": [...],
 * "x_end": [...]} (counts of the last run; "first": the first heel strike's record).
 * Exit code 0: done; 1: bad arguments; 2: the library or a symbol is missing; 3: an FMI call
 * failed.
 *
 *     bench_loop rhs NAME=VALUE ...   the floor: the generated right-hand side alone
 *
 *   calls, repeats        calls of pvpdw_ode per timed run, timed runs
 *   x, u, p               its arguments (the full state with the quadratures, the inputs, the
 *                         parameter vector), comma-separated
 *
 *     bench_loop rk8 NAME=VALUE ...   the floor: a fixed-step 8th-order Runge-Kutta loop
 *
 *   stances, repeats      stance phases per timed run, timed runs
 *   steps, T              fixed steps per stance phase, its duration (s)
 *   x, u, p               as for rhs; x is the start of every stance phase
 *
 * DOP853's 8th-order formula (cosim_solver.c's coefficients and stage code) without error
 * control, event location or dense output: per stance f(x0) once, then `steps` steps of 12
 * evaluations (11 stages and f at the new point). After the timed runs the same stance is
 * walked with 16 x the steps, as the reference its end state is judged against. Prints
 * {"stances", "n_rhs" (per stance), "cpu": [seconds per stance, per run], "x_end", "x_ref"}.
 *
 * The program is linked with the generated model C (pvpdw_model.c, compiled as the FMU's
 * library is), so both modes time the very function the FMU's solver calls, without the
 * FMU's solver around it. rhs prints {"calls", "cpu": [seconds per call, per run], "xdot"}.
 */
#define _POSIX_C_SOURCE 200809L
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "fmi2Functions.h"
#include "pvpdw_model.h"

/* the FMU's Runge-Kutta coefficients and stage code, for the fixed-step floor (rk8) */
#define SOLVER_API static
#if defined(__GNUC__)
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wunused-function"
#endif
#include "cosim_solver.c"
#if defined(__GNUC__)
#pragma GCC diagnostic pop
#endif

#define MAX_REC 64
#define MAX_REPEATS 1000

/* ------------------------------------------------------------------ arguments */
static int n_args;
static char **args;

static const char *arg(const char *name) {
    size_t n = strlen(name);
    for (int i = 0; i < n_args; i++)
        if (strncmp(args[i], name, n) == 0 && args[i][n] == '=') return args[i] + n + 1;
    fprintf(stderr, "bench_loop: missing argument %s=...\n", name);
    exit(1);
}

static double arg_real(const char *name) {
    char *end;
    const char *s = arg(name);
    double v = strtod(s, &end);
    if (end == s || *end) { fprintf(stderr, "bench_loop: %s=%s is not a number\n", name, s); exit(1); }
    return v;
}

static long arg_int(const char *name) {
    char *end;
    const char *s = arg(name);
    long v = strtol(s, &end, 10);
    if (end == s || *end) { fprintf(stderr, "bench_loop: %s=%s is not an integer\n", name, s); exit(1); }
    return v;
}

/* A comma-separated list of at most `cap` numbers; returns how many. */
static int arg_list(const char *name, double *out, int cap) {
    const char *s = arg(name);
    int n = 0;
    while (*s) {
        char *end;
        if (n == cap) { fprintf(stderr, "bench_loop: %s has more than %d entries\n", name, cap); exit(1); }
        out[n++] = strtod(s, &end);
        if (end == s || (*end && *end != ',')) { fprintf(stderr, "bench_loop: bad list %s\n", name); exit(1); }
        s = *end ? end + 1 : end;
    }
    return n;
}

static int arg_vrs(const char *name, fmi2ValueReference *out, int cap, int need) {
    double v[MAX_REC];
    int n = arg_list(name, v, cap < MAX_REC ? cap : MAX_REC);
    if (need >= 0 && n != need) { fprintf(stderr, "bench_loop: %s needs %d entries\n", name, need); exit(1); }
    for (int i = 0; i < n; i++) out[i] = (fmi2ValueReference)v[i];
    return n;
}

/* ------------------------------------------------------------------ the FMU */
static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                   fmi2String category, fmi2String message, ...) {
    (void)env; (void)name;
    if (status != fmi2OK) fprintf(stderr, "[%s] %s\n", category, message);
}

static double now(clockid_t id) {
    struct timespec ts;
    clock_gettime(id, &ts);
    return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

static struct {
    fmi2InstantiateTYPE *Instantiate;
    fmi2FreeInstanceTYPE *FreeInstance;
    fmi2SetupExperimentTYPE *SetupExperiment;
    fmi2EnterInitializationModeTYPE *EnterInitializationMode;
    fmi2ExitInitializationModeTYPE *ExitInitializationMode;
    fmi2ResetTYPE *Reset;
    fmi2SetRealTYPE *SetReal;
    fmi2GetRealTYPE *GetReal;
    fmi2GetIntegerTYPE *GetInteger;
    fmi2DoStepTYPE *DoStep;
    fmi2GetFMUstateTYPE *GetFMUstate;
    fmi2SetFMUstateTYPE *SetFMUstate;
    fmi2FreeFMUstateTYPE *FreeFMUstate;
} F;

#define SYM(name)                                                             \
    do {                                                                      \
        *(void **)&F.name = dlsym(lib, "fmi2" #name);                         \
        if (!F.name) { fprintf(stderr, "bench_loop: no fmi2" #name "\n"); return 2; } \
    } while (0)
#define CHECK(call)                                                           \
    do {                                                                      \
        if ((call) > fmi2Warning) { fprintf(stderr, "bench_loop: failed: " #call "\n"); return 3; } \
    } while (0)

/* What one run needs and what it leaves. */
static struct {
    double tol, first_comm_step, comm_step_fraction, min_comm_step, x0[4];
    fmi2ValueReference vr_tol, vr_u[2], vr_x[4], vr_count, vr_rhs, vr_rec[MAX_REC];
    int has_rhs, n_rec, i_T;
    /* results of the last run */
    long do_steps, redo, steps, lost;
    int fell;
    double first[MAX_REC], x_end[4];
} R;

/* Reset, initialize at the start state, walk n heel strikes. 0 or an exit code. */
static int walk(fmi2Component c, long n, int reset) {
    const double u0[2] = {0, 0};
    double t = 0, h_gait = R.first_comm_step, rec[MAX_REC];
    fmi2Integer count = 0, newc, rhs_now, rhs_back;
    fmi2FMUstate saved = NULL;
    long lost = 0;
    if (reset) CHECK(F.Reset(c));
    CHECK(F.SetReal(c, &R.vr_tol, 1, &R.tol));
    CHECK(F.SetReal(c, R.vr_u, 2, u0));
    CHECK(F.SetReal(c, R.vr_x, 4, R.x0));
    CHECK(F.SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0));
    CHECK(F.EnterInitializationMode(c));
    CHECK(F.ExitInitializationMode(c));
    R.do_steps = R.redo = 0;
    R.fell = 0;
    while (count < n) {
        double h = h_gait;
        CHECK(F.GetFMUstate(c, &saved));
        fmi2Status st = F.DoStep(c, t, h, fmi2True);
        R.do_steps++;
        if (st == fmi2Discard) { R.fell = 1; break; }
        if (st > fmi2Warning) { fprintf(stderr, "bench_loop: fmi2DoStep failed\n"); return 3; }
        t += h;
        CHECK(F.GetInteger(c, &R.vr_count, 1, &newc));
        if (newc > count + 1) { /* two heel strikes in one communication step: redo in halves */
            if (R.has_rhs) CHECK(F.GetInteger(c, &R.vr_rhs, 1, &rhs_now));
            CHECK(F.SetFMUstate(c, saved));
            if (R.has_rhs) {
                CHECK(F.GetInteger(c, &R.vr_rhs, 1, &rhs_back));
                lost += rhs_now - rhs_back;
            }
            t -= h;
            h_gait = h / 2;
            R.redo++;
            continue;
        }
        if (newc > count) {
            CHECK(F.GetReal(c, R.vr_rec, R.n_rec, rec));
            if (count == 0) memcpy(R.first, rec, sizeof(double) * R.n_rec);
            count = newc;
            h_gait = R.comm_step_fraction * rec[R.i_T];
            if (h_gait < R.min_comm_step) h_gait = R.min_comm_step;
        }
    }
    CHECK(F.GetReal(c, R.vr_x, 4, R.x_end));
    F.FreeFMUstate(c, &saved);
    R.steps = count;
    R.lost = lost;
    return 0;
}

static void print_list(const char *name, const double *v, int n, const char *fmt) {
    printf(", \"%s\": [", name);
    for (int i = 0; i < n; i++) {
        if (i) printf(", ");
        printf(fmt, v[i]);
    }
    printf("]");
}


/* ------------------------------------------------------------------ the floor */
/* CPU seconds per call of the generated right-hand side, `repeats` runs of `calls` calls. */
static int rhs_floor(void) {
    double x[MAX_REC], u[MAX_REC], p[MAX_REC], xdot[MAX_REC];
    static double cpu[MAX_REPEATS];
    long calls = arg_int("calls");
    int repeats = (int)arg_int("repeats");
    int nx = arg_list("x", x, MAX_REC), nu = arg_list("u", u, MAX_REC), np = arg_list("p", p, MAX_REC);
    const casadi_int *sp[3] = {pvpdw_ode_sparsity_in(0), pvpdw_ode_sparsity_in(1), pvpdw_ode_sparsity_in(2)};
    if (calls < 1 || repeats < 1 || repeats > MAX_REPEATS) {
        fprintf(stderr, "bench_loop: need calls >= 1, 1 <= repeats <= %d\n", MAX_REPEATS);
        return 1;
    }
    if (sp[0][0] != nx || sp[1][0] != nu || sp[2][0] != np) { /* dense column vectors: nrow first */
        fprintf(stderr, "bench_loop: pvpdw_ode takes x, u, p of %d, %d, %d entries, not %d, %d, %d\n",
                (int)sp[0][0], (int)sp[1][0], (int)sp[2][0], nx, nu, np);
        return 1;
    }
    const double *arg[pvpdw_ode_SZ_ARG] = {x, u, p};
    double *res[pvpdw_ode_SZ_RES] = {xdot};
    double w[pvpdw_ode_SZ_W > 0 ? pvpdw_ode_SZ_W : 1];
    casadi_int iw[pvpdw_ode_SZ_IW > 0 ? pvpdw_ode_SZ_IW : 1];
    volatile double sink = 0;   /* the results are used: no call can be dropped */
    pvpdw_ode(arg, res, iw, w, 0);   /* warm-up */
    for (int r = 0; r < repeats; r++) {
        double c0 = now(CLOCK_PROCESS_CPUTIME_ID);
        for (long i = 0; i < calls; i++) {
            pvpdw_ode(arg, res, iw, w, 0);
            sink += xdot[0];
        }
        cpu[r] = (now(CLOCK_PROCESS_CPUTIME_ID) - c0) / calls;
    }
    (void)sink;
    printf("{\"calls\": %ld", calls);
    print_list("cpu", cpu, repeats, "%.9g");
    print_list("xdot", xdot, nx, "%.17g");
    printf("}\n");
    return 0;
}

/* The generated RHS as the solver's callback, on fixed inputs and parameters. */
typedef struct { const double *u, *p; } Fixed;

static void fixed_rhs(void *ctx, const double *x, double *xdot) {
    const Fixed *c = ctx;
    const double *arg[pvpdw_ode_SZ_ARG] = {x, c->u, c->p};
    double *res[pvpdw_ode_SZ_RES] = {xdot};
    double w[pvpdw_ode_SZ_W > 0 ? pvpdw_ode_SZ_W : 1];
    casadi_int iw[pvpdw_ode_SZ_IW > 0 ? pvpdw_ode_SZ_IW : 1];
    pvpdw_ode(arg, res, iw, w, 0);
}

/* One stance phase of `n` fixed DOP853 steps over [0, T] from x0 into x (RHS calls added
 * to *n_rhs). */
static void rk8_stance(const OdeProblem *pb, const double *x0, double T, long n, double *x, long *n_rhs) {
    double k[13][SOLVER_NX], xs[SOLVER_NX], x1[SOLVER_NX], h = T / n;
    memcpy(x, x0, sizeof xs);
    pb->rhs(pb->ctx, x, k[0]);
    for (long i = 0; i < n; i++) {
        memcpy(xs, x, sizeof xs);
        for (int s = 1; s <= 11; s++) {
            stage_point(x, h, &DOP_A[s], k, SOLVER_NE, xs);
            pb->rhs(pb->ctx, xs, k[s]);
        }
        stage_point(x, h, &DOP_A[12], k, SOLVER_NX, x1);
        memcpy(x, x1, sizeof x1);
        pb->rhs(pb->ctx, x, k[0]);   /* f at the new point: the next step's first stage */
    }
    *n_rhs += 1 + 12 * n;
}

static int rk8_floor(void) {
    double x0[MAX_REC], u[MAX_REC], p[MAX_REC], x[SOLVER_NX], ref[SOLVER_NX];
    static double cpu[MAX_REPEATS];
    long stances = arg_int("stances"), steps = arg_int("steps"), n_rhs = 0;
    int repeats = (int)arg_int("repeats");
    double T = arg_real("T");
    int nx = arg_list("x", x0, MAX_REC);
    arg_list("u", u, MAX_REC);
    arg_list("p", p, MAX_REC);
    if (stances < 1 || steps < 1 || repeats < 1 || repeats > MAX_REPEATS || !(T > 0) || nx != SOLVER_NX) {
        fprintf(stderr, "bench_loop: rk8 needs stances, steps >= 1, 1 <= repeats <= %d, T > 0, "
                "x of %d entries\n", MAX_REPEATS, SOLVER_NX);
        return 1;
    }
    Fixed ctx = {u, p};
    OdeProblem pb = {&ctx, fixed_rhs, NULL, NULL, NULL, NULL};
    for (int r = 0; r < repeats; r++) {
        double c0 = now(CLOCK_PROCESS_CPUTIME_ID);
        n_rhs = 0;
        for (long i = 0; i < stances; i++) rk8_stance(&pb, x0, T, steps, x, &n_rhs);
        cpu[r] = (now(CLOCK_PROCESS_CPUTIME_ID) - c0) / stances;
    }
    long ref_rhs = 0;
    rk8_stance(&pb, x0, T, 16 * steps, ref, &ref_rhs);
    printf("{\"stances\": %ld, \"n_rhs\": %.17g", stances, (double)n_rhs / stances);
    print_list("cpu", cpu, repeats, "%.9g");
    print_list("x_end", x, SOLVER_NX, "%.17g");
    print_list("x_ref", ref, SOLVER_NX, "%.17g");
    printf("}\n");
    return 0;
}

int main(int argc, char **argv) {
    n_args = argc - 1;
    args = argv + 1;
    if (n_args > 0 && (strcmp(args[0], "rhs") == 0 || strcmp(args[0], "rk8") == 0)) {
        int rk8 = strcmp(args[0], "rk8") == 0;
        n_args--;
        args++;
        return rk8 ? rk8_floor() : rhs_floor();
    }
    const char *path = arg("lib"), *guid = arg("guid");
    long n_steps = arg_int("steps"), warmup = arg_int("warmup"), vr_rhs = arg_int("vr_rhs");
    int repeats = (int)arg_int("repeats");
    double x0[MAX_REC];
    if (n_steps < 1 || warmup < 0 || repeats < 1 || repeats > MAX_REPEATS) {
        fprintf(stderr, "bench_loop: need steps >= 1, warmup >= 0, 1 <= repeats <= %d\n", MAX_REPEATS);
        return 1;
    }
    R.tol = arg_real("tol");
    R.first_comm_step = arg_real("first_comm_step");
    R.comm_step_fraction = arg_real("comm_step_fraction");
    R.min_comm_step = arg_real("min_comm_step");
    if (!(R.first_comm_step > 0 && R.comm_step_fraction > 0 && R.min_comm_step > 0)) {
        fprintf(stderr, "bench_loop: the communication-step rule needs positive numbers\n");
        return 1;
    }
    arg_vrs("vr_tol", &R.vr_tol, 1, 1);
    arg_vrs("vr_u", R.vr_u, 2, 2);
    arg_vrs("vr_x", R.vr_x, 4, 4);
    arg_vrs("vr_count", &R.vr_count, 1, 1);
    if (arg_list("x", x0, 4) != 4) { fprintf(stderr, "bench_loop: x needs 4 entries\n"); return 1; }
    memcpy(R.x0, x0, sizeof R.x0);
    R.n_rec = arg_vrs("vr_rec", R.vr_rec, MAX_REC, -1);
    R.i_T = (int)arg_int("i_T");
    if (R.i_T < 0 || R.i_T >= R.n_rec) { fprintf(stderr, "bench_loop: i_T is not in vr_rec\n"); return 1; }
    R.has_rhs = vr_rhs >= 0;
    R.vr_rhs = R.has_rhs ? (fmi2ValueReference)vr_rhs : 0;

    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) { fprintf(stderr, "bench_loop: %s\n", dlerror()); return 2; }
    SYM(Instantiate); SYM(FreeInstance); SYM(SetupExperiment); SYM(EnterInitializationMode);
    SYM(ExitInitializationMode); SYM(Reset); SYM(SetReal); SYM(GetReal); SYM(GetInteger);
    SYM(DoStep); SYM(GetFMUstate); SYM(SetFMUstate); SYM(FreeFMUstate);
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2Component c = F.Instantiate("bench", fmi2CoSimulation, guid, "", &cb, fmi2False, fmi2False);
    if (!c) { fprintf(stderr, "bench_loop: fmi2Instantiate failed\n"); return 3; }

    static double cpu[MAX_REPEATS], wall[MAX_REPEATS];
    long n_rhs = -1;
    int rc, used = 0;
    if (warmup > 0 && (rc = walk(c, warmup, used++)) != 0) return rc;
    for (int r = 0; r < repeats; r++) {
        double c0 = now(CLOCK_PROCESS_CPUTIME_ID), w0 = now(CLOCK_MONOTONIC);
        if ((rc = walk(c, n_steps, used++)) != 0) return rc;
        cpu[r] = now(CLOCK_PROCESS_CPUTIME_ID) - c0;
        wall[r] = now(CLOCK_MONOTONIC) - w0;
        if (R.has_rhs) { /* the counter (since initialization), read after the clock stopped */
            fmi2Integer rhs;
            if (F.GetInteger(c, &R.vr_rhs, 1, &rhs) > fmi2Warning) return 3;
            n_rhs = rhs + R.lost;
        }
        if (R.fell) { repeats = r + 1; break; }
    }
    printf("{\"steps\": %ld, \"fell\": %d, \"do_steps\": %ld, \"redo\": %ld, \"n_rhs\": %ld",
           R.steps, R.fell, R.do_steps, R.redo, n_rhs);
    print_list("cpu", cpu, repeats, "%.9g");
    print_list("wall", wall, repeats, "%.9g");
    print_list("first", R.first, R.n_rec, "%.17g");
    print_list("x_end", R.x_end, 4, "%.17g");
    printf("}\n");
    F.FreeInstance(c);
    return 0;
}
