#!/usr/bin/env bash
# Long runs (issue 7, docs/reliability.md "Long runs"): streams a long
# simulated sequence through `bitvio run`, samples the process's resident
# memory (VmRSS, VmHWM of /proc/PID/status) every SAMPLE_S seconds of wall
# time, maps wall time to sequence time through the frames.csv being written
# (its last complete row's stamp), prints a table of sequence time against
# memory, and fails if memory is not flat.
#
# usage: scripts/long_run.sh BITVIO OUT [DURATION_S [OPTION...]]
#   BITVIO      the bitvio binary (build/tools/bitvio)
#   OUT         directory for the run's outputs and the memory samples
#   DURATION_S  sequence seconds (default 600)
#   OPTION...   more `bitvio run` options (e.g. --fps 100)
# Environment:
#   TRAJECTORY  simulator trajectory (default curve: a 1.5 m arc with a
#               slow height change; it loops for ever and stays in its
#               room; BIT-VO tracks it with one map for about 130 s, until
#               its shrinking scale loses it for good, and on the 0.4 m
#               circle for about 40 s)
#   SAMPLE_S    wall seconds between samples (default 5)
#   REF_S       sequence second of the reference sample (default 60)
#   MARGIN_MB   fixed allowance [MiB] (default 8)
#   PER_FRAME_B allowance per frame between the two samples [bytes] (default 320)
#
# The check: RSS at the last sample taken while frames were streaming must
# not exceed RSS at REF_S by more than MARGIN_MB + PER_FRAME_B * (frames in
# between). What legitimately grows is the four trajectories kept for the
# TUM files and the whole-run ATE (BIT-VO, BIT-VIO, IMU-only, ground truth:
# one 64-byte eval::Pose each per frame, 256 bytes); 320 leaves 25 % for
# page and allocator granularity. MARGIN_MB absorbs heap noise (glibc keeps
# freed chunks, bundle-adjustment problems vary in size). Anything growing
# by a kilobyte per frame, or a buffer of frames, fails by far.
# The peak of the whole process (the final evaluation and the TUM files
# included) is /usr/bin/time's maximum resident set size, reported beside.
# Memory in MiB (2^20 bytes; /proc and /usr/bin/time give KiB).
# Exit status: 0 flat, 1 not flat, 2 usage or the run failed.
set -euo pipefail

