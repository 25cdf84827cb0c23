"""Reference points for NSGA-III style niching.

Das-Dennis points (all vectors of multiples of 1/p on the unit simplex), a two-layer variant for
many objectives, and :class:`RefDirs`, the reference points together with their unit directions
precomputed once so that survival does not renormalise them every generation.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from itertools import combinations
from math import comb

import numpy as np

__all__ = ["RefDirs", "as_ref_dirs", "das_dennis", "das_dennis_two_layer", "n_das_dennis"]


def n_das_dennis(n_obj: int, partitions: int) -> int:
    """Number of Das-Dennis points, H = C(p + M - 1, M - 1)."""
    return comb(partitions + n_obj - 1, n_obj - 1)


def _lexsort_rows(W: np.ndarray) -> np.ndarray:
    """Rows sorted lexicographically, first column the primary key (pymoo's order)."""
    return W[np.lexsort(W.T[::-1])]


def das_dennis(n_obj: int, partitions: int) -> np.ndarray:
    """All points with entries k/p (k >= 0 integer) summing to 1, lexsorted like pymoo.

    Returns an (H, n_obj) float array, H = C(p + M - 1, M - 1) (84 for M=4, p=6). Built by
    stars and bars: each (M-1)-subset of p+M-1 slots is one composition of p. ``partitions=0``
    gives the single centroid, as pymoo does.
    """
    if n_obj < 1:
        raise ValueError(f"n_obj must be >= 1, got {n_obj}")
    if partitions < 0:
        raise ValueError(f"partitions must be >= 0, got {partitions}")
    if n_obj == 1:
        return np.ones((1, 1))
    if partitions == 0:
        return np.full((1, n_obj), 1.0 / n_obj)
    n_slots = partitions + n_obj - 1
    bars = np.fromiter(
        combinations(range(n_slots), n_obj - 1),
        dtype=np.dtype((np.int64, n_obj - 1)),
        count=n_das_dennis(n_obj, partitions),
    )
    n = bars.shape[0]
    edges = np.hstack([np.full((n, 1), -1), bars, np.full((n, 1), n_slots)])
    counts = np.diff(edges, axis=1) - 1
    return _lexsort_rows(counts / float(partitions))


def das_dennis_two_layer(n_obj: int, p_outer: int, p_inner: int) -> np.ndarray:
    """Two-layer Das-Dennis points (Deb & Jain 2014 for M >= 8): boundary layer plus inner layer.

    The inner layer is shrunk towards the centroid, ``w / 2 + 1 / (2M)`` (pymoo's
    ``scaling=0.5``). As pymoo's "multi-layer" factory: each layer lexsorted, outer first,
    inner points that duplicate an earlier point (distance <= 1e-16) dropped.
    """
    outer = das_dennis(n_obj, p_outer)
    inner = das_dennis(n_obj, p_inner) * 0.5 + 0.5 / n_obj
    W = np.vstack([outer, inner])
    diff = W[:, None, :] - W[None, :, :]
    dist = np.sqrt(np.einsum("ijk,ijk->ij", diff, diff))
    dist[np.triu_indices(len(W))] = np.inf
    return W[~np.any(dist <= 1e-16, axis=1)]


@dataclass(frozen=True, eq=False)
class RefDirs:
    """Reference points ``Z`` (H, M) and their unit directions ``unit`` (H, M), computed once.

    Pass one of these to :func:`shared.moea.survival.nsga3_survival` to skip the per-call
    renormalisation (a plain array is accepted too and wrapped on the fly).
    """

    Z: np.ndarray
    unit: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        Z = np.array(self.Z, dtype=float, order="C")
        if Z.ndim != 2 or Z.shape[0] == 0:
            raise ValueError(f"reference points must be a non-empty (H, M) array, got {Z.shape}")
        norms = np.linalg.norm(Z, axis=1)
        if np.any(norms == 0) or not np.all(np.isfinite(Z)):
            raise ValueError("reference points must be finite and non-zero")
        Z.flags.writeable = False
        unit = Z / norms[:, None]
        unit.flags.writeable = False
        object.__setattr__(self, "Z", Z)
        object.__setattr__(self, "unit", unit)

    @property
    def n_points(self) -> int:
        """H, the number of reference points."""
        return self.Z.shape[0]

    @property
    def n_obj(self) -> int:
        """M, the number of objectives."""
        return self.Z.shape[1]


def as_ref_dirs(ref_dirs: RefDirs | np.ndarray) -> RefDirs:
    """Return ``ref_dirs`` as a :class:`RefDirs` (no copy if it already is one)."""
    return ref_dirs if isinstance(ref_dirs, RefDirs) else RefDirs(np.asarray(ref_dirs))
