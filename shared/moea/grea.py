"""GrEA (Yang, Li, Liu, Zheng 2013) on the generation loop of ``base``.

Reference: PlatEMO ``Algorithms/Multi-objective optimization/GrEA`` (``GrEA.m``,
``MatingSelection.m``, ``EnvironmentalSelection.m``); pymoo has no GrEA. With ``div``
divisions (``settings.grea_div``, 10 for four objectives) the grid of a set X is, per
objective k, lb = min - (max - min) / 2 / div, ub = max + (max - min) / 2 / div,
d = (ub - lb) / div, and G_k(x) = floor((F_k(x) - lb_k) / d_k) (0 where max = min). Then

- GR(x) = sum_k G_k(x), the grid ranking;
- GD(x, y) = sum_k |G_k(x) - G_k(y)|, the grid difference (GD(x, x) = inf);
- x grid-dominates y when G(x) <= G(y) everywhere and G(x) < G(y) somewhere;
- GCD(x) = sum over y with GD(x, y) < M of (M - GD(x, y)), the grid crowding distance;
- GCPD(x) = sqrt(sum_k ((F_k(x) - (lb_k + G_k(x) d_k)) / d_k)^2), the grid coordinate point
  distance (an objective with d_k = 0 contributes 0; PlatEMO's NaN makes its minimum fall
  to the first candidate instead).

One generation: mating (:func:`grea_mating`), then the base loop's variation, NSGA-III's
(SBX on every pair, eta_c, polynomial mutation at 1/n, eta_m; so the comparison with the
other algorithms is fair), then :func:`grea_survival` on R = P + Q + immigrants.

Constraint handling: Deb's constrained domination, as the rest of archipel (PlatEMO's GrEA
ignores constraints). Survival is feasible-first: GrEA's selection runs on the feasible
members of R, and slots it leaves go to the infeasible ones by CV ascending (ties by pool
index). In a mating tournament, if either candidate is infeasible and their CVs differ, the
smaller CV wins; otherwise GrEA's rules decide. The grid of the mating selection is that
of the feasible members of P (of all of P if none is feasible); every member is located in
it, so an infeasible outlier does not stretch it.

``State.memory`` is a :class:`Normalisation` for the island's emigrant choice: ``ideal`` and
``worst`` the cumulative min and max over the feasible pools, ``nadir`` the max over the
feasible survivors (None while there are none), ``extremes`` None. GrEA itself keeps no
memory between generations. ``ref_dirs`` are NSGA-III's (used only by migration and the
coordinator's archive).
"""

from __future__ import annotations

import numpy as np

from archipel.shared.moea.base import Algorithm, State
from archipel.shared.moea.population import Population
from archipel.shared.moea.ranking import pareto_ranks
from archipel.shared.moea.survival import Normalisation, update_ideal_worst
from archipel.shared.problems.base import Problem
from archipel.shared.scenario.model import AlgorithmSettings

__all__ = [
    "GrEA",
    "grea_mating",
    "grea_survival",
    "grid_crowding",
    "grid_difference",
    "grid_dominance",
    "grid_locations",
    "grid_point_distance",
    "last_front_selection",
]


def _frame(F: np.ndarray, div: int) -> tuple[np.ndarray, np.ndarray]:
    """(lb, d) of the grid of the rows of F, in PlatEMO's operation order."""
    fmax = F.max(axis=0)
    fmin = F.min(axis=0)
    half = (fmax - fmin) / 2 / div
    lb = fmin - half
    ub = fmax + half
    return lb, (ub - lb) / div


