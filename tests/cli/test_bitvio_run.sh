#!/usr/bin/env bash
# End-to-end test of `bitvio run` (docs/results.md): outputs, report, plots,
# consistency with `bitvio eval`, and bad input.
#   test_bitvio_run.sh BITVIO CLI_CHECK SOURCE_DIR
set -u
BITVIO=$1
CHECK=$2
SRC=$3
T=$(mktemp -d "${TMPDIR:-/tmp}/bitvio_run.XXXXXX")
trap 'rm -rf "$T"' EXIT
FAILS=0
CHECKS=0
. "$(dirname "$0")/lib.sh"

# 3.6 s of suite C: still start, BIT-VO from 1.2 s, fusion from 2.4 s.
run "$BITVIO" run C --duration 3.6 --out "$T/r" --no-progress
expect_eq "run exit code" "$RC" 0
expect_contains "table header" "$OUT" "BIT-VO Sim(3)"
expect_contains "table row" "$OUT" "C "
R="$T/r/report.json"
expect_eq "report name" "$(jget "$R" sequences.0.name)" C
expect_eq "report mode" "$(jget "$R" mode)" relative
expect_eq "report frames" "$(jget "$R" sequences.0.frames)" 1081
expect_eq "init" "$(jget "$R" sequences.0.bitvio.init)" "still start"
for f in bitvo bitvio imu_only groundtruth; do
  [ -s "$T/r/C/$f.tum" ] || fail "missing $T/r/C/$f.tum"
  CHECKS=$((CHECKS + 1))
done
for f in trajectory_top error_translation error_rotation; do
  [ "$(head -c 4 "$T/r/C/$f.png" | od -An -c | tr -d ' ')" = "211PNG" ] || fail "$f.png is not a PNG"
  CHECKS=$((CHECKS + 1))
done
expect_eq "frames.csv rows" "$(($(wc -l <"$T/r/C/frames.csv") - 1))" 1081
# One BIT-VIO pose per frame from the filter's start (0.3 s of IMU): 991 frames.
expect_eq "bitvio.tum rows" "$(grep -vc '^#' "$T/r/C/bitvio.tum")" 991
expect_eq "imu_only.tum rows" "$(grep -vc '^#' "$T/r/C/imu_only.tum")" 991
# The report's figures are those of the written files, as bitvio eval computes them.
same() {  # same WHAT A B: |A - B| < 1e-6
  CHECKS=$((CHECKS + 1))
  awk -v a="$2" -v b="$3" 'BEGIN { d = a - b; if (d < 0) d = -d; exit !(d < 1e-6) }' || fail "$1: $2 vs $3"
}
run "$BITVIO" eval "$T/r/C/groundtruth.tum" "$T/r/C/bitvio.tum" --align se3 --t-max-diff 0.0001 --json
echo "$OUT" >"$T/e1.json"
same "bitvio rmse" "$(jget "$T/e1.json" ate.rmse)" "$(jget "$R" sequences.0.bitvio.rmse)"
same "bitvio median" "$(jget "$T/e1.json" ate.median)" "$(jget "$R" sequences.0.bitvio.median)"
run "$BITVIO" eval "$T/r/C/groundtruth.tum" "$T/r/C/bitvo.tum" --align sim3 --t-max-diff 0.0001 --json
echo "$OUT" >"$T/e2.json"
same "bitvo rmse" "$(jget "$T/e2.json" ate.rmse)" "$(jget "$R" sequences.0.bitvo.rmse)"
# BIT-VIO is smoother than BIT-VO and fused poses. The issue asks 5x on the
# suite (asserted by test_pipeline_vio on F); on C, with the 2,000-corner
# readout, BIT-VO's own jitter is 6.9 mm and BIT-VIO's 3.3 mm (docs/results.md).
CHECKS=$((CHECKS + 1))
awk -v a="$(jget "$R" sequences.0.bitvio.jitter)" -v b="$(jget "$R" sequences.0.bitvo.jitter)" 'BEGIN { exit !(a * 1.5 < b) }' ||
  fail "jitter: BIT-VIO $(jget "$R" sequences.0.bitvio.jitter) not 1.5x below BIT-VO $(jget "$R" sequences.0.bitvo.jitter)"
