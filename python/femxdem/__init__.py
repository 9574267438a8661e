"""femxdem: FEMxDEM (FE2) material points for granular solids.

The compiled core (``femxdem._femxdem``, Rust through pyo3) holds batches of material points:
2D DEM REVs of discs (:class:`RevBatch`) and analytic laws (:class:`NeoHookeanBatch`,
:class:`LinearElasticBatch`). A finite-element code (dolfinx: ``fenics/femxdem_dolfinx.py``)
evaluates a whole batch in one call per Newton iteration::

    P, A = batch.evaluate(F)      # F (n, 2, 2) -> P (n, 2, 2), A (n, 16) at 8i+4J+2k+L
    batch.commit()                # the load step converged (else batch.rollback())

The GIL is released during batch work (the points run in parallel on RAYON_NUM_THREADS
threads). Every failure raises a subclass of :class:`Error`; bad arguments raise
:class:`InputError`, a :class:`ValueError`.

This veneer adds :func:`run_rev` and :func:`prepare`, which return numpy arrays and dicts.
"""

import csv as _csv
import json as _json
import os as _os
import tempfile as _tempfile

import numpy as _np

from ._errors import (  # noqa: F401
    Error,
    FileError,
    InadmissibleError,
    InputError,
    InternalError,
    MaterialError,
    NonFiniteError,
    NotSettledError,
    RunError,
)
from ._femxdem import (  # noqa: F401
    Batch,
    LinearElasticBatch,
    NeoHookeanBatch,
    RevBatch,
    __build__,
    __version__,
    gauss_points,
)
from . import _femxdem


def read_table(path):
    """A CSV table written by femxdem as a dict {column: float64 array} (empty fields: NaN)."""
    with open(path, newline="") as fh:
        rows = list(_csv.reader(fh))
    if not rows:
        raise InputError(f"{path}: an empty table")
    head, body = rows[0], rows[1:]
    cols = {}
    for k, name in enumerate(head):
        vals = []
        for r in body:
            v = r[k] if k < len(r) else ""
            try:
                vals.append(float(v) if v != "" else _np.nan)
            except ValueError:
                vals.append(_np.nan)
        cols[name] = _np.array(vals, dtype=float)
    return cols


def run_rev(scene, out=None):
    """Runs a ``femxdem rev`` scene (a path or a dict) and returns its ``path.csv`` columns
    as a dict of numpy arrays (``"alpha"``, ``"P11"``, ..., ``"detq_min"``; NaN where a row
    has no value). The run's files (``path.csv``, ``final.json``, ...) go to the folder
    ``out``, or to a temporary folder that is removed afterwards.
    """
    if out is None:
        with _tempfile.TemporaryDirectory(prefix="femxdem-rev-") as d:
            return run_rev(scene, d)
    _femxdem._run_rev(scene, _os.fspath(out))
    return read_table(_os.path.join(_os.fspath(out), "path.csv"))


def run_fe2(problem, out, threads=None):
    """Solves an FE² (or FE) problem (a path or a dict, as ``femxdem fe2`` reads it; a dict's
    relative paths start from the working folder) into the folder ``out``, writing the files of
    ``femxdem fe2`` (``reaction.csv``, ``gauss.csv``, ``step_<k>.vtu``, ``summary.json``), and
    returns the summary as a dict. ``threads``: the run's own pool of that many threads (None:
    rayon's global pool, ``RAYON_NUM_THREADS``). Invalid input raises ``InputError``.
    """
    return _json.loads(_femxdem._run_fe2(problem, _os.fspath(out), threads))


def prepare(scene=None, out=None, **sample):
    """Prepares a packing (``femxdem prepare``) and returns it as a dict (the packing file's
    JSON: ``format``, ``summary``, ``lab``, ``state``), which ``RevBatch(..., packings=[p])``
    takes as it is. ``scene`` is a ``femxdem rev`` scene or the ``"rev"`` section of an FE²
    problem (a path or a dict), or None for the defaults; keyword arguments set its ``sample``
    section (``n=100, seed=3``). With ``out``
    the packing is also written to that file.
    """
    if scene is None:
        scene = {}
    elif not isinstance(scene, dict):
        try:
            with open(scene) as fh:
                scene = _json.load(fh)
        except (OSError, TypeError, ValueError) as e:
            what = "malformed JSON" if isinstance(e, ValueError) else "cannot be read"
            err = InputError(f"invalid input: {scene}: field `scene`: {what}: {e}")
            err.field, err.value = "scene", str(scene)
            raise err from None
    if sample:
        scene = dict(scene)
        scene["sample"] = {**scene.get("sample", {}), **sample}
    if out is None:
        with _tempfile.TemporaryDirectory(prefix="femxdem-prep-") as d:
            return prepare(scene, _os.path.join(d, "packing.json"))
    _femxdem._prepare(scene, _os.fspath(out))
    with open(out) as fh:
        return _json.load(fh)


__all__ = [
    "Batch",
    "RevBatch",
    "NeoHookeanBatch",
    "LinearElasticBatch",
    "gauss_points",
    "run_rev",
    "run_fe2",
    "prepare",
    "read_table",
    "Error",
    "InputError",
    "FileError",
    "RunError",
    "MaterialError",
    "NotSettledError",
    "NonFiniteError",
    "InadmissibleError",
    "InternalError",
    "__version__",
    "__build__",
]
