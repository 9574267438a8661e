"""The dolfinx driver's Newton (PETSc SNES with femxdem's convergence test, Aitken and modified
Newton through its callbacks, load stepping with cut-back around it) takes the native solver's
steps: on a neo-Hookean block, every variant gives the native reactions and the native Newton
iteration count of every step — the count includes the failed attempts of a step, so equal
counts mean the same cut-back sequence. One variant compresses the block so far in one step that
Newton's iterates fail (non-convergence and inverted elements, raised by the material inside
SNES's residual callback) and the step is cut back repeatedly."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from mpi4py import MPI

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
EXE = os.path.join(ROOT, "target", "release", "femxdem")
sys.path.insert(0, os.path.join(ROOT, "fenics"))

VARIANTS = {
    "full": {},
    "modified": {"newton": {"modified": True, "max_iterations": 60}},
    "aitken": {"newton": {"aitken": True}},
    "cut_back": {"steps": 1, "newton": {"max_iterations": 3}},
    # YADE FEMxDEM's stop alone: the correction against the step's displacement.
    "displacement": {"newton": {"displacement_rtol": 1e-3, "residual_rtol": 0.0, "residual_atol": 0.0,
                                "increment_rtol": 0.0}},
    "inverting": {"steps": 1, "dirichlet": [{"on": "bottom", "ux": 0.0, "uy": 0.0},
                                            {"on": "top", "ux": 0.0, "uy": -1.3}]},
}


def problem(variant):
    with open(os.path.join(ROOT, "examples", "fe_neohookean.json")) as fh:
        p = json.load(fh)
    p["mesh"]["rectangle"]["cells"] = [4, 8]
    p["steps"] = 3
    p["output_every"] = 0
    p.update(VARIANTS[variant])
    return p


def table(path):
    """reaction.csv without its wall-time column: (step, load, tag) → (reaction, newton_iters)."""
    with open(path) as fh:
        head = fh.readline().strip().split(",")
        assert head[:6] == ["step", "load", "tag", "reaction_x", "reaction_y", "newton_iters"]
        rows = [line.strip().split(",") for line in fh]
    return {(int(r[0]), r[2]): (float(r[1]), np.array([float(r[3]), float(r[4])]), int(r[5])) for r in rows}


@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_dolfinx_newton_takes_the_native_steps(variant, tmp_path):
    import femxdem_dolfinx as fd
    p = problem(variant)
    path = tmp_path / "problem.json"
    path.write_text(json.dumps(p))
    subprocess.run([EXE, "fe2", str(path), "--out", str(tmp_path / "native")], check=True, capture_output=True)
    with open(tmp_path / "native" / "summary.json") as fh:
        cutbacks = sum(json.load(fh)["cutbacks"])
    if variant in ("cut_back", "inverting"):
        assert cutbacks > 0, "the variant must cut back natively"
    fd.solve_problem(p, str(tmp_path / "dolfinx"), comm=MPI.COMM_SELF)
    nat, dx = table(tmp_path / "native" / "reaction.csv"), table(tmp_path / "dolfinx" / "reaction.csv")
    assert sorted(nat) == sorted(dx)
    for key, (lam, r, its) in nat.items():
        lam_d, r_d, its_d = dx[key]
        assert lam_d == pytest.approx(lam, abs=1e-15), key
        assert its_d == its, f"{key}: Newton iterations {its_d} in dolfinx, {its} natively"
        scale = max(1.0, np.abs(r).max())
        assert np.abs(r_d - r).max() <= 1e-9 * scale, f"{key}: reaction {r_d} in dolfinx, {r} natively"
