"""Type stubs of femxdem (the compiled core femxdem._femxdem and the veneer)."""

import os
from typing import Any, Dict, Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

from ._errors import (
    Error as Error,
    FileError as FileError,
    InadmissibleError as InadmissibleError,
    InputError as InputError,
    InternalError as InternalError,
    MaterialError as MaterialError,
    NonFiniteError as NonFiniteError,
    NotSettledError as NotSettledError,
    RunError as RunError,
)

__version__: str
__build__: str

PathLike = Union[str, "os.PathLike[str]"]
Document = Union[PathLike, dict]
Array = npt.NDArray[np.float64]

class Batch:
    """A batch of material points (one per Gauss point). F, P: (m, 2, 2) row-major,
    F_iJ = dx_i/dX_J; A_iJkL = dP_iJ/dF_kL: (m, 16) at 8i + 4J + 2k + L."""

    def evaluate(
        self, f: npt.ArrayLike, points: Optional[Sequence[int]] = None, tangent: bool = True
    ) -> Tuple[Array, Optional[Array]]:
        """(P, A) at the trial F from the committed states: all n points, or the subset
        `points` (F then has len(points) rows). A is None when tangent is False. The GIL is
        released; raises MaterialError (with .point) when a point cannot answer."""
    def commit(self) -> None:
        """Accepts every point's last trial (a converged load step)."""
    def rollback(self) -> None:
        """Discards every point's last trial (a failed load step)."""
    def analyze(self) -> None:
        """Computes each trial point's analysis tangent (an REV's detq_tangent) for det_q."""
    def det_q(self) -> Tuple[Array, Array]:
        """(detq_min, theta_crit), each (n,): min det Q of each committed tangent and its angle."""
    def save(self, path: PathLike) -> None:
        """Writes the committed states to a file."""
    def load(self, path: PathLike) -> None:
        """Restores committed states written by save(); trials are discarded."""
    def len(self) -> int: ...
    def __len__(self) -> int: ...
    @property
    def evaluations(self) -> int:
        """Material-point evaluations so far."""
    @property
    def counters(self) -> Dict[str, Any]:
        """The points' counters, summed: rev_particle_steps, unsettled_evaluations, ... (summary.json's)."""
    @property
    def kind(self) -> str:
        """"rev", "neo_hookean" or "linear_elastic"."""

class RevBatch(Batch):
    """n DEM REV material points from a scene: the "rev" material section of an FE² problem
    (a dict or a JSON file; a whole problem file works too).

    assign: None (the scene's "assign", by default "same"), "same" (every point copies one packing: the scene's, or packings[0]), "pool"
    (pool_size packings, prepared from seeds derived from the scene's sample.seed or taken
    from the files in packings, drawn per point with pool_seed), "per_point" (a packing per
    point, prepared from a seed derived from its global index, or packings[k] for point k).
    seeds: an explicit seed per point instead. points: the points' global Gauss-point indices
    (default 0..n), on which per-point seeds and pool draws depend, so that an MPI rank owning
    a subset gets the serial run's packings. cache: a folder for prepared packings (reused
    when their scene matches). x: (n, 2) reference positions (for weak zones).
    """

    def __init__(
        self,
        scene: Document,
        n: int,
        seeds: Optional[Sequence[int]] = None,
        packings: Optional[Sequence[Document]] = None,
        assign: Optional[str] = None,
        *,
        points: Optional[Sequence[int]] = None,
        cache: Optional[PathLike] = None,
        pool_size: Optional[int] = None,
        pool_seed: Optional[int] = None,
        x: Optional[npt.ArrayLike] = None,
    ) -> None: ...

class NeoHookeanBatch(Batch):
    """n compressible neo-Hookean points, W = mu/2 (tr C - 2) - mu ln J + lmbda/2 (ln J)^2."""

    def __init__(self, n: int, mu: float, lmbda: float) -> None: ...

class LinearElasticBatch(Batch):
    """n small-strain isotropic linear elastic points (plane strain)."""

    def __init__(self, n: int, young: float, poisson: float) -> None: ...

def gauss_points(problem: Document) -> Array:
    """(ng, 2) reference positions of a problem's Gauss points in femxdem's order."""

def read_table(path: PathLike) -> dict[str, Array]:
    """A femxdem CSV table as {column: array} (empty fields NaN)."""

def run_rev(scene: Document, out: Optional[PathLike] = None) -> dict[str, Array]:
    """Runs a `femxdem rev` scene; its path.csv columns (into out, or a temporary folder)."""

def run_fe2(problem: Document, out: PathLike, threads: Optional[int] = None) -> dict[str, Any]:
    """Solves an FE² problem into out (the files of `femxdem fe2`); returns its summary."""

def prepare(scene: Optional[Document] = None, out: Optional[PathLike] = None, **sample: Any) -> dict:
    """Prepares a packing; returns it as a dict (also written to out when given)."""
