"""Non-dominated ranking with Deb's constrained domination, on top of moocore.

All objectives are minimised. A solution is feasible when its constraint violation is <= 0
(CV >= 0 by construction, so this is CV == 0; pymoo's ``FEAS`` is the same test). Constrained
domination (Deb 2000): feasible beats infeasible, two infeasible compare by CV, two feasible by
Pareto dominance. A NaN CV counts as infeasible and ranks after every finite CV.
"""

from __future__ import annotations

import moocore
import numpy as np

__all__ = ["constrained_nondominated", "constrained_ranks", "nondominated_mask", "pareto_ranks"]


def _as_f(F: np.ndarray) -> np.ndarray:
    """F as a C-contiguous float64 (N, M) array, the layout moocore wants."""
    F = np.ascontiguousarray(F, dtype=np.float64)
    if F.ndim != 2:
        raise ValueError(f"F must be a 2-D (N, M) array, got shape {F.shape}")
    return F


def _as_cv(CV: np.ndarray, n: int) -> np.ndarray:
    """CV as a float64 (N,) array; a trailing singleton column (pymoo style) is accepted."""
    CV = np.asarray(CV, dtype=np.float64)
    if CV.ndim == 2 and CV.shape[1] == 1:
        CV = CV[:, 0]
    if CV.shape != (n,):
        raise ValueError(f"CV must have shape ({n},), got {CV.shape}")
    return CV


def pareto_ranks(F: np.ndarray) -> np.ndarray:
    """0-based Pareto ranks (moocore.pareto_rank); duplicates share a rank; N=0 gives ()."""
    F = _as_f(F)
    if F.shape[0] == 0:
        return np.zeros(0, dtype=np.intp)
    return np.asarray(moocore.pareto_rank(F), dtype=np.intp)


def nondominated_mask(F: np.ndarray, keep_weakly: bool = True) -> np.ndarray:
    """Boolean mask of the non-dominated rows of F (moocore.is_nondominated).

    With ``keep_weakly=True`` (default) every copy of a duplicated non-dominated point is kept,
    so the mask equals ``pareto_ranks(F) == 0``; with False only the first copy is kept.
    """
    F = _as_f(F)
    if F.shape[0] == 0:
        return np.zeros(0, dtype=bool)
    return np.asarray(moocore.is_nondominated(F, keep_weakly=keep_weakly), dtype=bool)


def constrained_ranks(F: np.ndarray, CV: np.ndarray) -> np.ndarray:
    """0-based fronts under Deb's constrained domination, as an int array (N,).

    Feasible solutions get their Pareto ranks 0..R-1; infeasible ones come after, ranked
    R, R+1, ... by CV ascending with equal CV sharing a rank (dense ranking: under constrained
    domination two infeasible solutions with the same CV do not dominate each other).
    """
    F = _as_f(F)
    n = F.shape[0]
    CV = _as_cv(CV, n)
    ranks = np.empty(n, dtype=np.intp)
    feasible = CV <= 0.0
    n_feas_ranks = 0
    if feasible.any():
        r = pareto_ranks(F[feasible])
        ranks[feasible] = r
        n_feas_ranks = int(r.max()) + 1
    infeasible = ~feasible
    if infeasible.any():
        _, dense = np.unique(CV[infeasible], return_inverse=True)
        ranks[infeasible] = dense.reshape(-1) + n_feas_ranks
    return ranks


def constrained_nondominated(F: np.ndarray, CV: np.ndarray) -> np.ndarray:
    """Mask of the first constrained front (``constrained_ranks(F, CV) == 0``), computed directly.

    If any solution is feasible: its non-dominated feasible solutions (duplicates kept);
    otherwise the solutions with the smallest CV.
    """
    F = _as_f(F)
    n = F.shape[0]
    CV = _as_cv(CV, n)
    mask = np.zeros(n, dtype=bool)
    if n == 0:
        return mask
    feasible = CV <= 0.0
    if feasible.any():
        mask[feasible] = nondominated_mask(F[feasible], keep_weakly=True)
    elif np.isnan(CV).all():
        mask[:] = True
    else:
        mask = np.nanmin(CV) == CV
    return mask
