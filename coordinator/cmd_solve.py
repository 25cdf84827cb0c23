"""`archipel solve`: one island in one process, no bus; a result folder at the end."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import click

from archipel.coordinator.errors import InputError
from archipel.coordinator.problem_spec import build_problem
from archipel.island.evolve import GenerationStats
from archipel.island.solve import solve as run_solve
from archipel.shared.moea.registry import ALGORITHMS, make_algorithm
from archipel.shared.report import write_result_folder


class Progress:
    """One status line on stderr: rewritten in place on a terminal, every 10% otherwise."""

    def __init__(self, generations: int, names: tuple[str, ...], quiet: bool) -> None:
        self.generations, self.names, self.quiet = generations, names, quiet
        self.tty = sys.stderr.isatty()
        self.next_report = 0

    def __call__(self, s: GenerationStats, elapsed: float) -> None:
        if self.quiet:
            return
        done = s.gen / max(self.generations, 1)
        if not self.tty and (s.gen < self.next_report and s.gen != self.generations):
            return
        self.next_report = s.gen + max(1, self.generations // 10)
        rate = s.gen / elapsed if elapsed > 0 else 0.0
        eta = (self.generations - s.gen) / rate if rate > 0 else 0.0
        means = " ".join(f"{n[:5]}={m:.5g}" for n, m in zip(self.names, s.means, strict=True))
        line = (
            f"gen {s.gen}/{self.generations} ({done:4.0%})  feasible {s.feasible_share:4.0%}"
            f"  hv {s.hv:.4f}  pc {s.pc1:.2f}/{s.pc2:.2f}  {means}  "
            f"{rate:.0f} gen/s  eta {eta:.0f}s"
        )
        click.echo(("\r" + line + "\x1b[K") if self.tty else line, err=True, nl=not self.tty)

    def close(self) -> None:
        if self.tty and not self.quiet:
            click.echo("", err=True)


@click.command()
@click.argument("scenario", required=False, type=click.Path(dir_okay=False, path_type=Path))
@click.option(
    "--problem",
    "problem_name",
    metavar="NAME",
    help="A built-in problem instead of a scenario: dtlz1, dtlz2, dtlz3, dtlz4.",
)
@click.option(
    "--objectives",
    type=click.IntRange(2, 30),
    default=None,
    help="Number of objectives of a built-in problem (default 4).",
)
@click.option(
    "--variables",
    type=click.IntRange(1, 10_000),
    default=None,
    help="Number of variables of a built-in problem (default M + k - 1).",
)
@click.option(
    "--algorithm", type=click.Choice(sorted(ALGORITHMS)), default="dsnsga3", show_default=True
)
@click.option(
    "--population",
    type=click.IntRange(4, 100_000),
    default=None,
    help="Population size N [default: the scenario's, 100].",
)
@click.option(
    "--generations",
    type=click.IntRange(0, 10_000_000),
    default=None,
    help="Generations [default: the scenario's, 1100].",
)
@click.option("--seed", type=click.IntRange(0, 2**63 - 1), default=1, show_default=True)
@click.option(
    "--pc-rule",
    type=click.Choice(["formula", "prose"]),
    default=None,
    help="DSNSGA-III dynamic crossover rule [default: the scenario's, formula].",
)
@click.option(
    "--out",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    help="Result folder [default: results/solve-<problem>-<algorithm>-s<seed>].",
)
@click.option("--quiet", is_flag=True, help="No progress line.")
def solve(
    scenario: Path | None,
    problem_name: str | None,
    objectives: int | None,
    variables: int | None,
    algorithm: str,
    population: int | None,
    generations: int | None,
    seed: int,
    pc_rule: str | None,
    out: Path | None,
    quiet: bool,
) -> None:
    """Optimise SCENARIO (a TOML file) or a built-in --problem on one island, without a bus.

    Writes to --out: front.csv/json (the final first front: objectives, cv, feasible,
    x0..), best.json (the best solution for each objective, with trajectories),
    history.csv/json (per generation: objective means, pc1, pc2, feasible share,
    hypervolume), summary.json/txt and pictures. The same seed gives the same files, bit
    for bit.

    Exit codes: 0 done, 2 bad input, 130 interrupted (results so far are written).
    """
    spec = build_problem(scenario, problem_name, objectives, variables)
    settings = spec.settings
    if pc_rule is not None:
        settings = dataclasses.replace(settings, pc_rule=pc_rule)
    n = population if population is not None else settings.population
    gens = generations if generations is not None else settings.generations
    settings = dataclasses.replace(settings, generations=gens)  # RVEA's schedule reads it
    try:
        algo = make_algorithm(algorithm, spec.problem, settings, n)
    except ValueError as exc:
        raise InputError(str(exc)) from None
    out = out or Path("results") / f"solve-{spec.label}-{algorithm}-s{seed}"
    progress = Progress(gens, spec.problem.objective_names, quiet)
    result = run_solve(algo, gens, seed, progress)
    progress.close()
    ideal, ref = spec.problem.hv_box()
    summary = {
        "command": "solve",
        "problem": spec.problem.name,
        "scenario": str(scenario) if scenario else None,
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
        },
    }
    summary = write_result_folder(
        out,
        spec.problem,
        result.state.pop,
        result.history,
        summary,
        spec.scenario,
        title=f"{algorithm} on {spec.label}, seed {seed}",
    )
    click.echo((out / "summary.txt").read_text())
    click.echo(
        f"{result.state.gen} generations in {result.wall_time:.1f} s "
        f"({1000 * result.wall_time / max(result.state.gen, 1):.2f} ms/generation); "
        f"results in {out}/"
    )
    if result.interrupted:
        click.echo("interrupted: the results above are those of the last full generation", err=True)
        sys.exit(130)
