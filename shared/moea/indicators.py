"""Quality indicators (all objectives minimised), computed by moocore.

Hypervolume is exact (moocore's HV4D+ for 4 objectives), unlike PlatEMO's Monte-Carlo estimate
for M >= 4. IGD and IGD+ follow PlatEMO's IGD.m / IGDp.m: the mean, over the reference set Z,
of the distance to the nearest point of F.
"""

from __future__ import annotations

import math

import moocore
import numpy as np

__all__ = ["hypervolume", "igd", "igd_plus", "normalised_hypervolume"]


def _points(F: np.ndarray, n_obj: int | None = None) -> np.ndarray:
    """F as a C-contiguous float64 (N, M) array (a single point may be given as (M,))."""
    F = np.asarray(F, dtype=np.float64)
    if F.ndim == 1 and n_obj is not None and F.shape[0] in (0, n_obj):
        F = F.reshape(-1, n_obj)
    if F.ndim != 2:
        raise ValueError(f"points must be a 2-D (N, M) array, got shape {F.shape}")
    if n_obj is not None and F.shape[0] and F.shape[1] != n_obj:
        raise ValueError(f"points have {F.shape[1]} objectives, expected {n_obj}")
    return np.ascontiguousarray(F)


def hypervolume(F: np.ndarray, ref: np.ndarray) -> float:
    """Volume dominated by F and bounded by ``ref``; only points strictly better than ``ref``
    in every objective count, and an empty set (or none of them counting) gives 0.0."""
    ref = np.asarray(ref, dtype=np.float64).reshape(-1)
    F = _points(F, ref.shape[0])
    F = F[(ref > F).all(axis=1)]
    if F.shape[0] == 0:
        return 0.0
    return float(moocore.hypervolume(F, ref=ref))


def normalised_hypervolume(F: np.ndarray, ideal: np.ndarray, reference: np.ndarray) -> float:
    """Hypervolume in the box [ideal, reference] scaled to the unit cube, a value in [0, 1].

    F is mapped to (F - ideal) / (reference - ideal); points not strictly below 1 in every
    coordinate are dropped and coordinates below 0 (better than ``ideal``) are clipped to 0,
    so the result is the dominated fraction of the box. HV is then taken with ref = ones.
    """
    ideal = np.asarray(ideal, dtype=np.float64).reshape(-1)
    reference = np.asarray(reference, dtype=np.float64).reshape(-1)
    if ideal.shape != reference.shape:
        raise ValueError(f"ideal {ideal.shape} and reference {reference.shape} differ in shape")
    span = reference - ideal
    if not np.all(span > 0):
        raise ValueError("reference must be strictly worse than ideal in every objective")
    Fn = (_points(F, ideal.shape[0]) - ideal) / span
    Fn = Fn[(Fn < 1.0).all(axis=1)]
    if Fn.shape[0] == 0:
        return 0.0
    np.maximum(Fn, 0.0, out=Fn)
    return min(1.0, float(moocore.hypervolume(Fn, ref=np.ones(ideal.shape[0]))))


def _igd_args(F: np.ndarray, Z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Validate F and the reference set Z (both (., M), Z non-empty)."""
    Z = _points(Z)
    if Z.shape[0] == 0:
        raise ValueError("the reference set Z is empty")
    return _points(F, Z.shape[1]), Z


def igd(F: np.ndarray, Z: np.ndarray) -> float:
    """Inverted generational distance: mean over z in Z of min_a ||a - z||; inf for empty F."""
    F, Z = _igd_args(F, Z)
    if F.shape[0] == 0:
        return math.inf
    return float(moocore.igd(F, ref=Z))


def igd_plus(F: np.ndarray, Z: np.ndarray) -> float:
    """IGD+: as IGD with d+(a, z) = ||max(a - z, 0)||, Pareto-compliant; inf for empty F."""
    F, Z = _igd_args(F, Z)
    if F.shape[0] == 0:
        return math.inf
    return float(moocore.igd_plus(F, ref=Z))
