"""What every algorithm shares: the state it carries and the generation loop it runs.

An algorithm is a small state machine, ``init(rng) -> state`` and ``step(state) -> state``.
One generation: mating, variation (crossover, mutation, repair) into N children,
evaluation, survival over R = P + Q + immigrants, bookkeeping. The defaults are
NSGA-III's mating and variation (binary tournament by CV; SBX on every pair, polynomial
mutation at 1/n), which every algorithm of archipel uses unless it says otherwise, so the
comparison between them is fair; survival is each algorithm's own.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, replace
from typing import ClassVar

import numpy as np

from archipel.shared.moea.dynamic_pc import normalised_means
from archipel.shared.moea.local_search import check_problem, with_local_search
from archipel.shared.moea.operators import (
    binary_tournament,
    pair_mask,
    polynomial_mutation,
    sbx,
)
from archipel.shared.moea.population import Population
from archipel.shared.moea.refpoints import RefDirs, das_dennis
from archipel.shared.moea.survival import Normalisation
from archipel.shared.problems.base import Problem
from archipel.shared.scenario.model import AlgorithmSettings


@dataclass(frozen=True)
class State:
    """Everything an algorithm needs to go on: a checkpoint is exactly this."""

    pop: Population
    gen: int
    n_eval: int
    memory: Normalisation
    means: np.ndarray  # population means of the reported objective values
    prev_means: np.ndarray | None  # the previous population's formula (10) means (pc_basis)
    pc1: float  # the probabilities used to breed the current population
    pc2: float
    immigrants: int  # immigrants offered to the last survival
    rng: np.random.Generator


def reported_means(problem: Problem, F: np.ndarray) -> np.ndarray:
    """Population means of the objectives as a person reads them (coordination positive)."""
    return (F * problem.signs).mean(axis=0)


class Algorithm(ABC):
    """The generation loop over a problem; a subclass names itself and defines survival.

    ``ref_dirs`` are NSGA-III's Das-Dennis directions for every algorithm: the island's
    emigrant choice and the coordinator's archive use them whatever the algorithm.
    """

    name: ClassVar[str]
    repairs: ClassVar[bool] = False  # whether children go through the problem's repair

    def __init__(
        self,
        problem: Problem,
        settings: AlgorithmSettings | None = None,
        population: int | None = None,
    ) -> None:
        self.problem = problem
        self.settings = settings or AlgorithmSettings()
        self.n = int(population or self.settings.population)
        self.ref_dirs = RefDirs(das_dennis(problem.n_obj, self.settings.partitions))
        if self.settings.local_search != "off":
            check_problem(problem)

    def pc_basis(self, F: np.ndarray) -> np.ndarray:
        """Formula (10)'s means of a population's objectives ``F``: normalised per objective
        by the population's own ideal and nadir (``pc_means = normalised``) or reported."""
        if self.settings.pc_means == "raw":
            return reported_means(self.problem, F)
        return normalised_means(F)

    # -- pieces a subclass may change -------------------------------------------------
    def mutate(self, Q: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Polynomial mutation of every child, each variable with probability 1/n."""
        p = self.problem
        return polynomial_mutation(Q, p.xl, p.xu, self.settings.eta_m, 1.0 / p.n_var, rng)

    def crossover(
        self, parents: np.ndarray, state: State, pc: tuple[float, float]
    ) -> tuple[np.ndarray, np.ndarray]:
        """Plain SBX: every pair crossed, each variable with probability 0.5."""
        p, X = self.problem, state.pop.X
        active = pair_mask(parents.shape[0], p.n_var, 1.0, state.rng)
        return sbx(
            X[parents[:, 0]],
            X[parents[:, 1]],
            p.xl,
            p.xu,
            self.settings.eta_c,
            state.rng,
            active=active,
        )

    def initial_probabilities(self) -> tuple[float, float]:
        """(pc1, pc2) recorded for the initial population: 1, 1 without dynamic crossover."""
        return 1.0, 1.0

    def crossover_probabilities(
        self, state: State, pc_means: tuple[np.ndarray, np.ndarray] | None
    ) -> tuple[float, float]:
        """(pc1, pc2) of this generation's crossover: 1, 1 without dynamic crossover."""
        return 1.0, 1.0

    def repair(self, X: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """The problem's repair, if this algorithm repairs (or the problem, a user's, asks for
        its repair always), the settings allow it and the problem has one; else X unchanged."""
        wanted = self.repairs or getattr(self.problem, "repair_always", False)
        if wanted and self.settings.repair and hasattr(self.problem, "repair"):
            return self.problem.repair(X, rng)
        return X

    def select_parents(self, state: State) -> np.ndarray:
        """(ceil(N / 2), 2) parent indices: binary tournament by CV."""
        n_pairs = (self.n + 1) // 2
        return binary_tournament(state.pop.CV, 2 * n_pairs, state.rng).reshape(n_pairs, 2)

    @abstractmethod
    def survive(self, state: State, pool: Population) -> tuple[Population, Normalisation]:
        """The survivors of ``pool`` (in pool order) and the memory after them; the
        generation being made is ``state.gen + 1``."""

    # -- the state machine ------------------------------------------------------------
    def sample(self, rng: np.random.Generator) -> np.ndarray:
        """The initial decision vectors: uniform in the box unless the problem samples."""
        p = self.problem
        if hasattr(p, "sample"):
            return p.sample(self.n, rng)
        return p.xl + rng.random((self.n, p.n_var)) * (p.xu - p.xl)

    def init(self, rng: np.random.Generator) -> State:
        """The evaluated (and repaired, if this algorithm repairs) initial population."""
        X = self.repair(self.sample(rng), rng)
        pop = Population.evaluated(self.problem, X)
        pc1, pc2 = self.initial_probabilities()
        return State(
            pop=pop,
            gen=0,
            n_eval=len(pop),
            memory=Normalisation.initial(self.problem.n_obj),
            means=reported_means(self.problem, pop.F),
            prev_means=None,
            pc1=pc1,
            pc2=pc2,
            immigrants=0,
            rng=rng,
        )

    def offspring(
        self, state: State, pc_means: tuple[np.ndarray, np.ndarray] | None = None
    ) -> tuple[np.ndarray, tuple[float, float]]:
        """Mating, crossover, mutation and repair: N new decision vectors, and (pc1, pc2).
        With a local search, its shortened elites take the place of the last children."""
        pc = self.crossover_probabilities(state, pc_means)
        Q = self.children(self.select_parents(state), state, pc)
        s = self.settings
        if s.local_search != "off":
            Q = with_local_search(Q, state.pop, self.problem, s.local_search_size, state.rng)
        return Q, pc

    def children(self, parents: np.ndarray, state: State, pc: tuple[float, float]) -> np.ndarray:
        """Crossover of the (pairs, 2) parent indices, mutation and repair: N children."""
        C1, C2 = self.crossover(parents, state, pc)
        Q = np.concatenate([C1, C2])[: self.n]
        return self.repair(self.mutate(Q, state.rng), state.rng)

    def pool(
        self, state: State, Q: np.ndarray, immigrants: Population | None
    ) -> tuple[Population, int]:
        """The survival pool P + Q (+ immigrants), Q evaluated, and the evaluations made."""
        parts = [state.pop, Population.evaluated(self.problem, Q)]
        if immigrants is not None and len(immigrants):
            parts.append(immigrants)
        return Population.concat(*parts), len(Q)

    def step(
        self,
        state: State,
        immigrants: Population | None = None,
        pc_means: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> State:
        """One generation. ``pc_means`` replaces this population's (current, previous)
        objective means for a dynamic crossover (pc_scope = global); others ignore it."""
        Q, (pc1, pc2) = self.offspring(state, pc_means)
        pool, evaluations = self.pool(state, Q, immigrants)
        pop, memory = self.survive(state, pool)
        return replace(
            state,
            pop=pop,
            gen=state.gen + 1,
            n_eval=state.n_eval + evaluations,
            memory=memory,
            means=reported_means(self.problem, pop.F),
            prev_means=self.pc_basis(state.pop.F),
            pc1=pc1,
            pc2=pc2,
            immigrants=0 if immigrants is None else len(immigrants),
        )
