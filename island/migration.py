"""Migration policies, independent of the algorithm: who emigrates, and which immigrants enter.

Emigrants are diverse elites: members of the island's first constrained front, spread over the
reference directions the island already niches on. Immigrants are checked once more (shapes,
finiteness, bounds) before they join the survival pool R = P + Q + immigrants, where the
algorithm's own environmental selection decides whether they stay.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from archipel.shared.moea.population import Population
from archipel.shared.moea.ranking import constrained_nondominated
from archipel.shared.moea.refpoints import RefDirs, as_ref_dirs
from archipel.shared.moea.survival import Normalisation, associate, normalise

__all__ = [
    "MIGRATION_MODES",
    "TOPOLOGY_KINDS",
    "MigrationSettings",
    "immigrant_population",
    "select_emigrants",
]

# the same kinds as coordinator.topology.KINDS (island must not import coordinator)
TOPOLOGY_KINDS: tuple[str, ...] = ("ring", "full", "random", "none")
MIGRATION_MODES: tuple[str, ...] = ("async", "sync")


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
    batches: Sequence[Population],
    n_var: int,
    n_obj: int,
    n_con: int,
    xl: np.ndarray | float,
    xu: np.ndarray | float,
) -> tuple[Population, int]:
    """Accepted immigrant batches as one Population, and how many rows were dropped.

    The codec has validated each message already; this is the last line of defence before
    the survival pool. A batch whose arrays do not have the shapes (r, n_var), (r, n_obj),
    (r, n_con), (r,) is dropped whole; within a batch, rows with a non-finite value, a
    negative CV or X outside [xl, xu] are dropped. Batches are concatenated in order.
    """
    xl = np.broadcast_to(np.asarray(xl, dtype=float), (n_var,))
    xu = np.broadcast_to(np.asarray(xu, dtype=float), (n_var,))
    parts: list[Population] = []
    dropped = 0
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
            dropped += r
            continue
        X, F, V, CV = (a.astype(np.float64, copy=False) for a in (X, F, V, CV))
        ok = (
            np.isfinite(X).all(axis=1)
            & np.isfinite(F).all(axis=1)
            & np.isfinite(V).all(axis=1)
            & np.isfinite(CV)
            & (CV >= 0.0)
            & ((xl <= X) & (xu >= X)).all(axis=1)
        )
        dropped += int(r - ok.sum())
        parts.append(Population(X[ok], F[ok], V[ok], CV[ok]))
    if not parts:
        return Population.empty(n_var, n_obj, n_con), dropped
    return Population.concat(*parts), dropped
