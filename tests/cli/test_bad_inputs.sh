#!/usr/bin/env bash
# The bad-input catalogue of docs/reliability.md ("Bad-input catalogue"):
# each bad input is made in a scratch folder, most from a copy of the real
# EuRoC excerpt, and fed to every command that reads it. Errors must exit 2
# with one line on stderr naming the file and line or field; the lenient
# cases must run to the end, count what they met, and write finite outputs.
#
#   test_bad_inputs.sh FPSP BITVIO CLI_CHECK SOURCE_DIR [fpsp|bitvio|eval ...]
#
# CLI_CHECK is the helper built from cli_check.cpp (test PNGs, JSON);
# SOURCE_DIR the repository, with the data in ../shared/data beside it.
set -u
if [ $# -lt 4 ]; then
  echo "usage: $0 FPSP BITVIO CLI_CHECK SOURCE_DIR [section ...]" >&2
  exit 1
fi
FPSP=$1
BITVIO=$2
CHECK=$3
SRC=$4
shift 4
SECTIONS=${*:-fpsp bitvio eval}

T=$(mktemp -d "${TMPDIR:-/tmp}/bad_inputs.XXXXXX")
trap 'rm -rf "$T"' EXIT
FAILS=0
CHECKS=0
. "$(dirname "$0")/lib.sh"

EUROC="$SRC/../shared/data/euroc/V1_01_easy_head"
V102="$SRC/../shared/data/euroc/V1_02_medium_imu_gt"
for d in "$EUROC" "$V102"; do
  if [ ! -d "$d" ]; then
    echo "FAIL: EuRoC data not found at $d (../shared/data beside the repository)" >&2
    exit 1
  fi
done

# The base sequence: the excerpt's first 3 frames (data.csv lines 2-4), its
# first 39 IMU and ground-truth rows (lines 2-40), both sensor.yaml files.
C=mav0/cam0
I=mav0/imu0
G=mav0/state_groundtruth_estimate0
B=$T/base
mkdir -p "$B/$C/data" "$B/$I" "$B/$G"
cp "$EUROC/$C/sensor.yaml" "$B/$C/"
cp "$EUROC/$I/sensor.yaml" "$B/$I/"
head -4 "$EUROC/$C/data.csv" >"$B/$C/data.csv"
head -40 "$EUROC/$I/data.csv" >"$B/$I/data.csv"
head -40 "$EUROC/$G/data.csv" >"$B/$G/data.csv"
FRAMES=()
for f in $(tail -n +2 "$B/$C/data.csv" | cut -d, -f2 | tr -d '\r'); do
  cp "$EUROC/$C/data/$f" "$B/$C/data/"
  FRAMES+=("$f")
done
F0=${FRAMES[0]}
F1=${FRAMES[1]}
stamp() { sed -n "$2p" "$1" | cut -d, -f1; }  # stamp FILE LINE

# mk NAME: a fresh copy of the base sequence at $T/NAME.
mk() {
  rm -rf "${T:?}/$1"
  cp -r "$B" "$T/$1"
}
# Broken PNGs made from a real frame.
corrupt_png() { printf 'this is not a PNG\n' >"$1"; }
truncate_png() { head -c 3000 "$B/$C/data/$F0" >"$1"; }
damage_png() {  # inverts one byte in the middle (inside an IDAT chunk)
  cp "$B/$C/data/$F0" "$1"
  local n b
  n=$(($(stat -c %s "$1") / 2))
  b=$(od -An -tu1 -j "$n" -N1 "$1" | tr -d ' ')
  printf "\\x$(printf %02x $((b ^ 255)))" | dd of="$1" bs=1 seek="$n" conv=notrunc status=none
}
# Unreadable files: chmod 000 stops everyone but root, so as root the command
# runs as nobody (setpriv); elsewhere those checks are skipped, saying so.
as_reader() {
  if [ "$(id -u)" != 0 ]; then
    "$@"
  else
    setpriv --reuid=65534 --regid=65534 --clear-groups -- "$@"
  fi
}
can_test_unreadable() { [ "$(id -u)" != 0 ] || command -v setpriv >/dev/null; }
chmod 755 "$T"  # nobody must reach the files (mktemp -d makes the folder 700)
mkdir -p "$T/pub"
chmod 1777 "$T/pub"  # and may write its outputs here

# no_nan WHAT FILE...: no NaN or infinity in the files
no_nan() {
  local what=$1
  shift
  CHECKS=$((CHECKS + 1))
  if grep -Eiq '(^|[^a-z])(nan|inf)' "$@"; then fail "$what: a NaN or infinity in $*"; fi
}

# --------------------------------------------------------------------- fpsp ---
section_fpsp() {
  write_spec_sobel "$T/sobel.txt"
  local K=(run "$T/sobel.txt" --rows 32 --cols 32)

  # Images: fpsp run KERNEL --image FILE.
  truncate_png "$T/trunc.png"
  damage_png "$T/damaged.png"
  : >"$T/empty.png"
  mkdir -p "$T/dir.png"
  expect_error "--image truncated PNG" "trunc\.png: cannot decode image \(unreadable or corrupt\)" "decoder: libpng error" \
    -- "$FPSP" "${K[@]}" --image "$T/trunc.png" --out "$T/e"
  expect_error "--image damaged PNG" "damaged\.png: cannot decode image \(unreadable or corrupt\)" "decoder: libpng error" \
    -- "$FPSP" "${K[@]}" --image "$T/damaged.png" --out "$T/e"
  expect_error "--image empty file" "empty\.png: cannot decode image" -- "$FPSP" "${K[@]}" --image "$T/empty.png" --out "$T/e"
  expect_error "--image is a folder" "dir\.png: is a directory, not an image file" \
    -- "$FPSP" "${K[@]}" --image "$T/dir.png" --out "$T/e"
  if can_test_unreadable; then
    cp "$B/$C/data/$F0" "$T/noperm.png"
    chmod 000 "$T/noperm.png"
    expect_error "--image unreadable" "noperm\.png: cannot open for reading" \
      -- as_reader "$FPSP" "${K[@]}" --image "$T/noperm.png" --out "$T/e"
  else
    echo "note: unreadable files not tested (root without setpriv)"
  fi
  [ -e "$T/e" ] && fail "fpsp run: a bad image created the output folder"

  # A frame of another size is fitted like any image: a notice, exit 0.
  run "$FPSP" run "$T/sobel.txt" --image "$B/$C/data/$F0" --out "$T/o_fit" --json
  expect_eq "--image 752x480 exit code" "$RC" 0
  expect_eq "--image 752x480 notice" "$ERR" "fpsp: $B/$C/data/$F0: resampled 752x480 -> 256x256"
  expect_eq "--image 752x480 notice in report.json" "$(jget "$T/o_fit/report.json" notices.0)" "resampled 752x480 -> 256x256"

  # Sequences: fpsp run --sequence on broken copies of the excerpt. Each
  # damaged frame is frame 0, so no notice of a good frame comes first.
  local s
  for s in corrupt trunc damaged empty; do
    mk "fs_$s"
    case $s in
      corrupt) corrupt_png "$T/fs_$s/$C/data/$F0" ;;
      trunc) truncate_png "$T/fs_$s/$C/data/$F0" ;;
      damaged) damage_png "$T/fs_$s/$C/data/$F0" ;;
      empty) : >"$T/fs_$s/$C/data/$F0" ;;
    esac
    expect_error "--sequence $s frame" "^fpsp: frame 0 of 3: .*fs_$s/$C/data/$F0: cannot decode image \(unreadable or corrupt\)" \
      -- "$FPSP" run --sequence "$T/fs_$s" --out "$T/x_$s"
    [ -e "$T/x_$s/summary.json" ] && fail "--sequence $s frame: summary.json written"
  done
  mk fs_dir
  rm "$T/fs_dir/$C/data/$F1"
  mkdir "$T/fs_dir/$C/data/$F1"
  expect_error "--sequence frame is a folder" "frame 1 of 3: .*$F1: not a regular file \(listed at .*fs_dir/$C/data\.csv:3\)" \
    -- "$FPSP" run --sequence "$T/fs_dir" --out "$T/x"
  if can_test_unreadable; then
    mk fs_noperm
    chmod 000 "$T/fs_noperm/$C/data/$F0"
    expect_error "--sequence unreadable frame" "frame 0 of 3: .*$F0: cannot open for reading" \
      -- as_reader "$FPSP" run --sequence "$T/fs_noperm" --out "$T/pub/x_noperm"
  fi
  # Wrong size: every frame is fitted to the array; a frame of another size
  # gets its own notice (once, from its frame on), here and in summary.json.
  mk fs_size
  "$CHECK" png "$T/fs_size/$C/data/$F1" 100 120 || fail "cannot write the 120x100 frame"
  run "$FPSP" run --sequence "$T/fs_size" --out "$T/o_size"
  expect_eq "--sequence wrong-size frame exit code" "$RC" 0
  expect_contains "--sequence wrong-size frame notice" "$ERR" "resampled 120x100 -> 256x256 (from frame 1 on; shown once)"
  expect_eq "--sequence wrong-size notice in summary.json" "$(jget "$T/o_size/summary.json" notices.1.notice)" "resampled 120x100 -> 256x256"
  expect_eq "--sequence wrong-size notice's first frame" "$(jget "$T/o_size/summary.json" notices.1.first_frame)" 1
  expect_eq "--sequence wrong-size frames" "$(jget "$T/o_size/summary.json" frames)" 3

  # data.csv: truncated, stamps, missing files, empty.
  mk fs_tcsv
  printf '%s\n%s\n%s' "$(sed -n 1p "$B/$C/data.csv")" "$(sed -n 2p "$B/$C/data.csv")" "$(sed -n 3p "$B/$C/data.csv" | head -c 11)" \
    >"$T/fs_tcsv/$C/data.csv"
  expect_error "--sequence data.csv cut in a stamp" "fs_tcsv/$C/data\.csv:3: malformed row '$(stamp "$B/$C/data.csv" 3 | head -c 11)' \(expected 'timestamp \[ns\],filename'\)" \
    -- "$FPSP" run --sequence "$T/fs_tcsv" --out "$T/x"
  mk fs_tname
  head -c $(($(head -3 "$B/$C/data.csv" | wc -c) + 30)) "$B/$C/data.csv" >"$T/fs_tname/$C/data.csv"
  expect_error "--sequence data.csv cut in a file name" "frame 2 of 3: .*fs_tname/$C/data/[0-9]{10}: no such file \(listed at .*data\.csv:4\)" \
    -- "$FPSP" run --sequence "$T/fs_tname" --out "$T/x"
  mk fs_dup
  sed -i "3s/^[0-9]*/$(stamp "$B/$C/data.csv" 2)/" "$T/fs_dup/$C/data.csv"
  expect_error "--sequence duplicate stamp" "fs_dup/$C/data\.csv:3: timestamp $(stamp "$B/$C/data.csv" 2) is not after the previous row's $(stamp "$B/$C/data.csv" 2)" \
    -- "$FPSP" run --sequence "$T/fs_dup" --out "$T/x"
  mk fs_back
  sed -i '2{h;d};3{G}' "$T/fs_back/$C/data.csv"
  expect_error "--sequence stamp going back" "fs_back/$C/data\.csv:3: timestamp $(stamp "$B/$C/data.csv" 2) is not after the previous row's $(stamp "$B/$C/data.csv" 3)" \
    -- "$FPSP" run --sequence "$T/fs_back" --out "$T/x"
  mkdir -p "$T/fs_names"
  cp "$B/$C/data/$F0" "$T/fs_names/$F0"
  cp "$B/$C/data/$F0" "$T/fs_names/0$F0"
  expect_error "--sequence folder: two names, one stamp" "fs_names: two images have the timestamp ${F0%.png} \(0$F0, $F0\)" \
    -- "$FPSP" run --sequence "$T/fs_names" --out "$T/x"
  mk fs_missing
  rm "$T/fs_missing/$C/data/$F1"
  expect_error "--sequence missing frame" "frame 1 of 3: .*fs_missing/$C/data/$F1: no such file \(listed at .*fs_missing/$C/data\.csv:3\)" \
    -- "$FPSP" run --sequence "$T/fs_missing" --out "$T/x"
  mk fs_header
  head -1 "$B/$C/data.csv" >"$T/fs_header/$C/data.csv"
  expect_error "--sequence data.csv with only its header" "fs_header/$C/data\.csv: empty sequence \(no frame rows\)" \
    -- "$FPSP" run --sequence "$T/fs_header" --out "$T/x"
  mk fs_zero
  : >"$T/fs_zero/$C/data.csv"
  expect_error "--sequence empty data.csv" "fs_zero/$C/data\.csv: empty sequence \(no frame rows\)" \
    -- "$FPSP" run --sequence "$T/fs_zero" --out "$T/x"
  mk fs_nocsv
  rm "$T/fs_nocsv/$C/data.csv"
  expect_error "--sequence without data.csv" "fs_nocsv: empty sequence \(no images" "no EuRoC data\.csv" \
    -- "$FPSP" run --sequence "$T/fs_nocsv" --out "$T/x"
  [ -e "$T/x" ] && fail "a bad sequence found before the run created the output folder"

  # Kernel text: fpsp profile FILE and fpsp run FILE report the same.
  printf 'kernel k {\n  movx(B, A, west)\n}\n' >"$T/nosemi.txt"
  printf 'kernel k {\n  get_image(A);\n' >"$T/open.txt"
  printf 'kernel k {\n  movx(B, A, west); /* open\n}\n' >"$T/comment.txt"
  printf 'kernel k {\n  movx(Q, A, west);\n}\n' >"$T/word.txt"
  printf 'kernel k {\n  get_image(A);\n}\nkernel k {\n  get_image(B);\n}\n' >"$T/twice.txt"
  printf 'kernel k {\n  in(A, 99999999999999999999);\n}\n' >"$T/number.txt"
  printf 'kernel k {\n  movx(B, A);\n}\n' >"$T/arity.txt"
  printf 'kernel k {\n  OR(A, R5, R6);\n}\n' >"$T/dreg.txt"
  printf 'kernel k {\n  get_image(R5);\n}\n' >"$T/areg.txt"
  { echo "kernel big {"; for _ in $(seq 600); do echo "  movx(B, A, west);"; done; echo "}"; } >"$T/big.txt"
  "$CHECK" png "$T/img.png" 32 32 || fail "cannot write the test image"
  local k pat
  for k in nosemi open comment word twice number arity dreg areg big; do
    case $k in
      nosemi) pat="nosemi\.txt:3:1: expected ';', got '\}'" ;;
      open) pat="open\.txt:3:1: expected '\}' to close kernel k \(at end of file\)" ;;
      comment) pat="comment\.txt:2:21: unterminated comment" ;;
      word) pat="word\.txt:2:8: expected a register, direction or number, got 'Q'" ;;
      twice) pat="twice\.txt:4:8: kernel 'k' is defined twice" ;;
      number) pat="number\.txt:2:9: malformed number '99999999999999999999'" ;;
      arity) pat="kernel 'k', movx\(B, A\) at .*arity\.txt:2: no form of movx takes these arguments" ;;
      dreg) pat="kernel 'k', OR\(A, R5, R6\) at .*dreg\.txt:2: destination A of OR must be one of R0-R12" ;;
      areg) pat="kernel 'k', get_image\(R5\) at .*areg\.txt:2: argument 1 of get_image must be an analog register A-F, got R5" ;;
      big) pat="big\.txt: kernel 'big': program of 1200 ICWs exceeds the device's 1024-ICW program store" ;;
    esac
    expect_error "profile $k.txt" "^fpsp: .*$pat" -- "$FPSP" profile "$T/$k.txt"
    # Both load the file through one function (load_kernel_file): run once per kind.
    case $k in
      nosemi | dreg | big) expect_error "run $k.txt" "^fpsp: .*$pat" -- "$FPSP" run "$T/$k.txt" --image "$T/img.png" --rows 32 --cols 32 --out "$T/ek" ;;
    esac
  done
  [ -e "$T/ek" ] && fail "fpsp run: a bad kernel created the output folder"
}

