"""`archipel solve`: one island in one process, no bus; a result folder at the end."""

from __future__ import annotations

import sys
from pathlib import Path

import click

from archipel.cli.errors import EXIT_INTERRUPTED, Command, disk_losses
from archipel.cli.options import flag, option, quiet_option
from archipel.cli.run_options import (
    generations_option,
    local_search_option,
    pc_means_option,
    pc_rule_option,
    population_option,
    problem_options,
    seed_option,
)
from archipel.island.solve import default_out, solve_to_folder
from archipel.shared.disk_need import results_need
from archipel.shared.moea.registry import ALGORITHMS
from archipel.shared.out_folder import claim
from archipel.shared.problems.spec import build_problem, default_algorithm


@click.command(cls=Command, short_help="Optimise on one island, without a bus.")
@problem_options
@option(
    "--algorithm",
    type=click.Choice(sorted(ALGORITHMS)),
    default=None,
    show_default="dsnsga3; nsga3 for --problem MODULE:ATTR",
    help="The optimiser.",
)
@population_option
@generations_option
@seed_option
@pc_rule_option
@local_search_option
@pc_means_option
@option(
    "-o",
    "--out",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    show_default="results/solve-<problem>-<algorithm>-s<seed>",
    help="Result folder.",
)
@flag("--force", help="Write into an --out that holds a finished run, overwriting it.")
@quiet_option("No progress line.")
def solve(
    scenario: Path | None,
    problem_name: str | None,
    problem_args: dict,
    objectives: int | None,
    variables: int | None,
    algorithm: str | None,
    population: int | None,
    generations: int | None,
    seed: int,
    pc_rule: str | None,
    local_search: str | None,
    pc_means: str | None,
    out: Path | None,
    force: bool,
    quiet: bool,
) -> None:
    """Optimise SCENARIO (a built-in name or a TOML file), a built-in --problem or your own
    --problem MODULE:ATTR (docs/problems.md) on one island, without a bus.

    Writes to --out: front.csv/json (the final first front: objectives, cv, feasible,
    x0..), best.json (the best solution for each objective, with trajectories),
    history.csv/json (per generation: objective means, pc1, pc2, feasible share,
    hypervolume), summary.json/txt and pictures. The same seed gives the same files, bit
    for bit.

    --out must be writable with room for the results, not in use by another run, and not
    hold a finished run unless --force.

    Exit codes: 0 done, 2 bad input (--out included), 5 the results could not be written
    to --out (they are in the fallback folder named), 130 interrupted (results so far are
    written).

    \b
    Examples:
      archipel solve paper --generations 200 --out results/paper
      archipel solve my-scenario.toml --algorithm nsga3 --seed 7
      archipel solve --problem dtlz2 --objectives 3 --population 92
      archipel solve --problem mymodule:MyProblem --problem-arg size=10
    """
    spec = build_problem(scenario, problem_name, objectives, variables, problem_args)
    algorithm = algorithm or default_algorithm(spec)
    out = out or default_out(spec, algorithm, seed)
    p = spec.problem
    need = results_need(
        members=population or spec.settings.population,
        generations=generations if generations is not None else spec.settings.generations,
        histories=1,
        dims=(p.n_var, p.n_obj, len(p.constraint_names)),
    )
    with claim(out, force=force, needs=[need]):
        result, out, write_error = solve_to_folder(
            spec,
            algorithm,
            population=population,
            generations=generations,
            seed=seed,
            pc_rule=pc_rule,
            local_search=local_search,
            pc_means=pc_means,
            out=out,
            scenario_path=scenario,
            quiet=quiet,
        )
    click.echo((out / "summary.txt").read_text())
    click.echo(
        f"{result.state.gen} generations in {result.wall_time:.1f} s "
        f"({1000 * result.wall_time / max(result.state.gen, 1):.2f} ms/generation); "
        f"results in {out}/"
    )
    lost = disk_losses(write_error, out, None)
    if result.interrupted:
        click.echo("interrupted: the results above are those of the last full generation", err=True)
        sys.exit(EXIT_INTERRUPTED)
    if lost:
        sys.exit(lost)
