"""One island in one process, no bus: `archipel solve`."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from archipel.island.evolve import GenerationStats, evolve, generation_stats
from archipel.island.identity import island_rng
from archipel.shared.moea.base import Algorithm, State


@dataclass
class SolveResult:
    state: State
    history: list[dict[str, Any]] = field(default_factory=list)
    interrupted: bool = False
    wall_time: float = 0.0


def solve(
    algorithm: Algorithm,
    generations: int,
    seed: int,
    progress: Callable[[GenerationStats, float], None] | None = None,
) -> SolveResult:
    """Evolve ``generations`` generations from ``seed``; Ctrl-C keeps what was computed."""
    problem = algorithm.problem
    t0 = time.perf_counter()
    state = algorithm.init(island_rng(seed))
    stats0 = generation_stats(problem, state)
    result = SolveResult(state, [stats0.as_row(problem.objective_names)])

    def on_generation(st: State, stats: GenerationStats) -> None:
        result.state = st
        result.history.append(stats.as_row(problem.objective_names))
        if progress is not None:
            progress(stats, time.perf_counter() - t0)

    try:
        evolve(algorithm, state, generations, on_generation)
    except KeyboardInterrupt:
        result.interrupted = True
    result.wall_time = time.perf_counter() - t0
    return result
