#!/usr/bin/env bash
# The stability study (paper Figs. 6-8): simple shear with the paper's tangent along the path.
# default: sizes 400-3025 x 2 seeds, sweeps on N = 400 x 2 seeds (about 20 min here); extended: default plus
# N = 4900 in Fig. 6 (about 1.5 h more); full: 4900, the paper's N = 3025 for the sweeps and 10 seeds everywhere.
# extended starts from the default results when they exist (same scenes, so the same numbers), and every mode
# resumes per sample. The df = 0.1 sweep is read from the sizes run where that run has its N and seeds.
#   Fig. 6: sizes (det Q < 0 marked), several seeds each;  Fig. 7: df sweep at eps = 2e-6;
#   Fig. 8: eps sweep at df = 0.01;  Fig. 9: main-step against perturbation fluctuations; the
#   contact-stiffness tangent on the same samples for comparison.  Then
#   validation/figures/fig{6,7,8,9}_*.png and
#   validation/STABILITY_STUDY.md.
#   validation/stability_study.sh [quick|default|extended|full]
set -euo pipefail
cd "$(dirname "$0")/.."
MODE=${1:-default}
MODE=${MODE#--}
PY=${PYTHON:-/usr/bin/python3}
case "$MODE" in
  quick)   SIZES=100,200;            SEEDS=2;  SWEEPN=100;  SWEEPSEEDS=2;  ALPHA=0.2; EVERY=5 ;;
  default) SIZES=400,1024,3025;      SEEDS=2;  SWEEPN=400;  SWEEPSEEDS=2;  ALPHA=1.0; EVERY=5 ;;
  extended) SIZES=400,1024,3025,4900; SEEDS=2; SWEEPN=400; SWEEPSEEDS=2; ALPHA=1.0; EVERY=5 ;;
  full)    SIZES=400,1024,3025,4900; SEEDS=10; SWEEPN=3025; SWEEPSEEDS=10; ALPHA=1.0; EVERY=5; PASSES="3 10" ;;
  *) echo "usage: $0 [quick|default|extended|full]" >&2; exit 2 ;;
esac
# The sweeps run in passes of growing seed counts (full: every sweep point on 3 seeds, then on 10),
# so that a long study has every point early; a pass resumes the samples of the one before.
PASSES=${PASSES:-$SWEEPSEEDS}
OUT=validation/out/stability_$MODE
if [ "$MODE" = extended ] && [ ! -d "$OUT" ] && [ -d validation/out/stability_default ]; then
  cp -r validation/out/stability_default "$OUT"
fi
mkdir -p "$OUT"
cargo build --release -q
BIN=target/release/femxdem
echo "stage,seconds" > "$OUT/timings.csv"
common() { "$PY" validation/common.py "$@"; } # scene patching and stage timing (validation/common.py)
scene() { # name df eps [kind] [bisect]
  # A tangent run that cannot settle within max_steps is reported as NaN, not waited for.
  common scene examples/tangent_shear_400.json "$OUT/$1.json" "loading.alpha_end=$ALPHA" \
    "tangent.every=$EVERY" "tangent.df=$2" "tangent.eps=$3" "tangent.kind=\"${4:-perturbation}\"" \
    "tangent.bisect=${5:-0}" "loading.equilibrium.max_steps=300000"
}
run() { # dir scene sizes seeds: one ensemble, its wall seconds appended to timings.csv
  echo "== $1: sizes $3 x $4" >&2
  common timed "$OUT/timings.csv" "$1" "$BIN" ensemble "$2" --sizes "$3" --samples "$4" --boundary periodic \
    --out "$OUT/$1" --resume >/dev/null
}
scene sizes 0.1 2e-6 perturbation 3
run sizes "$OUT/sizes.json" "$SIZES" "$SEEDS"
# The same samples with the contact-stiffness tangent: onset and cost side by side.
scene contact_stiffness 0.1 2e-6 contact_stiffness
run contact_stiffness "$OUT/contact_stiffness.json" "$SIZES" "$SEEDS"
# df = 0.1 at eps = 2e-6 is the sizes scene without bisection, which works on copies and leaves the
# path as it is (tests/tangent.rs): where the sweep's N and seeds are among the sizes run's, its
# samples are those, linked rather than run again (a real run of it would give the same bytes).
reuse_df01() {
  [ "$SWEEPSEEDS" = "$SEEDS" ] && [[ ",$SIZES," == *",$SWEEPN,"* ]] && [ -f "$OUT/sizes/N$SWEEPN/s0/path.csv" ]
}
if reuse_df01; then
  echo "== df_0.1: the sizes run's N = $SWEEPN samples" >&2
  rm -rf "$OUT/df_0.1"
  mkdir -p "$OUT/df_0.1"
  ln -s "../sizes/N$SWEEPN" "$OUT/df_0.1/N$SWEEPN"
fi
for k in $PASSES; do
  for df in 0.05 0.1 0.25 0.5 1.0; do
    if [ "$df" = 0.1 ] && reuse_df01; then continue; fi
    scene "df_$df" "$df" 2e-6; run "df_$df" "$OUT/df_$df.json" "$SWEEPN" "$k"
  done
  for eps in 2e-6 2e-5 2e-4 2e-3; do scene "eps_$eps" 0.01 "$eps"; run "eps_$eps" "$OUT/eps_$eps.json" "$SWEEPN" "$k"; done
done
if [ "$MODE" = quick ]; then
  "$PY" validation/plot_stability.py "$OUT" "$OUT/figures" "$MODE" "$OUT/STABILITY_STUDY.md"
else
  "$PY" validation/plot_stability.py "$OUT" validation/figures "$MODE" validation/STABILITY_STUDY.md
fi
