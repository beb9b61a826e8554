/*
 * What the C drivers of the platform checks share (platform_driver.c for FMI 2.0,
 * fmi3_driver.c for FMI 3.0): loading the FMU's library at run time (dlopen, or LoadLibrary
 * on Windows), looking up its functions and reading the command line
 *
 *     DRIVER LIBRARY GUID VR_STEP_COUNT VR_T_IMPACT N_STEPS [H]   (GUID: FMI 3.0 instantiationToken)
 *     DRIVER LIBRARY GUID           (any FMU: 10 steps of 0.01 s)
 *
 * Included by a driver after its FMI header, not compiled on its own. The driver defines
 * DRIVER_WARNING (its fmiXWarning) before it.
 */
#ifdef _WIN32
#include <windows.h>
typedef HMODULE library_t;
static library_t open_library(const char *path) { return LoadLibraryA(path); }
static void *symbol(library_t lib, const char *name) { return (void *)GetProcAddress(lib, name); }
#else
#include <dlfcn.h>
typedef void *library_t;
static library_t open_library(const char *path) { return dlopen(path, RTLD_NOW | RTLD_LOCAL); }
static void *symbol(library_t lib, const char *name) { return dlsym(lib, name); }
#endif

#define LOAD(name)                                                          \
    name##TYPE *name = (name##TYPE *)symbol(lib, #name);                    \
    if (!name) {                                                            \
        fprintf(stderr, "%s: no function %s\n", argv[1], #name);            \
        return 2;                                                           \
    }

#define CHECK(call)                                                         \
    do {                                                                    \
        if ((call) > DRIVER_WARNING) {                                      \
            fprintf(stderr, "%s failed\n", #call);                          \
            return 2;                                                       \
        }                                                                   \
    } while (0)

typedef struct {
    unsigned vr_count, vr_t; /* value references of step_count and t_impact_last */
    int n_steps;
    double h;
    library_t lib;
} DriverArgs;

/* Read the command line and load the library: 0, or 2 (the exit code) with a message. */
static int driver_args(int argc, char **argv, DriverArgs *a) {
    if (argc != 3 && argc < 6) {
        fprintf(stderr, "usage: %s LIBRARY GUID VR_STEP_COUNT VR_T_IMPACT N_STEPS [H]\n", argv[0]);
        return 2;
    }
    a->vr_count = argc > 3 ? (unsigned)strtoul(argv[3], NULL, 10) : 0;
    a->vr_t = argc > 4 ? (unsigned)strtoul(argv[4], NULL, 10) : 0;
    a->n_steps = argc > 5 ? atoi(argv[5]) : 10;
    a->h = argc > 6 ? atof(argv[6]) : argc == 3 ? 0.01 : 0.05;
    if (a->n_steps < 1 || !(a->h > 0)) {
        fprintf(stderr, "N_STEPS must be >= 1 and H > 0\n");
        return 2;
    }
    a->lib = open_library(argv[1]);
    if (!a->lib) {
        fprintf(stderr, "cannot load %s\n", argv[1]);
        return 2;
    }
    return 0;
}