def grid_locations(
    F: np.ndarray, div: int, frame: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Grid coordinates (n, M) float (integer-valued) of the rows of F, and the grid's lb, d.

    The grid is that of ``frame`` (rows of objective values; default F itself); an
    objective with zero range gets coordinate 0 (PlatEMO: NaN -> 0).
    """
    F = np.asarray(F, dtype=np.float64)
    lb, d = _frame(F if frame is None else np.asarray(frame, dtype=np.float64), div)
    with np.errstate(divide="ignore", invalid="ignore"):
        G = np.floor((F - lb) / d)
    G[~np.isfinite(G)] = 0.0
    return G, lb, d


def grid_point_distance(F: np.ndarray, G: np.ndarray, lb: np.ndarray, d: np.ndarray) -> np.ndarray:
    """GCPD of each row: distance to its cell's lower corner, in cell widths."""
    with np.errstate(divide="ignore", invalid="ignore"):
        R = (F - (lb + G * d)) / d
    R[~np.isfinite(R)] = 0.0
    return np.sqrt(np.vecdot(R, R))


def _small_ints(G: np.ndarray) -> np.ndarray:
    """G as the narrowest integer type whose sums of |differences| cannot overflow (grid
    coordinates are small, and integer arithmetic on them is 4-6x faster), else float64."""
    n_obj = G.shape[1]
    top = float(np.abs(G).max()) if G.size else 0.0
    for dtype in (np.int16, np.int32):
        if 2.0 * top * n_obj < np.iinfo(dtype).max:
            return G.astype(dtype)
    return G


def _grid_difference_int(Gi: np.ndarray) -> np.ndarray:
    """GD in Gi's integer type, the diagonal 0 (callers mask it)."""
    n, n_obj = Gi.shape
    GD = np.zeros((n, n), dtype=Gi.dtype)
    for k in range(n_obj):
        col = Gi[:, k]
        GD += np.abs(col[:, None] - col[None, :])
    return GD


def grid_difference(G: np.ndarray) -> np.ndarray:
    """GD (n, n) float: sum_k |G_ik - G_jk|, inf on the diagonal (one objective at a time)."""
    GD = _grid_difference_int(_small_ints(G)).astype(np.float64)
    np.fill_diagonal(GD, np.inf)
    return GD


def grid_dominance(G: np.ndarray) -> np.ndarray:
    """(n, n) bool: [i, j] when row i grid-dominates row j."""
    Gi = _small_ints(G)
    n, n_obj = Gi.shape
    le = np.ones((n, n), dtype=bool)
    lt = np.zeros((n, n), dtype=bool)
    for k in range(n_obj):
        a, b = Gi[:, k, None], Gi[None, :, k]
        le &= a <= b
        lt |= a < b
    return le & lt


def grid_crowding(GD: np.ndarray, n_obj: int) -> np.ndarray:
    """GCD of each row over all others: sum of max(M - GD, 0)."""
    return np.maximum(n_obj - GD, 0.0).sum(axis=1)


def _pareto_sign(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """+1 where row A dominates row B (any(A < B) and not any(A > B)), -1 the reverse, else 0
    (PlatEMO's ``any(<) - any(>)``); works for objectives and grid coordinates alike."""
    return (A < B).any(axis=1).astype(np.int8) - (A > B).any(axis=1).astype(np.int8)


def grea_mating(
    F: np.ndarray,
    CV: np.ndarray | None,
    div: int,
    n_select: int,
    rng: np.random.Generator,
) -> np.ndarray:
    """Indices of ``n_select`` binary-tournament winners (PlatEMO ``MatingSelection``).

    Candidates p1, p2 are uniform with replacement: draws ``rng.integers(0, n, (2,
    n_select))`` (row 0 p1, row 1 p2). If either is infeasible and their CVs differ, the
    smaller CV wins. Otherwise p1 wins if it Pareto- or grid-dominates p2, p2 if the
    reverse, else the smaller GCD wins, p1 on a tie. Winners are in draw order (PlatEMO
    groups them by the rule that decided, which only reorders the mating pool).
    """
    F = np.asarray(F, dtype=np.float64)
    n, n_obj = F.shape
    if n_select <= 0:
        return np.zeros(0, dtype=np.intp)
    if n == 0:
        raise ValueError("cannot select from an empty population")
    p1, p2 = rng.integers(0, n, size=(2, n_select))
    if CV is None:
        CV = np.zeros(n)
    CV = np.asarray(CV, dtype=np.float64).reshape(n)
    feasible = CV <= 0.0
    frame = F[feasible] if feasible.any() and not feasible.all() else None
    G, _, _ = grid_locations(F, div, frame)
    gcd = grid_crowding(grid_difference(G), n_obj)
    dom = _pareto_sign(F[p1], F[p2])
    gdom = _pareto_sign(G[p1], G[p2])
    first = (dom == 1) | (gdom == 1)
    second = ~first & ((dom == -1) | (gdom == -1))
    pick2 = second | (~first & ~second & (gcd[p1] > gcd[p2]))
    c1, c2 = CV[p1], CV[p2]
    by_cv = ((c1 > 0.0) | (c2 > 0.0)) & (c1 != c2)
    pick2 = np.where(by_cv, c2 < c1, pick2)
    return np.where(pick2, p2, p1).astype(np.intp, copy=False)


def last_front_selection(F: np.ndarray, k: int, div: int) -> np.ndarray:
    """Indices (ascending) of the ``k`` rows of F (one front) GrEA keeps (PlatEMO
    ``LastSelection``).

    Grid, GR and GCPD of F; GCD starts at 0. Each pick takes, among the remaining rows, the
    least GR, then least GCD, then least GCPD (first row on further ties); then every GCD
    grows by max(M - GD(q, .), 0) and the remaining rows' GR is adjusted: +M+2 in q's cell
    (GD = 0), +M if q grid-dominates them, and for the others (not dominated by q, not in
    its cell) +PD, where PD(r) = max of M - GD(q, p) over the neighbours p of q
    (GD(q, p) < M, not dominated by q, not in its cell) with p = r or p grid-dominating r.
    That maximum is exactly what PlatEMO's propagation loop over p in index order computes
    (grid dominance is transitive), here one masked max over the neighbours.
    """
    F = np.asarray(F, dtype=np.float64)
    n, n_obj = F.shape
    if k >= n:
        return np.arange(n)
    if k <= 0:
        return np.zeros(0, dtype=np.intp)
    G, lb, d = grid_locations(F, div)  # coordinates 0..div-1: small integers
    GCPD = grid_point_distance(F, G, lb, d)
    Gi = _small_ints(G)
    GD = _grid_difference_int(Gi)  # integer, diagonal 0: masked below (PlatEMO: inf)
    GDOM = grid_dominance(Gi)
    off = ~np.eye(n, dtype=bool)
    # GR and GCD are integers: one exact float key GR * S + GCD orders rows as (GR, GCD) do,
    # with S above any GCD (each pick adds at most M to it); every value stays below 2^53
    S = float(n_obj * k + 1)
    if (n_obj * (div + 1) + k * (2 * n_obj + 2)) * S >= 2.0**53:  # pragma: no cover
        raise ValueError("last_front_selection: too many picks for an exact key")
    same = (GD == 0) & off
    others = ~(same | GDOM)  # rows of pick q that may take a PD
    # row q: the key increments that do not depend on what remains: GCD += max(M - GD, 0),
    # GR += M + 2 in q's cell, += M if q grid-dominates the row
    step = np.maximum(n_obj - GD, 0).astype(np.float64)
    np.fill_diagonal(step, 0.0)
    np.add(step, (n_obj + 2.0) * S, out=step, where=same)
    np.add(step, n_obj * S, out=step, where=GDOM)
    sources = others & off & (n_obj > GD)  # q's neighbours that hand out PD, if they remain
    self_or_dom = GDOM | ~off
    key = G.sum(axis=1) * S
    remain = np.ones(n, dtype=bool)
    inf = np.full(n, np.inf)
    eq = np.empty(n, dtype=bool)
    minimum, where = np.minimum.reduce, np.where
    for _ in range(k):
        # removed rows carry key = inf: never picked again, and increments leave them inf
        np.equal(key, minimum(key), out=eq)
        q = int(where(eq, GCPD, inf).argmin())
        remain[q] = False
        key[q] = np.inf
        key += step[q]
        near = (sources[q] & remain).nonzero()[0]
        if near.shape[0]:
            value = n_obj - GD[q, near]  # > 0
            PD = (value[:, None] * self_or_dom[near]).max(axis=0)
            PD *= others[q]
            key += PD * S
    return np.flatnonzero(~remain)


def grea_survival(F: np.ndarray, CV: np.ndarray | None, n_survive: int, div: int) -> np.ndarray:
    """GrEA's environmental selection with feasible-first constraint handling.

    On the feasible rows: non-dominated sort, whole fronts while they fit, then
    :func:`last_front_selection` on the front that does not. Remaining slots go to the
    infeasible rows by CV ascending, ties by index. Returns min(n_survive, n) distinct
    indices: the feasible survivors ascending, then the infeasible ones by CV. No
    randomness.
    """
    F = np.asarray(F, dtype=np.float64)
    n = F.shape[0]
    n_survive = max(0, min(int(n_survive), n))
    if CV is None:
        feasible = np.ones(n, dtype=bool)
    else:
        CV = np.asarray(CV, dtype=np.float64).reshape(n)
        feasible = CV <= 0.0
    fidx = np.flatnonzero(feasible)
    n_keep = min(fidx.shape[0], n_survive)
    selected = np.zeros(0, dtype=np.intp)
    if n_keep > 0:
        Ff = F[fidx]
        ranks = pareto_ranks(Ff)
        cum = np.bincount(ranks).cumsum()
        last = int(cum.searchsorted(n_keep))
        keep = ranks < last
        members = np.flatnonzero(ranks == last)
        n_before = int(cum[last - 1]) if last > 0 else 0
        picks = last_front_selection(Ff[members], n_keep - n_before, div)
        keep[members[picks]] = True
        selected = fidx[np.flatnonzero(keep)]
    n_fill = n_survive - selected.shape[0]
    if n_fill > 0:
        iidx = np.flatnonzero(~feasible)
        by_cv = np.argsort(CV[iidx], kind="stable")[:n_fill]
        selected = np.concatenate([selected, iidx[by_cv]])
    return selected


class GrEA(Algorithm):
    """Grid-based EA: grid tournament, grid environmental selection, N kept."""

    name = "grea"

    def __init__(
        self,
        problem: Problem,
        settings: AlgorithmSettings | None = None,
        population: int | None = None,
    ) -> None:
        super().__init__(problem, settings, population)
        self.div = int(self.settings.grea_div)

    def select_parents(self, state: State) -> np.ndarray:
        """(ceil(N / 2), 2) parent indices by grid tournament (:func:`grea_mating`)."""
        pop = state.pop
        n_pairs = (self.n + 1) // 2
        return grea_mating(pop.F, pop.CV, self.div, 2 * n_pairs, state.rng).reshape(n_pairs, 2)

    def survive(self, state: State, pool: Population) -> tuple[Population, Normalisation]:
        """GrEA's environmental selection of N members, then the emigrant-choice memory."""
        pop = pool.take(np.sort(grea_survival(pool.F, pool.CV, self.n, self.div)))
        return pop, self.update_memory(state.memory, pool, pop)

    @staticmethod
    def update_memory(memory: Normalisation, pool: Population, pop: Population) -> Normalisation:
        """Cumulative ideal/worst over feasible pools; nadir: max of the feasible survivors."""
        feasible = pool.CV <= 0.0
        if not feasible.any():
            return memory
        ideal, worst = update_ideal_worst(pool.F[feasible], memory.ideal, memory.worst)
        ok = pop.CV <= 0.0
        nadir = pop.F[ok].max(axis=0) if ok.any() else memory.nadir
        return Normalisation(ideal, worst, None, nadir)
