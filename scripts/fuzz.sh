#!/usr/bin/env bash
# Builds the libFuzzer targets of fuzz/ with clang (ASan + UBSan) in
# build-fuzz and runs each for SECONDS (default 60) on a scratch copy of its
# seed corpus and regression inputs, so the committed corpus never grows.
# Prints each target's execution count; exits non-zero on any finding
# (crash, sanitizer report, unexpected exception, broken property, timeout,
# out of memory), leaving the input in build-fuzz/fuzz-artifacts/<target>/.
# docs/fuzzing.md. Environment: JOBS (build jobs, 2), FUZZ_BUILD (build-fuzz),
# FUZZ_CXX (clang++), FUZZ_TARGETS (all four, space-separated), FUZZ_SEED
# (1: the same inputs in the same order on every run, so a commit's verdict
# does not depend on luck; 0 draws a seed, for longer campaigns).
set -euo pipefail
cd "$(dirname "$0")/.."

seconds=${1:-60}
[[ "$seconds" =~ ^[0-9]+$ ]] && [ "$seconds" -gt 0 ] || { echo "usage: $0 [SECONDS > 0]" >&2; exit 2; }
build=${FUZZ_BUILD:-build-fuzz}
jobs=${JOBS:-2}
cxx=${FUZZ_CXX:-clang++}
seed=${FUZZ_SEED:-1}
[[ "$seed" =~ ^[0-9]+$ ]] || { echo "fuzz: FUZZ_SEED must be a non-negative integer" >&2; exit 2; }
read -r -a targets <<< "${FUZZ_TARGETS:-kernel_text euroc_csv euroc_yaml trajectory}"

command -v "$cxx" >/dev/null || { echo "fuzz: $cxx not found (scripts/install-deps.sh installs clang)" >&2; exit 1; }

start=$(date +%s)
cmake -S . -B "$build" -DCMAKE_BUILD_TYPE=RelWithDebInfo -DCMAKE_CXX_COMPILER="$cxx" -DBITVIO_FUZZ=ON \
      -DBITVIO_BUILD_TESTS=OFF -DBITVIO_BUILD_BENCH=OFF -DFPSP_WERROR=OFF
cmake --build "$build" --target bitvio_fuzzers -j "$jobs"
built=$(date +%s)
echo "fuzz: built in $((built - start)) s"

scratch=$(mktemp -d "${TMPDIR:-/tmp}/bitvio-fuzz.XXXXXX")
trap 'rm -rf "$scratch"' EXIT
# Reports abort the run; leaks count as findings (libFuzzer checks them).
export ASAN_OPTIONS=${ASAN_OPTIONS:-abort_on_error=1:detect_leaks=1}
export UBSAN_OPTIONS=${UBSAN_OPTIONS:-print_stacktrace=1:halt_on_error=1}

failed=0
summary=()
for t in "${targets[@]}"; do
  bin="$build/fuzz/fuzz_$t"
  [ -x "$bin" ] || { echo "fuzz: no target $bin" >&2; exit 1; }
  corpus="$scratch/$t/corpus"
  art="$build/fuzz-artifacts/$t"
  log="$build/fuzz-artifacts/$t.log"
  mkdir -p "$corpus"
  rm -rf "$art" && mkdir -p "$art"
  cp fuzz/corpus/"$t"/* "$corpus"/
  # Past findings are seeds too: a regression shows at once.
  if compgen -G "fuzz/regressions/$t/*" > /dev/null; then cp fuzz/regressions/"$t"/* "$corpus"/; fi
  seeds=$(ls "$corpus" | wc -l)
  dict=()
  [ -f "fuzz/$t.dict" ] && dict=(-dict="$PWD/fuzz/$t.dict")
  echo "fuzz: $t for $seconds s from $seeds seeds"
  rc=0
  "$bin" -max_total_time="$seconds" -timeout=10 -rss_limit_mb=2048 -max_len=8192 "${dict[@]}" \
         -seed="$seed" -artifact_prefix="$art/" -print_final_stats=1 "$corpus" > "$log" 2>&1 || rc=$?
  execs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$log" | tail -1)
  line="fuzz_$t: ${execs:-?} executions in $seconds s, corpus $seeds -> $(ls "$corpus" | wc -l) inputs"
  if [ "$rc" -ne 0 ] || [ -n "$(ls -A "$art")" ]; then
    failed=1
    line="$line: FINDING (exit $rc), see $log and $art/"
    # What a log reader needs first: the broken property or the report, and
    # the input itself (at most 8 KiB), so it can be replayed from the log.
    echo "---- $log: the finding" >&2
    grep -E "reliability finding|ERROR: |SUMMARY: |runtime error" "$log" | head -10 >&2 || true
    for a in "$art"/*; do
      [ -f "$a" ] || continue
      echo "---- $a, base64 (replay: base64 -d > f && $bin f)" >&2
      base64 "$a" >&2
    done
    echo "---- $log (end)" >&2
    tail -20 "$log" >&2
  fi
  echo "$line"
  summary+=("$line")
done
echo "fuzz: total $(($(date +%s) - start)) s"
printf '%s\n' "${summary[@]}"
exit "$failed"
