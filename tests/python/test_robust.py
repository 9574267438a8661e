"""Robustness of the Python module: every failure is a femxdem.Error subclass (bad types,
strings, ragged or complex arrays, integers too large, missing files), non-finite answers raise,
a commit after a failed evaluation commits nothing, a saved state restores only into the
material it was saved from and only unchanged, and batches too large for memory are refused."""

import json
import os

import numpy as np
import pytest

import femxdem

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
PACKING = os.path.join(ROOT, "examples", "bad", "data", "packing_20.json")
SCENE = {"packing": PACKING, "protocol": {"fixed_steps": {"steps": 20}}, "tangent": {"kind": "contact_stiffness"}}


def stretch(n, a=0.001):
    F = np.tile(np.eye(2), (n, 1, 1))
    F[:, 0, 0] += a
    F[:, 1, 1] -= a
    return F


@pytest.mark.parametrize("F", [
    [["1", "0"], ["0", "1"]],
    [[[1.0, 0.0], [0.0]]],
    np.eye(2)[None] + 0j,
    np.array([[[object(), 0], [0, 1]]], dtype=object),
    "identity",
])
def test_a_deformation_gradient_that_is_not_real_numbers_raises_an_input_error(F):
    b = femxdem.NeoHookeanBatch(1, 1.0, 1.5)
    with pytest.raises(femxdem.InputError) as e:
        b.evaluate(F)
    assert e.value.field == "F"


@pytest.mark.parametrize("make, field", [
    (lambda: femxdem.NeoHookeanBatch(10 ** 30, 1.0, 1.5), "n"),
    (lambda: femxdem.NeoHookeanBatch("5", 1.0, 1.5), "n"),
    (lambda: femxdem.NeoHookeanBatch(2.5, 1.0, 1.5), "n"),
    (lambda: femxdem.NeoHookeanBatch(-3, 1.0, 1.5), "n"),
    (lambda: femxdem.NeoHookeanBatch(2, "1.0", 1.5), "mu"),
    (lambda: femxdem.LinearElasticBatch(2, 1.0, 0.3j), "poisson"),
    (lambda: femxdem.RevBatch(SCENE, 2, seeds="12"), "seeds"),
    (lambda: femxdem.RevBatch(SCENE, 2, points=[0, 2 ** 70]), "points[1]"),
    (lambda: femxdem.RevBatch(SCENE, 2, assign=3), "assign"),
    (lambda: femxdem.RevBatch(SCENE, 2, packings=PACKING), "packings"),
    (lambda: femxdem.RevBatch({"sample": {"n": float("nan")}}, 2), "scene"),
    (lambda: femxdem.NeoHookeanBatch(2, 1.0, 1.5).evaluate(stretch(2), tangent="yes"), "tangent"),
    (lambda: femxdem.NeoHookeanBatch(2, 1.0, 1.5).evaluate(stretch(2), points=["a", "b"]), "points[0]"),
])
def test_wrong_types_and_integers_too_large_raise_input_errors_naming_the_argument(make, field):
    with pytest.raises(femxdem.InputError) as e:
        make()
    assert e.value.field == field, str(e.value)


def test_batches_that_would_not_fit_in_memory_are_refused_before_allocating():
    with pytest.raises(femxdem.InputError, match="needs about") as e:
        femxdem.RevBatch({"sample": {"n": 100, "seed": 1}}, 10 ** 10)
    assert e.value.field == "n"
    with pytest.raises(femxdem.InputError) as e:
        femxdem.NeoHookeanBatch(10 ** 9, 1.0, 1.5)
    assert e.value.field == "n"


def test_non_finite_answers_raise():
    b = femxdem.NeoHookeanBatch(2, 1.0, 1.5)
    F = np.tile(np.eye(2), (2, 1, 1))
    F[1] *= 1e160
    with pytest.raises(femxdem.NonFiniteError) as e:
        b.evaluate(F)
    assert e.value.point == 1 and isinstance(e.value, femxdem.MaterialError)


