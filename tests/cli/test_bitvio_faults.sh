#!/usr/bin/env bash
# End-to-end test of `bitvio run`'s fault injection (docs/reliability.md,
# docs/cli.md): every option on one short run, the report's "faults" object
# against frames.csv and the options given, finite outputs, and bad values.
#   test_bitvio_faults.sh BITVIO CLI_CHECK SOURCE_DIR
set -u
BITVIO=$1
CHECK=$2
SRC=$3
T=$(mktemp -d "${TMPDIR:-/tmp}/bitvio_faults.XXXXXX")
trap 'rm -rf "$T"' EXIT
FAILS=0
CHECKS=0
. "$(dirname "$0")/lib.sh"
: "$SRC"

# 3.6 s of suite C (1081 frames; BIT-VO from about 1.9 s, fusion from about 2.8 s) with every fault on.
run "$BITVIO" run C --duration 3.6 --out "$T/r" --no-progress --no-plots \
  --drop-frames 0.05 --frame-burst 2:10 --frame-reorder 0.01 --frame-jitter-us 100 \
  --imu-gap 2.5013:0.1 --imu-spikes 0.01 --imu-spike-size 120:12 --imu-jitter-us 50 --imu-reorder 0.01 \
  --vo-blackout 2.8:0.3 --vo-outliers 0.05 --vo-outlier-size 0.3:10 --vo-scale-step 3:0.5 --corrupt-images 0.02:noise --fault-seed 7 \
  --p-i-c-error 0.01:-0.02:0.03 --estimate-p-i-c
expect_eq "faulted run exit code" "$RC" 0
expect_contains "stdout fault line" "$OUT" "C faults: injected"
expect_contains "stdout fault line: seen" "$OUT" "; seen "
expect_contains "stdout fault line: miscalibration" "$OUT" "camera-in-IMU translation off by 3.74 cm"
R="$T/r/report.json"
O=fault_options
expect_eq "seed" "$(jget "$R" $O.seed)" 7
expect_eq "spike size" "$(jget "$R" $O.imu_spike_acc_m_s2)" 120
expect_eq "spike gyro" "$(jget "$R" $O.imu_spike_gyro_rad_s)" 12
expect_eq "corruption kind" "$(jget "$R" $O.corrupt_kind)" noise
expect_eq "blackout" "$(jget "$R" $O.vo_blackout.duration_s)" 0.3
expect_eq "outlier size" "$(jget "$R" $O.vo_outlier_deg)" 10
expect_eq "scale step" "$(jget "$R" $O.vo_scale_step_factor)" 0.5
expect_eq "p_i_c error" "$(jget "$R" $O.p_i_c_error_m.1)" -0.02
# The filter is given the simulator's calibration (0.006, 0.04, 0.07) m plus
# the error, and estimates p_i_c from it: its sigma shrinks from the 2-cm prior.
V=sequences.0.bitvio
# C starts still: no alignment window was tried, none disagreed.
expect_eq "alignment disagreements" "$(jget "$R" $V.align_disagreements)" 0
expect_eq "alignments refuted" "$(jget "$R" $V.alignments_refuted)" 0
CHECKS=$((CHECKS + 1))
awk -v x="$(jget "$R" $V.p_i_c_calibration.0)" -v z="$(jget "$R" $V.p_i_c_calibration.2)" \
  'BEGIN { exit !(x > 0.01599 && x < 0.01601 && z > 0.09999 && z < 0.10001) }' ||
  fail "p_i_c given to the filter: $(jget "$R" $V.p_i_c_calibration.0), $(jget "$R" $V.p_i_c_calibration.2); expected 0.016, 0.1"
for k in 0 1 2; do
  CHECKS=$((CHECKS + 1))
  awk -v s="$(jget "$R" $V.p_i_c_sigma_final.$k)" 'BEGIN { exit !(s > 0 && s < 0.02) }' ||
    fail "p_i_c sigma $k: $(jget "$R" $V.p_i_c_sigma_final.$k), expected in (0, 0.02)"
