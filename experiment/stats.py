"""Statistics for comparing runs: Wilcoxon rank-sum (independent samples) and signed-rank
(runs paired by seed), Vargha-Delaney A12, Cliff's delta, Holm's correction, and summaries.

The rank-sum test is the Mann-Whitney U test with the normal approximation, the tie
correction of the variance and a continuity correction of 0.5: the same p-value as
``scipy.stats.mannwhitneyu(x, y, use_continuity=True, method="asymptotic")``. With 20 runs
per side the approximation is close to the exact distribution. Infinite values rank as the
worst (or best) of all and tie with each other, so a run without a feasible solution can be
entered as +inf (a minimised measure) or -inf (a maximised one).

The signed-rank test drops zero differences (Wilcoxon's rule), ranks the absolute
differences with ties averaged and uses the normal approximation with tie and continuity
corrections: ``scipy.stats.wilcoxon(x, y, zero_method="wilcox", correction=True,
method="approx")``. Two equal infinities differ by 0; one infinity gives an infinite
difference, the largest of all.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class RankSum:
    """U of the first sample, its z score (continuity-corrected) and the two-sided p."""

    u: float
    z: float
    p: float


def average_ranks(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Ranks 1..n with ties sharing their mean rank, and the sizes of the tie groups."""
    v = np.asarray(values, dtype=np.float64)
    order = np.argsort(v, kind="stable")
    s = v[order]
    new = np.ones(s.shape[0], dtype=bool)
    new[1:] = s[1:] != s[:-1]
    group = np.cumsum(new) - 1
    counts = np.bincount(group)
    first = np.flatnonzero(new)
    mean_rank = first + (counts + 1) / 2.0  # ranks first+1 .. first+count
    ranks = np.empty(s.shape[0])
    ranks[order] = mean_rank[group]
    return ranks, counts


def rank_sum(x: np.ndarray, y: np.ndarray) -> RankSum:
    """Two-sided Wilcoxon rank-sum (Mann-Whitney U) test of x against y."""
    x = np.asarray(x, dtype=np.float64).ravel()
    y = np.asarray(y, dtype=np.float64).ravel()
    n1, n2 = x.shape[0], y.shape[0]
    if n1 == 0 or n2 == 0 or np.isnan(x).any() or np.isnan(y).any():
        raise ValueError("rank_sum needs two non-empty samples without NaN")
    ranks, ties = average_ranks(np.concatenate([x, y]))
    n = n1 + n2
    u1 = float(ranks[:n1].sum() - n1 * (n1 + 1) / 2.0)
    mu = n1 * n2 / 2.0
    var = n1 * n2 / 12.0 * ((n + 1) - float((ties**3 - ties).sum()) / (n * (n - 1)))
    if var <= 0.0:  # every value equal
        return RankSum(u1, 0.0, 1.0)
    z = (max(u1, n1 * n2 - u1) - mu - 0.5) / math.sqrt(var)
    return RankSum(u1, z if u1 >= mu else -z, min(1.0, math.erfc(max(z, 0.0) / math.sqrt(2.0))))


@dataclass(frozen=True)
class SignedRank:
    """W+ (the rank sum of positive differences x - y), its z score and the two-sided p;
    n is the number of non-zero differences."""

    w_plus: float
    z: float
    p: float
    n: int


def signed_rank(x: np.ndarray, y: np.ndarray) -> SignedRank:
    """Two-sided Wilcoxon signed-rank test of the pairs (x[i], y[i])."""
    x = np.asarray(x, dtype=np.float64).ravel()
    y = np.asarray(y, dtype=np.float64).ravel()
    if x.shape != y.shape or x.shape[0] == 0 or np.isnan(x).any() or np.isnan(y).any():
        raise ValueError("signed_rank needs two equal non-empty samples without NaN")
    same = x == y  # equal infinities included
    with np.errstate(invalid="ignore"):
        d = np.where(same, 0.0, x - y)
    d = d[d != 0.0]
    n = d.shape[0]
    if n == 0:
        return SignedRank(0.0, 0.0, 1.0, 0)
    ranks, ties = average_ranks(np.abs(d))
    w_plus = float(ranks[d > 0].sum())
    mu = n * (n + 1) / 4.0
    var = n * (n + 1) * (2 * n + 1) / 24.0 - float((ties**3 - ties).sum()) / 48.0
    if var <= 0.0:
        return SignedRank(w_plus, 0.0, 1.0, n)
    diff = w_plus - mu
    z = (abs(diff) - 0.5) / math.sqrt(var)
    z = max(z, 0.0)
    return SignedRank(w_plus, z if diff >= 0 else -z, min(1.0, math.erfc(z / math.sqrt(2.0))), n)


def a12(x: np.ndarray, y: np.ndarray) -> float:
    """Vargha-Delaney A12: the probability that a value of x exceeds one of y, ties half."""
    x = np.asarray(x, dtype=np.float64).ravel()[:, None]
    y = np.asarray(y, dtype=np.float64).ravel()[None, :]
    return float((x > y).mean() + 0.5 * (x == y).mean())


def cliffs_delta(x: np.ndarray, y: np.ndarray) -> float:
    """Cliff's delta = P(x > y) - P(x < y) = 2 A12 - 1."""
    return 2.0 * a12(x, y) - 1.0


def a12_magnitude(a: float) -> str:
    """Vargha and Delaney's labels for |A12 - 0.5|: negligible, small, medium, large."""
    d = abs(a - 0.5)
    if d < 0.06:
        return "negligible"
    if d < 0.14:
        return "small"
    if d < 0.21:
        return "medium"
    return "large"


def holm(p: np.ndarray) -> np.ndarray:
    """Holm's step-down adjusted p-values (family-wise error), in the input order."""
    p = np.asarray(p, dtype=np.float64).ravel()
    m = p.shape[0]
    order = np.argsort(p, kind="stable")
    adjusted = np.minimum(1.0, np.maximum.accumulate(p[order] * (m - np.arange(m))))
    out = np.empty(m)
    out[order] = adjusted
    return out


@dataclass(frozen=True)
class Summary:
    """Median, quartiles, mean, standard deviation, min, max over the finite values; n counts
    all values, n_finite those that enter the figures."""

    median: float
    q1: float
    q3: float
    mean: float
    std: float
    min: float
    max: float
    n: int
    n_finite: int

    @classmethod
    def of(cls, values: np.ndarray) -> Summary:
        v = np.asarray(values, dtype=np.float64).ravel()
        f = v[np.isfinite(v)]
        if f.shape[0] == 0:
            return cls(*([math.nan] * 7), v.shape[0], 0)
        q1, med, q3 = np.quantile(f, [0.25, 0.5, 0.75])
        std = float(f.std(ddof=1)) if f.shape[0] > 1 else 0.0
        return cls(
            float(med),
            float(q1),
            float(q3),
            float(f.mean()),
            std,
            float(f.min()),
            float(f.max()),
            v.shape[0],
            f.shape[0],
        )