# ------------------------------------------------------------------- bitvio ---
# bad_seq "vo run"|vo|run WHAT DIR PATTERN...: bitvio vo DIR and/or bitvio
# run DIR exit 2 with one stderr line matching every PATTERN. Both read the
# folder through the same code (bitvio_cli::open_source), so each kind of
# input is run through both once and its variants through one or the other
# (every bitvio process takes about 0.25 s to start).
bad_seq() {
  local cmds=$1 what=$2 dir=$3 c
  shift 3
  for c in $cmds; do
    case $c in
      vo) expect_error "vo: $what" "$@" -- "$BITVIO" vo "$dir" --no-progress ;;
      run) expect_error "run: $what" "$@" -- "$BITVIO" run "$dir" --no-progress --no-plots ;;
    esac
  done
}

section_bitvio() {
  local L3
  L3="\(listed at .*/$C/data\.csv:3\)"
  # Images (streamed during the run: frame 1, data.csv line 3).
  mk b_corrupt
  corrupt_png "$T/b_corrupt/$C/data/$F1"
  bad_seq "vo run" "corrupt PNG" "$T/b_corrupt" "^bitvio: .*b_corrupt/$C/data/$F1: cannot decode image \(unreadable or corrupt\) $L3$"
  mk b_trunc
  truncate_png "$T/b_trunc/$C/data/$F1"
  bad_seq "vo run" "truncated PNG" "$T/b_trunc" \
    "^bitvio: .*b_trunc/$C/data/$F1: cannot decode image \(unreadable or corrupt\): truncated PNG: chunk 'IDAT' at byte [0-9]+ holds [0-9]+ bytes, the file ends at byte 3000 $L3$"
  mk b_damaged
  damage_png "$T/b_damaged/$C/data/$F1"
  bad_seq vo "damaged PNG" "$T/b_damaged" \
    "^bitvio: .*b_damaged/$C/data/$F1: cannot decode image \(unreadable or corrupt\): damaged PNG: chunk 'IDAT' at byte [0-9]+ fails its CRC check $L3$"
  mk b_empty
  : >"$T/b_empty/$C/data/$F1"
  bad_seq run "empty PNG" "$T/b_empty" "^bitvio: .*b_empty/$C/data/$F1: cannot decode image \(unreadable or corrupt\) $L3$"
  mk b_dir
  rm "$T/b_dir/$C/data/$F1"
  mkdir "$T/b_dir/$C/data/$F1"
  bad_seq vo "image is a folder" "$T/b_dir" "^bitvio: .*b_dir/$C/data\.csv:3: image .*$F1 is not a regular file$"
  if can_test_unreadable; then
    mk b_noperm
    chmod 000 "$T/b_noperm/$C/data/$F1"
    expect_error "vo: unreadable PNG" "b_noperm/$C/data/$F1: cannot open for reading $L3" \
      -- as_reader "$BITVIO" vo "$T/b_noperm" --no-progress
  fi
  mk b_size
  "$CHECK" png "$T/b_size/$C/data/$F1" 100 120 || fail "cannot write the 120x100 frame"
  bad_seq "vo run" "wrong image size" "$T/b_size" "^bitvio: .*b_size/$C/data/$F1: image is 120x100, expected 752x480 $L3$"
  truncate_png "$T/texture.png"
  expect_error "simulate: truncated texture image" "^bitvio: .*texture\.png: cannot decode image \(unreadable or corrupt\): truncated PNG" \
    -- "$BITVIO" simulate --texture-image "$T/texture.png" --duration 0.1 --out "$T/sim"

  # Truncated CSVs (cut inside a row) and YAML.
  mk b_tcam
  head -c $(($(head -3 "$B/$C/data.csv" | wc -c) + 11)) "$B/$C/data.csv" >"$T/b_tcam/$C/data.csv"
  bad_seq run "cam0/data.csv cut in a stamp" "$T/b_tcam" "b_tcam/$C/data\.csv:4: expected 2 comma-separated fields, got 1$"
  mk b_tcam2
  head -c $(($(head -3 "$B/$C/data.csv" | wc -c) + 30)) "$B/$C/data.csv" >"$T/b_tcam2/$C/data.csv"
  bad_seq vo "cam0/data.csv cut in a file name" "$T/b_tcam2" "b_tcam2/$C/data\.csv:4: image .*/$C/data/[0-9]{10} does not exist$"
  mk b_timu
  head -c $(($(head -20 "$B/$I/data.csv" | wc -c) + 60)) "$B/$I/data.csv" >"$T/b_timu/$I/data.csv"
  bad_seq "vo run" "imu0/data.csv cut in a row" "$T/b_timu" "b_timu/$I/data\.csv:21: expected 7 comma-separated fields, got 3$"
  mk b_tgt
  head -c $(($(head -20 "$B/$G/data.csv" | wc -c) + 100)) "$B/$G/data.csv" >"$T/b_tgt/$G/data.csv"
  bad_seq run "ground truth cut in a row" "$T/b_tgt" "b_tgt/$G/data\.csv:21: expected 17 comma-separated fields, got [0-9]+$"
  mk b_tyaml
  head -c 300 "$B/$C/sensor.yaml" >"$T/b_tyaml/$C/sensor.yaml"
  bad_seq vo "cam0/sensor.yaml cut in a list" "$T/b_tyaml" "b_tyaml/$C/sensor\.yaml:[0-9]+: 'T_BS\.data': list not closed with '\]' before the end of the file"

  # NaN and infinity.
  mk b_nan
  sed -i '5s/,[^,]*$/,nan/' "$T/b_nan/$I/data.csv"
  bad_seq "vo run" "NaN in the IMU" "$T/b_nan" "b_nan/$I/data\.csv:5: a_RS_S_z: non-finite value 'nan'$"
  mk b_inf
  sed -i '6s/^\([0-9]*\),[^,]*/\1,-inf/' "$T/b_inf/$I/data.csv"
  bad_seq run "infinity in the IMU" "$T/b_inf" "b_inf/$I/data\.csv:6: w_RS_S_x: non-finite value '-inf'$"
  mk b_nangt
  sed -i '5s/^\([0-9]*\),[^,]*/\1,nan/' "$T/b_nangt/$G/data.csv"
  bad_seq vo "NaN in the ground truth" "$T/b_nangt" "b_nangt/$G/data\.csv:5: p_x: non-finite value 'nan'$"
  mk b_nanyaml
  sed -i 's/^intrinsics: \[[^,]*,/intrinsics: [nan,/' "$T/b_nanyaml/$C/sensor.yaml"
  bad_seq run "NaN in cam0/sensor.yaml" "$T/b_nanyaml" "b_nanyaml/$C/sensor\.yaml:[0-9]+: intrinsics: non-finite value 'nan'$"
  rm -rf "$T/ri_nan"
  mkdir -p "$T/ri_nan/mav0"
  cp -r "$V102/mav0/gt0" "$V102/mav0/imu0" "$T/ri_nan/mav0/"
  sed -i '100s/,[^,]*$/,nan/' "$T/ri_nan/$I/data.csv"
  expect_error "run --real-imu: NaN in the IMU" "ri_nan/$I/data\.csv:100: a_RS_S_z: non-finite value 'nan'$" \
    -- "$BITVIO" run --real-imu "$T/ri_nan" --duration 0.5 --no-progress --no-plots
  # Finite but absurd IMU values (1e300): the filter replaces them, counted as
  # spikes; the run goes on and its outputs stay finite.
  mk b_spike
  sed -i '10s/,[^,]*$/,1e300/; 11s/^\([0-9]*\),[^,]*/\1,-1e300/' "$T/b_spike/$I/data.csv"
  run "$BITVIO" run "$T/b_spike" --no-progress --no-plots --out "$T/o_spike"
  expect_eq "run: IMU spikes exit code" "$RC" 0
  expect_eq "run: IMU spikes counted" "$(jget "$T/o_spike/report.json" sequences.0.warnings.imu_spikes)" 2
  expect_eq "run: IMU spikes, nothing else" "$(jget "$T/o_spike/report.json" sequences.0.warnings.total)" 2
  expect_contains "run: IMU spikes in the table" "$OUT" "(2 warnings)"
  no_nan "run: IMU spikes" "$T/o_spike/b_spike/"*.tum "$T/o_spike/b_spike/frames.csv"  # report.json: its writer refuses them

  # Stamps: duplicated or going back, in each file.
  local t2 t5
  t2=$(stamp "$B/$C/data.csv" 2)
  t5=$(stamp "$B/$I/data.csv" 5)
  mk b_dupcam
  sed -i "3s/^[0-9]*/$t2/" "$T/b_dupcam/$C/data.csv"
  bad_seq vo "duplicate frame stamp" "$T/b_dupcam" "b_dupcam/$C/data\.csv:3: duplicate timestamp $t2 \(also at line 2\)$"
  mk b_backcam
  sed -i '2{h;d};3{G}' "$T/b_backcam/$C/data.csv"
  bad_seq run "frame stamp going back" "$T/b_backcam" \
    "b_backcam/$C/data\.csv:3: timestamp $t2 is before the previous one $(stamp "$B/$C/data.csv" 3) \(line 2\): timestamps must increase$"
  mk b_dupimu
  sed -i "6s/^[0-9]*/$t5/" "$T/b_dupimu/$I/data.csv"
  bad_seq "vo run" "duplicate IMU stamp" "$T/b_dupimu" "b_dupimu/$I/data\.csv:6: duplicate timestamp $t5 \(also at line 5\)$"
  mk b_backimu
  sed -i '5{h;d};6{G}' "$T/b_backimu/$I/data.csv"
  bad_seq vo "IMU stamp going back" "$T/b_backimu" \
    "b_backimu/$I/data\.csv:6: timestamp $t5 is before the previous one $(stamp "$B/$I/data.csv" 6) \(line 5\): timestamps must increase$"
  mk b_dupgt
  sed -i "6s/^[0-9]*/$(stamp "$B/$G/data.csv" 5)/" "$T/b_dupgt/$G/data.csv"
  bad_seq run "duplicate ground-truth stamp" "$T/b_dupgt" "b_dupgt/$G/data\.csv:6: duplicate timestamp $(stamp "$B/$G/data.csv" 5) \(also at line 5\)$"

  # Missing files and folders.
  mk b_noimg
  rm "$T/b_noimg/$C/data/$F1"
  bad_seq "vo run" "missing image" "$T/b_noimg" "b_noimg/$C/data\.csv:3: image .*b_noimg/$C/data/$F1 does not exist$"
  mk b_nocamyaml
  rm "$T/b_nocamyaml/$C/sensor.yaml"
  bad_seq vo "missing cam0/sensor.yaml" "$T/b_nocamyaml" "b_nocamyaml/$C/sensor\.yaml: no such file \(required here\)$"
  mk b_nocamcsv
  rm "$T/b_nocamcsv/$C/data.csv"
  bad_seq run "missing cam0/data.csv" "$T/b_nocamcsv" "b_nocamcsv/$C/data\.csv: no such file \(required here\)$"
  mkdir -p "$T/b_notEuroc"
  bad_seq vo "not a EuRoC folder" "$T/b_notEuroc" "b_notEuroc: not a EuRoC folder \(no mav0/, cam0/, imu0/, state_groundtruth_estimate0/ or gt0/\)$"
  mk b_noimu
  rm -r "$T/b_noimu/$I"
  expect_error "run: missing imu0" "b_noimu/$I/data\.csv: no such file: the sequence has no IMU \(BIT-VIO needs one; bitvio vo runs BIT-VO alone\)$" \
    -- "$BITVIO" run "$T/b_noimu" --no-progress --no-plots
  rm -rf "$T/ri_noimu"
  mkdir -p "$T/ri_noimu/mav0"
  cp -r "$V102/mav0/gt0" "$T/ri_noimu/mav0/"
  expect_error "run --real-imu: missing imu0" "ri_noimu/$I/data\.csv: no such file \(required here\)$" \
    -- "$BITVIO" run --real-imu "$T/ri_noimu" --duration 0.5 --no-progress --no-plots
  # What a sequence may lack: vo needs no IMU; without ground truth there is
  # no ATE; without imu0/sensor.yaml the EuRoC ADIS16448 noise figures serve.
  run "$BITVIO" vo "$T/b_noimu" --no-progress --json
  expect_eq "vo: missing imu0 exit code" "$RC" 0
  mk b_nogt
  rm -r "$T/b_nogt/$G"
  run "$BITVIO" run "$T/b_nogt" --no-progress --no-plots --out "$T/o_nogt"
  expect_eq "run: no ground truth exit code" "$RC" 0
  expect_eq "run: no ground truth, no ATE" "$(jget "$T/o_nogt/report.json" sequences.0.bitvio.rmse)" null
  [ -e "$T/o_nogt/b_nogt/groundtruth.tum" ] && fail "run: no ground truth, yet groundtruth.tum written"
  mk b_noimuyaml
  rm "$T/b_noimuyaml/$I/sensor.yaml"
  run "$BITVIO" run "$T/b_noimuyaml" --no-progress --no-plots
  expect_eq "run: missing imu0/sensor.yaml exit code" "$RC" 0

  # Empty files and sequences.
  mk b_hcam
  head -1 "$B/$C/data.csv" >"$T/b_hcam/$C/data.csv"
  bad_seq "vo run" "cam0/data.csv with only its header" "$T/b_hcam" "b_hcam/$C/data\.csv: no data rows$"
  mk b_zcam
  : >"$T/b_zcam/$C/data.csv"
  bad_seq run "empty cam0/data.csv" "$T/b_zcam" "b_zcam/$C/data\.csv: no data rows$"
  mk b_himu
  head -1 "$B/$I/data.csv" >"$T/b_himu/$I/data.csv"
  bad_seq "vo run" "imu0/data.csv with only its header" "$T/b_himu" "b_himu/$I/data\.csv: no data rows \(the file is there but empty or only a header\)$"
  mk b_zgt
  : >"$T/b_zgt/$G/data.csv"
  bad_seq vo "empty ground truth" "$T/b_zgt" "b_zgt/$G/data\.csv: no data rows \(the file is there but empty or only a header\)$"
  rm -rf "$T/ri_hgt"
  mkdir -p "$T/ri_hgt/mav0"
  cp -r "$V102/mav0/gt0" "$V102/mav0/imu0" "$T/ri_hgt/mav0/"
  head -1 "$V102/mav0/gt0/data.csv" >"$T/ri_hgt/mav0/gt0/data.csv"
  expect_error "run --real-imu: ground truth with only its header" "ri_hgt/mav0/gt0/data\.csv: no data rows$" \
    -- "$BITVIO" run --real-imu "$T/ri_hgt" --duration 0.5 --no-progress --no-plots
}