def test_a_commit_after_a_failed_evaluation_commits_nothing_and_says_so():
    b = femxdem.RevBatch(SCENE, 2)
    P0 = b.evaluate(np.tile(np.eye(2), (2, 1, 1)), tangent=False)[0]
    bad = stretch(2, 0.002)
    bad[1] = [[1.0, 0.0], [0.0, -1.0]]  # det F < 0: point 1 fails, point 0 has a new trial
    with pytest.raises(femxdem.InadmissibleError):
        b.evaluate(bad)
    with pytest.raises(femxdem.RunError, match="nothing was committed"):
        b.commit()
    b.rollback()
    assert np.array_equal(b.evaluate(np.tile(np.eye(2), (2, 1, 1)), tangent=False)[0], P0)
    b.evaluate(stretch(2))
    b.commit()


def test_a_saved_state_restores_only_into_its_own_material_and_only_unchanged(tmp_path):
    a = femxdem.RevBatch(SCENE, 2)
    a.evaluate(stretch(2))
    a.commit()
    f = tmp_path / "a.bin"
    a.save(f)
    other = dict(SCENE, contact={"mu": 0.3})
    with pytest.raises(femxdem.InputError, match="another material") as e:
        femxdem.RevBatch(other, 2).load(f)
    assert "mu" in str(e.value)
    nh = femxdem.NeoHookeanBatch(2, 1.0, 1.5)
    nh.save(tmp_path / "nh.bin")
    with pytest.raises(femxdem.InputError, match="another material"):
        femxdem.LinearElasticBatch(2, 1.0, 0.3).load(tmp_path / "nh.bin")
    with pytest.raises(femxdem.InputError, match="another material"):
        femxdem.NeoHookeanBatch(2, 1.0, 1.6).load(tmp_path / "nh.bin")
    raw = bytearray(f.read_bytes())
    raw[len(raw) // 2] ^= 0x04
    (tmp_path / "flip.bin").write_bytes(bytes(raw))
    with pytest.raises(femxdem.InputError, match="content hash"):
        femxdem.RevBatch(SCENE, 2).load(tmp_path / "flip.bin")
    c = femxdem.RevBatch(SCENE, 2)
    c.load(f)
    assert np.array_equal(c.evaluate(stretch(2, 0.002))[0], a.evaluate(stretch(2, 0.002))[0])


def test_packings_that_do_not_fit_the_scene_are_refused():
    walls = os.path.join(ROOT, "examples", "bad", "data", "packing_20_walls.json")
    with pytest.raises(femxdem.InputError, match="boundary"):
        femxdem.RevBatch(SCENE, 2, packings=[walls])
    with pytest.raises(femxdem.InputError, match="summary.n|sample.n"):
        femxdem.RevBatch(dict(SCENE, sample={"n": 100}), 2)
    one_point = os.path.join(ROOT, "examples", "bad", "data", "packing_20_all_at_one_point.json")
    with pytest.raises(femxdem.InputError, match="overlap"):
        femxdem.RevBatch({"protocol": {"fixed_steps": {"steps": 20}}}, 2, packings=[one_point])


def test_files_and_folders_are_named_as_arguments(tmp_path):
    with pytest.raises(femxdem.InputError) as e:
        femxdem.prepare(str(tmp_path / "missing.json"))
    assert e.value.field == "scene"
    with pytest.raises(femxdem.InputError) as e:
        femxdem.prepare({"sample": {"n": 30, "seed": 1}}, out=tmp_path)
    assert "(command line)" not in str(e.value) and e.value.field == "out", str(e.value)
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(femxdem.InputError) as e:
        femxdem.run_rev({"sample": {"n": 30, "seed": 1}}, out=blocker / "run")
    assert "(command line)" not in str(e.value) and e.value.field == "out", str(e.value)


def test_an_adaptive_rev_batch_is_refused_outside_femxdems_fe2_loop():
    # Predictions stand only with the audit of every increment, which femxdem's FE² loop runs.
    with pytest.raises(femxdem.InputError, match="adaptive") as e:
        femxdem.RevBatch(dict(SCENE, adaptive={}), 2)
    assert "audit" in str(e.value)
