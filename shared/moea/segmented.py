"""DSNSGA-III's variation (Bai et al.): each UAV's threat and non-threat segments crossed as
blocks with the dynamic probabilities pc1/pc2 (``dynamic_pc``), the scenario's mutation, and
repair (``docs/scenario.md``). DSNSGA-III is NSGA-III with it; a baseline may take it too
(``variation = "dsnsga3"``), which separates the variation from the survival.
"""

from __future__ import annotations

import numpy as np

from archipel.shared.moea.base import Algorithm, State
from archipel.shared.moea.dynamic_pc import segment_probabilities
from archipel.shared.moea.operators import (
    block_sbx,
    pair_mask,
    polynomial_mutation,
    sbx,
    segmented_mask,
)
from archipel.shared.problems.base import Problem


def pc_objectives(problem: Problem) -> tuple[tuple[int, int], tuple[int, int]]:
    """Objectives driving pc1 and pc2; for problems that name none, the first and last two."""
    if hasattr(problem, "pc_objectives"):
        return problem.pc_objectives
    M = problem.n_obj
    return (0, 1 % M), ((M - 2) % M, M - 1)


class SegmentedVariation(Algorithm):
    """DSNSGA-III's variation, for DSNSGA-III and for a baseline given it (``variation =
    "dsnsga3"``): segmented SBX with dynamic pc1/pc2, the scenario's mutation, repair."""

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

    def initial_probabilities(self) -> tuple[float, float]:
        """The settings' initial probability for both segments."""
        return self.settings.pc_initial, self.settings.pc_initial

    def crossover_probabilities(
        self, state: State, pc_means: tuple[np.ndarray, np.ndarray] | None
    ) -> tuple[float, float]:
        """pc1, pc2 from the change of formula (10)'s (current, previous) means: this
        population's (``pc_basis``), or ``pc_means`` when given (pc_scope = global)."""
        if pc_means is not None:
            means, prev = pc_means
        else:
            means, prev = self.pc_basis(state.pop.F), state.prev_means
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
        # the threat mask once for the population, then per parent; without segments each
        # UAV's whole path is one (non-threat) segment, opened with pc2
        T = p.threat_mask(X) if self.settings.segments else np.zeros(X.shape, dtype=bool)
        t1, t2 = T[parents[:, 0]], T[parents[:, 1]]
        active = segmented_mask(p.blocks, t1, t2, pc[0], pc[1], rng)
        if self.settings.segment_sbx == "variable":
            return sbx(P1, P2, p.xl, p.xu, eta, rng, active=active)
        segment = 2 * p.blocks[None, :] + (t1 | t2)
        return block_sbx(P1, P2, p.xl, p.xu, eta, rng, active, segment)
