"""The Python module femxdem: API, shapes, errors, subsets, save/load, determinism."""

import json
import os
import sys

import numpy as np
import pytest

import femxdem

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
# A small REV: 60 discs, increments applied in 50 DEM steps, contact-stiffness tangent.
SCENE = {"sample": {"n": 60, "seed": 3}, "protocol": {"fixed_steps": {"steps": 50}},
         "tangent": {"kind": "contact_stiffness"}}


def stretch(n, a=0.01, b=-0.004):
    F = np.tile(np.eye(2), (n, 1, 1))
    F[:, 0, 0] += a * (1 + np.arange(n) / max(n, 1))
    F[:, 1, 1] += b
    F[:, 0, 1] += 0.002
    return F


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return str(tmp_path_factory.mktemp("packings"))


def test_api_names():
    for name in ["RevBatch", "NeoHookeanBatch", "LinearElasticBatch", "Batch", "run_rev", "run_fe2", "prepare", "gauss_points",
                 "Error", "InputError", "MaterialError", "InternalError", "__version__", "__build__"]:
        assert hasattr(femxdem, name), name
    # The build that run.json's `builds` records: the version, then the commit.
    assert femxdem.__build__.startswith(femxdem.__version__ + " (") and femxdem.__build__.endswith(")")
    assert issubclass(femxdem.InputError, ValueError) and issubclass(femxdem.InputError, femxdem.Error)
    assert issubclass(femxdem.NotSettledError, femxdem.MaterialError)


def test_neo_hookean_shapes_values_and_tangent():
    b = femxdem.NeoHookeanBatch(4, 1.0, 2.0)
    assert len(b) == 4 and b.len() == 4 and b.kind == "neo_hookean"
    F = stretch(4)
    P, A = b.evaluate(F)
    assert P.shape == (4, 2, 2) and A.shape == (4, 16) and P.dtype == np.float64
    mu, lm = 1.0, 2.0
    for k in range(4):
        Fi = np.linalg.inv(F[k]).T
        ref = mu * (F[k] - Fi) + lm * np.log(np.linalg.det(F[k])) * Fi
        assert np.allclose(P[k], ref, rtol=0, atol=1e-14)
    # A_iJkL = dP_iJ/dF_kL at 8i + 4J + 2k + L, against central differences.
    h = 1e-6
    for kk in range(2):
        for L in range(2):
            dF = np.zeros((4, 2, 2))
            dF[:, kk, L] = h
            dP = (b.evaluate(F + dF, tangent=False)[0] - b.evaluate(F - dF, tangent=False)[0]) / (2 * h)
            for i in range(2):
                for J in range(2):
                    assert np.allclose(A[:, 8 * i + 4 * J + 2 * kk + L], dP[:, i, J], atol=1e-7)
    assert b.evaluate(F, tangent=False)[1] is None
    # (n, 4) rows are accepted too, and any float-convertible input.
    P2, _ = b.evaluate(F.reshape(4, 4).tolist())
    assert np.array_equal(P, P2)


def test_linear_elastic():
    b = femxdem.LinearElasticBatch(2, young=10.0, poisson=0.25)
    F = stretch(2)
    P, A = b.evaluate(F)
    lam, mu = 10 * 0.25 / (1.25 * 0.5), 10 / 2.5
    eps = 0.5 * (F[0] - np.eye(2) + (F[0] - np.eye(2)).T)
    assert np.allclose(P[0], lam * np.trace(eps) * np.eye(2) + 2 * mu * eps, atol=1e-14)
    assert np.allclose(A[0], A[1])


def test_bad_arguments_raise_value_errors_naming_them():
    b = femxdem.NeoHookeanBatch(3, 1.0, 2.0)
    with pytest.raises(ValueError, match=r"`F`.*\[2, 2, 2\]"):
        b.evaluate(np.zeros((2, 2, 2)))
    with pytest.raises(femxdem.InputError) as e:
        femxdem.NeoHookeanBatch(3, -1.0, 2.0)
    assert e.value.field == "mu" and e.value.value == "-1"
    with pytest.raises(ValueError, match="lmbda"):
        femxdem.NeoHookeanBatch(3, 1.0, -5.0)
    with pytest.raises(ValueError, match="poisson"):
        femxdem.LinearElasticBatch(3, 1.0, 0.5)
    with pytest.raises(ValueError, match="`n`"):
        femxdem.NeoHookeanBatch(0, 1.0, 2.0)
    with pytest.raises(ValueError, match="`n`"):
        femxdem.NeoHookeanBatch(-2, 1.0, 2.0)
    with pytest.raises(ValueError, match="points"):
        b.evaluate(stretch(2), points=[0, 0])
    with pytest.raises(ValueError, match="points"):
        b.evaluate(stretch(2), points=[0, 3])
    with pytest.raises(ValueError, match="points"):
        b.evaluate(stretch(1), points=[-1])
    with pytest.raises(ValueError, match="assign"):
        femxdem.RevBatch(SCENE, 2, assign="sometimes")
    with pytest.raises(ValueError, match="scene"):
        femxdem.RevBatch(42, 2)
    with pytest.raises(femxdem.InputError, match="no-such-scene.json"):
        femxdem.RevBatch("no-such-scene.json", 2)
    with pytest.raises(ValueError, match="sample.n"):
        femxdem.RevBatch({"sample": {"n": 1}}, 2)
    with pytest.raises(ValueError, match="seeds"):
        femxdem.RevBatch(SCENE, 2, seeds=[1, 2, 3])


