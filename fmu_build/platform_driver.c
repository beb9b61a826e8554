/*
 * platform_driver.c: load an FMU's binary at run time (dlopen, or LoadLibrary on Windows),
 * walk it in co-simulation and print each heel-strike time, for checking the binaries of
 * other platforms under an emulator (qemu-user, wine) against the host's.
 *
 *     platform_driver LIBRARY GUID VR_STEP_COUNT VR_T_IMPACT N_STEPS [H]
 *     platform_driver LIBRARY GUID          (any FMU: 10 steps of 0.01 s, prints "stepped 10")
 *
 * GUID and the value references of step_count (Integer) and t_impact_last (Real) come from
 * the FMU's modelDescription.xml, so one driver serves every build. It prints
 *
 *     platform <fmi2GetTypesPlatform()> <fmi2GetVersion()>
 *     strike 1 1.2740655424324701
 *     ...
 *
 * with %.17g (every double printed exactly). Exit code 0 after N_STEPS heel strikes, 1 on a
 * fall, 2 on an error (message on stderr).
 */
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>

#include "fmi2Functions.h"

#define DRIVER_WARNING fmi2Warning
#include "driver_common.inc"

static void logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status,
                   fmi2String category, fmi2String message, ...) {
    va_list ap;
    (void)env;
    fprintf(stderr, "[%s] status %d %s: ", instance ? instance : "?", (int)status,
            category ? category : "");
    va_start(ap, message);
    vfprintf(stderr, message, ap);
    va_end(ap);
    fputc('\n', stderr);
}

int main(int argc, char **argv) {
    library_t lib;
    fmi2Component c;
    const fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    fmi2ValueReference vr_count, vr_t;
    fmi2Integer count = 0, last = 0;
    fmi2Real t = 0.0, h, t_impact;
    int n_steps;

    DriverArgs a;
    int bad = driver_args(argc, argv, &a);
    if (bad) return bad;
    lib = a.lib;
    vr_count = (fmi2ValueReference)a.vr_count;
    vr_t = (fmi2ValueReference)a.vr_t;
    n_steps = a.n_steps;
    h = a.h;
    {
        LOAD(fmi2GetTypesPlatform)
        LOAD(fmi2GetVersion)
        LOAD(fmi2Instantiate)
        LOAD(fmi2SetupExperiment)
        LOAD(fmi2EnterInitializationMode)
        LOAD(fmi2ExitInitializationMode)
        LOAD(fmi2DoStep)
        LOAD(fmi2GetInteger)
        LOAD(fmi2GetReal)
        LOAD(fmi2Terminate)
        LOAD(fmi2FreeInstance)

        printf("platform %s %s\n", fmi2GetTypesPlatform(), fmi2GetVersion());
        c = fmi2Instantiate("driver", fmi2CoSimulation, argv[2], "", &callbacks, fmi2False, fmi2False);
        if (!c) {
            fprintf(stderr, "fmi2Instantiate failed\n");
            return 2;
        }
        CHECK(fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0));
        CHECK(fmi2EnterInitializationMode(c));
        CHECK(fmi2ExitInitializationMode(c));
        if (argc == 3) { /* no heel strikes to watch: step and stop */
            for (int i = 0; i < n_steps; i++, t += h) CHECK(fmi2DoStep(c, t, h, fmi2True));
            printf("stepped %d\n", n_steps);
            CHECK(fmi2Terminate(c));
            fmi2FreeInstance(c);
            return 0;
        }
        while (last < n_steps && t < 10.0 * n_steps) {
            fmi2Status s = fmi2DoStep(c, t, h, fmi2True);
            if (s == fmi2Discard) {
                printf("fell\n");
                fmi2FreeInstance(c);
                return 1;
            }
            CHECK(s);
            t += h;
            CHECK(fmi2GetInteger(c, &vr_count, 1, &count));
            if (count != last) {
                CHECK(fmi2GetReal(c, &vr_t, 1, &t_impact));
                printf("strike %d %.17g\n", (int)count, t_impact);
                last = count;
            }
        }
        CHECK(fmi2Terminate(c));
        fmi2FreeInstance(c);
    }
    return last >= n_steps ? 0 : 1;
}
