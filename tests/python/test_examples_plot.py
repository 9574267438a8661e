"""Every shipped FE² example writes outputs that the shipped plot script reads: one load step of
each (the REV examples stopped with --max-steps 1, whose tables are then `.part` files), then
validation/plot_fe2.py on the folder; every reaction.csv row has the header's fields (a point
support's tag holds no comma)."""

import csv
import glob
import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
BIN = os.path.join(ROOT, "target", "release", "femxdem")
EXAMPLES = sorted(glob.glob(os.path.join(ROOT, "examples", "fe*.json")))


@pytest.mark.parametrize("problem", EXAMPLES, ids=[os.path.basename(f) for f in EXAMPLES])
def test_each_example_plots(problem, tmp_path):
    out = tmp_path / "out"
    r = subprocess.run([BIN, "fe2", problem, "--out", str(out), "--max-steps", "1"], capture_output=True, text=True,
                       timeout=600)
    assert r.returncode in (0, 1), r.stderr[-2000:]
    assert r.returncode == 0 or "stopped after step 1" in r.stderr, r.stderr[-2000:]
    table = out / "reaction.csv" if (out / "reaction.csv").is_file() else out / "reaction.csv.part"
    with open(table, newline="") as fh:
        rows = list(csv.reader(fh))
    assert len(rows) >= 2 and all(len(row) == len(rows[0]) for row in rows), rows[:4]
    p = subprocess.run([sys.executable, os.path.join(ROOT, "validation", "plot_fe2.py"), str(out)],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stdout + p.stderr
    assert (out / "fe2_load.png").is_file() and (out / "fe2_maps.png").is_file()
