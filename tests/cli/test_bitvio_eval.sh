#!/usr/bin/env bash
# End-to-end test of `bitvio eval` (docs/evaluation.md).
#   test_bitvio_eval.sh BITVIO CLI_CHECK SOURCE_DIR
set -u
BITVIO=$1
CHECK=$2
SRC=$3
T=$(mktemp -d "${TMPDIR:-/tmp}/bitvio_eval.XXXXXX")
trap 'rm -rf "$T"' EXIT
FAILS=0
CHECKS=0
. "$(dirname "$0")/lib.sh"

ATE="$SRC/../shared/data/ate"
if [ ! -d "$ATE" ]; then
  echo "FAIL: evaluation fixtures not found at $ATE (../shared/data beside the repository)" >&2
  exit 1
fi

# The published figure, through the command and its JSON.
run "$BITVIO" eval "$ATE/fr2_desk_groundtruth.txt" "$ATE/fr2_desk_ORB.txt" --keep-duplicates --json
expect_eq "eval exit code" "$RC" 0
echo "$OUT" >"$T/r.json"
RMSE=$(jget "$T/r.json" ate.rmse)
CHECKS=$((CHECKS + 1))
awk -v a="$RMSE" 'BEGIN { d = a - 0.008119; if (d < 0) d = -d; exit !(d <= 1e-6) }' ||
  fail "fr2/desk ATE rmse: got '$RMSE', expected 0.008119 within 1e-6"
expect_eq "scale with se3" "$(jget "$T/r.json" scale)" 1
expect_eq "align" "$(jget "$T/r.json" align)" se3

# Plots: three PNGs a person can look at.
run "$BITVIO" eval "$ATE/fr2_desk_groundtruth.txt" "$ATE/fr2_desk_ORB.txt" --keep-duplicates --plot "$T/plots"
expect_eq "plot exit code" "$RC" 0
for f in trajectory_top.png trajectory_side.png ate_over_time.png; do
  CHECKS=$((CHECKS + 1))
  head -c 8 "$T/plots/$f" 2>/dev/null | od -An -tx1 | grep -q "89 50 4e 47" || fail "$f is not a PNG"
  [ "$(stat -c %s "$T/plots/$f" 2>/dev/null || echo 0)" -gt 5000 ] || fail "$f is empty or tiny"
done

# Readable output.
run "$BITVIO" eval "$ATE/V102_groundtruth.csv" "$ATE/V102.txt" --keep-duplicates --align sim3
expect_eq "sim3 exit code" "$RC" 0
printf '%s' "$OUT" | grep -q "ATE translation" || fail "no ATE line in: $OUT"

# Bad input: exit 2, a message naming the file and line.
printf '1 0 0 0 0 0 0 1\n2 0 0 x 0 0 0 1\n' >"$T/bad.txt"
expect_error "non-number" "bad.txt:2" "not a number" -- "$BITVIO" eval "$T/bad.txt" "$ATE/fr2_desk_ORB.txt"
expect_error "duplicate stamps" "fr2_desk_groundtruth.txt:10863" "duplicate" -- "$BITVIO" eval "$ATE/fr2_desk_groundtruth.txt" "$ATE/fr2_desk_ORB.txt"
expect_error "missing file" "nope.txt" -- "$BITVIO" eval "$T/nope.txt" "$ATE/fr2_desk_ORB.txt"
expect_error "bad align" "alignment 'affine'" -- "$BITVIO" eval "$ATE/fr2_desk_ORB.txt" "$ATE/fr2_desk_ORB.txt" --align affine
expect_error "no subcommand" "bitvio" -- "$BITVIO"
# Lenient: the bad row is skipped and counted.
printf '1 0 0 0 0 0 0 1\n2 0 0 x 0 0 0 1\n3 1 0 0 0 0 0 1\n4 2 0 0 0 0 0 1\n5 3 1 0 0 0 0 1\n' >"$T/lenient.txt"
run "$BITVIO" eval "$T/lenient.txt" "$T/lenient.txt" --lenient --json
expect_eq "lenient exit code" "$RC" 0
echo "$OUT" >"$T/l.json"
expect_eq "lenient skipped rows" "$(jget "$T/l.json" skipped_rows)" 2

