"""The band study's own measures: its strain-increment maps use femxdem bands' measure (a simple
shear increment g t⊗n gives |g| whatever the rotation before it, a rigid rotation gives 0), and its
summary gives Rice's angle only where most of the band's points lost ellipticity."""

import math
import os
import sys

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.join(ROOT, "validation"))
import localization_study as study  # noqa: E402


def write_gauss(path, fs):
    """A gauss.csv of one step per F in `fs`, two points each (the columns the study reads)."""
    with open(path, "w") as fh:
        fh.write("step,point,x,y,F11,F12,F21,F22\n")
        for k, f in enumerate(fs):
            for p, (x, y) in enumerate(((0.25, 0.5), (0.75, 1.5))):
                fh.write("%d,%d,%g,%g,%.17g,%.17g,%.17g,%.17g\n" % (k, p, x, y, *np.asarray(f).ravel()))


def rotation(a):
    return np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])


def test_strain_increments_are_femxdem_bands_measure(tmp_path):
    f0 = rotation(0.3) @ np.array([[1.02, 0.01], [0.0, 0.97]])
    t, n, g = np.array([math.cos(0.7), math.sin(0.7)]), np.array([-math.sin(0.7), math.cos(0.7)]), 0.004
    f1 = (np.eye(2) + g * np.outer(t, n)) @ f0
    f2 = rotation(0.05) @ f1
    write_gauss(tmp_path / "gauss.csv", [np.eye(2), f0, f1, f2])
    inc = study.strain_increments(str(tmp_path))
    assert sorted(inc) == [1, 2, 3]
    xy, gamma = inc[2]
    assert xy.shape == (2, 2) and np.allclose(gamma, g, rtol=1e-12)
    assert np.allclose(inc[3][1], 0.0, atol=1e-14)


def test_rice_angle_needs_most_of_the_band():
    assert study.rice_angle(dict(points=553, lost=1, angle_deg=34.1)) is None
    assert study.rice_angle(dict(points=172, lost=70, angle_deg=28.7)) is None
    assert study.rice_angle(dict(points=10, lost=6, angle_deg=55.0)) == 55.0
    assert study.rice_angle(dict(points=0, lost=0, angle_deg=None)) is None
    assert study.lost_share(None) is None and study.lost_share(dict(points=4, lost=1)) == 0.25
