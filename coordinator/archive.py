"""The coordinator's merged archive: the first constrained front of everything the islands sent.

Bounded by a capacity and never keeping history: each :meth:`Archive.add` merges the incoming
population with the current members, drops repeated decision vectors, keeps the first
constrained front and, above capacity, truncates it by NSGA-III reference-point niching with a
fresh normalisation and an rng seeded by the archive version, so the archive is a
deterministic function of the sequence of inputs (a restarted coordinator replaying the log
rebuilds the same archive).
"""

from __future__ import annotations

import numpy as np

from archipel.shared.moea.indicators import normalised_hypervolume
from archipel.shared.moea.population import Population
from archipel.shared.moea.ranking import constrained_nondominated
from archipel.shared.moea.refpoints import RefDirs, as_ref_dirs
from archipel.shared.moea.survival import nsga3_survival

__all__ = ["Archive", "dominated_or_equal"]

_BLOCK = 1024  # rows of ``front`` compared at once by dominated_or_equal (bounds memory)


def _readonly(a: np.ndarray) -> np.ndarray:
    a.flags.writeable = False
    return a


class Archive:
    """The merged, bounded, non-dominated archive of a run.

    Members are the first constrained front of the union of all inputs: the non-dominated
    feasible solutions once any feasible solution has been added, until then the solutions
    of minimum CV (under constrained domination infeasible solutions compare by CV alone,
    so these are the infeasible "non-dominated" ones, kept to show progress towards
    feasibility). No repeated X, at most ``capacity`` members. ``version`` counts changes;
    ``sources`` records which island sent each member.
    """

    def __init__(
        self, capacity: int, ref_dirs: RefDirs | np.ndarray, n_var: int, n_obj: int, n_con: int
    ) -> None:
        if int(capacity) < 1:
            raise ValueError(f"archive capacity must be >= 1, got {capacity}")
        self.capacity = int(capacity)
        self.ref_dirs = as_ref_dirs(ref_dirs)
        if self.ref_dirs.n_obj != n_obj:
            raise ValueError(
                f"reference directions have {self.ref_dirs.n_obj} objectives, expected {n_obj}"
            )
        self.n_var, self.n_obj, self.n_con = int(n_var), int(n_obj), int(n_con)
        self.version = 0
        self._pop = Population.empty(self.n_var, self.n_obj, self.n_con)
        self._sources = np.zeros(0, dtype=np.str_)

    def __len__(self) -> int:
        return len(self._pop)

    @property
    def population(self) -> Population:
        """The current members (read-only arrays), in merge order."""
        return self._pop

    @property
    def sources(self) -> np.ndarray:
        """The source island id of each member ("" when it was added without one)."""
        return self._sources

    @property
    def contributors(self) -> dict[str, int]:
        """Number of current members per source island (members without a source left out)."""
        ids, counts = np.unique(self._sources, return_counts=True)
        return {str(i): int(c) for i, c in zip(ids, counts, strict=True) if i != ""}

    def _check(self, pop: Population) -> Population:
        """``pop`` as float64 arrays of the archive's shapes, rows with non-finite values or a
        NaN/negative CV dropped (the codec rejects those; this keeps moocore safe)."""
        X, F, V, CV = (np.asarray(a, dtype=np.float64) for a in (pop.X, pop.F, pop.V, pop.CV))
        r = X.shape[0] if X.ndim else 0
        want = ((r, self.n_var), (r, self.n_obj), (r, self.n_con), (r,))
        if (X.shape, F.shape, V.shape, CV.shape) != want:
            raise ValueError(
                f"population shapes X{X.shape} F{F.shape} V{V.shape} CV{CV.shape} do not "
                f"match the archive's (n_var={self.n_var}, n_obj={self.n_obj}, "
                f"n_con={self.n_con})"
            )
        ok = (
            np.isfinite(X).all(axis=1)
            & np.isfinite(F).all(axis=1)
            & np.isfinite(V).all(axis=1)
            & np.isfinite(CV)
            & (CV >= 0.0)
        )
        return Population(X, F, V, CV) if ok.all() else Population(X[ok], F[ok], V[ok], CV[ok])

    def add(self, pop: Population, source: str = "") -> bool:
        """Merge ``pop`` (sent by island ``source``); True if the member set changed.

        Union with the members (members first, so a repeated X keeps its first source), drop
        repeated X, keep the first constrained front, then truncate to ``capacity`` with
        NSGA-III niching on the front's objectives (fresh normalisation, rng seeded by the
        version). The version increments on every change.
        """
        new = self._check(pop)
        if len(new) == 0:
            return False
        n_old = len(self._pop)
        union = Population.concat(self._pop, new)
        sources = np.concatenate([self._sources, np.full(len(new), source, dtype=np.str_)])
        _, first = np.unique(union.X, axis=0, return_index=True)
        keep = np.sort(first)
        keep = keep[constrained_nondominated(union.F[keep], union.CV[keep])]
        if keep.shape[0] > self.capacity:
            # the front is mutually non-dominated (all feasible, or all of the same minimum CV),
            # so CV plays no part: niche on F alone, from a fresh normalisation
            picks, _ = nsga3_survival(
                union.F[keep],
                None,
                self.capacity,
                self.ref_dirs,
                None,
                np.random.default_rng(self.version),
            )
            keep = keep[np.sort(picks)]
        if keep.shape[0] == n_old and keep[-1] == n_old - 1:
            return False  # exactly the old members (indices 0..n_old-1, ascending)
        self._pop = Population(*(_readonly(a[keep]) for a in (union.X, union.F, union.V, union.CV)))
        self._sources = _readonly(sources[keep])
        self.version += 1
        return True

    def hv(self, ideal: np.ndarray, reference: np.ndarray) -> float:
        """Normalised hypervolume (in [0, 1]) of the feasible members in the box
        [ideal, reference]; 0.0 when no member is feasible."""
        F = self._pop.F[self._pop.feasible]
        if F.shape[0] == 0:
            return 0.0
        return normalised_hypervolume(F, ideal, reference)