done
CHECKS=$((CHECKS + 1))
awk -v a="$(jget "$R" $O.frame_jitter_s)" 'BEGIN { exit !(a == 1e-4) }' || fail "frame jitter: $(jget "$R" $O.frame_jitter_s) s, expected 1e-4"
I=sequences.0.faults.injected
S=sequences.0.faults.seen
expect_eq "frames in" "$(jget "$R" $I.frames_in)" 1081
expect_eq "burst" "$(jget "$R" $I.frames_burst_lost)" 10
expect_eq "IMU gap: 100 ms at 400 Hz" "$(jget "$R" $I.imu_removed)" 40
DROPPED=$(jget "$R" $I.frames_dropped)
SEEN_FRAMES=$(jget "$R" $S.frames)
expect_eq "frames seen = in - dropped - burst" "$SEEN_FRAMES" "$((1081 - DROPPED - 10))"
expect_eq "report frames" "$(jget "$R" sequences.0.frames)" "$SEEN_FRAMES"
expect_eq "late frames: BIT-VO's bad stamps" "$(jget "$R" $S.bitvo_bad_timestamps)" "$(jget "$R" $S.frames_out_of_order)"
for k in frames_dropped frames_reordered frames_jittered images_corrupted imu_spiked imu_jittered imu_reordered vo_blacked_out vo_outliers vo_scaled; do
  CHECKS=$((CHECKS + 1))
  [ "$(jget "$R" $I.$k)" -gt 0 ] 2>/dev/null || fail "injected $k: $(jget "$R" $I.$k), expected > 0"
done
CHECKS=$((CHECKS + 1))
[ "$(jget "$R" $S.imu_gaps)" -ge 1 ] 2>/dev/null || fail "the IMU gap was not seen: $(jget "$R" $S.imu_gaps)"
# A refit that gave up was a refit first.
CHECKS=$((CHECKS + 1))
[ "$(jget "$R" $S.scale_refit_fallbacks)" -le "$(jget "$R" $S.scale_refits)" ] 2>/dev/null ||
  fail "refits given up: $(jget "$R" $S.scale_refit_fallbacks), refits $(jget "$R" $S.scale_refits)"
# frames.csv: one row per frame seen, the last column says what the link did.
F="$T/r/C/frames.csv"
expect_eq "frames.csv rows" "$(($(wc -l <"$F") - 1))" "$SEEN_FRAMES"
expect_eq "frames.csv header" "$(head -1 "$F" | awk -F, '{ print $NF }')" vo_fault
expect_eq "blackout rows" "$(awk -F, '$NF == "blackout"' "$F" | wc -l)" "$(jget "$R" $I.vo_blacked_out)"
expect_eq "outlier rows" "$(awk -F, '$NF == "outlier"' "$F" | wc -l)" "$(jget "$R" $I.vo_outliers)"
# An outlier after the step was scaled too; its row says "outlier".
SCALED_ROWS=$(awk -F, '$NF == "scaled"' "$F" | wc -l)
SCALED=$(jget "$R" $I.vo_scaled)
CHECKS=$((CHECKS + 1))
[ "$SCALED_ROWS" -gt 50 ] && [ "$SCALED" -ge "$SCALED_ROWS" ] && [ "$SCALED" -le "$((SCALED_ROWS + $(jget "$R" $I.vo_outliers)))" ] ||
  fail "scaled poses $SCALED, rows $SCALED_ROWS"
# Never a NaN: the JSON writer refuses non-finite numbers; the trajectories are checked here.
for f in bitvo bitvio imu_only groundtruth; do
  CHECKS=$((CHECKS + 1))
  [ -s "$T/r/C/$f.tum" ] || fail "missing $f.tum"
  CHECKS=$((CHECKS + 1))
  ! grep -qiE 'nan|inf' "$T/r/C/$f.tum" || fail "$f.tum holds a non-finite number"
done
# (On 3.6 s the blackout and the outliers delay fusion past the end: the
# filter runs on the IMU; docs/reliability.md has the full-length figures.)
expect_eq "filter started" "$(jget "$R" sequences.0.bitvio.init)" "still start"
# The reordered frames are left out of the outputs: their stamps increase.
CHECKS=$((CHECKS + 1))
grep -v '^#' "$T/r/C/bitvio.tum" | awk 'NR > 1 && $1 <= prev { bad = 1 } { prev = $1 } END { exit bad }' ||
  fail "bitvio.tum stamps do not increase"
# Without faults the report still has the object, all zero.
run "$BITVIO" run C --duration 1.0 --no-progress --json
echo "$OUT" >"$T/c.json"
expect_eq "no faults: total" "$(jget "$T/c.json" sequences.0.faults.injected.total)" 0
expect_eq "no faults: frames in" "$(jget "$T/c.json" sequences.0.faults.injected.frames_in)" 301
expect_eq "no faults: seen frames" "$(jget "$T/c.json" sequences.0.faults.seen.frames)" 301
case "$(cat "$T/out")" in *"faults: injected"*) fail "fault line printed without faults" ;; esac

