#!/usr/bin/env bash
# The REV study (paper Figs. 3-5): ensembles over sizes and boundaries, the inertial-number
# study and the constant-area comparison, then figures and validation/REV_STUDY.md.
#   validation/rev_study.sh [quick|default|full]     (default: default, about 20-30 min here)
# Outputs: validation/out/rev_<mode>/ (git-ignored raw data), validation/figures/*.png and
# validation/REV_STUDY.md (default and full modes; quick writes to validation/out only).
# Samples that already finished are reused (--resume), so an interrupted study continues.
set -euo pipefail
cd "$(dirname "$0")/.."
MODE=${1:-default}
MODE=${MODE#--}
PY=${PYTHON:-/usr/bin/python3}
case "$MODE" in
  quick)   SIZES=100,200;                 SAMPLES=2;  ISIZE=100;  ISAMPLES=2;  ILIST=5.6e-3,1e-3;                  CASIZES=100;      ALPHA=0.1 ;;
  default) SIZES=400,1024,3025;           SAMPLES=10; ISIZE=1024; ISAMPLES=4;  ILIST=5.6e-3,1e-3,2.8e-4,2.8e-5;    CASIZES=400,1024; ALPHA=1.0 ;;
  full)    SIZES=400,1024,3025,4900,9801; SAMPLES=10; ISIZE=3025; ISAMPLES=10; ILIST=5.6e-3,1e-3,2.8e-4,2.8e-5;    CASIZES=400,1024; ALPHA=1.0 ;;
  *) echo "usage: $0 [quick|default|full]" >&2; exit 2 ;;
esac
OUT=validation/out/rev_$MODE
mkdir -p "$OUT"
cargo build --release -q
BIN=target/release/femxdem
SCENE="$OUT/scene.json"
CASCENE="$OUT/scene_constant_area.json"
common() { "$PY" validation/common.py "$@"; } # scene patching and stage timing (validation/common.py)
common scene examples/biaxial_isochoric_400.json "$SCENE" "loading.alpha_end=$ALPHA"
common scene examples/biaxial_isochoric_400.json "$CASCENE" "loading.alpha_end=$ALPHA" 'loading.path="constant_area"'
echo "stage,seconds" > "$OUT/timings.csv"
stage() { # name cmd...: runs cmd, its wall seconds appended to timings.csv (commas in the name made spaces)
  echo "== ${1//,/ }: ${*:2}" >&2
  common timed "$OUT/timings.csv" "$@"
}
stage "PLC sizes $SIZES x $SAMPLES" "$BIN" ensemble "$SCENE" --sizes "$SIZES" --samples "$SAMPLES" --boundary periodic --out "$OUT/plc" --resume
stage "WLC sizes $SIZES x $SAMPLES" "$BIN" ensemble "$SCENE" --sizes "$SIZES" --samples "$SAMPLES" --boundary walls --out "$OUT/wlc" --resume
stage "inertial N=$ISIZE x $ISAMPLES" "$BIN" ensemble "$SCENE" --sizes "$ISIZE" --samples "$ISAMPLES" --boundary periodic --inertial "$ILIST" --out "$OUT/inertial" --resume
stage "constant area $CASIZES x $SAMPLES" "$BIN" ensemble "$CASCENE" --sizes "$CASIZES" --samples "$SAMPLES" --boundary periodic --out "$OUT/constant_area" --resume
if [ "$MODE" = quick ]; then
  "$PY" validation/plot_rev.py "$OUT" "$OUT/figures"
  "$PY" validation/rev_report.py "$OUT" "$MODE" "$OUT/REV_STUDY.md"
else
  "$PY" validation/plot_rev.py "$OUT" validation/figures
  "$PY" validation/rev_report.py "$OUT" "$MODE" validation/REV_STUDY.md
fi