def test_material_failures_name_the_point():
    b = femxdem.NeoHookeanBatch(3, 1.0, 2.0)
    F = stretch(3)
    F[2] = [[-1.0, 0.0], [0.0, 1.0]]
    with pytest.raises(femxdem.InadmissibleError) as e:
        b.evaluate(F)
    assert e.value.point == 2 and e.value.recoverable and isinstance(e.value, femxdem.MaterialError)


def test_no_panic_crosses_the_boundary():
    with pytest.raises(femxdem.InternalError, match="deliberate"):
        femxdem._femxdem._panic()


def test_subset_evaluation_matches_the_full_one(cache):
    for b in [femxdem.NeoHookeanBatch(5, 1.0, 2.0), femxdem.RevBatch(SCENE, 4, assign="per_point", cache=cache)]:
        n = len(b)
        F = stretch(n)
        P, A = b.evaluate(F)
        idx = [n - 1, 0]
        Ps, As = b.evaluate(F[idx], points=idx)
        assert np.array_equal(Ps, P[idx]) and np.array_equal(As, A[idx])


def test_rev_commit_rollback_det_q(cache):
    b = femxdem.RevBatch(SCENE, 2, cache=cache)
    assert b.kind == "rev"
    d0, t0 = b.det_q()
    assert d0.shape == (2,) and np.isnan(d0).all()
    P1, A1 = b.evaluate(stretch(2))
    b.rollback()
    P1b, _ = b.evaluate(stretch(2))
    assert np.array_equal(P1, P1b)
    b.commit()
    d, t = b.det_q()
    assert np.isfinite(d).all() and ((t >= 0) & (t < np.pi)).all()
    # Both points copy one packing ("same"), and see the same F here except row scaling.
    P0, _ = b.evaluate(np.tile(np.eye(2), (2, 1, 1)) * 1.0 + 0.0 * stretch(2), tangent=False)
    assert P0.shape == (2, 2, 2) and b.evaluations >= 3


def test_counters_count_every_particle_step(cache):
    # SCENE's fixed-steps protocol runs exactly 50 DEM steps of 60 discs per evaluation.
    b = femxdem.RevBatch(SCENE, 3, cache=cache)
    assert b.counters["rev_particle_steps"] == 0
    b.evaluate(stretch(3))
    b.evaluate(stretch(3)[:1], points=[2], tangent=False)
    c = b.counters
    assert c["rev_particle_steps"] == 4 * 50 * 60
    assert c["unsettled_evaluations"] == 0 and c["predicted_evaluations"] == 0
    assert set(c["refused"]) == {"unrelaxed", "skin", "contact_change", "sliding"}
    law = femxdem.NeoHookeanBatch(2, 1.0, 1.0)
    law.evaluate(stretch(2))
    assert law.counters["rev_particle_steps"] == 0


def test_save_load_round_trip(cache, tmp_path):
    b = femxdem.RevBatch(SCENE, 3, assign="per_point", cache=cache)
    b.evaluate(stretch(3))
    b.commit()
    f = tmp_path / "batch.bin"
    b.save(f)
    c = femxdem.RevBatch(SCENE, 3, assign="per_point", cache=cache)
    c.load(str(f))
    F2 = stretch(3, 0.02, -0.008)
    assert np.array_equal(b.evaluate(F2)[0], c.evaluate(F2)[0])
    assert np.array_equal(b.det_q()[0], c.det_q()[0])
    with pytest.raises(ValueError):
        femxdem.RevBatch(SCENE, 2, assign="per_point", cache=cache).load(f)
    with pytest.raises(femxdem.FileError):
        c.load(tmp_path / "missing.bin")


def test_determinism_and_global_point_seeds(cache):
    full = femxdem.RevBatch(SCENE, 4, assign="per_point", cache=cache)
    sub = femxdem.RevBatch(SCENE, 2, assign="per_point", points=[3, 1], cache=cache)
    again = femxdem.RevBatch(SCENE, 4, assign="per_point")  # prepared afresh, no cache
    F = stretch(4)
    P = full.evaluate(F)[0]
    assert np.array_equal(sub.evaluate(F[[3, 1]])[0], P[[3, 1]])
    assert np.array_equal(again.evaluate(F)[0], P)
    assert not np.array_equal(P[0], P[1])  # per-point packings differ
    seeds = femxdem.RevBatch(SCENE, 2, seeds=[7, 7], cache=cache)
    Ps = seeds.evaluate(F[:2] * 0 + np.eye(2))[0]
    assert np.array_equal(Ps[0], Ps[1])
    pool = femxdem.RevBatch(SCENE, 6, assign="pool", pool_size=2, pool_seed=5, cache=cache)
    Pp = pool.evaluate(np.tile(np.eye(2), (6, 1, 1)), tangent=False)[0]
    assert len({tuple(np.round(p.ravel(), 12)) for p in Pp}) <= 2


