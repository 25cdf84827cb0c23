"""One island generation, shared by the live island and ``replay --verify``.

An island's evolution is a function of its configuration, its seed, the immigrant batches it
consumed at each generation and (with ``pc_scope = global``) the pc means it used: :func:`step`
takes exactly these (no bus, no clock) and returns the new state and its statistics; like
the algorithm's own step it draws from, and so advances, the state's generator. What an
island publishes from a state -- the statistics, the first front, the emigrants -- is
computed here too, so the re-execution recomputes the very values the island sent.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from archipel.island.evolve import front_mask, generation_stats
from archipel.island.migration import immigrant_population, select_emigrants
from archipel.shared.moea.base import Algorithm, State
from archipel.shared.moea.population import Population
from archipel.shared.problems.base import Problem

__all__ = [
    "BLOCK",
    "STATS_FIELDS",
    "Generation",
    "PcMeans",
    "emigrants",
    "first_front",
    "state_stats",
    "step",
]

# the fields of a stats message that follow from the state (what --verify compares)
STATS_FIELDS = (
    "evaluations",
    "means",
    "pc1",
    "pc2",
    "feasible_share",
    "front_size",
    "hv",
    "population",
    "immigrants",
)
BLOCK = ("X", "F", "V", "CV")  # the solution arrays of a front, migrant batch or population

PcMeans = tuple[np.ndarray, np.ndarray]  # population-weighted means (current, previous)


@dataclass(frozen=True)
class Generation:
    """The outcome of one :func:`step`: the new state, its statistics (:func:`state_stats`)
    and the immigrant rows refused, by reason (the island counts them as drops)."""

    state: State
    stats: dict[str, Any]
    rejected: dict[str, int]


def state_stats(problem: Problem, state: State) -> dict[str, Any]:
    """The generation and :data:`STATS_FIELDS` of a stats message for ``state``."""
    s = generation_stats(problem, state)
    return {
        "gen": s.gen,
        "evaluations": s.evaluations,
        "means": np.asarray(s.means, dtype=np.float64),
        "pc1": s.pc1,
        "pc2": s.pc2,
        "feasible_share": s.feasible_share,
        "front_size": s.front_size,
        "hv": s.hv,
        "population": len(state.pop),
        "immigrants": s.immigrants,
    }


def step(
    algo: Algorithm,
    state: State,
    batches: Sequence[Mapping[str, Any]],
    pc_means: PcMeans | None,
) -> Generation:
    """One generation from ``state``: the migrant ``batches`` (bodies with X, F, V, CV, in
    the order consumed) join the survival pool after their rows are re-evaluated and
    checked (deterministic: the re-execution refuses and keeps the same rows); ``pc_means``
    are the global means the dynamic crossover uses (None: the island's own)."""
    immigrants, rejected = None, {}
    p = algo.problem
    if batches:
        pops = [Population(*(b[k] for k in BLOCK)) for b in batches]
        immigrants, rejected = immigrant_population(pops, p)
    new = algo.step(state, immigrants, pc_means)
    return Generation(new, state_stats(p, new), rejected)


def first_front(state: State) -> Population:
    """The first constrained front of the population (what a front message carries)."""
    return state.pop.take(np.flatnonzero(front_mask(state)))


def emigrants(algo: Algorithm, state: State, size: int, rng: np.random.Generator) -> Population:
    """Up to ``size`` diverse first-front members, drawn from the island's emigration stream
    (empty when there is no one to send)."""
    idx = select_emigrants(state.pop, size, algo.ref_dirs, state.memory, rng)
    return state.pop.take(np.asarray(idx))
