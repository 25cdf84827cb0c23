"""Track geometry of a plan: how close two UAVs' continuous paths come, and where their top
views cross. Claim C6 ("the tracks do not intersect") is judged on these, not on the
pointwise safety constraint, which feasibility already implies.

Every UAV ends at the common target, so the segment into it is left out: tracks are the
polylines from the start to point n - 1 (metric coordinates, (hs x, hs y, z)).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

_EPS = 1e-12


def segment_distances(p0: np.ndarray, p1: np.ndarray, q0: np.ndarray, q1: np.ndarray) -> np.ndarray:
    """Smallest distance between segments [p0, p1] and [q0, q1], row by row ((k, d) arrays):
    the closest points of two segments (Ericson, Real-Time Collision Detection, 5.1.9)."""
    d1, d2, r = p1 - p0, q1 - q0, p0 - q0
    a = np.einsum("ij,ij->i", d1, d1)
    e = np.einsum("ij,ij->i", d2, d2)
    f = np.einsum("ij,ij->i", d2, r)
    c = np.einsum("ij,ij->i", d1, r)
    b = np.einsum("ij,ij->i", d1, d2)
    denom = a * e - b * b
    safe_a = np.where(a > _EPS, a, 1.0)
    safe_e = np.where(e > _EPS, e, 1.0)
    # s on the first segment from the infinite lines, clamped (parallel: s = 0); a point
    # for a second segment: s from the first's projection
    s = np.clip((b * f - c * e) / np.where(denom > _EPS, denom, 1.0), 0.0, 1.0)
    s = np.where(denom > _EPS, s, 0.0)
    s = np.where(e > _EPS, s, np.clip(-c / safe_a, 0.0, 1.0))
    t = np.where(e > _EPS, (b * s + f) / safe_e, 0.0)
    # t outside [0, 1]: clamp it and recompute s for the clamped t
    low, high = t < 0.0, t > 1.0
    t = np.clip(t, 0.0, 1.0)
    s = np.where(low, np.clip(-c / safe_a, 0.0, 1.0), s)
    s = np.where(high, np.clip((b - c) / safe_a, 0.0, 1.0), s)
    s = np.where(a > _EPS, s, 0.0)
    gap = (p0 + s[:, None] * d1) - (q0 + t[:, None] * d2)
    return np.sqrt(np.einsum("ij,ij->i", gap, gap))


def _orient(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Sign of the 2-D cross product (b - a) x (c - a), row by row."""
    v = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
    return np.sign(v)


def proper_crossings(p0: np.ndarray, p1: np.ndarray, q0: np.ndarray, q1: np.ndarray) -> np.ndarray:
    """Whether 2-D segments [p0, p1] and [q0, q1] cross at one interior point, row by row
    (touching ends and collinear overlaps do not count)."""
    o1, o2 = _orient(p0, p1, q0), _orient(p0, p1, q1)
    o3, o4 = _orient(q0, q1, p0), _orient(q0, q1, p1)
    return (o1 * o2 < 0) & (o3 * o4 < 0)


@dataclass(frozen=True)
class TrackGeometry:
    """A plan's smallest 3-D distance between two UAVs' tracks (any two of their segments)
    and the number of segment pairs whose top views cross, over all UAV pairs."""

    min_distance: float
    crossings: int


def track_geometry(points: np.ndarray) -> TrackGeometry:
    """Geometry of a plan's tracks; ``points`` (q, n + 1, 3) metric, the last point being the
    common target (its segments are left out)."""
    P = np.asarray(points, dtype=np.float64)
    q = P.shape[0]
    if q < 2 or P.shape[1] < 3:
        return TrackGeometry(math.inf, 0)
    a, b = P[:, :-2], P[:, 1:-1]  # (q, n - 1, 3): segments 0 .. n - 2
    m = a.shape[1]
    best, crossings = math.inf, 0
    for u in range(q):
        for v in range(u + 1, q):
            i, j = np.repeat(np.arange(m), m), np.tile(np.arange(m), m)
            d = segment_distances(a[u, i], b[u, i], a[v, j], b[v, j])
            best = min(best, float(d.min()))
            cross = proper_crossings(a[u, i, :2], b[u, i, :2], a[v, j, :2], b[v, j, :2])
            crossings += int(cross.sum())
    return TrackGeometry(best, crossings)
