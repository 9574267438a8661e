#!/usr/bin/env bash
# Installs what the tests need, idempotently: Debian packages (YADE, escript 5.6 for YADE's
# FEMxDEM, dolfinx 0.5.2, meshio, matplotlib, h5py, OpenMPI's mpirun) and a git-ignored venv at
# .venv that sees them, with maturin and pytest (the module femxdem is built into it by
# scripts/test_all.sh).
set -euo pipefail
cd "$(dirname "$0")/.."
APT_PKGS="yade python3-escript python3-dolfinx-real python3-meshio python3-matplotlib python3-h5py python3-venv openmpi-bin"
missing=""
for p in $APT_PKGS; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing="$missing $p"
done
if [ -n "$missing" ]; then
  echo "install_deps: apt installing:$missing" >&2
  SUDO=""; [ "$(id -u)" = 0 ] || SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends $missing >/dev/null
fi
if [ ! -x .venv/bin/python ]; then
  /usr/bin/python3 -m venv --system-site-packages .venv
fi
if ! .venv/bin/python -c "import pytest, maturin" 2>/dev/null; then
  .venv/bin/pip install -q maturin pytest
fi
echo "install_deps: ok (yade $(command -v yade >/dev/null && echo present), venv .venv)" >&2
