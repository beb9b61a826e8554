/*
 * fmi3_driver.c: platform_driver.c for FMI 3.0 (both over driver_common.inc). Load an FMU's
 * binary at run time (dlopen, or LoadLibrary on Windows), walk it in co-simulation and print
 * each heel-strike time, for checking the FMI 3.0 binaries of other platforms under an
 * emulator (qemu-user, wine) against the host's.
 *
 *     fmi3_driver LIBRARY GUID VR_STEP_COUNT VR_T_IMPACT N_STEPS [H]
 *     fmi3_driver LIBRARY GUID           (any FMU: 10 steps of 0.01 s, prints "stepped 10")
 *
 * GUID (the instantiationToken) and the value references of step_count (Int32) and
 * t_impact_last (Float64) come from the FMU's modelDescription.xml. It prints
 *
 *     platform fmi3 <fmi3GetVersion()>
 *     strike 1 1.2740655424324701
 *     ...
 *
 * with %.17g (every double printed exactly). Exit code 0 after N_STEPS heel strikes, 1 on a
 * fall, 2 on an error (message on stderr).
 */
#include <stdbool.h>
#include <stdio.h>
#include <stdlib.h>

#include "fmi3Functions.h"

#define DRIVER_WARNING fmi3Warning
#include "driver_common.inc"

static void logger(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category, fmi3String message) {
    (void)env;
    fprintf(stderr, "[driver] status %d %s: %s\n", (int)status, category ? category : "", message ? message : "");
}

int main(int argc, char **argv) {
    library_t lib;
    fmi3Instance c;
    fmi3ValueReference vr_count, vr_t;
    fmi3Int32 count = 0, last = 0;
    fmi3Float64 t = 0.0, h, t_impact, t_done;
    fmi3Boolean event, stop, early;
    int n_steps;

    DriverArgs a;
    int bad = driver_args(argc, argv, &a);
    if (bad) return bad;
    lib = a.lib;
    vr_count = (fmi3ValueReference)a.vr_count;
    vr_t = (fmi3ValueReference)a.vr_t;
    n_steps = a.n_steps;
    h = a.h;
    {
        LOAD(fmi3GetVersion)
        LOAD(fmi3InstantiateCoSimulation)
        LOAD(fmi3EnterInitializationMode)
        LOAD(fmi3ExitInitializationMode)
        LOAD(fmi3DoStep)
        LOAD(fmi3GetInt32)
        LOAD(fmi3GetFloat64)
        LOAD(fmi3Terminate)
        LOAD(fmi3FreeInstance)

        printf("platform fmi3 %s\n", fmi3GetVersion());
        c = fmi3InstantiateCoSimulation("driver", argv[2], "", false, false, false, false, NULL, 0, NULL, logger, NULL);
        if (!c) {
            fprintf(stderr, "fmi3InstantiateCoSimulation failed\n");
            return 2;
        }
        CHECK(fmi3EnterInitializationMode(c, false, 0.0, 0.0, false, 0.0));
        CHECK(fmi3ExitInitializationMode(c));
        if (argc == 3) { /* no heel strikes to watch: step and stop */
            for (int i = 0; i < n_steps; i++, t += h) CHECK(fmi3DoStep(c, t, h, true, &event, &stop, &early, &t_done));
            printf("stepped %d\n", n_steps);
            CHECK(fmi3Terminate(c));
            fmi3FreeInstance(c);
            return 0;
        }
        while (last < n_steps && t < 10.0 * n_steps) {
            CHECK(fmi3DoStep(c, t, h, true, &event, &stop, &early, &t_done));
            if (stop) {   /* a fall: the FMU asks to end the run */
                printf("fell\n");
                fmi3FreeInstance(c);
                return 1;
            }
            t += h;
            CHECK(fmi3GetInt32(c, &vr_count, 1, &count, 1));
            if (count != last) {
                CHECK(fmi3GetFloat64(c, &vr_t, 1, &t_impact, 1));
                printf("strike %d %.17g\n", (int)count, t_impact);
                last = count;
            }
        }
        CHECK(fmi3Terminate(c));
        fmi3FreeInstance(c);
    }
    return last >= n_steps ? 0 : 1;
}
