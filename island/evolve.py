"""The evolve loop of one island, and the per-generation statistics it reports."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from archipel.shared.moea.base import Algorithm, State
from archipel.shared.moea.indicators import normalised_hypervolume
from archipel.shared.moea.ranking import constrained_nondominated
from archipel.shared.problems.base import Problem


@dataclass(frozen=True)
class GenerationStats:
    """What an island says about itself after each generation."""

    gen: int
    evaluations: int
    means: tuple[float, ...]  # reported objective means (coordination positive)
    pc1: float
    pc2: float
    feasible_share: float
    front_size: int
    hv: float  # normalised hypervolume of the feasible non-dominated set
    immigrants: int

    def as_row(self, objective_names: tuple[str, ...]) -> dict[str, float | int]:
        row: dict[str, float | int] = {"gen": self.gen, "evaluations": self.evaluations}
        row.update({f"mean_{n}": m for n, m in zip(objective_names, self.means, strict=True)})
        row.update(
            pc1=self.pc1,
            pc2=self.pc2,
            feasible_share=self.feasible_share,
            front_size=self.front_size,
            hv=self.hv,
            immigrants=self.immigrants,
        )
        return row


def front_mask(state: State) -> np.ndarray:
    """The first front under constrained domination (the feasible non-dominated set if
    any solution is feasible)."""
    return constrained_nondominated(state.pop.F, state.pop.CV)


def generation_stats(problem: Problem, state: State) -> GenerationStats:
    """Statistics of the current population, cheap enough to compute every generation."""
    pop = state.pop
    feasible = pop.feasible
    front = front_mask(state)
    ideal, ref = problem.hv_box()
    hv = normalised_hypervolume(pop.F[front & feasible], ideal, ref) if feasible.any() else 0.0
    return GenerationStats(
        gen=state.gen,
        evaluations=state.n_eval,
        means=tuple(float(m) for m in state.means),
        pc1=float(state.pc1),
        pc2=float(state.pc2),
        feasible_share=float(feasible.mean()),
        front_size=int(front.sum()),
        hv=float(hv),
        immigrants=state.immigrants,
    )


def evolve(
    algorithm: Algorithm,
    state: State,
    generations: int,
    on_generation: Callable[[State, GenerationStats], bool | None] | None = None,
) -> State:
    """Run up to ``generations`` generations; ``on_generation`` may return True to stop."""
    problem = algorithm.problem
    while state.gen < generations:
        state = algorithm.step(state)
        if on_generation is not None:
            stop = on_generation(state, generation_stats(problem, state))
            if stop:
                break
    return state
