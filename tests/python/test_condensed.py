"""The condensed tangent through the Python module: RevBatch takes it as its tangent (the default
kind), answers finite tangents at a relaxed state, with major symmetry for keep_kt without
geometric terms, and refuses fields the kind ignores, naming them."""

import numpy as np
import pytest

import femxdem


def batch(tangent, n=2):
    return femxdem.RevBatch({"sample": {"n": 100, "seed": 3}, "tangent": tangent}, n)


def stretch(n, a=5e-4):
    return np.repeat(np.diag([1.0 + a, 1.0 - a])[None], n, axis=0)


@pytest.mark.parametrize("sliding", ["keep_kt", "drop_kt", "coulomb"])
def test_condensed_tangents_are_finite(sliding):
    P, A = batch({"kind": "condensed", "sliding": sliding, "geometric": True}).evaluate(stretch(2))
    A = np.asarray(A)
    assert A.shape[0] == 2 and np.all(np.isfinite(A))
    assert np.all(np.isfinite(np.asarray(P)))


def test_the_default_tangent_is_the_condensed_one():
    _, a = batch({}, 1).evaluate(stretch(1))
    _, b = batch({"kind": "condensed", "sliding": "keep_kt", "geometric": True}, 1).evaluate(stretch(1))
    assert np.array_equal(np.asarray(a), np.asarray(b))


def test_keep_kt_without_geometric_terms_has_major_symmetry():
    _, A = batch({"kind": "condensed", "sliding": "keep_kt", "geometric": False}, 1).evaluate(stretch(1))
    B = np.asarray(A).reshape(-1, 2, 2, 2, 2)[0]
    assert np.max(np.abs(B - B.transpose(2, 3, 0, 1))) <= 1e-9 * np.max(np.abs(B))


def test_fields_the_condensed_kind_ignores_are_refused():
    with pytest.raises(femxdem.InputError, match="eps"):
        batch({"kind": "condensed", "eps": 1e-6})
