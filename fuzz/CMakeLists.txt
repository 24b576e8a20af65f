# libFuzzer targets (docs/fuzzing.md), enabled by -DBITVIO_FUZZ=ON. Each
# fuzz_<target>.cpp feeds its input to harness/checks.hpp; scripts/fuzz.sh
# builds them (target bitvio_fuzzers) and runs each on fuzz/corpus/<target>/.
if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
  message(FATAL_ERROR "BITVIO_FUZZ needs clang (libFuzzer): configure with -DCMAKE_CXX_COMPILER=clang++ "
                      "(the compiler is ${CMAKE_CXX_COMPILER_ID})")
endif()

# clang before 15 cannot compile std::source_location with libstdc++
# (compat/source_location.hpp says why); the shim is force-included.
if(CMAKE_CXX_COMPILER_VERSION VERSION_LESS 15)
  target_compile_options(bitvio_options INTERFACE -include ${CMAKE_CURRENT_SOURCE_DIR}/compat/source_location.hpp)
endif()

# Every library the targets reach is compiled with coverage feedback and the
# sanitizers, so a bug deep in a reader is reported where it happens. Any
# report aborts (-fno-sanitize-recover), which libFuzzer counts as a crash.
set(BITVIO_FUZZ_SANITIZERS -fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer)
target_compile_options(bitvio_options INTERFACE -fsanitize=fuzzer-no-link ${BITVIO_FUZZ_SANITIZERS})
target_link_options(bitvio_options INTERFACE ${BITVIO_FUZZ_SANITIZERS})

add_custom_target(bitvio_fuzzers)
foreach(target kernel_text euroc_csv euroc_yaml trajectory)
  add_executable(fuzz_${target} fuzz_${target}.cpp)
  target_include_directories(fuzz_${target} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
  target_link_libraries(fuzz_${target} PRIVATE fpsp dataset eval bitvio_options)
  target_link_options(fuzz_${target} PRIVATE -fsanitize=fuzzer)
  add_dependencies(bitvio_fuzzers fuzz_${target})
endforeach()
