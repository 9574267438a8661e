#!/usr/bin/env bash
# The one test command: installs what the tests need (idempotent), then runs every test.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install_deps.sh
# One release build serves the CLI and the tests, so neither rebuilds the other.
cargo build --release --locked
cargo test --release --locked
# The Python module femxdem (feature "python") into .venv, from the same target/ (only the crate
# itself is compiled again, with the feature; a no-op when nothing changed).
.venv/bin/maturin develop --release --locked -q
# Quick forms of the validation studies (the full ones are documented commands).
bash validation/rev_study.sh quick
bash validation/stability_study.sh quick
# Speed against error, quick form (≈ 1 min): the pipeline and its sanity checks (base path error,
# FE² reaction error) on a handful of small runs.
.venv/bin/python validation/speed_vs_error.py --quick
# Onset against size for the paper's and the paired tangent, quick form (N = 100, 200, 2 seeds, ≈ 10 s).
.venv/bin/python validation/onset_vs_size.py --quick
# Which tangent predicts the REV, quick form (N = 400, one seed, both paths to 3 %, h = 1e-4, ≈ 30 s),
# and FE² Newton with each REV tangent, quick form (8 Gauss points, 2 steps, ≈ 15 s).
.venv/bin/python validation/tangent_consistency.py --quick
.venv/bin/python validation/fe2_tangents.py --quick
# Shear bands in FE², quick form (a 2 x 4 Q8 mesh to 3 %, three drained REV seeds, ≈ 30 s): the
# pipeline of the mesh study (femxdem fe2, femxdem bands, classical angles, Rice, the report).
.venv/bin/python validation/localization_study.py --quick
# Adaptive fidelity against the full run, quick form (2 x 4 meshes, a few steps, ≈ 40 s): the pipeline
# (full, the reference's spread, adaptive, continued iterates, the report).
.venv/bin/python validation/adaptive_study.py --quick
# The YADE cross-validation, quick form (N = 400, 2 seeds, 2 % strain, elastic and dt checks).
.venv/bin/python validation/compare_yade.py --quick
# FE² against YADE's FEMxDEM with the same REV, quick form (32 Gauss points, one packing, 5 load
# steps, ≈ 1 min): the first step, the curve and the largest stress against their tolerances.
.venv/bin/python validation/compare_fe2_yade.py --quick
# The dolfinx cross-validation, quick form (native FE/FE² against dolfinx with femxdem's material
# points, serial and under mpirun -n 2).
.venv/bin/python validation/compare_dolfinx.py --quick
if compgen -G "tests/python/test_*.py" >/dev/null; then
  .venv/bin/python -m pytest -q tests/python
fi
