"""`archipel experiment paper`: the paper's Section 5 protocol, resumable and parallel."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path
from typing import Any

import click

from archipel.cli.errors import EXIT_FAILED, EXIT_INTERRUPTED, Group
from archipel.cli.options import option, quiet_option, scenario_argument
from archipel.cli.run_options import generations_option, population_option, problem_options
from archipel.experiment.protocol import PARTS, PRESETS, Job, build_plan
from archipel.shared.errors import InputError
from archipel.shared.moea.registry import ALGORITHMS
from archipel.shared.scenario import ScenarioError, load_scenario


def _parts(values: tuple[str, ...]) -> tuple[str, ...]:
    """--only values, each possibly comma-separated; none means every part."""
    parts = tuple(p.strip() for v in values for p in v.split(",") if p.strip())
    return parts or PARTS


@click.group(cls=Group)
def experiment() -> None:
    """Experiments made of many independent runs, stored run by run.

    \b
    Example:
      archipel experiment paper --runs 5 --only protocol
    """


@experiment.command()
@scenario_argument(required=False, default="paper")
@option(
    "--runs",
    type=click.IntRange(1, 10_000),
    default=None,
    show_default="the scenario's, 20",
    help="Independent runs per contender and point.",
)
@option(
    "--jobs",
    type=click.IntRange(1, 1024),
    default=None,
    show_default="the CPU count",
    help="Runs at a time (an island run counts one per island).",
)
@option(
    "-o",
    "--out",
    type=click.Path(file_okay=False, path_type=Path),
    default=Path("results/experiment-paper"),
    help="Experiment folder: runs/ (one file per run), tables/, figures/, report.md.",
)
@option(
    "--only",
    "only",
    multiple=True,
    metavar="PART[,PART]",
    show_default="all",
    help=f"Parts to run and report (repeatable): {', '.join(PARTS)}.",
)
@option(
    "--population",
    type=click.IntRange(4, 100_000),
    default=None,
    show_default="the scenario's, 100",
    help="Population N of the protocol; Fig. 4 sweeps 0.5 N..1.5 N, the island runs split "
    "N over 2 and 4 islands.",
)
@option(
    "--generations",
    type=click.IntRange(1, 10_000_000),
    default=None,
    show_default="the scenario's, 1100",
    help="Generations G of the protocol; Fig. 3 sweeps G/11..12 G/11.",
)
@option(
    "--preset",
    type=click.Choice(sorted(PRESETS)),
    default=None,
    help="Replace the scenario's DSNSGA-III settings: paper-literal = the mutation "
    "probability per variable and per-variable SBX in a segment, as the paper reads.",
)
@quiet_option("No progress line.")
def paper(
    scenario: Path,
    runs: int | None,
    jobs: int | None,
    out: Path,
    only: tuple[str, ...],
    population: int | None,
    generations: int | None,
    preset: str | None,
    quiet: bool,
) -> None:
    """Run the paper's Section 5 on SCENARIO (a built-in name or a TOML file; default: the
    built-in paper scenario) and report.

    Parts: protocol (DSNSGA-III, NSGA-III, RVEA, GrEA; Fig. 5, Tables 1-2, Figs. 6-7),
    ablation (DSNSGA-III with one component changed: pc means raw, prose rule, fixed pc
    0.8, no segments, no segments and fixed pc, per-variable mutation, per-variable SBX,
    no repair, paper-literal), variation (RVEA and GrEA with DSNSGA-III's variation), fig4
    (population sweep), fig3 (generation sweep), islands (DSNSGA-III on 2 and 4 islands at
    equal evaluations).
    Seeds are 1..runs. Each run is stored in OUT/runs/ as it finishes and skipped when the
    command runs again, so an interrupted experiment continues where it stopped. Writes
    OUT/report.md (claims held or not, with the numbers and pictures), OUT/results.json,
    OUT/tables/*.csv, OUT/figures/*.png and OUT/timings.json.

    Exit codes: 0 done, 1 some runs failed, 2 bad input, 130 interrupted (finished runs kept).

    \b
    Examples:
      archipel experiment paper --jobs 2
      archipel experiment paper --runs 3 --population 40 --generations 110 --out results/quick
      archipel experiment paper my-scenario.toml --only ablation,fig4
      archipel experiment paper --preset paper-literal --only protocol
    """
    from archipel.experiment.analysis import analyse
    from archipel.experiment.report import write_report
    from archipel.experiment.runner import Interrupted, Progress, pending_jobs, run_jobs

    try:
        sc = load_scenario(scenario)
    except ScenarioError as exc:
        raise InputError(str(exc)) from None
    settings = sc.algorithm
    try:
        plan = build_plan(
            population or settings.population,
            generations or settings.generations,
            runs or settings.runs,
            _parts(only),
            preset,
        )
    except ValueError as exc:
        raise InputError(str(exc)) from None
    jobs = jobs or os.cpu_count() or 1
    by_part: dict[str, list[Job]] = {p: [] for p in plan.parts}
    for part, job in plan.all_jobs():
        by_part[part].append(job)
    todo = []
    stored = 0
    for part, part_jobs in by_part.items():
        pending, done = pending_jobs(part_jobs, out, sc)
        todo.append((part, pending))
        stored += done
    n_todo = sum(len(p) for _, p in todo)
    click.echo(
        f"{sc.name}: N = {plan.population}, G = {plan.generations}, {plan.runs} runs; parts "
        f"{', '.join(plan.parts)}: {n_todo + stored} runs, {stored} stored, {n_todo} to run "
        f"on {jobs} job(s)"
        + (f"; not registered: {', '.join(plan.missing)}" if plan.missing else ""),
        err=True,
    )
    failures: list[str] = []

    def on_error(job: Job, message: str) -> None:
        failures.append(f"{job.key}: {message}")
        click.echo(f"run {job.key} failed: {message}", err=True)

    progress = Progress(
        total=n_todo,
        total_evaluations=sum(j.evaluations for _, p in todo for j, _ in p),
        quiet=quiet,
    )
    timings_path = out / "timings.json"
    try:
        timings = run_jobs(todo, out, scenario.resolve(), jobs, progress, on_error)
    except Interrupted as exc:
        _merge_timings(timings_path, exc.timings)
        click.echo(
            f"interrupted: {progress.done} runs finished and are stored in {out}/runs; run the "
            "same command again to continue",
            err=True,
        )
        sys.exit(EXIT_INTERRUPTED)
    results = write_report(analyse(out, plan, sc), out, _merge_timings(timings_path, timings))
    for c in results["claims"]:
        click.echo(f"{c['id']} {c['verdict']:<10} {c['claim']}")
    click.echo(f"report: {out / 'report.md'}")
    if failures:
        click.echo(f"{len(failures)} run(s) failed; rerun to retry them", err=True)
        sys.exit(EXIT_FAILED)


def _merge_timings(path: Path, new: dict[str, Any]) -> dict[str, Any]:
    """timings.json keeps, per part, the last invocation that computed runs of it."""
    old = json.loads(path.read_text()) if path.exists() else {}
    old.update(new)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(old, indent=2) + "\n")
    return old


@experiment.command()
@problem_options
@option(
    "--algorithms",
    metavar="NAME[,NAME...]",
    default=None,
    show_default="dsnsga3,nsga3,rvea,grea; nsga3,rvea,grea without a scenario",
    help=f"The algorithms to compare, of {', '.join(sorted(ALGORITHMS))}.",
)
@option(
    "--runs",
    type=click.IntRange(1, 10_000),
    default=5,
    help="Runs per algorithm (seeds 1..runs).",
)
@population_option
@generations_option
@option(
    "-o",
    "--out",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    show_default="results/compare-<problem>",
    help="Folder: runs.csv (one row per run), results.json, report.md.",
)
@quiet_option("No line per run.")
def compare(
    scenario: Path | None,
    problem_name: str | None,
    problem_args: dict,
    objectives: int | None,
    variables: int | None,
    algorithms: str | None,
    runs: int,
    population: int | None,
    generations: int | None,
    out: Path | None,
    quiet: bool,
) -> None:
    """Compare algorithms on SCENARIO, a built-in --problem or your own --problem
    MODULE:ATTR (docs/problems.md): each runs on one island with seeds 1..--runs, and the
    final normalised hypervolumes (one box for every run) are compared.

    Writes OUT/runs.csv, OUT/results.json (per algorithm: mean, sd, median, min, max, and
    against the best by median the rank-sum p and A12) and OUT/report.md. The same
    command gives the same files.

    Exit codes: 0 done, 2 bad input.

    \b
    Examples:
      archipel experiment compare --problem mymodule:MyProblem --runs 10
      archipel experiment compare --problem dtlz2 --objectives 3 --algorithms nsga3,rvea
    """
    from archipel.experiment.compare import compare as run_compare
    from archipel.shared.problems.spec import build_problem

    spec = build_problem(scenario, problem_name, objectives, variables, problem_args)
    default = "dsnsga3,nsga3,rvea,grea" if spec.scenario is not None else "nsga3,rvea,grea"
    names = [a.strip().lower() for a in (algorithms or default).split(",") if a.strip()]
    unknown = [a for a in names if a not in ALGORITHMS]
    if unknown or not names:
        raise InputError(f"--algorithms: {unknown or names!r} not of {sorted(ALGORITHMS)}")
    n = population or spec.settings.population
    gens = generations if generations is not None else spec.settings.generations
    out = out or Path("results") / f"compare-{spec.label}"

    def said(row: dict[str, Any]) -> None:
        if not quiet:
            click.echo(f"{row['algorithm']} seed {row['seed']}: hv {row['hv']:.6f}", err=True)

    results = run_compare(spec, names, runs, n, gens, out, said)
    for a, s in results["hypervolume"].items():
        click.echo(f"{a:<8} hv mean {s['mean']:.6f} sd {s['sd']:.6f} median {s['median']:.6f}")
    if results["hypervolume_box"]["note"]:
        click.echo(results["hypervolume_box"]["note"])
    click.echo(f"best by median: {results['best_by_median']}; report: {out / 'report.md'}")