CHECKS=$((CHECKS + 1))
# Fusion from 2.4 s, a relative pose every 0.2 s: 6 tried, 3 applied.
[ "$(jget "$R" sequences.0.bitvio.updates)" -ge 3 ] || fail "too few fused poses: $(jget "$R" sequences.0.bitvio.updates)"

# JSON on stdout, no plots, absolute mode, gyro-aided BIT-VO, turn-on IMU biases, on one thread.
run "$BITVIO" run C --duration 3.6 --mode absolute --no-progress --json --gyro-aided --turn-on-acc-bias 0.05 \
  --turn-on-gyro-bias 0.003 --one-thread
expect_eq "json exit code" "$RC" 0
echo "$OUT" >"$T/j.json"
expect_eq "json mode" "$(jget "$T/j.json" mode)" absolute
expect_eq "json name" "$(jget "$T/j.json" sequences.0.name)" C
# Pipelined by default (the source and the front end on threads of their own), not with --one-thread.
expect_eq "pipelined by default" "$(jget "$R" sequences.0.timing.pipelined)" true
expect_eq "one thread" "$(jget "$T/j.json" sequences.0.timing.pipelined)" false
CHECKS=$((CHECKS + 1))
awk -v w="$(jget "$R" sequences.0.timing.wall_fps)" -v s="$(jget "$R" sequences.0.timing.wall_s)" \
  'BEGIN { exit !(w > 0 && s > 0 && (w * s - 1081) ^ 2 < 1) }' ||
  fail "wall_fps $(jget "$R" sequences.0.timing.wall_fps) is not frames / wall_s $(jget "$R" sequences.0.timing.wall_s)"
expect_eq "gyro_aided in the report" "$(jget "$T/j.json" gyro_aided)" true
expect_eq "gyro_aided off by default" "$(jget "$R" gyro_aided)" false
# Gyro-aided poses have their own variance factor.
expect_eq "gyro-aided factor in the report" "$(jget "$T/j.json" gyro_vo_covariance_scale)" 2
expect_eq "no gyro-aided factor by default" "$(jget "$R" gyro_vo_covariance_scale)" "<missing gyro_vo_covariance_scale>"
expect_eq "factor by default" "$(jget "$R" vo_covariance_scale)" 4
expect_eq "gyro frames = tracked - 1" "$(jget "$T/j.json" sequences.0.bitvo.gyro_frames)" \
  "$(($(jget "$T/j.json" sequences.0.bitvo.tracked) - 1))"
expect_eq "no gyro frames by default" "$(jget "$R" sequences.0.bitvo.gyro_frames)" 0
# The report names the simulator's settings and the true initial biases.
expect_eq "turn-on bias in the report" "$(jget "$T/j.json" simulator.turn_on_acc_bias)" 0.05
expect_eq "no turn-on bias by default" "$(jget "$R" simulator.turn_on_acc_bias)" 0
expect_eq "texture seed in the report" "$(jget "$R" simulator.texture_seed)" 1
expect_eq "no initial bias by default" "$(jget "$R" sequences.0.imu_true_initial_bias.acc.0)" 0
CHECKS=$((CHECKS + 1))
awk -v a="$(jget "$T/j.json" sequences.0.imu_true_initial_bias.acc.0)" 'BEGIN { exit !(a != 0 && a > -0.25 && a < 0.25) }' ||
  fail "drawn initial accelerometer bias: $(jget "$T/j.json" sequences.0.imu_true_initial_bias.acc.0)"

# A sequence without an IMU is refused by name; EuRoC V1_01's excerpt has one.
EUROC="$SRC/../shared/data/euroc/V1_01_easy_head"
if [ ! -d "$EUROC" ]; then
  echo "FAIL: EuRoC data not found at $EUROC (../shared/data beside the repository)" >&2
  exit 1
