"""`archipel plans`: the trajectories of a result folder's front members as one JSON file."""

from __future__ import annotations

import sys
from pathlib import Path

import click

from archipel.cli.errors import Command
from archipel.cli.options import flag, option, quiet_option
from archipel.shared.errors import InputError
from archipel.shared.problems.uav import OBJECTIVE_NAMES

HELP = """Write the trajectories of front members of RUN_DIR to --out as JSON.

RUN_DIR is a result folder of `archipel solve`, `run` or `coordinator` on a UAV scenario
(its front.csv; the scenario is the file its summary.json names, or --scenario). Rows are
those of front.csv, from 0 (the line after the header). The whole front is re-evaluated
first: when the scenario no longer gives front.csv's objectives (to 1e-9 relative) nothing
is written.

Choose the members with one of --rows, --all (the default) or --best.

The file (format "archipel-plans/1"; docs/commands.md gives every key):

\b
    {"format": "archipel-plans/1", "run_dir": .., "problem": "uav:paper",
     "scenario": .., "front_size": .., "objectives": [..], "maximised": [..],
     "uavs": q, "segments": n, "horizontal_scale": hs, "speed_variables": ..,
     "members": [{"row": .., "best_for": .. (with --best),
                  "objectives": {"distance": .., ..}, "cv": .., "feasible": ..,
                  "uavs": [{"uav": 0, "grid": [[x, y, z], .. n+1 points],
                            "metric": [[hs x, hs y, z], ..],
                            "speeds": [v, .. n] (variable speeds only)}, ..],
                  "x": [.. the decision vector, front.csv's x0..]}, ..]}

`archipel evaluate SCENARIO plans.json` reads the file back and gives the same objectives
(to within 1e-12 relative).

Exit codes: 0 done, 2 bad input (a missing folder, a row out of range, another scenario).

\b
Examples:
  archipel plans results/solve --best distance --out best-distance.json
  archipel plans results/run --rows 0,5,7 --out plans.json
  archipel plans results/solve --all --out - | jq '.members[0].uavs[0].metric'
  archipel plans results/old --scenario my-scenario.toml --all --out plans.json
"""


def _scenario(ctx: click.Context, param: click.Parameter, value: str | None) -> Path | None:
    from archipel.shared.scenario.catalog import resolve_scenario

    return None if value is None else resolve_scenario(value)


@click.command(cls=Command, help=HELP, short_help="Trajectories of front members as JSON.")
@click.argument("run_dir", type=click.Path(path_type=Path))
@option("--rows", default=None, help="Rows of front.csv, from 0, separated by commas: 0,5,7.")
@flag(
    "--all",
    "all_rows",
    help="Every member of the front (the default without --rows or --best).",
)
@option(
    "--best",
    type=click.Choice(OBJECTIVE_NAMES),
    default=None,
    help="The member best in this objective (feasible first: the one of best.json).",
)
@option(
    "--scenario",
    metavar="SCENARIO",
    callback=_scenario,
    default=None,
    show_default="the one summary.json names",
    help="The run's scenario: a built-in name or a TOML file.",
)
@option(
    "-o",
    "--out",
    type=click.Path(dir_okay=False, allow_dash=True, path_type=Path),
    required=True,
    help="The plans file to write; - for stdout.",
)
@quiet_option("No line saying what was written.")
def plans(
    run_dir: Path,
    rows: str | None,
    all_rows: bool,
    best: str | None,
    scenario: Path | None,
    out: Path,
    quiet: bool,
) -> None:
    """Write the plans of RUN_DIR's front members to --out (see HELP)."""
    from archipel.shared.atomic import write_text
    from archipel.shared.run_plans import (
        load_run_front,
        parse_rows,
        plans_document,
        plans_text,
        select,
    )

    given = [n for n, v in (("--rows", rows), ("--all", all_rows), ("--best", best)) if v]
    if len(given) > 1:
        raise InputError(f"give one of --rows, --all and --best, not {' and '.join(given)}")
    wanted = parse_rows(rows) if rows is not None else None
    front = load_run_front(run_dir, scenario)
    chosen = select(front, wanted, best)
    text = plans_text(plans_document(front, chosen))
    if str(out) == "-":
        sys.stdout.write(text)
        return
    try:
        write_text(out, text)
    except OSError as exc:
        raise InputError(f"--out {out}: cannot write: {exc.strerror or exc}") from None
    if not quiet:
        listed = f" (rows {', '.join(str(r) for r, _ in chosen)})" if len(chosen) <= 10 else ""
        click.echo(f"{out}: {len(chosen)} of the {len(front)} front members of {run_dir}{listed}")
