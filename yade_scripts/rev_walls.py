"""femxdem's REV between four rigid frictionless walls (WLC), run by YADE on femxdem's packing.

    yade -n -x yade_scripts/rev_walls.py SCENE.json OUT_DIR
    yade -n -x yade_scripts/rev_walls.py --bench SCENE.json STEPS

SCENE is a femxdem scene whose "packing" names a wall-box femxdem packing (femxdem prepare --boundary walls); the path, rate, law,
equilibrium criterion and tangent protocol are taken from it (see femxdem_yade.py for the mapping).
Writes OUT_DIR/path.csv (femxdem's columns), OUT_DIR/yade_params.json and OUT_DIR/yade_timing.json.
"""
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(sys.argv[0])))
import femxdem_yade  # noqa: E402

femxdem_yade.main("walls", sys.argv)