# bitvio simulate: an EuRoC folder, whose ground truth scores zero against itself.
run "$BITVIO" simulate --trajectory curve --duration 0.1 --out "$T/sim"
expect_eq "simulate exit code" "$RC" 0
expect_eq "simulated frames" "$(ls "$T/sim/mav0/cam0/data" | wc -l)" 31
expect_eq "simulated imu rows" "$(($(wc -l <"$T/sim/mav0/imu0/data.csv") - 1))" 41
GT="$T/sim/mav0/state_groundtruth_estimate0/data.csv"
run "$BITVIO" eval "$GT" "$GT" --json
echo "$OUT" >"$T/s.json"
SELF=$(jget "$T/s.json" ate.rmse)
CHECKS=$((CHECKS + 1))
awk -v a="$SELF" 'BEGIN { exit !(a + 0 == a && a < 1e-12) }' || fail "self ATE: got '$SELF', expected 0 (below 1e-12)"
expect_error "simulate into a used folder" "already exists" -- "$BITVIO" simulate --duration 0.1 --out "$T/sim"
expect_error "simulate unknown trajectory" "--trajectory" -- "$BITVIO" simulate --trajectory spiral --out "$T/sim2"
expect_error "simulate too long" "exceeds the trajectory's" -- "$BITVIO" simulate --trajectory C --duration 9 --out "$T/sim3"
expect_error "simulate missing file" "/nonexistent.txt" -- "$BITVIO" simulate --trajectory file:/nonexistent.txt --out "$T/sim3"
expect_error "simulate blur too long" "blur_exposure_s" -- "$BITVIO" simulate --blur-exposure 0.1 --out "$T/sim3"
expect_error "simulate negative turn-on bias" "--turn-on-acc-bias" -- "$BITVIO" simulate --turn-on-acc-bias -0.1 --out "$T/sim3"
expect_error "simulate turn-on bias on a real IMU" "not to --real-imu" -- "$BITVIO" simulate --real-imu "$T/nope" --turn-on-gyro-bias 0.003 --out "$T/sim3"
expect_error "simulate non-finite turn-on bias" "--turn-on-gyro-bias" -- "$BITVIO" simulate --turn-on-gyro-bias nan --out "$T/sim3"
# Turn-on biases: the ground truth carries the drawn biases (EuRoC columns
# 12-14 gyro, 15-17 accelerometer), constant but for the walk; none without.
run "$BITVIO" simulate --trajectory curve --duration 0.1 --turn-on-acc-bias 0.05 --turn-on-gyro-bias 0.003 --out "$T/simb"
expect_eq "simulate turn-on exit code" "$RC" 0
GTB="$T/simb/mav0/state_groundtruth_estimate0/data.csv"
CHECKS=$((CHECKS + 1))
awk -F, 'NR == 2 { a = $15 * $15 + $16 * $16 + $17 * $17; g = $12 * $12 + $13 * $13 + $14 * $14;
                   exit !(a > 1e-8 && a < 0.25 * 9 && g > 1e-12 && g < 1e-4 * 9) }' "$GTB" ||
  fail "turn-on biases: first ground-truth row $(sed -n 2p "$GTB")"
CHECKS=$((CHECKS + 1))
awk -F, 'NR == 2 { exit !($15 == 0 && $16 == 0 && $17 == 0 && $12 == 0) }' "$GT" ||
  fail "no turn-on biases: first ground-truth row $(sed -n 2p "$GT")"
expect_error "simulate time scale on analytic" "--time-scale" -- "$BITVIO" simulate --time-scale 2 --out "$T/sim3"
expect_error "simulate bad texture image" "nope.png" -- "$BITVIO" simulate --texture-image "$T/nope.png" --out "$T/sim3"
# The suite: C is 0.5 s still, then 2.0 m straight at 0.5 m/s (ramp 0.6 s), 4.8 s; default duration is the whole path.
run "$BITVIO" simulate --trajectory C --fps 10 --imu-rate 50 --out "$T/simC"
expect_eq "suite C exit code" "$RC" 0
expect_eq "suite C frames" "$(ls "$T/simC/mav0/cam0/data" | wc -l)" 49
# A file trajectory, slowed down twice: 1 s of V1_02 spans 2 s.
run "$BITVIO" simulate --trajectory "file:$SRC/../shared/data/trajectories/euroc_V1_02_medium.txt" --time-scale 2 \
    --duration 2 --fps 5 --imu-rate 20 --out "$T/simF"
expect_eq "file trajectory exit code" "$RC" 0
expect_eq "file trajectory frames" "$(ls "$T/simF/mav0/cam0/data" | wc -l)" 11
# The real-IMU mode: the IMU rows are the data set's.
run "$BITVIO" simulate --real-imu "$SRC/../shared/data/euroc/V1_02_medium_imu_gt" --duration 0.5 --fps 10 --out "$T/simR"
expect_eq "real-IMU exit code" "$RC" 0
expect_eq "real-IMU first row" "$(sed -n 2p "$T/simR/mav0/imu0/data.csv" | cut -d, -f1)" \
          "$(awk -F, -v t0="$(sed -n 2p "$SRC/../shared/data/euroc/V1_02_medium_imu_gt/mav0/gt0/data.csv" | cut -d, -f1)" \
             'NR > 1 && $1 >= t0 { print $1; exit }' "$SRC/../shared/data/euroc/V1_02_medium_imu_gt/mav0/imu0/data.csv")"

echo "$CHECKS checks, $FAILS failed"
[ "$FAILS" = 0 ]
