"""yade_scripts/fe2_rve.py: a femxdem packing as the RVE of YADE's FEMxDEM. The RVE's stress (per
unit volume, times the cell depth) is the packing's own, and a wall-box packing is refused with
exit 2."""

import json
import os
import shutil
import subprocess

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
EXE = os.path.join(ROOT, "target", "release", "femxdem")
SCRIPT = os.path.join(ROOT, "yade_scripts", "fe2_rve.py")

pytestmark = pytest.mark.skipif(shutil.which("yade") is None, reason="yade is not installed (scripts/install_deps.sh)")


def packing(tmp_path, boundary):
    out = tmp_path / ("packing_%s.json" % boundary)
    subprocess.run([EXE, "prepare", "--n", "60", "--seed", "2", "--boundary", boundary, "--out", str(out)],
                   check=True, capture_output=True)
    return out


def test_the_rve_carries_the_packings_stress(tmp_path):
    pk = packing(tmp_path, "periodic")
    out = tmp_path / "rve"
    r = subprocess.run(["yade", "-n", "-x", SCRIPT, str(pk), str(out)], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
    assert (out / "0.yade.gz").is_file()
    info = json.loads((out / "rve_params.json").read_text())
    s = json.loads(pk.read_text())["summary"]
    assert info["n"] == s["n"] and info["contacts"] == s["n_contacts"]
    lab = json.loads(pk.read_text())["lab"]
    assert info["depth"] > 2 * max(lab["radius"]), "no disc may meet its own image along z"
    assert info["p"] == pytest.approx(s["p"], rel=1e-4)
    assert abs(info["q"] - s["q"]) <= 1e-4 * s["p"]


def test_a_wall_box_is_refused(tmp_path):
    pk = packing(tmp_path, "walls")
    r = subprocess.run(["yade", "-n", "-x", SCRIPT, str(pk), str(tmp_path / "rve")], capture_output=True, text=True)
    assert r.returncode == 2, r.stdout + r.stderr
    assert "periodic" in r.stderr
    assert not (tmp_path / "rve" / "0.yade.gz").exists()
