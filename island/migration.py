"""Migration policies, independent of the algorithm: who emigrates, and which immigrants enter.

Emigrants are diverse elites: members of the island's first constrained front, spread over the
reference directions the island already niches on. Batches are taken only from the island's
in-neighbours in the topology (:class:`NeighbourFilter`), and immigrants are re-evaluated by
the receiver (shapes, finiteness, bounds, then their claimed values against its own
evaluation) before they join the survival pool R = P + Q + immigrants, where the algorithm's
own environmental selection decides whether they stay.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from archipel.shared.moea.population import Population
from archipel.shared.moea.ranking import constrained_nondominated
from archipel.shared.moea.recheck import counts, recheck
from archipel.shared.moea.refpoints import RefDirs, as_ref_dirs
from archipel.shared.moea.survival import Normalisation, associate, normalise
from archipel.shared.problems.base import Problem

__all__ = [
    "MIGRATION_MODES",
    "NEIGHBOUR_GRACE_S",
    "TOPOLOGY_KINDS",
    "MigrationSettings",
    "NeighbourFilter",
    "immigrant_population",
    "select_emigrants",
]

# the same kinds as coordinator.topology.KINDS (island must not import coordinator)
TOPOLOGY_KINDS: tuple[str, ...] = ("ring", "full", "random", "none")
MIGRATION_MODES: tuple[str, ...] = ("async", "sync")
NEIGHBOUR_GRACE_S = 2.0  # the previous topology's in-neighbours, and early batches, for so long


def _is_int(v: object) -> bool:
    return isinstance(v, int | np.integer) and not isinstance(v, bool)


@dataclass
class MigrationSettings:
    """How often, how many and to whom an island sends migrants.

    ``interval``: generations between emigrations (>= 1); ``size``: individuals per batch
    (>= 0, 0 disables emigration); ``topology``: ring | full | random | none; ``k``:
    out-degree of the random topology (>= 1); ``mode``: async (use what has arrived) or
    sync (epoch barriers, reproducible from the seed alone).
    """

    interval: int = 10
    size: int = 5
    topology: str = "ring"
    k: int = 2
    mode: str = "async"

    def __post_init__(self) -> None:
        for name, low in (("interval", 1), ("size", 0), ("k", 1)):
            value = getattr(self, name)
            if not _is_int(value) or value < low:
                raise ValueError(f"migration.{name} must be an integer >= {low}, got {value!r}")
        if self.topology not in TOPOLOGY_KINDS:
            raise ValueError(
                f"migration.topology must be one of {', '.join(TOPOLOGY_KINDS)}, "
                f"got {self.topology!r}"
            )
        if self.mode not in MIGRATION_MODES:
            raise ValueError(
                f"migration.mode must be one of {', '.join(MIGRATION_MODES)}, got {self.mode!r}"
            )


def _frame(F: np.ndarray, memory: Normalisation) -> tuple[np.ndarray, np.ndarray]:
    """Ideal and nadir for normalising ``F``: the island's memory if it is complete and
    finite, else the min/max of ``F`` itself (e.g. before the first feasible solution)."""
    ideal, nadir = memory.ideal, memory.nadir
    if nadir is not None and np.isfinite(ideal).all() and np.isfinite(nadir).all():
        return np.array(ideal, dtype=float), np.array(nadir, dtype=float)
    return F.min(axis=0), F.max(axis=0)


def select_emigrants(
    pop: Population,
    n: int,
    ref_dirs: RefDirs | np.ndarray,
    memory: Normalisation,
    rng: np.random.Generator,
) -> np.ndarray:
    """Indices of up to ``n`` distinct, diverse members of the first constrained front.

    If the front has <= n members all of them go (ascending indices). Otherwise the front is
    normalised in the island's frame (:func:`_frame`), associated to the reference lines, and
    members are taken round-robin over niches: round r takes the r-th closest member of every
    niche that has more than r, niches in order of their front population (least crowded
    first, ties at random), so the first min(n, #niches) picks cover distinct niches. The
    result is in pick order (most isolated first).
    """
    n = max(0, int(n))
    front = constrained_nondominated(pop.F, pop.CV).nonzero()[0]
    if front.shape[0] <= n:
        return front
    if n == 0:
        return np.zeros(0, dtype=np.intp)
    refs = as_ref_dirs(ref_dirs)
    F = np.asarray(pop.F[front], dtype=float)
    ideal, nadir = _frame(F, memory)
    niche, dist = associate(normalise(F, ideal, nadir), refs)
    u = rng.random((2, front.shape[0] + refs.n_points))
    # niche order: least populated first, random among equal counts
    count = np.bincount(niche, minlength=refs.n_points)
    niche_rank = np.empty(refs.n_points, dtype=np.intp)
    niche_rank[np.lexsort((u[0, : refs.n_points], count))] = np.arange(refs.n_points)
    # position of each member in its niche's queue: closest first, random among equal distances
    by_niche = np.lexsort((u[1, : front.shape[0]], dist, niche))
    sorted_niche = niche[by_niche]
    position = np.empty(front.shape[0], dtype=np.intp)
    position[by_niche] = np.arange(front.shape[0]) - sorted_niche.searchsorted(sorted_niche)
    picks = np.lexsort((niche_rank[niche], position))[:n]
    return front[picks]


def immigrant_population(
    batches: Sequence[Population], problem: Problem
) -> tuple[Population, dict[str, int]]:
    """Accepted immigrant batches as one Population, and the rows refused, by reason.

    The codec has validated each message already; this is the last line of defence before
    the survival pool. A batch whose arrays do not have the shapes (r, n_var), (r, n_obj),
    (r, n_con), (r,) is refused whole (``shape``); the rows of the others are re-evaluated
    together, in one call (:func:`archipel.shared.moea.recheck.recheck`: ``non_finite``,
    ``out_of_bounds``, ``false_feasible``, ``mismatch``). Accepted rows keep their batch
    order and their values (confirmed to a tight tolerance).
    """
    n_var, n_obj, n_con = problem.n_var, problem.n_obj, len(problem.constraint_names)
    parts: list[Population] = []
    refused: Counter[str] = Counter()
    for b in batches:  # per batch, not per individual
        X, F, V, CV = (np.asarray(a) for a in (b.X, b.F, b.V, b.CV))
        r = X.shape[0] if X.ndim >= 1 else 0
        if (
            X.shape != (r, n_var)
            or F.shape != (r, n_obj)
            or V.shape != (r, n_con)
            or CV.shape != (r,)
            or any(a.dtype.kind not in "fiu" for a in (X, F, V, CV))
        ):
            refused["shape"] += r
            continue
        parts.append(Population(*(a.astype(np.float64, copy=False) for a in (X, F, V, CV))))
    if not parts:
        return Population.empty(n_var, n_obj, n_con), dict(refused)
    result = recheck(problem, Population.concat(*parts))
    refused.update(counts(result.reason))
    return result.pop, dict(refused)


class NeighbourFilter:
    """Whose migrant batches an island takes: its in-neighbours in the current topology
    and, for ``grace`` seconds after it adopted a new one, those of the previous one.

    A batch from anyone else is held for ``grace`` seconds, since its sender may have
    adopted a newer topology than ours, and refused (counted) if it is still not from an
    in-neighbour by then. At most ``limit`` batches are held (the oldest are refused)."""

    def __init__(self, grace: float = NEIGHBOUR_GRACE_S, limit: int = 256) -> None:
        self.grace, self.limit = float(grace), int(limit)
        self.current: frozenset[str] = frozenset()
        self.previous: frozenset[str] = frozenset()
        self.previous_until = -float("inf")
        self.held: list[tuple[float, Mapping[str, Any]]] = []

    def adopt(self, in_neighbours: Iterable[str], now: float) -> None:
        """A new topology's in-neighbours, adopted at ``now``."""
        self.previous, self.previous_until = self.current, now + self.grace
        self.current = frozenset(in_neighbours)

    def accepts(self, src: str, now: float) -> bool:
        """Is ``src`` an in-neighbour now (or, within the grace, in the previous topology)?"""
        return src in self.current or (src in self.previous and now < self.previous_until)

    def admit(
        self, arrived: Iterable[Mapping[str, Any]], now: float
    ) -> tuple[list[Mapping[str, Any]], int]:
        """The batches accepted at ``now`` (held ones first, then those ``arrived``, in
        order) and how many held ones were refused."""
        held = [*self.held, *((now, b) for b in arrived)]
        accepted = [b for _, b in held if self.accepts(b["src"], now)]
        waiting = [(t, b) for t, b in held if not self.accepts(b["src"], now)]
        self.held = [(t, b) for t, b in waiting if now - t <= self.grace][-self.limit :]
        return accepted, len(waiting) - len(self.held)
