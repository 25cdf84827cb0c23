"""NSGA-III and DSNSGA-III as small state machines: ``init(rng) -> state``, ``step(state)``.

Both share mating (binary tournament by CV), evaluation and NSGA-III survival over
R = P + Q + immigrants. They differ only in variation: NSGA-III crosses every pair with
probability 1 and mutates 1/n of the variables; DSNSGA-III crosses each UAV's threat and
non-threat segments as blocks with the dynamic probabilities pc1/pc2, mutates with the
scenario's mutation probability and repairs (docs/scenario.md).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from archipel.shared.moea.dynamic_pc import segment_probabilities
from archipel.shared.moea.operators import (
    binary_tournament,
    block_sbx,
    pair_mask,
    polynomial_mutation,
    sbx,
    segmented_mask,
)
from archipel.shared.moea.population import Population
from archipel.shared.moea.refpoints import RefDirs, das_dennis
from archipel.shared.moea.survival import Normalisation, nsga3_survival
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
    prev_means: np.ndarray | None
    pc1: float  # the probabilities used to breed the current population
    pc2: float
    immigrants: int  # immigrants offered to the last survival
    rng: np.random.Generator


def reported_means(problem: Problem, F: np.ndarray) -> np.ndarray:
    """Population means of the objectives as a person reads them (coordination positive)."""
    return (F * problem.signs).mean(axis=0)


class NSGA3:
    """Deb and Jain's NSGA-III with constrained tournament and feasible-first survival."""

    name = "nsga3"
    repairs = False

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

    def crossover_probabilities(
        self, state: State, pc_means: tuple[np.ndarray, np.ndarray] | None
    ) -> tuple[float, float]:
        return 1.0, 1.0

    def repair(self, X: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        if self.repairs and self.settings.repair and hasattr(self.problem, "repair"):
            return self.problem.repair(X, rng)
        return X

    # -- the state machine ------------------------------------------------------------
    def sample(self, rng: np.random.Generator) -> np.ndarray:
        """The initial decision vectors: uniform in the box unless the problem samples."""
        p = self.problem
        if hasattr(p, "sample"):
            return p.sample(self.n, rng)
        return p.xl + rng.random((self.n, p.n_var)) * (p.xu - p.xl)

    def init(self, rng: np.random.Generator) -> State:
        X = self.repair(self.sample(rng), rng)
        pop = Population.evaluated(self.problem, X)
        memory = Normalisation.initial(self.problem.n_obj)
        pc0 = self.settings.pc_initial if self.name == "dsnsga3" else 1.0
        return State(
            pop=pop,
            gen=0,
            n_eval=len(pop),
            memory=memory,
            means=reported_means(self.problem, pop.F),
            prev_means=None,
            pc1=pc0,
            pc2=pc0,
            immigrants=0,
            rng=rng,
        )

    def offspring(
        self, state: State, pc_means: tuple[np.ndarray, np.ndarray] | None = None
    ) -> tuple[np.ndarray, tuple[float, float]]:
        """Mating, crossover, mutation and repair: N new decision vectors."""
        rng = state.rng
        pc = self.crossover_probabilities(state, pc_means)
        n_pairs = (self.n + 1) // 2
        parents = binary_tournament(state.pop.CV, 2 * n_pairs, rng).reshape(n_pairs, 2)
        return self.children(parents, state, pc), pc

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
        objective means for the dynamic crossover (pc_scope = global)."""
        Q, (pc1, pc2) = self.offspring(state, pc_means)
        pool, evaluations = self.pool(state, Q, immigrants)
        idx, memory = nsga3_survival(
            pool.F, pool.CV, self.n, self.ref_dirs, state.memory, state.rng
        )
        pop = pool.take(np.sort(idx))
        return replace(
            state,
            pop=pop,
            gen=state.gen + 1,
            n_eval=state.n_eval + evaluations,
            memory=memory,
            means=reported_means(self.problem, pop.F),
            prev_means=state.means,
            pc1=pc1,
            pc2=pc2,
            immigrants=0 if immigrants is None else len(immigrants),
        )


class DSNSGA3(NSGA3):
    """Bai et al.'s DSNSGA-III: segmented SBX with dynamic pc1/pc2, mutation, repair."""

    name = "dsnsga3"
    repairs = True

    def mutate(self, Q: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """The paper's mutation probability, per child (default) or per variable."""
        p, s = self.problem, self.settings
        if s.mutation_scope == "variable":
            return polynomial_mutation(Q, p.xl, p.xu, s.eta_m, s.mutation_probability, rng)
        chosen = np.flatnonzero(rng.random(Q.shape[0]) < s.mutation_probability)
        out = Q.copy()
        out[chosen] = polynomial_mutation(Q[chosen], p.xl, p.xu, s.eta_m, 1.0 / p.n_var, rng)
        return out

    def crossover_probabilities(
        self, state: State, pc_means: tuple[np.ndarray, np.ndarray] | None
    ) -> tuple[float, float]:
        means, prev = pc_means if pc_means is not None else (state.means, state.prev_means)
        s = self.settings
        return segment_probabilities(
            means,
            prev,
            pc_objectives(self.problem),
            base=s.pc_initial,
            bounds=s.pc_bounds,
            rule=s.pc_rule,
        )

    def crossover(
        self, parents: np.ndarray, state: State, pc: tuple[float, float]
    ) -> tuple[np.ndarray, np.ndarray]:
        """Segmented SBX: per pair and UAV, the threat segment opens with pc1, the rest
        with pc2; opened segments are crossed as blocks (or per variable, if so set).
        A problem without threat areas has no segments: plain SBX with probability pc2."""
        p, X, rng = self.problem, state.pop.X, state.rng
        P1, P2 = X[parents[:, 0]], X[parents[:, 1]]
        eta = self.settings.eta_c
        if not hasattr(p, "threat_mask"):  # no segments: each pair crossed with pc2
            active = pair_mask(P1.shape[0], p.n_var, pc[1], rng)
            return sbx(P1, P2, p.xl, p.xu, eta, rng, active=active)
        T = p.threat_mask(X)  # once for the population, then per parent
        t1, t2 = T[parents[:, 0]], T[parents[:, 1]]
        active = segmented_mask(p.blocks, t1, t2, pc[0], pc[1], rng)
        if self.settings.segment_sbx == "variable":
            return sbx(P1, P2, p.xl, p.xu, eta, rng, active=active)
        segment = 2 * p.blocks[None, :] + (t1 | t2)
        return block_sbx(P1, P2, p.xl, p.xu, eta, rng, active, segment)


def pc_objectives(problem: Problem) -> tuple[tuple[int, int], tuple[int, int]]:
    """Objectives driving pc1 and pc2; for problems that name none, the first and last two."""
    if hasattr(problem, "pc_objectives"):
        return problem.pc_objectives
    M = problem.n_obj
    return (0, 1 % M), ((M - 2) % M, M - 1)


ALGORITHMS: dict[str, type[NSGA3]] = {"nsga3": NSGA3, "dsnsga3": DSNSGA3}


def make_algorithm(
    name: str,
    problem: Problem,
    settings: AlgorithmSettings | None = None,
    population: int | None = None,
) -> NSGA3:
    """Build an algorithm by its CLI name."""
    try:
        cls = ALGORITHMS[name]
    except KeyError:
        raise ValueError(f"unknown algorithm {name!r}; choose from {sorted(ALGORITHMS)}") from None
    return cls(problem, settings, population)


# RVEA and GrEA subclass NSGA3 and add themselves to ALGORITHMS when their modules load;
# importing them here gives every importer of this module all four, in either import order.
from archipel.shared.moea import grea as _grea  # noqa: E402, F401
from archipel.shared.moea import rvea as _rvea  # noqa: E402, F401
