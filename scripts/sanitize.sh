#!/usr/bin/env bash
# The whole test suite under AddressSanitizer + UndefinedBehaviorSanitizer:
# configures build-asan with GCC and -DBITVIO_SANITIZE=ON (every target,
# compile and link, through bitvio_options), builds it and runs ctest there.
# Any report aborts its test (-fno-sanitize-recover=all), so ctest fails.
# docs/fuzzing.md. Environment: JOBS (build and ctest jobs, 2), ASAN_BUILD
# (build-asan), ASAN_CXX (g++), CTEST_ARGS (extra ctest arguments).
set -euo pipefail
cd "$(dirname "$0")/.."

build=${ASAN_BUILD:-build-asan}
jobs=${JOBS:-2}
cxx=${ASAN_CXX:-g++}

start=$(date +%s)
# -O1 (the optimisation ASan is made for) compiles much faster than -O2 and
# -g1 (line tables) is enough to name the lines in reports; NDEBUG as in the
# tested Release build. Warnings are the normal build's gate: with the
# sanitizers GCC adds spurious ones (-Wmaybe-uninitialized in <regex>).
cmake -S . -B "$build" -DCMAKE_BUILD_TYPE=RelWithDebInfo -DCMAKE_CXX_FLAGS_RELWITHDEBINFO="-O1 -g1 -DNDEBUG" \
      -DCMAKE_CXX_COMPILER="$cxx" -DBITVIO_SANITIZE=ON -DBITVIO_BUILD_BENCH=OFF -DFPSP_WERROR=OFF
cmake --build "$build" -j "$jobs"
built=$(date +%s)
echo "sanitize: built in $((built - start)) s"

# Leaks are reported too (LeakSanitizer); reports abort with a stack trace.
# No suppressions and no leak exceptions (the one third-party clash, Eigen
# inside Debian's static libceres.a, is settled in CMakeLists.txt, see
# BITVIO_SANITIZE).
export ASAN_OPTIONS=${ASAN_OPTIONS:-abort_on_error=1:detect_leaks=1:check_initialization_order=1:strict_init_order=1}
export UBSAN_OPTIONS=${UBSAN_OPTIONS:-print_stacktrace=1:halt_on_error=1}
# ctest -j 2 runs two pipelined runs at once (three threads each, plus the
# renderer's OpenMP worker) on two cores; a spinning OpenMP worker then takes
# the core from the other run's stages. Measured: two ASan runs at once took
# 79.6 s passive against 93.8 s with libgomp's default spin.
export OMP_WAIT_POLICY=${OMP_WAIT_POLICY:-passive}
# Skipped here only: three tests whose assertions are wall-clock budgets of
# the Release build (microseconds per spline evaluation, milliseconds per
# pose optimisation and bundle adjustment), which the sanitizers' slowdown
# breaks by design; and the memory-flatness check of a 60-s run, since
# ASan's quarantine of freed memory (256 MB) grows the resident set by
# design. And the suite's accuracy targets (cli_bitvio_suite): the whole
# A..H suite would take about 17 min of a core here, and every code path it
# runs is run under the sanitizers by test_pipeline_vio and the other CLI
# tests. So is the refuted moving start's accuracy on 20 s of `curve` (two
# runs, about 16 min here): its rule runs here in the 5-s test of
# off-scale poses after a moving start. Everything else they check runs in
# `make test`.
skipped='^(spline: at\(\) costs microseconds|pose: optimize_pose time for 100, 200, 300 points|bundle adjustment: time for 5 keyframes x 200 points, and the time budget|cli_long_run|cli_bitvio_suite|BIT-VIO: a moving start that its first poses refute is aligned afresh)$'
rc=0
# shellcheck disable=SC2086
(cd "$build" && ctest --output-on-failure -j "$jobs" --timeout 1500 -E "$skipped" ${CTEST_ARGS:-}) || rc=$?
end=$(date +%s)
echo "sanitize: ctest in $((end - built)) s, total $((end - start)) s"
exit "$rc"
