/*
 * The whole FMU in one translation unit: the file a source-FMU importer compiles.
 *
 * modelDescription.xml lists only this file under <SourceFiles>. An importer such as
 * `fmpy compile` builds it with its own compiler settings: no preprocessor definitions, no
 * -fvisibility=hidden. Compiling the CasADi-generated model into the same unit with
 * CASADI_SYMBOL_EXPORT set to `static` (and CasADi's helpers under hidden visibility) keeps
 * every model function internal, so the binary exports the fmi2* functions only (also with
 * FMI2_FUNCTION_PREFIX for static linking) and two builds of the model in one process cannot
 * clash.
 *
 * The CMake project next to it (CMakeLists.txt) compiles fmi2_biped.c, cosim_solver.c and
 * pvpdw_model.c separately instead; both give the same binary behaviour.
 */
#ifndef CASADI_SYMBOL_EXPORT
#define CASADI_SYMBOL_EXPORT static
#endif

/* system headers first, so that the visibility pragma below applies to the model only */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* CasADi's small helpers (pvpdw_model_sq, _fabs, ...) are not static: hide them too */
#if defined(__GNUC__)
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wunused-function"
#pragma GCC diagnostic ignored "-Wunused-parameter"
#if !defined(_WIN32) && !defined(__CYGWIN__)
#pragma GCC visibility push(hidden)
#endif
#endif
#include "pvpdw_model.c"
#if defined(__GNUC__)
#if !defined(_WIN32) && !defined(__CYGWIN__)
#pragma GCC visibility pop
#endif
#pragma GCC diagnostic pop
#endif

#define SOLVER_API static
#include "cosim_solver.c"
#include "fmi2_biped.c"
