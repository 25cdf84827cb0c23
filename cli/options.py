"""Click options shared by several commands: the bus session, the scenario argument, the
problem and the archipelago; and the option class that shows every default one way."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import click

from archipel.coordinator.topology import KINDS
from archipel.shared.bus.session import ZENOH_CONFIG_ENV
from archipel.shared.moea.nsga3 import ALGORITHMS
from archipel.shared.scenario.catalog import resolve_scenario

Decorator = Callable[[Callable[..., Any]], Callable[..., Any]]


class Option(click.Option):
    """A click option that shows a written default (``show_default="the scenario's"``) as
    ``[default: the scenario's]``, like a value, rather than in click's parentheses."""

    def get_help_extra(self, ctx: click.Context) -> Any:
        extra = super().get_help_extra(ctx)
        if isinstance(self.show_default, str):
            extra["default"] = self.show_default
        return extra


def option(*decls: str, **kw: Any) -> Decorator:
    """``click.option`` with :class:`Option`."""
    return click.option(*decls, cls=Option, **kw)


def flag(*decls: str, help: str) -> Decorator:  # noqa: A002 - click's name
    """An on/off flag, off unless given (its help says so)."""
    return option(*decls, is_flag=True, show_default="off", help=help)


verbose_option = option("--verbose", "-v", count=True, help="Log more (-v info, -vv debug).")

mode_option = option(
    "--mode",
    type=click.Choice(["peer", "client"]),
    default="peer",
    help="Zenoh session mode (client: through a router).",
)


def _set_zenoh_config(ctx: click.Context, param: click.Parameter, value: Path | None) -> Any:
    """Export the file for this process's sessions and the island processes it spawns."""
    if value is not None:
        os.environ[ZENOH_CONFIG_ENV] = str(value.resolve())
    return value


zenoh_config_option = option(
    "--zenoh-config",
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    default=None,
    expose_value=False,
    callback=_set_zenoh_config,
    is_eager=True,
    envvar=ZENOH_CONFIG_ENV,
    show_default="none",
    help="A zenoh JSON5 config file to start every session from (TLS, user/password, "
    "access control; see deploy/); the command line still sets mode and endpoints.",
)


def _scenario(ctx: click.Context, param: click.Parameter, value: str | None) -> Path | None:
    return None if value is None else resolve_scenario(value)


def scenario_argument(**kw: Any) -> Decorator:
    """The SCENARIO argument: a built-in name (``archipel scenarios``) or a TOML file."""
    return click.argument("scenario", metavar="SCENARIO", callback=_scenario, **kw)


def problem_options(f: Callable[..., Any]) -> Callable[..., Any]:
    """SCENARIO or a built-in --problem with --objectives and --variables."""
    opts = [
        scenario_argument(required=False),
        option(
            "--problem",
            "problem_name",
            metavar="NAME",
            help="A built-in problem instead of a scenario: dtlz1, dtlz2, dtlz3, dtlz4.",
        ),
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


def run_options(f: Callable[..., Any]) -> Callable[..., Any]:
    """Decorate a command with the problem, migration and termination options of a run."""
    opts = [
        problem_options,
        option(
            "--algorithm",
            metavar="NAME[,NAME...]",
            default="dsnsga3",
            help=f"One of {', '.join(sorted(ALGORITHMS))}; a comma-separated list gives the "
            "islands different algorithms (island i runs the (i mod k)-th).",
        ),
        population_option,
        generations_option,
        seed_option,
        pc_rule_option,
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
            type=click.IntRange(1, 1_000_000),
            default=10,
            help="Generations between emigrations.",
        ),
        option(
            "--migration-size",
            type=click.IntRange(0, 100_000),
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
            type=click.IntRange(1, 4096),
            default=2,
            help="Out-degree of the random topology.",
        ),
        option(
            "--front-every",
            type=click.IntRange(1, 1_000_000),
            default=10,
            help="Generations between the fronts an island sends the coordinator.",
        ),
        option(
            "--checkpoint-every",
            type=click.IntRange(0, 1_000_000),
            default=50,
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
        flag("--quiet", help="No progress display."),
    ]
    for o in reversed(opts):
        f = o(f)
    return f
