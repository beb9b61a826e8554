# Builds the PVPDW biped FMU binary (and, optionally, a small C driver) from the generated
# model C, the generated variable header and the hand-written FMI 2.0 (or 3.0) layer.
# Needs only a C compiler: `cmake -S . -B build && cmake --build build`.
cmake_minimum_required(VERSION 3.13)
project(pvpdw_biped C)

set(MODEL_IDENTIFIER pvpdw_biped CACHE STRING "FMI modelIdentifier (name of the shared library)")
# The example is built whenever example_cosim.c is in the tree (`pvpdw export-c` puts it
# there; the FMU build tree has no example). The stress driver is for the memory and
# thread checks (tests/test_memcheck.py).
option(PVPDW_BUILD_EXAMPLE "also build the example co-simulation driver" ON)
option(PVPDW_BUILD_STRESS "also build the stress driver (cycles, instances, threads)" OFF)
# The benchmark's C loop (`pvpdw bench`, row c-loop) dlopens an FMU binary; POSIX only.
option(PVPDW_BUILD_BENCH "also build the benchmark's C loop (bench_loop)" OFF)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

# The FMI version of the layer: 2 (fmi2_biped.c) or 3 (fmi3_biped.c); both include the same
# model glue (biped_model.inc). Only the fmi2* (or fmi3*) functions are exported; the CasADi
# functions stay internal.
set(PVPDW_FMI_VERSION 2 CACHE STRING "FMI version of the layer: 2 or 3")
if(PVPDW_FMI_VERSION STREQUAL "3")
  set(PVPDW_LAYER fmi3_biped.c)
elseif(PVPDW_FMI_VERSION STREQUAL "2")
  set(PVPDW_LAYER fmi2_biped.c)
else()
  message(FATAL_ERROR "PVPDW_FMI_VERSION must be 2 or 3, not ${PVPDW_FMI_VERSION}")
endif()
add_library(${MODEL_IDENTIFIER} SHARED ${PVPDW_LAYER} cosim_solver.c pvpdw_model.c)
target_include_directories(${MODEL_IDENTIFIER} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
target_compile_definitions(${MODEL_IDENTIFIER} PRIVATE CASADI_SYMBOL_EXPORT=)
set_target_properties(${MODEL_IDENTIFIER} PROPERTIES PREFIX "" C_VISIBILITY_PRESET hidden
                      C_STANDARD 99)
# No fused multiply-adds: with them (GCC's default) aarch64 and x86_64 round differently and
# heel-strike times differ in the last bits; without, every platform gives the same doubles.
option(PVPDW_FP_CONTRACT "let the compiler fuse multiply-adds (results then differ by processor)" OFF)
if(NOT MSVC)
  if(PVPDW_FP_CONTRACT)
    target_compile_options(${MODEL_IDENTIFIER} PRIVATE -Wall -ffp-contract=fast)
  else()
    target_compile_options(${MODEL_IDENTIFIER} PRIVATE -Wall -ffp-contract=off)
  endif()
  target_link_libraries(${MODEL_IDENTIFIER} PRIVATE m)
endif()
if(MINGW)   # no dependency on libgcc's DLL: the FMU's DLL loads on its own
  target_link_options(${MODEL_IDENTIFIER} PRIVATE -static-libgcc)
endif()

if(PVPDW_BUILD_EXAMPLE AND EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/example_cosim.c)
  add_executable(example_cosim example_cosim.c)
  target_include_directories(example_cosim PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
  target_link_libraries(example_cosim PRIVATE ${MODEL_IDENTIFIER})
  if(NOT MSVC)
    target_link_libraries(example_cosim PRIVATE m)
  endif()
endif()

if(PVPDW_BUILD_STRESS AND EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/stress_cosim.c)
  find_package(Threads REQUIRED)
  add_executable(stress_cosim stress_cosim.c)
  target_include_directories(stress_cosim PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
  target_link_libraries(stress_cosim PRIVATE ${MODEL_IDENTIFIER} Threads::Threads)
  if(NOT MSVC)
    target_link_libraries(stress_cosim PRIVATE m)
  endif()
endif()

if(PVPDW_BUILD_BENCH AND NOT WIN32 AND EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/bench_loop.c)
  # linked with the generated model, compiled as the library is, for the floor (`bench_loop rhs`)
  add_executable(bench_loop bench_loop.c pvpdw_model.c)
  target_include_directories(bench_loop PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
  target_compile_definitions(bench_loop PRIVATE CASADI_SYMBOL_EXPORT=)
  set_target_properties(bench_loop PROPERTIES C_STANDARD 99)
  target_compile_options(bench_loop PRIVATE -Wall -ffp-contract=off)
  target_link_libraries(bench_loop PRIVATE ${CMAKE_DL_LIBS} m)
endif()