def test_prepare_and_packings(tmp_path, cache):
    p = femxdem.prepare(SCENE, n=40, seed=9)
    assert p["format"].startswith("femxdem") and p["summary"]["n"] == 40
    f = tmp_path / "p.json"
    p2 = femxdem.prepare(SCENE, out=f, n=40, seed=9)
    assert p2 == p and f.is_file()
    scene40 = {**SCENE, "sample": {"n": 40, "seed": 3}}
    a = femxdem.RevBatch(scene40, 2, packings=[p])
    b = femxdem.RevBatch(scene40, 2, packings=[str(f)])
    F = stretch(2)
    assert np.array_equal(a.evaluate(F)[0], b.evaluate(F)[0])
    # A scene that leaves sample.n out takes the packing's size.
    unsized = {k: v for k, v in SCENE.items() if k != "sample"}
    assert np.array_equal(femxdem.RevBatch(unsized, 2, packings=[p]).evaluate(F)[0], a.evaluate(F)[0])
    with pytest.raises(ValueError, match="packings"):
        femxdem.RevBatch(scene40, 2, packings=[p, p])
    # A packing of another size than the scene states is refused, as `femxdem rev` refuses it.
    with pytest.raises(femxdem.InputError, match="40 discs but material.rev.sample.n is 60"):
        femxdem.RevBatch(SCENE, 2, packings=[p])


def test_run_rev_returns_the_path_columns(tmp_path):
    scene = {"sample": {"n": 40, "seed": 2}, "loading": {"alpha_end": 0.02, "output_every": 0.01}}
    cols = femxdem.run_rev(scene, out=tmp_path / "run")
    assert {"alpha", "P11", "q_over_p", "detq_min"} <= set(cols)
    assert len(cols["alpha"]) == 3 and cols["alpha"][-1] == 0.02
    assert (tmp_path / "run" / "final.json").is_file()
    assert np.isnan(cols["detq_min"]).all()


def test_gauss_points_in_femxdem_order():
    x = femxdem.gauss_points(os.path.join(ROOT, "examples", "fe2_shear.json"))
    assert x.shape == (32, 2)
    with open(os.path.join(ROOT, "examples", "fe_neohookean.json")) as fh:
        p = json.load(fh)
    assert femxdem.gauss_points(p).shape == (8 * 16 * 2 * 3, 2)


def test_dolfinx_helper_matches_points_loudly():
    sys.path.insert(0, os.path.join(ROOT, "fenics"))
    import femxdem_dolfinx as fd
    xg = np.array([[0.0, 0.0], [1.0, 0.5], [0.25, 0.75]])
    assert fd.match_points(xg[[2, 0, 1]] + 1e-14, xg).tolist() == [2, 0, 1]
    with pytest.raises(RuntimeError, match="within"):
        fd.match_points(np.array([[0.5, 0.5]]), xg)
    assert fd.point_tag("bottom", [0.5, 0.0]) == "bottom@(0.5 0)"


def test_run_fe2_writes_the_clis_files_and_returns_the_summary(tmp_path):
    """run_fe2 with a dict, a path and threads=1 writes the CLI's reaction.csv (to its wall-time column)."""
    import subprocess
    problem = os.path.join(ROOT, "examples", "fe_neohookean.json")
    cli = tmp_path / "cli"
    exe = os.path.join(ROOT, "target", "release", "femxdem")
    subprocess.run([exe, "fe2", problem, "--out", str(cli)], check=True, capture_output=True, cwd=ROOT)
    cut = lambda f: [",".join(line.split(",")[:-1]) for line in open(f)]  # noqa: E731
    with open(problem) as fh:
        d = json.load(fh)
    cwd = os.getcwd()
    os.chdir(os.path.join(ROOT, "examples"))
    try:
        s = femxdem.run_fe2(d, tmp_path / "dict", threads=1)
    finally:
        os.chdir(cwd)
    assert s["steps"] == d["steps"] and len(s["newton_iterations"]) == d["steps"]
    assert cut(tmp_path / "dict" / "reaction.csv") == cut(cli / "reaction.csv")
    s2 = femxdem.run_fe2(problem, tmp_path / "path")
    assert s2["reactions"] == s["reactions"]
    with open(tmp_path / "path" / "summary.json") as fh:
        assert json.load(fh)["reactions"] == s["reactions"]
    with pytest.raises(femxdem.InputError, match="threads"):
        femxdem.run_fe2(problem, tmp_path / "t", threads=0)
    with pytest.raises(femxdem.InputError):
        femxdem.run_fe2({"mesh": {"rectangle": {"size": [1, 1], "cells": [1, 1]}}, "nonsense": 1}, tmp_path / "bad")
