#!/usr/bin/env bash
# The stability study (paper Figs. 6-8): simple shear with the paper's tangent along the path.
# default: sizes 400-3025 x 2 seeds, sweeps on N = 400 x 2 seeds (about 20 min here); extended: default plus
# N = 4900 in Fig. 6 (about 1.5 h more); full: 4900, the paper's N = 3025 for the sweeps and 10 seeds everywhere.
# extended starts from the default results when they exist (same scenes, so the same numbers), and every mode
# resumes per sample. The sweep points are tangent variants of the sizes run's samples at the sweeps' N.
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
# The sweeps' samples run in passes of growing seed counts (full: 3, then 10), so that a long study
# has every point early; a pass resumes the samples of the one before.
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
  # A tangent run that cannot settle within max_steps is reported as NaN, not waited for. A
  # contact-stiffness tangent takes no df, eps or relaxation (femxdem refuses fields a kind ignores).
  local kind=${4:-perturbation} pert=()
  if [ "$kind" = perturbation ]; then pert=("tangent.df=$2" "tangent.eps=$3"); else pert=("-tangent.df" "-tangent.eps" "-tangent.inertial" "-tangent.unbalanced" "-tangent.scheme"); fi
  common scene examples/tangent_shear_400.json "$OUT/$1.json" "loading.alpha_end=$ALPHA" \
    "tangent.every=$EVERY" "${pert[@]}" "tangent.kind=\"$kind\"" \
    "tangent.bisect=${5:-0}" "loading.equilibrium.max_steps=300000"
}
run() { # dir scene sizes seeds: one ensemble, its wall seconds appended to timings.csv
  echo "== $1: sizes $3 x $4" >&2
  common timed "$OUT/timings.csv" "$1" "$BIN" ensemble "$2" --sizes "$3" --samples "$4" --boundary periodic \
    --out "$OUT/$1" --resume >/dev/null
}
# The sweeps' points are tangent variants of the sizes run's samples at the sweeps' N: one path
# and one relaxation per tangent row serve them all, and each variant's path.csv and onset.json
# are the bytes a run of its own (that df and eps, no bisection) would write (tests/tangent.rs).
if ! { [ "$SWEEPSEEDS" = "$SEEDS" ] && [[ ",$SIZES," == *",$SWEEPN,"* ]]; }; then
  echo "$0: the sweeps' N ($SWEEPN) and seeds ($SWEEPSEEDS) must be among the sizes run's" >&2
  exit 2
fi
DFS="0.05 0.25 0.5 1.0"     # at eps = 2e-6; df = 0.1 is the sizes run's own tangent
EPSS="2e-6 2e-5 2e-4 2e-3"  # at df = 0.01
VARIANTS=""
for df in $DFS; do VARIANTS+="{\"name\":\"df_$df\",\"df\":$df,\"eps\":2e-6},"; done
for eps in $EPSS; do VARIANTS+="{\"name\":\"eps_$eps\",\"df\":0.01,\"eps\":$eps},"; done
OTHER=$(echo ",$SIZES," | sed "s/,$SWEEPN,/,/; s/^,//; s/,$//")
scene sizes 0.1 2e-6 perturbation 3
if [ -n "$OTHER" ]; then run sizes "$OUT/sizes.json" "$OTHER" "$SEEDS"; fi
# The same samples with the contact-stiffness tangent: onset and cost side by side.
scene contact_stiffness 0.1 2e-6 contact_stiffness
run contact_stiffness "$OUT/contact_stiffness.json" "$SIZES" "$SEEDS"
# The sizes run at the sweeps' N, with the sweeps as variants, in passes of growing seed counts.
common scene "$OUT/sizes.json" "$OUT/sweep.json" "tangent.variants=[${VARIANTS%,}]"
for k in $PASSES; do run sweep "$OUT/sweep.json" "$SWEEPN" "$k"; done
# Links in the layout of separate runs (OUT/<point>/N<n>/s<k>/path.csv), which the report reads.
link() { # link target
  rm -rf "$1"
  mkdir -p "$(dirname "$1")"
  ln -s "$2" "$1"
}
link "$OUT/sizes/N$SWEEPN" "../sweep/N$SWEEPN"
link "$OUT/df_0.1/N$SWEEPN" "../sweep/N$SWEEPN"
for v in $(for df in $DFS; do echo "df_$df"; done; for eps in $EPSS; do echo "eps_$eps"; done); do
  rm -rf "${OUT:?}/$v"
  for d in "$OUT/sweep/N$SWEEPN"/s*; do
    link "$OUT/$v/N$SWEEPN/$(basename "$d")" "../../sweep/N$SWEEPN/$(basename "$d")/variants/$v"
  done
done
if [ "$MODE" = quick ]; then
  "$PY" validation/plot_stability.py "$OUT" "$OUT/figures" "$MODE" "$OUT/STABILITY_STUDY.md"
else
  "$PY" validation/plot_stability.py "$OUT" validation/figures "$MODE" validation/STABILITY_STUDY.md
fi
