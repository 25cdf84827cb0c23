"""One island in one process, no bus: `archipel solve`."""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from archipel.island.evolve import GenerationStats, evolve, generation_stats
from archipel.island.identity import island_rng
from archipel.island.progress import Progress
from archipel.shared.errors import InputError
from archipel.shared.fallback import Written, write_or_fall_back
from archipel.shared.moea.base import Algorithm, State
from archipel.shared.moea.registry import make_algorithm
from archipel.shared.problems.capacity import check_memory
from archipel.shared.problems.checked import fix_hv_box, hv_box_source
from archipel.shared.problems.spec import ProblemSpec, check_algorithms
from archipel.shared.runconfig import settings_from_dict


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


def solve_spec(
    spec: ProblemSpec,
    algorithm: str,
    *,
    population: int | None,
    generations: int | None,
    seed: int,
    overrides: Mapping[str, Any] | None = None,
    scenario_path: Path | None = None,
    quiet: bool = True,
    progress: Callable[[GenerationStats, float], None] | None = None,
) -> tuple[SolveResult, dict[str, Any]]:
    """Evolve ``spec`` with ``algorithm`` (None values: the scenario's settings; ``overrides``
    replace algorithm settings by name) with a status line on stderr unless ``quiet`` and
    ``progress`` called after every generation; returns the result and its summary.
    InputError on settings the algorithm refuses."""
    settings = spec.settings
    given = {k: v for k, v in (overrides or {}).items() if v is not None}
    if given:
        try:
            settings = settings_from_dict({**dataclasses.asdict(settings), **given})
        except ValueError as exc:
            raise InputError(str(exc)) from None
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
    line = Progress(gens, spec.problem.objective_names, quiet)

    def on_generation(stats: GenerationStats, elapsed: float) -> None:
        line(stats, elapsed)
        if progress is not None:
            progress(stats, elapsed)

    try:
        result = solve(algo, gens, seed, on_generation)
    finally:
        line.close()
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
    return result, summary


def write_solve_folder(
    out: Path, spec: ProblemSpec, result: SolveResult, summary: dict[str, Any]
) -> Written:
    """The result folder of a solve in ``out`` (a fallback folder when writing there fails)."""
    from archipel.shared.report import write_result_folder  # matplotlib: only when writing

    title = f"{summary['algorithm']} on {spec.label}, seed {summary['seed']}"
    return write_or_fall_back(
        out,
        lambda d: write_result_folder(
            d, spec.problem, result.state.pop, result.history, summary, spec.scenario, title=title
        ),
    )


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
    """`archipel solve`: :func:`solve_spec`, then the result folder (``out``, default
    :func:`default_out`); returns the result, the folder written and why ``out`` failed
    (None when it did not)."""
    result, summary = solve_spec(
        spec,
        algorithm,
        population=population,
        generations=generations,
        seed=seed,
        overrides={"pc_rule": pc_rule, "local_search": local_search, "pc_means": pc_means},
        scenario_path=scenario_path,
        quiet=quiet,
    )
    written = write_solve_folder(out or default_out(spec, algorithm, seed), spec, result, summary)
    return result, written.out, written.error