usage() {
  echo "usage: $0 BITVIO OUT [DURATION_S [OPTION...]]" >&2
  exit 2
}
[ $# -ge 2 ] || usage
BITVIO=$1
OUT=$2
DURATION=${3:-600}
shift $(($# < 3 ? $# : 3))
TRAJECTORY=${TRAJECTORY:-curve}
SAMPLE_S=${SAMPLE_S:-5}
REF_S=${REF_S:-60}
MARGIN_MB=${MARGIN_MB:-8}
PER_FRAME_B=${PER_FRAME_B:-320}
[ -x "$BITVIO" ] || { echo "$BITVIO: not an executable" >&2; exit 2; }
[ -x /usr/bin/time ] || { echo "/usr/bin/time is missing (Debian package time)" >&2; exit 2; }
awk -v d="$DURATION" -v r="$REF_S" 'BEGIN { exit !(d > 0 && r > 0 && r < d) }' ||
  { echo "DURATION_S ($DURATION) must be > REF_S ($REF_S) > 0" >&2; exit 2; }

mkdir -p "$OUT"
RUN="$OUT/run"
rm -rf "$RUN"
SAMPLES="$OUT/memory.tsv"
CMD=("$BITVIO" run "$TRAJECTORY" --duration "$DURATION" --no-plots --out "$RUN" "$@")
echo "${CMD[*]}" >"$OUT/command.txt"

/usr/bin/time -v -o "$OUT/time.txt" "${CMD[@]}" >"$OUT/stdout.txt" 2>"$OUT/stderr.txt" &
TIME_PID=$!
PID=""
for _ in $(seq 200); do  # bitvio is /usr/bin/time's child
  PID=$(pgrep -P "$TIME_PID" || true)
  [ -n "$PID" ] && break
  sleep 0.05
done
[ -n "$PID" ] || { wait "$TIME_PID" || true; echo "bitvio did not start (see $OUT/stderr.txt)" >&2; exit 2; }
trap 'kill "$PID" 2>/dev/null || true' INT TERM

FRAMES="$RUN/$TRAJECTORY/frames.csv"
START=$(date +%s.%N)
printf 'wall_s\tseq_s\tframes\trss_kb\thwm_kb\tstreaming\n' >"$SAMPLES"
last_frames=0
while kill -0 "$PID" 2>/dev/null; do
  status=$(awk '/^VmRSS|^VmHWM/ { printf "%s ", $2 }' "/proc/$PID/status" 2>/dev/null || true)
  now=$(date +%s.%N)
  t_ns=0
  frames=0
  if [ -s "$FRAMES" ]; then
    # The row before the last is complete (the last may be half flushed).
    frames=$(($(wc -l <"$FRAMES") - 2))
    t_ns=$(tail -n 2 "$FRAMES" | head -n 1 | cut -d, -f1)
    [[ "$t_ns" =~ ^[0-9]+$ ]] || { t_ns=0; frames=0; }
    [ "$frames" -ge 0 ] || frames=0
  fi
  if [ -n "$status" ]; then
    read -r rss hwm <<<"$status"
    streaming=$((frames > last_frames ? 1 : 0))
    awk -v w="$now" -v s="$START" -v t="$t_ns" -v f="$frames" -v r="$rss" -v h="$hwm" -v g="$streaming" \
      'BEGIN { printf "%.1f\t%.3f\t%d\t%d\t%d\t%d\n", w - s, t / 1e9, f, r, h, g }' >>"$SAMPLES"
    last_frames=$frames
  fi
  sleep "$SAMPLE_S"
done
RC=0
wait "$TIME_PID" || RC=$?
trap - INT TERM
if [ "$RC" -ne 0 ]; then
  echo "bitvio run failed with status $RC (see $OUT/stderr.txt)" >&2
  exit 2
fi
PEAK_KB=$(awk -F: '/Maximum resident set size/ { gsub(/ /, "", $2); print $2 }' "$OUT/time.txt")
WALL=$(awk '/Elapsed \(wall clock\)/ { print $NF }' "$OUT/time.txt")

# The table (about ten rows: every DURATION/10 s of sequence), the two
# samples compared, and the verdict.
awk -F'\t' -v dur="$DURATION" -v ref="$REF_S" -v margin="$MARGIN_MB" -v pfb="$PER_FRAME_B" -v peak="$PEAK_KB" \
  -v wall="$WALL" -v cmd="$(cat "$OUT/command.txt")" '
  NR == 1 { next }
  {
    n++; w[n] = $1; t[n] = $2; f[n] = $3; rss[n] = $4; hwm[n] = $5; g[n] = $6
    if (!iref && $2 >= ref) iref = n
    if ($3 > fmax) fmax = $3
  }
  END {
    # The end: the last sample taken while frames.csv was growing and before
    # it reached its final length (its last rows are flushed only when the
    # file is closed, after the final evaluation).
    for (i = 1; i <= n; ++i) if (g[i] == 1 && f[i] < fmax) iend = i
    mb = 1024.0
    printf "%s\n", cmd
    printf "%9s %9s %9s %9s %9s\n", "seq_s", "wall_s", "frames", "RSS_MiB", "peak_MiB"
    step = dur / 10; next_t = 0; mx = 0
    for (i = 1; i <= n; ++i) {
      mx = (rss[i] > mx ? rss[i] : mx); mx = (hwm[i] > mx ? hwm[i] : mx); pk[i] = mx
      if ((t[i] >= next_t && g[i] == 1) || i == iref || i == iend) {
        printf "%9.1f %9.1f %9d %9.1f %9.1f\n", t[i], w[i], f[i], rss[i] / mb, pk[i] / mb
        while (next_t <= t[i]) next_t += step
      }
    }
    if (!iref || !iend || iend <= iref) {
      printf "too few samples: the reference (%g s) or the end was not seen while streaming\n", ref
      exit 2
    }
    df = f[iend] - f[iref]; drss = rss[iend] - rss[iref]
    allow = margin * mb + pfb * df / 1024.0
    printf "at %.1f s: RSS %.1f MiB, peak so far %.1f MiB\n", t[iref], rss[iref] / mb, pk[iref] / mb
    printf "at %.1f s: RSS %.1f MiB, peak so far %.1f MiB\n", t[iend], rss[iend] / mb, pk[iend] / mb
    if (mx > peak) peak = mx  # the kernel updates the high-water mark lazily: the larger figure
    printf "process peak (final evaluation and files included): %.1f MiB; wall time %s\n", peak / mb, wall
    per = (df > 0 ? drss * 1024.0 / df : 0)
    printf("growth %.2f MiB over %d frames (%.0f bytes per frame); allowed %.2f MiB (%g MiB + %g B per frame)\n", drss / mb, df, per, allow / mb, margin, pfb)
    if (drss > allow) { print "NOT FLAT"; exit 1 }
    print "flat"
  }' "$SAMPLES"
