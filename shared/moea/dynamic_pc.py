"""DSNSGA-III's dynamic crossover probabilities (paper eqs. 11-14, docs/scenario.md)."""

from __future__ import annotations

import numpy as np

RULES = ("formula", "prose")
#: What formula (10) averages: each objective normalised by the population's own ideal and
#: nadir (the paper's "fitness value after normalization", default), or the reported values.
PC_MEANS = ("normalised", "raw")


def normalised_means(F: np.ndarray) -> np.ndarray:
    """Mean of each (minimised) objective after normalising the population by its own ideal
    and nadir, (f - min) / (max - min); an objective with a flat range gives 0."""
    F = np.asarray(F, dtype=float)
    if F.shape[0] == 0:
        return np.zeros(F.shape[1])
    lo, hi = F.min(axis=0), F.max(axis=0)
    span = hi - lo
    flat = span <= 0.0
    mean = (F.mean(axis=0) - lo) / np.where(flat, 1.0, span)
    return np.where(flat, 0.0, np.clip(mean, 0.0, 1.0))


def mean_ratios(means: np.ndarray, prev_means: np.ndarray) -> np.ndarray:
    """r_k = mean_k(s) / mean_k(s-1), and 1 where the previous mean is 0."""
    means = np.asarray(means, dtype=float)
    prev = np.asarray(prev_means, dtype=float)
    safe = np.where(prev == 0.0, 1.0, prev)
    return np.where(prev == 0.0, 1.0, means / safe)


def dynamic_pc(
    r_a: float,
    r_b: float,
    *,
    base: float = 0.8,
    bounds: tuple[float, float] = (0.1, 1.0),
    rule: str = "formula",
) -> float:
    """One segment's crossover probability from the ratios of its two driving objectives.

    formula (default, eqs. 11-12): both ratios on the same side of 1 -> base x max(r_a, r_b),
    clipped to bounds; otherwise base. prose: the branches the other way round.
    """
    same_side = (r_a >= 1.0 and r_b >= 1.0) or (r_a <= 1.0 and r_b <= 1.0)
    if rule == "formula":
        scaled = same_side
    elif rule == "prose":
        scaled = not same_side
    else:
        raise ValueError(f"pc rule must be one of {RULES}, got {rule!r}")
    if not scaled:
        return float(base)
    return float(np.clip(base * max(r_a, r_b), bounds[0], bounds[1]))


def segment_probabilities(
    means: np.ndarray | None,
    prev_means: np.ndarray | None,
    pc_objectives: tuple[tuple[int, int], tuple[int, int]],
    *,
    base: float = 0.8,
    bounds: tuple[float, float] = (0.1, 1.0),
    rule: str = "formula",
) -> tuple[float, float]:
    """(pc1, pc2) for the threat and non-threat segments; base for both at generation 0.

    ``means`` are formula (10)'s population means (``normalised_means`` or the reported
    values, as ``pc_means`` chooses), ``prev_means`` the previous generation's.
    """
    if means is None or prev_means is None:
        return float(base), float(base)
    r = mean_ratios(means, prev_means)
    (t1, t2), (n1, n2) = pc_objectives
    pc1 = dynamic_pc(r[t1], r[t2], base=base, bounds=bounds, rule=rule)
    pc2 = dynamic_pc(r[n1], r[n2], base=base, bounds=bounds, rule=rule)
    return pc1, pc2
