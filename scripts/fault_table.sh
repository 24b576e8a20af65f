#!/usr/bin/env bash
# Reproduces the fault-injection tables of docs/reliability.md: `bitvio run`
# on the simulated A..H suite without faults and then under each fault, one
# run after another (each is a full suite run, 1.5 to 3 minutes), and the
# markdown tables built from their report.json files.
#
#   scripts/fault_table.sh [OUT_DIR] [BUILD_DIR]
#
# OUT_DIR (default build/fault-table) gets one folder per fault with the
# run's report.json and stdout; a fault whose report.json exists is not run
# again (delete the folder to redo it). BUILD_DIR (default build) holds
# tools/bitvio and tests/fpsp_cli_check (the JSON reader of the CLI tests).
# The tables go to stdout; the script exits 1 if a worst case exceeds its
# stated bound.
set -eu
OUT=${1:-build/fault-table}
BUILD=${2:-build}
BITVIO=$BUILD/tools/bitvio
CHECK=$BUILD/tests/fpsp_cli_check
for b in "$BITVIO" "$CHECK"; do
  [ -x "$b" ] || { echo "fault_table.sh: $b not found (build the bitvio_cli and fpsp_cli_check targets)" >&2; exit 2; }
done
SEQS="A B C D E F G H"

# name | bound on the worst SE(3) ATE, % of the path (the worst measured,
# rounded up to 0.5 %, at least 1.5 %; docs/reliability.md) | bitvio run options
FAULTS=(
  "none|1.5|"
  "drop 10 %|1.5|--drop-frames 0.1"
  "bursts|1.5|--frame-burst 2:30:1"
  "IMU gaps|1.5|--imu-gap 2:0.1:1"
  "IMU spikes|1.5|--imu-spikes 0.01"
  "stamp jitter|1.5|--frame-jitter-us 300 --imu-jitter-us 200"
  "reordering|1.5|--frame-reorder 0.02 --imu-reorder 0.02"
  "VO blackout|1.5|--vo-blackout 3:1"
  "VO outliers|1.5|--vo-outliers 0.05"
  "VO scale step|2.5|--vo-scale-step 3:0.4"
  "VO scale step, no refit|2.5|--vo-scale-step 3:0.4 --scale-refit 0"
  "images: block|1.5|--corrupt-images 0.05:block"
  "images: noise|1.5|--corrupt-images 0.05:noise"
  "images: noise, no refit|1.5|--corrupt-images 0.05:noise --scale-refit 0"
  "images: black|1.5|--corrupt-images 0.05:black"
  "images: black, no refit|1.5|--corrupt-images 0.05:black --scale-refit 0"
  "all at once|1.5|--drop-frames 0.05 --frame-burst 2.5:30:1.5 --imu-gap 3:0.1 --imu-spikes 0.01 --frame-jitter-us 300 --imu-jitter-us 200 --frame-reorder 0.01 --imu-reorder 0.01 --vo-blackout 3.5:1 --vo-outliers 0.02 --corrupt-images 0.02:block"
)

slug() { echo "$1" | tr -c 'A-Za-z0-9\n' '_'; }
jget() { "$CHECK" json "$1" "$2" 2>/dev/null || echo "-"; }

# Runs, one after another.
for f in "${FAULTS[@]}"; do
  IFS='|' read -r name bound args <<<"$f"
  dir="$OUT/$(slug "$name")"
  [ -s "$dir/report.json" ] && continue
  mkdir -p "$dir"
  echo "fault_table.sh: $name: $BITVIO run --no-plots --no-progress --out $dir $args" >&2
  # shellcheck disable=SC2086 # the options are split on purpose
  "$BITVIO" run --no-plots --no-progress --out "$dir" $args >"$dir/stdout.txt"
done

# The ATE table: per sequence "rmse m (% of path)", the worst share, the
# bound, and on how many sequences the filter fused BIT-VO's poses (with the
# poses fused in all): elsewhere BIT-VIO is dead reckoning on the IMU.
header="| fault | bitvio run options |"
rule="|---|---|"
for s in $SEQS; do
  header="$header $s |"
  rule="$rule---|"
done
echo "BIT-VIO SE(3) ATE RMSE in metres (and % of the path) on the suite A..H:"
echo
echo "$header worst | bound | fused on (poses) |"
echo "$rule---|---|---|"
status=0
for f in "${FAULTS[@]}"; do
  IFS='|' read -r name bound args <<<"$f"
  R="$OUT/$(slug "$name")/report.json"
  row="| $name | \`${args:-(none)}\` |"
  worst=0
  fused=0
  updates=0
  for i in 0 1 2 3 4 5 6 7; do
    u=$(jget "$R" "sequences.$i.bitvio.updates")
    if [ "$u" != "-" ] && [ "$u" -gt 0 ]; then
      fused=$((fused + 1))
      updates=$((updates + u))
    fi
    rmse=$(jget "$R" "sequences.$i.bitvio.rmse")
    share=$(jget "$R" "sequences.$i.bitvio.share_of_length")
    if [ "$rmse" = "-" ] || [ "$rmse" = "null" ]; then
      row="$row - |"
      worst=999
      continue
    fi
    pct=$(awk -v s="$share" 'BEGIN { printf "%.2f", 100 * s }')
    row="$row $(awk -v r="$rmse" 'BEGIN { printf "%.4f", r }') ($pct %) |"
    worst=$(awk -v a="$worst" -v b="$pct" 'BEGIN { print (b > a ? b : a) }')
  done
  ok=$(awk -v w="$worst" -v b="$bound" 'BEGIN { print (w <= b ? "yes" : "no") }')
  [ "$ok" = yes ] || status=1
  echo "$row $worst % | $bound %$([ "$ok" = yes ] || echo " (exceeded)") | $fused of 8 ($updates) |"
done

# What was injected and what the pipeline saw, summed over A..H.
echo
echo "Injected and seen, summed over A..H (report.json: sequences.N.faults):"
echo
echo "| fault | injected | seen |"
echo "|---|---|---|"
INJ="frames_dropped frames_burst_lost frames_reordered frames_jittered images_corrupted imu_removed imu_spiked imu_jittered imu_reordered vo_blacked_out vo_outliers vo_scaled"
SEEN="bitvo_lost bitvo_bad_frames bitvo_bad_timestamps frames_out_of_order imu_out_of_order imu_gaps imu_spikes vo_gated vo_gate_bypassed vo_rejected map_changes scale_refits realignments filter_failures"
sum() {  # sum REPORT GROUP KEY
  local t=0 v
  for i in 0 1 2 3 4 5 6 7; do
    v=$(jget "$1" "sequences.$i.faults.$2.$3")
    [ "$v" = "-" ] || t=$((t + v))
  done
  echo "$t"
}
for f in "${FAULTS[@]}"; do
  IFS='|' read -r name bound args <<<"$f"
  R="$OUT/$(slug "$name")/report.json"
  inj=""
  for k in $INJ; do
    n=$(sum "$R" injected "$k")
    [ "$n" = 0 ] || inj="$inj${inj:+, }$k $n"
  done
  seen=""
  for k in $SEEN; do
    n=$(sum "$R" seen "$k")
    [ "$n" = 0 ] || seen="$seen${seen:+, }$k $n"
  done
  maps=0
  for i in 0 1 2 3 4 5 6 7; do
    m=$(jget "$R" "sequences.$i.faults.seen.bitvo_maps")
    [ "$m" = "-" ] || maps=$((maps + m))
  done
  echo "| $name | ${inj:-nothing} | ${seen:-nothing}; BIT-VO maps $maps |"
done
exit $status
