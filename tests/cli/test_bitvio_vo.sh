#!/usr/bin/env bash
# End-to-end test of `bitvio vo` (docs/bitvo.md).
#   test_bitvio_vo.sh BITVIO CLI_CHECK SOURCE_DIR
set -u
BITVIO=$1
CHECK=$2
SRC=$3
T=$(mktemp -d "${TMPDIR:-/tmp}/bitvio_vo.XXXXXX")
trap 'rm -rf "$T"' EXIT
FAILS=0
CHECKS=0
. "$(dirname "$0")/lib.sh"

EUROC="$SRC/../shared/data/euroc/V1_01_easy_head"
if [ ! -d "$EUROC" ]; then
  echo "FAIL: EuRoC data not found at $EUROC (../shared/data beside the repository)" >&2
  exit 1
fi

# A simulated sequence in memory: 2.5 s of suite C (still for 0.5 s; BIT-VO's first pose at about 1.9 s).
run "$BITVIO" vo C --duration 2.5 --out "$T/c" --no-progress --json
expect_eq "vo exit code" "$RC" 0
echo "$OUT" >"$T/c.json"
expect_eq "vo frames" "$(jget "$T/c.json" frames)" 751
expect_eq "frames.csv rows" "$(($(wc -l <"$T/c/frames.csv") - 1))" 751
expect_eq "summary.json frames" "$(jget "$T/c/summary.json" frames)" 751
expect_eq "initialised" "$(jget "$T/c.json" initialised)" true
TRACKED=$(jget "$T/c.json" tracked)
expect_eq "bitvo.tum rows = tracked frames" "$(wc -l <"$T/c/bitvo.tum")" "$TRACKED"
expect_eq "groundtruth.tum rows" "$(grep -vc '^#' "$T/c/groundtruth.tum")" 751
# The written trajectory evaluates like the summary says (Sim(3) ATE).
run "$BITVIO" eval "$T/c/groundtruth.tum" "$T/c/bitvo.tum" --align sim3 --t-max-diff 0.0001 --json
echo "$OUT" >"$T/e.json"
A=$(jget "$T/e.json" ate.rmse)
B=$(jget "$T/c.json" ate_sim3.rmse)
CHECKS=$((CHECKS + 1))
awk -v a="$A" -v b="$B" 'BEGIN { d = a - b; if (d < 0) d = -d; exit !(d < 1e-6) }' || fail "eval of bitvo.tum: $A, summary says $B"

# The real EuRoC excerpt (40 frames at 20 Hz): runs, says why it has no pose.
run "$BITVIO" vo "$EUROC" --no-progress
expect_eq "euroc exit code" "$RC" 0
expect_contains "euroc summary" "$OUT" "40 frames"

# Bad input.
expect_error "missing folder" "no such EuRoC folder" -- "$BITVIO" vo /nonexistent/seq
expect_error "unknown trajectory" "unknown trajectory 'Q'" -- "$BITVIO" vo Q
expect_error "bad noise" "noise" -- "$BITVIO" vo C --duration 0.1 --noise loud
mkdir -p "$T/bad/mav0/cam0"
printf '#timestamp [ns],filename\n100,100.png\n' >"$T/bad/mav0/cam0/data.csv"
expect_error "euroc without images" "100.png" -- "$BITVIO" vo "$T/bad"

echo "$CHECKS checks, $FAILS failed"
[ "$FAILS" = 0 ]
