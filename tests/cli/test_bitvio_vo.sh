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
# Pipelined by default; on one thread the trajectory is the same, byte for byte.
expect_eq "pipelined by default" "$(jget "$T/c.json" pipelined)" true
run "$BITVIO" vo C --duration 2.5 --out "$T/c1" --no-progress --json --one-thread
expect_eq "one-thread exit code" "$RC" 0
echo "$OUT" >"$T/c1.json"
expect_eq "one thread" "$(jget "$T/c1.json" pipelined)" false
CHECKS=$((CHECKS + 1))
cmp -s "$T/c/bitvo.tum" "$T/c1/bitvo.tum" || fail "bitvo.tum differs between the pipelined and the one-thread run"

# BIT-VO's options by name reach BIT-VO: a window of 5 keyframes holds at most 5
# (the default holds up to 12, and this run makes more than 5), and the summary lists them.
run "$BITVIO" vo C --duration 2.5 --out "$T/w" --no-progress --bitvo ba_window=5 --bitvo "kf_max_frames = 10"
expect_eq "vo --bitvo exit code" "$RC" 0
expect_eq "summary lists the options" "$(jget "$T/w/summary.json" bitvo_options.0)" "ba_window=5"
expect_eq "summary lists the options (2)" "$(jget "$T/w/summary.json" bitvo_options.1)" "kf_max_frames = 10"
expect_eq "default summary lists none" "$(jget "$T/c/summary.json" bitvo_options.0)" "<missing bitvo_options.0>"
KF_MAX_DEFAULT=$(awk -F, 'NR > 1 && $13 > m { m = $13 } END { print m + 0 }' "$T/c/frames.csv")
KF_MAX_W5=$(awk -F, 'NR > 1 && $13 > m { m = $13 } END { print m + 0 }' "$T/w/frames.csv")
CHECKS=$((CHECKS + 1))
[ "$KF_MAX_DEFAULT" -gt 5 ] && [ "$KF_MAX_W5" = 5 ] ||
  fail "keyframes held: default at most $KF_MAX_DEFAULT (expected > 5), ba_window=5 at most $KF_MAX_W5 (expected 5)"
run "$BITVIO" vo --bitvo list
expect_eq "--bitvo list exit code" "$RC" 0
expect_contains "--bitvo list: defaults" "$OUT" "ba_window = 12"
expect_contains "--bitvo list: nested" "$OUT" "ba.max_iterations = 5"
expect_error "bitvo option range" "--bitvo" "ba_window must be >= 3" -- "$BITVIO" vo C --duration 0.1 --bitvo ba_window=2
expect_error "bitvo option name" "--bitvo" "unknown BIT-VO option 'ba_windw'" -- "$BITVIO" vo C --duration 0.1 --bitvo ba_windw=20
expect_error "bitvo option form" "--bitvo" "KEY=VALUE" -- "$BITVIO" vo C --duration 0.1 --bitvo ba_window
expect_error "bitvo option value" "--bitvo" "whole number" -- "$BITVIO" vo C --duration 0.1 --bitvo ba_window=2.5
expect_error "bitvo option on run" "--bitvo" "huber_px" -- "$BITVIO" run C --duration 0.1 --bitvo pose.huber_px=0

# Gyro-aided tracking: every tracked pose after the first map's own has the
# gyro prior, no sample is at fault, and the summaries say which mode ran.
run "$BITVIO" vo C --duration 2.5 --out "$T/g" --no-progress --gyro-aided --json
expect_eq "vo --gyro-aided exit code" "$RC" 0
echo "$OUT" >"$T/g.json"
expect_eq "gyro_aided in the summary" "$(jget "$T/g/summary.json" gyro_aided)" true
expect_eq "gyro_aided off by default" "$(jget "$T/c/summary.json" gyro_aided)" false
expect_eq "gyro frames = tracked - 1" "$(jget "$T/g.json" gyro_frames)" "$(($(jget "$T/g.json" tracked) - 1))"
expect_eq "gyro faults" "$(jget "$T/g.json" gyro_faults)" 0
mkdir -p "$T/noimu/mav0"
ln -s "$EUROC/mav0/cam0" "$T/noimu/mav0/cam0"
expect_error "gyro-aided without an IMU" "noimu: --gyro-aided needs an IMU" -- "$BITVIO" vo "$T/noimu" --gyro-aided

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
