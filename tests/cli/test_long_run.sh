#!/usr/bin/env bash
# Memory flatness (issue 7, docs/reliability.md "Long runs"): a 60-s
# simulated sequence through `bitvio run` (scripts/long_run.sh), whose
# resident memory at 60 s must be within the allowance of that at 15 s.
# At 50 FPS (3,001 frames: under two minutes of wall time on the two
# loaded cores) so that it fits a test run; BIT-VO still tracks the curve
# with one map. Allowed: 6 MiB plus 320 bytes per frame (the 256 of the four
# trajectories kept for the ATE, with slack), 6.7 MiB over the 2,250 frames.
# Measured: 3.8 to 4.0 MiB in steps at about 9, 19 and 37 s and none after
# (BIT-VO's warm-up, presumably the heap growing while its map and
# bundle-adjustment problems reach their caps). A leak of about 1.2 KiB per
# frame or more fails, a kept image (64 KiB per frame) by 140 MiB.
#   test_long_run.sh BITVIO
set -u
[ $# -eq 1 ] || { echo "usage: $0 BITVIO" >&2; exit 2; }
BITVIO=$1
HERE=$(cd "$(dirname "$0")" && pwd)
T=$(mktemp -d "${TMPDIR:-/tmp}/bitvio_long.XXXXXX")
trap 'rm -rf "$T"' EXIT
REF_S=15 SAMPLE_S=1 MARGIN_MB=6 PER_FRAME_B=320 \
  bash "$HERE/../../scripts/long_run.sh" "$BITVIO" "$T" 60 --fps 50 --no-progress
RC=$?
if [ "$RC" -ne 0 ]; then
  echo "FAIL: long_run.sh exited with $RC" >&2
  tail -5 "$T/stderr.txt" >&2 2>/dev/null || true
fi
# BIT-VO must have tracked (else the run says nothing about the map's memory).
if [ -s "$T/run/curve/frames.csv" ]; then
  TRACKED=$(awk -F, 'NR > 1 && ($2 == "tracking" || $2 == "initialized") { n++ } END { print n + 0 }' "$T/run/curve/frames.csv")
  if [ "$TRACKED" -lt 2500 ]; then
    echo "FAIL: BIT-VO tracked only $TRACKED of 3,001 frames" >&2
    RC=1
  fi
fi
exit "$RC"
