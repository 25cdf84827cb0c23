"""One island in one process, no bus: `archipel solve`."""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from archipel.island.evolve import GenerationStats, evolve, generation_stats
from archipel.island.identity import island_rng
from archipel.island.progress import Progress
from archipel.shared.errors import InputError
from archipel.shared.fallback import write_or_fall_back
from archipel.shared.moea.base import Algorithm, State
from archipel.shared.moea.registry import make_algorithm
from archipel.shared.problems.capacity import check_memory
from archipel.shared.problems.checked import fix_hv_box, hv_box_source
from archipel.shared.problems.spec import ProblemSpec, check_algorithms


@dataclass
class SolveResult:
    """The last state of a solve, its per-generation history and how it ended."""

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


def default_out(spec: ProblemSpec, algorithm: str, seed: int) -> Path:
    """The result folder of a solve without --out."""
    return Path("results") / f"solve-{spec.label}-{algorithm}-s{seed}"


def solve_to_folder(
    spec: ProblemSpec,
    algorithm: str,
    *,
    population: int | None,
    generations: int | None,
    seed: int,
    pc_rule: str | None,
    out: Path | None,
    local_search: str | None = None,
    scenario_path: Path | None,
    quiet: bool = True,
    pc_means: str | None = None,
) -> tuple[SolveResult, Path, str | None]:
    """`archipel solve`: evolve ``spec`` with ``algorithm`` (None values: the scenario's
    settings) with a status line on stderr unless ``quiet``, and write the result folder
    (``out``, default :func:`default_out`; a fallback folder when writing there fails);
    returns the result, the folder written and why ``out`` failed (None when it did not).
    InputError on settings the algorithm refuses."""
    from archipel.shared.report import write_result_folder  # matplotlib: only when writing

    settings = spec.settings
    if pc_rule is not None:
        settings = dataclasses.replace(settings, pc_rule=pc_rule)
    if local_search is not None:
        settings = dataclasses.replace(settings, local_search=local_search)
    if pc_means is not None:
        settings = dataclasses.replace(settings, pc_means=pc_means)
    n = population if population is not None else settings.population
    gens = generations if generations is not None else settings.generations
    settings = dataclasses.replace(settings, generations=gens)  # RVEA's schedule reads it
    check_memory(spec, n, from_option=population is not None)
    check_algorithms(spec, algorithm)
    fix_hv_box(spec.problem, n, seed)  # a user problem without a box: from generation 0
    try:
        algo = make_algorithm(algorithm, spec.problem, settings, n)
    except ValueError as exc:
        raise InputError(str(exc)) from None
    out = out or default_out(spec, algorithm, seed)
    progress = Progress(gens, spec.problem.objective_names, quiet)
    result = solve(algo, gens, seed, progress)
    progress.close()
    ideal, ref = spec.problem.hv_box()
    summary = {
        "command": "solve",
        "problem": spec.problem.name,
        "scenario": str(scenario_path) if scenario_path else None,
        "algorithm": algorithm,
        "seed": seed,
        "population": n,
        "reference_points": algo.ref_dirs.n_points,
        "generations_requested": gens,
        "generations_done": result.state.gen,
        "evaluations": result.state.n_eval,
        "interrupted": result.interrupted,
        "settings": dataclasses.asdict(settings),
        "hypervolume_box": {
            "space": "minimised objectives (coordination negated), normalised to "
            "(F - ideal) / (reference - ideal); reference point 1 in each objective",
            "ideal": ideal.tolist(),
            "reference": ref.tolist(),
            "source": hv_box_source(spec.problem),
        },
    }
    written = write_or_fall_back(
        out,
        lambda d: write_result_folder(
            d,
            spec.problem,
            result.state.pop,
            result.history,
            summary,
            spec.scenario,
            title=f"{algorithm} on {spec.label}, seed {seed}",
        ),
    )
    return result, written.out, written.error
