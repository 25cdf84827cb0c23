"""Click options of the commands that optimise (solve, run, coordinator): the problem, the
algorithm and the archipelago with its stopping rules."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import click

from archipel.cli.options import flag, option, problem_arg_option, quiet_option, scenario_argument
from archipel.coordinator.commands import SET_RANGES
from archipel.coordinator.topology import KINDS
from archipel.shared.moea.registry import ALGORITHMS


def problem_options(f: Callable[..., Any]) -> Callable[..., Any]:
    """SCENARIO, a built-in --problem with --objectives and --variables, or a problem of the
    user's own, --problem MODULE:ATTR with --problem-arg."""
    opts = [
        scenario_argument(required=False),
        option(
            "--problem",
            "problem_name",
            metavar="NAME|MODULE:ATTR",
            help="A problem instead of a scenario: a built-in one (dtlz1, dtlz2, dtlz3, "
            "dtlz4) or your own, MODULE:ATTR (an instance, class or factory in an importable "
            "module; docs/problems.md).",
        ),
        problem_arg_option,
        option(
            "--objectives",
            type=click.IntRange(2, 30),
            default=None,
            show_default="4",
            help="Objectives of a built-in problem.",
        ),
        option(
            "--variables",
            type=click.IntRange(1, 10_000),
            default=None,
            show_default="M + k - 1",
            help="Variables of a built-in problem.",
        ),
    ]
    for o in reversed(opts):
        f = o(f)
    return f


population_option = option(
    "--population",
    type=click.IntRange(4, 100_000),
    default=None,
    show_default="the scenario's, 100",
    help="Population size N (per island).",
)
generations_option = option(
    "--generations",
    type=click.IntRange(0, 10_000_000),
    default=None,
    show_default="the scenario's, 1100",
    help="Generations (per island).",
)
seed_option = option(
    "--seed",
    type=click.IntRange(0, 2**63 - 1),
    default=1,
    help="Root seed: the same seed gives the same results.",
)
pc_rule_option = option(
    "--pc-rule",
    type=click.Choice(["formula", "prose"]),
    default=None,
    show_default="the scenario's, formula",
    help="DSNSGA-III dynamic crossover rule.",
)
local_search_option = option(
    "--local-search",
    type=click.Choice(["off", "shorten"]),
    default=None,
    show_default="the scenario's, off",
    help="Path shortening of a few elites each generation, inside the N evaluations "
    "(UAV scenarios; docs/decisions.md).",
)
pc_means_option = option(
    "--pc-means",
    type=click.Choice(["normalised", "raw"]),
    default=None,
    show_default="the scenario's, normalised",
    help="DSNSGA-III formula (10): average the population's objectives normalised by its "
    "own ideal and nadir (normalised) or the reported values (raw).",
)


def run_options(f: Callable[..., Any]) -> Callable[..., Any]:
    """Decorate a command with the problem, migration and termination options of a run."""
    opts = [
        problem_options,
        option(
            "--algorithm",
            metavar="NAME[,NAME...]",
            default=None,
            show_default="dsnsga3; nsga3 for --problem MODULE:ATTR",
            help=f"One of {', '.join(sorted(ALGORITHMS))}; a comma-separated list gives the "
            "islands different algorithms (island i runs the (i mod k)-th).",
        ),
        population_option,
        generations_option,
        seed_option,
        pc_rule_option,
        local_search_option,
        pc_means_option,
        option(
            "--pc-scope",
            type=click.Choice(["local", "global"]),
            default=None,
            show_default="the scenario's, local",
            help="Dynamic crossover from this island's means (local) or all islands' "
            "population-weighted means (global).",
        ),
        option(
            "--migration-interval",
            type=click.IntRange(*SET_RANGES["migration_interval"]),
            default=10,
            help="Generations between emigrations.",
        ),
        option(
            "--migration-size",
            type=click.IntRange(*SET_RANGES["migration_size"]),
            default=5,
            help="Migrants per batch (0: no migration).",
        ),
        option(
            "--topology",
            type=click.Choice(list(KINDS)),
            default="ring",
            help="Migration topology over the current islands.",
        ),
        option(
            "--migration-mode",
            type=click.Choice(["async", "sync"]),
            default="async",
            help="async: an island uses the migrants that have arrived; sync: epoch "
            "barriers, it waits for every in-neighbour's batch (reproducible from the seed).",
        ),
        option(
            "--k",
            type=click.IntRange(*SET_RANGES["k"]),
            default=2,
            help="Out-degree of the random topology.",
        ),
        option(
            "--front-every",
            type=click.IntRange(*SET_RANGES["front_every"]),
            default=10,
            help="Generations between the fronts an island sends the coordinator.",
        ),
        option(
            "--checkpoint-every",
            type=click.IntRange(*SET_RANGES["checkpoint_every"]),
            default=250,
            help="Generations between island checkpoints (0: on request only).",
        ),
        option(
            "--archive-size",
            type=click.IntRange(1, 10_000_000),
            default=None,
            show_default="population x islands, >= 200",
            help="Capacity of the merged archive.",
        ),
        option(
            "--max-evaluations",
            type=click.IntRange(1, 2**62),
            default=None,
            show_default="no limit",
            help="Stop when all islands together made this many evaluations.",
        ),
        option(
            "--wall-time",
            type=click.FloatRange(0, None, min_open=True),
            default=None,
            show_default="no limit",
            help="Stop after this many seconds.",
        ),
        option(
            "--hv-window",
            type=click.IntRange(1, 10_000_000),
            default=None,
            show_default="off",
            help="Stop when the merged hypervolume gains less than --hv-threshold over this "
            "many generations (of the slowest island).",
        ),
        option(
            "--hv-threshold",
            type=click.FloatRange(0, None),
            default=1e-4,
            help="Relative hypervolume gain for --hv-window.",
        ),
        option(
            "-o",
            "--out",
            type=click.Path(file_okay=False, path_type=Path),
            default=None,
            show_default="results/run-<problem>-<algorithm>-i<islands>-s<seed>",
            help="Result folder.",
        ),
        option(
            "--record",
            "record_path",
            type=click.Path(dir_okay=False, path_type=Path),
            default=None,
            show_default="<out>/bus.mcap",
            help="Record the whole bus into this MCAP file.",
        ),
        flag("--no-record", help="Do not record the bus (no bus.mcap)."),
        flag(
            "--force",
            help="Write into a --out (or --record) that holds a finished run's summary or "
            "log, overwriting it.",
        ),
        quiet_option("No progress display."),
    ]
    for o in reversed(opts):
        f = o(f)
    return f