# --------------------------------------------------------------------- eval ---
section_eval() {
  local good="$T/good.tum"
  printf '1 0 0 0 0 0 0 1\n2 1 0 0 0 0 0 1\n3 2 0 0 0 0 0 1\n4 3 1 0 0 0 0 1\n5 4 1 0 0 0 0 1\n' >"$good"
  printf '1 0 0 0 0 0 0 1\n2 1 0 0 0 0 0 1\n3 2 0 0 0 0 0 1\n4 3 1 0' >"$T/cut.tum"
  printf '1 0 0 0 0 0 0 1\n2 1 0 0 0 0 0 1\n3 nan 0 0 0 0 0 1\n4 3 1 0 0 0 0 1\n' >"$T/nan.tum"
  printf '1 0 0 0 0 0 0 1\n2 1 0 0 0 0 0 1\n3 2 0 0 0 0 inf 1\n4 3 1 0 0 0 0 1\n' >"$T/inf.tum"
  printf '1 0 0 0 0 0 0 1\n3 1 0 0 0 0 0 1\n2 2 0 0 0 0 0 1\n4 3 1 0 0 0 0 1\n' >"$T/back.tum"
  printf '1 0 0 0 0 0 0 1\n2 1 0 0 0 0 0 1\n2 2 0 0 0 0 0 1\n4 3 1 0 0 0 0 1\n' >"$T/dup.tum"
  : >"$T/empty.tum"
  printf '# timestamp tx ty tz qx qy qz qw\n' >"$T/header.tum"
  head -c 3000 "$B/$G/data.csv" >"$T/cut_gt.csv"
  sed '5s/^\([0-9]*\),[^,]*/\1,nan/' "$B/$G/data.csv" >"$T/nan_gt.csv"
  local f pat
  for f in cut nan inf back dup empty header cut_gt nan_gt; do
    case $f in
      cut) pat="cut\.tum:4: a TUM row has 8 numbers \(t tx ty tz qx qy qz qw\), this one 4" ;;
      nan) pat="nan\.tum:3: a value is not finite" ;;
      inf) pat="inf\.tum:3: a value is not finite" ;;
      back) pat="back\.tum:3: timestamp goes back in time" ;;
      dup) pat="dup\.tum:3: duplicate timestamp \(keep such rows as evo does with --keep-duplicates\)" ;;
      empty) pat="empty\.tum: no poses" ;;
      header) pat="header\.tum: no poses" ;;
      cut_gt) pat="cut_gt\.csv:[0-9]+: a EuRoC row has at least 8 numbers \(t_ns, p xyz, q wxyz\), this one [0-9]+" ;;
      nan_gt) pat="nan_gt\.csv:5: a value is not finite" ;;
    esac
    local file="$T/$f.tum"
    [ -e "$file" ] || file="$T/$f.csv"
    expect_error "eval: $f as ground truth" "^bitvio: .*$pat$" -- "$BITVIO" eval "$file" "$good"
    # Both files go through one reader: the estimate side once per kind.
    case $f in
      cut | nan | back | empty) expect_error "eval: $f as estimate" "^bitvio: .*$pat$" -- "$BITVIO" eval "$good" "$file" ;;
    esac
  done
  # --lenient: bad rows are skipped, each named on stderr and counted.
  cat "$good" >"$T/mixed.tum"
  printf '6 5 1 0 0 0 0 1\n7 nan 1 0 0 0 0 1\n5.5 6 1 0 0 0 0 1\n8 7 1 0 0 0 0 1\n9 8 1' >>"$T/mixed.tum"
  run "$BITVIO" eval "$T/mixed.tum" "$T/mixed.tum" --lenient --json
  expect_eq "eval --lenient exit code" "$RC" 0
  echo "$OUT" >"$T/l.json"
  # 3 bad rows in each of the two files read.
  expect_eq "eval --lenient skipped rows" "$(jget "$T/l.json" skipped_rows)" 6
  expect_eq "eval --lenient pairs" "$(jget "$T/l.json" pairs)" 7
  expect_eq "eval --lenient stderr lines" "$(printf '%s\n' "$ERR" | grep -c '^bitvio: skipped ')" 6
  expect_contains "eval --lenient names the NaN row" "$ERR" "bitvio: skipped $T/mixed.tum:7: a value is not finite"
  expect_contains "eval --lenient names the late row" "$ERR" "bitvio: skipped $T/mixed.tum:8: timestamp goes back in time"
  expect_contains "eval --lenient names the cut row" "$ERR" "bitvio: skipped $T/mixed.tum:10: a TUM row has 8 numbers"
  # Lenient does not excuse an empty file.
  expect_error "eval --lenient: empty file" "empty\.tum: no poses" -- "$BITVIO" eval "$T/empty.tum" "$good" --lenient
}

for s in $SECTIONS; do
  case $s in
    fpsp | bitvio | eval) "section_$s" ;;
    *) fail "unknown section $s" ;;
  esac
done
if [ -s "$T/jget.err" ]; then
  echo "JSON lookups that failed:" >&2
  cat "$T/jget.err" >&2
fi
echo "$CHECKS checks, $FAILS failed (sections: $SECTIONS)"
[ "$FAILS" = 0 ]
