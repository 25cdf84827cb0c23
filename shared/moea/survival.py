"""NSGA-III environmental selection, as pymoo 0.6.2 does it, on arrays and vectorised.

The reference is ``pymoo/algorithms/moo/nsga3.py`` (``ReferenceDirectionSurvival``,
``HyperplaneNormalization``, ``get_extreme_points_c``, ``get_nadir_point``, ``niching``) wrapped
in ``pymoo/core/survival.py`` with ``filter_infeasible=True``: NSGA-III runs on the feasible
solutions only and the remaining slots go to infeasible ones by CV ascending. Every step is
reproduced exactly except the random draws of the niching, which are batched (same
distribution, different random stream; see :func:`niching`).

The pieces are public so that other algorithms (RVEA, GrEA) and tests can reuse them.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import moocore
import numpy as np

from .refpoints import RefDirs, as_ref_dirs

__all__ = [
    "Normalisation",
    "associate",
    "extreme_points",
    "nadir_point",
    "niching",
    "normalise",
    "nsga3_survival",
    "update_ideal_worst",
    "update_normalisation",
]

_EXTREME_ZERO = 1e-3  # T < 1e-3 counts as 0 in the ASF (absolute, as in pymoo)
_ASF_WEIGHT = 1e6  # off-axis weight of the ASF (pymoo multiplies by 1e6)
_MIN_INTERCEPT = 1e-6  # intercepts <= this reject the hyperplane
_MIN_RANGE = 1e-6  # nadir_j - ideal_j <= this falls back to the worst of the pool
_ZERO_DENOM = 1e-12  # replaces a zero normalisation denominator


@dataclass(frozen=True, eq=False)
class Normalisation:
    """NSGA-III normalisation memory kept across generations (pymoo's HyperplaneNormalization).

    ``ideal`` and ``worst`` are cumulative min/max over every feasible pool seen, ``extremes``
    the (M, M) extreme points (row j for axis j), None before the first update. ``nadir`` is
    the nadir of the last update: derived, never read by the next update, kept for diagnostics
    and reuse. Updates return a new object; the arrays are never modified in place.
    """

    ideal: np.ndarray
    worst: np.ndarray
    extremes: np.ndarray | None = None
    nadir: np.ndarray | None = None

    @classmethod
    def initial(cls, n_obj: int) -> Normalisation:
        """The starting memory: ideal = +inf, worst = -inf, no extremes."""
        return cls(np.full(n_obj, np.inf), np.full(n_obj, -np.inf), None, None)


def update_ideal_worst(
    F: np.ndarray, ideal: np.ndarray, worst: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Cumulative ideal (min) and worst (max) point after seeing the rows of F."""
    Ft = np.ascontiguousarray(F.T)  # row reductions are ~4x faster than axis-0 ones on (N, 4)
    return np.minimum(ideal, Ft.min(axis=1)), np.maximum(worst, Ft.max(axis=1))


@lru_cache(maxsize=16)
def _ones(n_obj: int) -> np.ndarray:
    """A read-only vector of ones (the right-hand side of the hyperplane system)."""
    b = np.ones(n_obj)
    b.flags.writeable = False
    return b


@lru_cache(maxsize=16)
def _asf_weights(n_obj: int) -> np.ndarray:
    """(M, M, 1) ASF weights w[j, i]: 1 on axis j, 1e6 elsewhere (broadcast over candidates)."""
    W = np.full((n_obj, n_obj), _ASF_WEIGHT)
    np.fill_diagonal(W, 1.0)
    W.flags.writeable = False
    return W[:, :, None]


def extreme_points(
    F_front: np.ndarray, ideal: np.ndarray, extremes: np.ndarray | None = None
) -> np.ndarray:
    """Extreme point per axis (pymoo ``get_extreme_points_c``), an (M, M) array.

    Candidates are the previous extremes then the first front; T = C - ideal with entries
    below 1e-3 set to 0; axis j takes the candidate minimising max_i T_i * w_ij (w_jj = 1,
    else 1e6), the first one on ties (so a previous extreme wins a tie). Same products and
    maxima as pymoo, laid out (axis, objective, candidate) so each max is one elementwise call.
    """
    C = F_front if extremes is None else np.concatenate((extremes, F_front))
    T = np.ascontiguousarray((C - ideal).T)
    T[T < _EXTREME_ZERO] = 0.0
    Y = T[None, :, :] * _asf_weights(T.shape[0])  # Y[j, i, c] = T[c, i] * w[j, i]
    if T.shape[0] == 1:
        return C[Y[:, 0, :].argmin(axis=1)]
    asf = np.maximum(Y[:, 0, :], Y[:, 1, :])
    for i in range(2, T.shape[0]):  # loop over objectives, not individuals
        np.maximum(asf, Y[:, i, :], out=asf)
    return C[asf.argmin(axis=1)]


def nadir_point(
    extremes: np.ndarray,
    ideal: np.ndarray,
    worst: np.ndarray,
    worst_of_front: np.ndarray,
    worst_of_population: np.ndarray,
) -> np.ndarray:
    """Nadir from the hyperplane through the extremes, with pymoo's fallbacks (``get_nadir_point``).

    Solve (E - ideal) x = 1, intercepts a = 1/x, nadir = min(ideal + a, worst). If the solve
    raises LinAlgError, the solution is not allclose (rtol 1e-5, atol 1e-8), or any a <= 1e-6,
    the nadir is ``worst_of_front`` instead. Finally every axis with nadir - ideal <= 1e-6 takes
    ``worst_of_population``. Returns a new array.
    """
    A = extremes - ideal
    nadir = None
    try:
        plane = np.linalg.solve(A, _ones(A.shape[1]))
    except np.linalg.LinAlgError:
        pass
    else:
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            intercepts = 1.0 / plane
        # np.allclose(A @ plane, 1): max |residual| <= atol + rtol (NaN fails the test); a NaN
        # intercept needs a NaN plane, which fails it too, so min() > 1e-6 is pymoo's any(<=)
        if np.abs(A @ plane - 1.0).max() <= 1e-8 + 1e-5 and intercepts.min() > _MIN_INTERCEPT:
            nadir = np.minimum(ideal + intercepts, worst)
    if nadir is None:
        nadir = np.array(worst_of_front, dtype=float)
    small = nadir - ideal <= _MIN_RANGE
    if small.any():
        nadir[small] = worst_of_population[small]
    return nadir


def update_normalisation(F: np.ndarray, front1: np.ndarray, memory: Normalisation) -> Normalisation:
    """One HyperplaneNormalization.update: ideal/worst over F, extremes and nadir from ``front1``.

    ``F`` is the (feasible) pool, ``front1`` an index or mask of its first non-dominated front.
    """
    Ft = np.ascontiguousarray(F.T)
    worst_of_population = Ft.max(axis=1)
    ideal = np.minimum(memory.ideal, Ft.min(axis=1))
    worst = np.maximum(memory.worst, worst_of_population)
    F1 = F[front1]
    extremes = extreme_points(F1, ideal, memory.extremes)
    worst_of_front = np.ascontiguousarray(F1.T).max(axis=1)
    nadir = nadir_point(extremes, ideal, worst, worst_of_front, worst_of_population)
    return Normalisation(ideal, worst, extremes, nadir)


def normalise(F: np.ndarray, ideal: np.ndarray, nadir: np.ndarray) -> np.ndarray:
    """(F - ideal) / (nadir - ideal), a zero denominator replaced by 1e-12 (as pymoo)."""
    denom = nadir - ideal
    if not denom.all():
        denom[denom == 0] = _ZERO_DENOM
    return (F - ideal) / denom


def associate(Fn: np.ndarray, ref_dirs: RefDirs | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Nearest reference line by perpendicular distance: (niche index (n,), distance (n,)).

    d(s, z)^2 = |fn|^2 - (fn . zhat)^2, so the nearest line maximises |fn . zhat|: one matmul
    and an argmax (first index on ties, like pymoo's argmin). The distance to the chosen line
    is then computed directly, |fn - (fn . zhat) zhat|, which avoids the cancellation of the
    squared form for points close to their line.
    """
    unit = as_ref_dirs(ref_dirs).unit
    P = Fn @ unit.T
    # after normalisation by the ideal Fn >= 0, so P >= 0 and max |P| is max P
    niche = (np.abs(P) if Fn.size and Fn.min() < 0.0 else P).argmax(axis=1)
    proj = P[np.arange(P.shape[0]), niche]
    diff = Fn - proj[:, None] * unit[niche]
    dist = np.sqrt(np.vecdot(diff, diff))
    return niche, dist


def niching(
    n_select: int,
    niche_count: np.ndarray,
    niche: np.ndarray,
    dist: np.ndarray,
    rng: np.random.Generator,
) -> np.ndarray:
    """Pick ``n_select`` distinct last-front members by niche count (pymoo ``niching``), batched.

    pymoo repeats rounds: every niche that still has members and has the minimum count (a
    random subset of them if they outnumber the free slots) takes one member, the closest
    one if its count is 0, a random one otherwise, and its count grows by one. Equivalently,
    give each member a *level*: its niche's count plus its position in the niche's queue
    (the closest member first when the count is 0, random among equal distances; the rest in
    random order); pymoo takes members level by level, a uniformly random subset of the last
    level. This computes the levels with one sort and one partition and no Python loop: the
    selection has pymoo's distribution (three independent uniform draws per member: queue
    order, tie-break of the closest, order within a level) but consumes ``rng`` differently.
    Returns indices into ``niche``/``dist``, sorted ascending.
    """
    n = niche.shape[0]
    if n_select >= n:
        return np.arange(n)
    if n_select <= 0:
        return np.zeros(0, dtype=np.intp)
    n_niches = niche_count.shape[0]
    u = rng.random((3, n))  # queue order, tie-break of the closest, order within a level
    count = niche_count[niche]
    queue = u[0] + 1.0  # in [1, 2]: random order within a niche
    zero = count == 0
    if zero.any():
        # closest member of each count-0 niche, uniformly random among equal distances:
        # complex numbers compare lexicographically, so min(dist + i u) is (min dist, min u)
        key = dist + 1j * u[1]
        best = np.full(n_niches, np.inf, dtype=complex)
        np.minimum.at(best, niche, key)
        queue[zero & (key == best[niche])] = 0.0  # goes first in its niche
    # sort by (niche, queue) as one exact float key, niches 4 apart; the position in the
    # niche's queue is the distance to the first entry of the same niche
    queue += 4.0 * niche
    order = queue.argsort()
    sorted_niche = niche[order]
    position = np.arange(n) - sorted_niche.searchsorted(sorted_niche)
    # level by level (in sorted order): u[2] in [0, 1) orders members within a level, and
    # 2 * level + u[2] keeps levels strictly apart after rounding
    key2 = u[2] + 2.0 * (count[order] + position)
    chosen = order[key2.argpartition(n_select - 1)[:n_select]]
    chosen.sort()
    return chosen


def nsga3_survival(
    F: np.ndarray,
    CV: np.ndarray | None,
    n_survive: int,
    ref_dirs: RefDirs | np.ndarray,
    memory: Normalisation | None,
    rng: np.random.Generator,
) -> tuple[np.ndarray, Normalisation]:
    """NSGA-III environmental selection with feasible-first constraint handling.

    F (N, M) minimised objectives, CV (N,) violations (None or <= 0 means feasible).
    ``ref_dirs`` is an (H, M) array or, to skip renormalising it every call, a
    :class:`RefDirs`. ``memory`` is the previous :class:`Normalisation` (None = initial).

    On the feasible solutions: non-dominated sort until >= n ranked, update the memory,
    normalise, associate, keep all fronts before the last and niche the last. Then fill the
    remaining slots with infeasible solutions by CV ascending, ties by pool index (stable
    sort; pymoo's quicksort leaves tie order unspecified). The memory only sees feasible
    solutions and is returned unchanged when there are none.

    Returns (indices, memory): min(n_survive, N) distinct pool indices, feasible survivors
    first in ascending index order, then the infeasible ones by CV; and the new memory.
    """
    F = np.asarray(F, dtype=np.float64)
    n_pool, n_obj = F.shape
    if memory is None:
        memory = Normalisation.initial(n_obj)
    n_survive = max(0, min(int(n_survive), n_pool))

    if CV is None:
        feasible_idx = None
        Ff = F
    else:
        CV = np.asarray(CV, dtype=np.float64).reshape(n_pool)
        is_feasible = CV <= 0.0
        feasible_idx = None if is_feasible.all() else is_feasible.nonzero()[0]
        Ff = F if feasible_idx is None else F[feasible_idx]
    n_feas = Ff.shape[0]
    n_keep = min(n_feas, n_survive)

    selected = np.zeros(0, dtype=np.intp)
    if n_feas > 0:
        Ff = np.ascontiguousarray(Ff)
        ranks = moocore.pareto_rank(Ff)
        cum = np.bincount(ranks).cumsum()
        last = int(cum.searchsorted(n_keep))  # first front reaching n_keep ranked
        memory = update_normalisation(Ff, ranks == 0, memory)
        in_S = ranks <= last
        if cum[last] == n_keep:
            selected = in_S.nonzero()[0]
        else:
            S = in_S.nonzero()[0]
            Fn = normalise(Ff[S], memory.ideal, memory.nadir)
            refs = as_ref_dirs(ref_dirs)
            niche, dist = associate(Fn, refs)
            in_last = ranks[S] == last
            if last == 0:
                niche_count = np.zeros(refs.n_points, dtype=np.int64)
            else:
                niche_count = np.bincount(niche[~in_last], minlength=refs.n_points)
            n_before = cum[last - 1] if last > 0 else 0
            last_members = S[in_last]
            picks = niching(n_keep - n_before, niche_count, niche[in_last], dist[in_last], rng)
            keep = ranks < last
            keep[last_members[picks]] = True
            selected = keep.nonzero()[0]
        if feasible_idx is not None:
            selected = feasible_idx[selected]

    n_fill = n_survive - selected.shape[0]
    if n_fill > 0:
        infeasible_idx = (~is_feasible).nonzero()[0]
        by_cv = np.argsort(CV[infeasible_idx], kind="stable")[:n_fill]
        selected = np.concatenate([selected, infeasible_idx[by_cv]])
    return selected, memory