def dominated_or_equal(front: Population, by: Population) -> bool:
    """True if every member of ``front`` is weakly constrained-dominated by a member of ``by``.

    b weakly dominates a when: both feasible and F_b <= F_a in every objective; or b feasible
    and a infeasible; or both infeasible and CV_b <= CV_a. An empty ``front`` gives True.

    For the archive: with no truncation (the number of distinct first-front solutions never
    exceeds the capacity, e.g. capacity >= the total number of solutions added) the archive
    weakly dominates every population added to it, because a member only leaves when a
    later member dominates it (and domination is transitive). Truncation can drop a member
    that nothing dominates, so above capacity this check need not hold.
    """
    Fa, Fb = np.asarray(front.F, dtype=float), np.asarray(by.F, dtype=float)
    CVa, CVb = np.asarray(front.CV, dtype=float), np.asarray(by.CV, dtype=float)
    if Fa.shape[0] == 0:
        return True
    if Fb.shape[0] == 0:
        return False
    feas_a, feas_b = CVa <= 0.0, CVb <= 0.0
    for lo in range(0, Fa.shape[0], _BLOCK):  # blocks of rows bound the (a, b, M) temporary
        sl = slice(lo, lo + _BLOCK)
        weakly_better = (Fb[None, :, :] <= Fa[sl, None, :]).all(axis=2)
        both_feasible = feas_a[sl, None] & feas_b[None, :]
        both_infeasible = ~feas_a[sl, None] & ~feas_b[None, :]
        dom = (
            (both_feasible & weakly_better)
            | (~feas_a[sl, None] & feas_b[None, :])
            | (both_infeasible & (CVb[None, :] <= CVa[sl, None]))
        )
        if not dom.any(axis=1).all():
            return False
    return True
