#!/usr/bin/env bash
# The issues' accuracy targets on the built-in A..H suite, as `make demo`
# runs it (`bitvio run` with no dataset; docs/results.md):
# - BIT-VO (issue 5): Sim(3) ATE RMSE at most 3 % of the path, no lost frame;
# - BIT-VIO (issue 6): SE(3) ATE RMSE below BIT-VO's and at most 1 % of the
#   path, jitter at least 5x below BIT-VO's.
# Each sequence is checked on its own, so a failure names it.
#   test_bitvio_suite.sh BITVIO CLI_CHECK
set -u
BITVIO=$1
CHECK=$2
T=$(mktemp -d "${TMPDIR:-/tmp}/bitvio_suite.XXXXXX")
trap 'rm -rf "$T"' EXIT
FAILS=0
CHECKS=0
. "$(dirname "$0")/lib.sh"

run "$BITVIO" run --no-plots --no-progress --out "$T/s"
expect_eq "run exit code" "$RC" 0
R="$T/s/report.json"
# holds WHAT EXPR A B: the awk expression over a and b holds
holds() {
  CHECKS=$((CHECKS + 1))
  awk -v a="$3" -v b="$4" "BEGIN { exit !($2) }" || fail "$1 ($3, $4)"
}
k=0
for s in A B C D E F G H; do
  p="sequences.$k"
  expect_eq "sequence $k" "$(jget "$R" "$p.name")" "$s"
  vo=$(jget "$R" "$p.bitvo.rmse")
  vio=$(jget "$R" "$p.bitvio.rmse")
  len=$(jget "$R" "$p.length_m")
  holds "$s: BIT-VO Sim(3) RMSE over 3 % of the path" "a <= 0.03 * b" "$vo" "$len"
  expect_eq "$s: BIT-VO lost frames" "$(jget "$R" "$p.bitvo.lost")" 0
  holds "$s: BIT-VIO RMSE not below BIT-VO's" "a < b" "$vio" "$vo"
  holds "$s: BIT-VIO SE(3) RMSE over 1 % of the path" "a <= 0.01 * b" "$vio" "$len"
  holds "$s: BIT-VIO jitter not 5x below BIT-VO's" "5 * a <= b" "$(jget "$R" "$p.bitvio.jitter")" \
    "$(jget "$R" "$p.bitvo.jitter")"
  k=$((k + 1))
done

echo "$CHECKS checks, $FAILS failures"
[ "$FAILS" = 0 ]