fi
run "$BITVIO" run "$EUROC" --no-progress --no-plots --out "$T/eu"
expect_eq "euroc exit code" "$RC" 0
expect_eq "euroc report name" "$(jget "$T/eu/report.json" sequences.0.name)" V1_01_easy_head

# The real-IMU mode (measured V1_02 IMU): 6 s, still at first; the report is
# written (every number finite, or the JSON writer refuses) and names it.
V102="$SRC/../shared/data/euroc/V1_02_medium_imu_gt"
run "$BITVIO" run --real-imu "$V102" --duration 6 --no-progress --no-plots --out "$T/ri"
expect_eq "real-imu exit code" "$RC" 0
expect_eq "real-imu name" "$(jget "$T/ri/report.json" sequences.0.name)" real-imu
expect_eq "real-imu init" "$(jget "$T/ri/report.json" sequences.0.bitvio.init)" "still start"
# The filter assumes the flight's measured vibration, not the datasheet's 2e-3 (dataset::at_least_measured).
expect_eq "real-imu accelerometer noise" "$(jget "$T/ri/report.json" sequences.0.bitvio.imu_noise.acc_noise_density | cut -c1-5)" 0.072
# --imu-noise replaces it, each field in its place.
run "$BITVIO" run --real-imu "$V102" --duration 1 --imu-noise 0.05:0.003:0.004:3e-5 --no-progress --no-plots --out "$T/rn"
expect_eq "imu-noise exit code" "$RC" 0
for f in acc_noise_density:0.05 gyro_noise_density:0.003 acc_random_walk:0.004 gyro_random_walk:3e-05; do
  expect_eq "imu-noise ${f%%:*}" "$(jget "$T/rn/report.json" "sequences.0.bitvio.imu_noise.${f%%:*}")" "${f#*:}"
done

# Bad input: exit code 2, one line naming the problem.
expect_error "bad mode" "relative" "absolute" -- "$BITVIO" run C --mode sideways
expect_error "bad covariance scale" "vo_covariance_scale" -- "$BITVIO" run C --vo-cov-scale -1
expect_error "bad interval" "relative_interval_s" -- "$BITVIO" run C --relative-interval 0
expect_error "imu noise form" "--imu-noise" "ACC_N:GYRO_N:ACC_RW:GYRO_RW" -- "$BITVIO" run C --imu-noise 0.08:0.004
expect_error "imu noise value" "--imu-noise" "gyro_noise_density" -- "$BITVIO" run C --imu-noise 0.08:0:3e-3:2e-5
expect_error "bad gyro-aided factor" "gyro_vo_covariance_scale" -- "$BITVIO" run C --gyro-vo-cov-scale 0
expect_error "latency beyond the buffer" "vo_latency_s" "buffer_s" -- "$BITVIO" run C --vo-latency 0.6
expect_error "latency in absolute mode" "vo_latency_s" "relative" -- "$BITVIO" run C --vo-latency 0.05 --mode absolute
expect_error "missing folder" "no such EuRoC folder" -- "$BITVIO" run /nonexistent/seq
expect_error "unknown trajectory" "unknown trajectory 'Q'" -- "$BITVIO" run Q
mkdir -p "$T/noimu/mav0/cam0/data"
cp "$EUROC/mav0/cam0/sensor.yaml" "$T/noimu/mav0/cam0/"
head -3 "$EUROC/mav0/cam0/data.csv" >"$T/noimu/mav0/cam0/data.csv"
for f in $(tail -n +2 "$T/noimu/mav0/cam0/data.csv" | cut -d, -f2 | tr -d '\r'); do cp "$EUROC/mav0/cam0/data/$f" "$T/noimu/mav0/cam0/data/"; done
expect_error "no IMU" "noimu" "no IMU" -- "$BITVIO" run "$T/noimu" --no-progress

echo "$CHECKS checks, $FAILS failures"
[ "$FAILS" = 0 ]
