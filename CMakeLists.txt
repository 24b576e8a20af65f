cmake_minimum_required(VERSION 3.25)
project(bitvio VERSION 0.1 LANGUAGES CXX)

option(FPSP_WERROR "Treat compiler warnings as errors" OFF)
option(BITVIO_BUILD_TESTS "Build the test suite" ON)
option(BITVIO_BUILD_BENCH "Build the benchmarks" ON)
# Reliability builds (docs/fuzzing.md): AddressSanitizer + UBSan on every
# target (GCC or clang), and the libFuzzer targets of fuzz/ (clang only).
option(BITVIO_SANITIZE "Build everything with -fsanitize=address,undefined" OFF)
option(BITVIO_FUZZ "Build the libFuzzer targets in fuzz/ (needs clang)" OFF)

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

find_package(OpenMP REQUIRED)
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs features2d calib3d)
find_package(Ceres REQUIRED)
find_package(Eigen3 REQUIRED NO_MODULE)
find_package(CLI11 CONFIG REQUIRED)

# Settings every target of the project shares, carried by an interface
# target rather than global flags.
add_library(bitvio_options INTERFACE)
target_compile_features(bitvio_options INTERFACE cxx_std_20)
target_compile_options(bitvio_options INTERFACE -Wall -Wextra -Wpedantic -Wshadow
                       $<$<BOOL:${FPSP_WERROR}>:-Werror>)
if(BITVIO_SANITIZE)
  # Any report aborts the process so ctest sees it as a failure.
  set(BITVIO_SANITIZE_FLAGS -fsanitize=address,undefined -fno-sanitize-recover=all
      -fno-omit-frame-pointer)
  target_compile_options(bitvio_options INTERFACE ${BITVIO_SANITIZE_FLAGS})
  target_link_options(bitvio_options INTERFACE ${BITVIO_SANITIZE_FLAGS})
  # Under ASan Eigen switches to its own aligned allocator, but Debian's
  # libceres.a (linked statically, not instrumented) holds copies of the same
  # Eigen templates using plain malloc; the linker keeps one copy of each, so
  # memory got from one allocator went to the other's free (a
  # heap-buffer-overflow in handmade_aligned_free). Plain malloc for all, as in
  # the normal build: ASan's malloc is 16-byte aligned, all SSE2 Eigen needs.
  target_compile_definitions(bitvio_options INTERFACE EIGEN_MALLOC_ALREADY_ALIGNED=1)
endif()

add_subdirectory(fpsp)
add_subdirectory(kernels)
add_subdirectory(host)
add_subdirectory(fusion)
add_subdirectory(tools)

if(BITVIO_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(BITVIO_BUILD_BENCH)
  add_subdirectory(bench)
endif()
if(BITVIO_FUZZ)
  add_subdirectory(fuzz)
endif()
