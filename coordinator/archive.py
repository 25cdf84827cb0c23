"""The coordinator's merged archive: the first constrained front of everything the islands sent.

Bounded by a capacity and never keeping history: each :meth:`Archive.add` merges the incoming
population with the current members, drops repeated decision vectors, keeps the first
constrained front and, above capacity, truncates it by NSGA-III reference-point niching with a
fresh normalisation and an rng seeded by the archive version, so the archive is a
deterministic function of the sequence of inputs (a restarted coordinator replaying the log
rebuilds the same archive).

Objective values from the bus are never believed. Given the run's problem, the archive
re-evaluates every incoming row that would become a member (and only those: rows that are
dominated, repeated or truncated away cost nothing), refuses the rows whose claimed values
the evaluation does not confirm (:mod:`archipel.shared.moea.recheck`) and, if it refused
any, merges again without them.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence

import numpy as np

from archipel.shared.moea.indicators import normalised_hypervolume
from archipel.shared.moea.population import Population
from archipel.shared.moea.ranking import constrained_nondominated
from archipel.shared.moea.recheck import counts, recheck, screen
from archipel.shared.moea.refpoints import RefDirs, as_ref_dirs
from archipel.shared.moea.survival import nsga3_survival
from archipel.shared.problems.base import Problem

__all__ = ["Archive", "dominated_or_equal"]

_BLOCK = 1024  # rows of ``front`` compared at once by dominated_or_equal (bounds memory)

# one merge step's outcome: members, their sources, the version, and the incoming rows kept
_Step = tuple[Population, np.ndarray, int, np.ndarray]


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
    ``sources`` records which island sent each member. With a ``problem``, incoming rows
    are checked against it before they become members (see the module docstring);
    ``refused`` counts the rows refused, by source and reason, ``rechecked`` the rows
    re-evaluated.
    """

    def __init__(
        self,
        capacity: int,
        ref_dirs: RefDirs | np.ndarray,
        n_var: int,
        n_obj: int,
        n_con: int,
        problem: Problem | None = None,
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
        self.problem = problem
        bounds = (-np.inf, np.inf) if problem is None else (problem.xl, problem.xu)
        self._xl, self._xu = (np.broadcast_to(np.asarray(b, float), (self.n_var,)) for b in bounds)
        self.version = 0
        self._pop = Population.empty(self.n_var, self.n_obj, self.n_con)
        self._sources = np.zeros(0, dtype=np.str_)
        self.refused: dict[str, Counter[str]] = {}
        self.last_refused: dict[str, dict[str, int]] = {}  # by the latest add
        self.rechecked = 0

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
        """``pop`` as float64 arrays of the archive's shapes (ValueError otherwise)."""
        X, F, V, CV = (np.asarray(a, dtype=np.float64) for a in (pop.X, pop.F, pop.V, pop.CV))
        r = X.shape[0] if X.ndim else 0
        want = ((r, self.n_var), (r, self.n_obj), (r, self.n_con), (r,))
        if (X.shape, F.shape, V.shape, CV.shape) != want:
            raise ValueError(
                f"population shapes X{X.shape} F{F.shape} V{V.shape} CV{CV.shape} do not "
                f"match the archive's (n_var={self.n_var}, n_obj={self.n_obj}, "
                f"n_con={self.n_con})"
            )
        return Population(X, F, V, CV)

    def _refuse(self, source: str, refused: dict[str, int]) -> None:
        for reason, n in refused.items():
            if n:
                self.refused.setdefault(source, Counter())[reason] += n
                last = self.last_refused.setdefault(source, {})
                last[reason] = last.get(reason, 0) + n

    def _screened(self, pop: Population, source: str) -> Population:
        """``pop`` checked and without the rows the cheap checks refuse (non-finite values,
        a negative CV, X out of bounds), which are counted."""
        pop = self._check(pop)
        reason = screen(pop, self._xl, self._xu)
        if not reason.any():
            return pop
        self._refuse(source, counts(reason))
        return pop.take(np.flatnonzero(reason == 0))

    def _merge(
        self, members: Population, sources: np.ndarray, version: int, new: Population, source: str
    ) -> _Step | None:
        """One merge of ``new`` into ``members``; None if the member set stays the same.

        Union with the members (members first, so a repeated X keeps its first source), drop
        repeated X, keep the first constrained front, then truncate to ``capacity`` with
        NSGA-III niching on the front's objectives (fresh normalisation, rng seeded by the
        version)."""
        n_old = len(members)
        union = Population.concat(members, new)
        every = np.concatenate([sources, np.full(len(new), source, dtype=np.str_)])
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
                np.random.default_rng(version),
            )
            keep = keep[np.sort(picks)]
        if keep.shape[0] == n_old and (n_old == 0 or keep[-1] == n_old - 1):
            return None  # exactly the old members (indices 0..n_old-1, ascending)
        kept = Population(*(a[keep] for a in (union.X, union.F, union.V, union.CV)))
        return kept, every[keep], version + 1, keep[keep >= n_old] - n_old

    def add(self, pop: Population, source: str = "") -> bool:
        """Merge ``pop`` (sent by island ``source``); True if the member set changed."""
        return self.add_many([(pop, source)])

    def add_many(self, items: Sequence[tuple[Population, str]]) -> bool:
        """Merge the populations one after the other, each with its source island; True if
        the member set changed. The version increments on every change.

        With a problem, the incoming rows that became members at any of the merges are
        re-evaluated together, in one call; if any is refused, the merges are done again
        from the start without the refused rows, until every row that becomes a member has
        been checked (each row is evaluated at most once)."""
        self.last_refused = {}
        batches = [(self._screened(pop, source), source) for pop, source in items]
        checked = [np.zeros(len(p), dtype=bool) for p, _ in batches]
        while True:
            members, sources, version = self._pop, self._sources, self.version
            entered: list[np.ndarray] = []
            for new, source in batches:
                step = self._merge(members, sources, version, new, source) if len(new) else None
                if step is None:
                    entered.append(np.zeros(0, dtype=np.intp))
                    continue
                members, sources, version, rows = step
                entered.append(rows)
            if self.problem is None or not self._verify(batches, checked, entered):
                break
        if version == self.version:
            return False
        self._pop = Population(
            *(_readonly(a) for a in (members.X, members.F, members.V, members.CV))
        )
        self._sources = _readonly(sources)
        self.version = version
        return True

    def _verify(
        self,
        batches: list[tuple[Population, str]],
        checked: list[np.ndarray],
        entered: list[np.ndarray],
    ) -> bool:
        """Re-evaluate the rows that entered and were not checked yet; refused rows leave
        their batch (in place). True if any was refused: the merges must be done again."""
        todo = [rows[~checked[i][rows]] for i, rows in enumerate(entered)]
        if not any(t.shape[0] for t in todo):
            return False
        assert self.problem is not None
        parts = [batches[i][0].take(t) for i, t in enumerate(todo)]
        reason = recheck(self.problem, Population.concat(*parts)).reason
        self.rechecked += reason.shape[0]
        again, at = False, 0
        for i, t in enumerate(todo):
            mine, at = reason[at : at + t.shape[0]], at + t.shape[0]
            checked[i][t] = True
            if not mine.any():
                continue
            again = True
            new, source = batches[i]
            self._refuse(source, counts(mine))
            keep = np.ones(len(new), dtype=bool)
            keep[t[mine != 0]] = False
            batches[i] = (new.take(np.flatnonzero(keep)), source)
            checked[i] = checked[i][keep]
        return again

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