# Bad values: exit code 2, one line naming the option (and the field).
expect_error "drop share 1" "--drop-frames" "drop_share" -- "$BITVIO" run C --drop-frames 1
expect_error "drop share nan" "--drop-frames" "drop_share" -- "$BITVIO" run C --drop-frames nan
expect_error "drop share text" "--drop-frames" -- "$BITVIO" run C --drop-frames lots
expect_error "burst form" "--frame-burst" "T:N" -- "$BITVIO" run C --frame-burst 2
expect_error "burst count" "--frame-burst" "whole number" -- "$BITVIO" run C --frame-burst 2:0.5
expect_error "burst start" "--frame-burst" "burst_start_s" -- "$BITVIO" run C --frame-burst -1:5
expect_error "reorder share" "--frame-reorder" "frame_reorder_share" -- "$BITVIO" run C --frame-reorder 1.5
expect_error "frame jitter" "--frame-jitter-us" "frame_jitter_s" -- "$BITVIO" run C --frame-jitter-us -5
expect_error "gap duration" "--imu-gap" "imu_gap.duration_s" -- "$BITVIO" run C --imu-gap 1:-0.1
expect_error "gap period" "--imu-gap" "imu_gap.period_s" -- "$BITVIO" run C --imu-gap 1:0.5:0.2
expect_error "gap form" "--imu-gap" "T:DUR" -- "$BITVIO" run C --imu-gap 1:0.1:2:3
expect_error "spike share" "--imu-spikes" "imu_spike_share" -- "$BITVIO" run C --imu-spikes -0.1
expect_error "spike size" "--imu-spike-size" "ACC:GYRO" -- "$BITVIO" run C --imu-spike-size 100
expect_error "IMU jitter" "--imu-jitter-us" "imu_jitter_s" -- "$BITVIO" run C --imu-jitter-us -1
expect_error "IMU reorder" "--imu-reorder" "imu_reorder_share" -- "$BITVIO" run C --imu-reorder 2
expect_error "blackout form" "--vo-blackout" "T:DUR" -- "$BITVIO" run C --vo-blackout x:1
expect_error "blackout start" "--vo-blackout" "blackout.start_s" -- "$BITVIO" run C --vo-blackout -2:1
expect_error "outlier share" "--vo-outliers" "outlier_share" -- "$BITVIO" run C --vo-outliers 2
expect_error "outlier size" "--vo-outlier-size" "M:DEG" -- "$BITVIO" run C --vo-outlier-size 0.5
expect_error "outlier angle" "--vo-outlier-size" "outlier_deg" -- "$BITVIO" run C --vo-outlier-size 0.5:400
expect_error "scale step form" "--vo-scale-step" "T:FACTOR" -- "$BITVIO" run C --vo-scale-step 3
expect_error "scale step factor" "--vo-scale-step" "scale_step_factor" -- "$BITVIO" run C --vo-scale-step 3:-1
expect_error "scale refit" "scale_refit_outliers" -- "$BITVIO" run C --scale-refit -1
expect_error "scale refit ratio" "scale_refit_ratio" -- "$BITVIO" run C --scale-refit-ratio 1
expect_error "scale refit timeout" "scale_refit_timeout_s" -- "$BITVIO" run C --scale-refit-timeout 0
expect_error "output smoothing" "output_smoothing_s" -- "$BITVIO" run C --smoothing -1
expect_error "still window" "still_max_window_s" -- "$BITVIO" run C --still-max-window 0.1
expect_error "alignment windows" "align_windows" -- "$BITVIO" run C --align-windows 0
expect_error "alignment refutation" "align_refute_poses" -- "$BITVIO" run C --align-refute -1
expect_error "relative scale sigma" "relative_scale_sigma" -- "$BITVIO" run C --relative-scale-sigma -0.1
expect_error "ambiguity sigma" "ambiguity_sigma_rad" -- "$BITVIO" run C --ambiguity-sigma -0.01
expect_error "p_i_c error form" "--p-i-c-error" "X:Y:Z" -- "$BITVIO" run C --p-i-c-error 0.01:0.02
expect_error "p_i_c error value" "--p-i-c-error" "X:Y:Z" -- "$BITVIO" run C --p-i-c-error 0.01:nan:0
expect_error "extrinsic sigma" "extrinsic_translation_sigma" -- "$BITVIO" run C --estimate-p-i-c --extrinsic-sigma 0
expect_error "corruption kind" "--corrupt-images" "fog" -- "$BITVIO" run C --corrupt-images 0.1:fog
expect_error "corruption share" "--corrupt-images" "corrupt_share" -- "$BITVIO" run C --corrupt-images 1.1
expect_error "fault seed" "--fault-seed" -- "$BITVIO" run C --fault-seed many

echo "$CHECKS checks, $FAILS failures"
[ "$FAILS" = 0 ]
