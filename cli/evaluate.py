"""`archipel evaluate`: the objectives and constraint violations of given trajectories."""

from __future__ import annotations

import json
from pathlib import Path

import click

from archipel.cli.errors import Command
from archipel.cli.options import scenario_argument
from archipel.shared.problems.uav_plans import evaluate_file

HELP = """Evaluate trajectories on SCENARIO; print objectives and violations as JSON.

SCENARIO is a built-in name (see `archipel scenarios`) or a TOML file.

TRAJ is a JSON file in grid coordinates, one object

\b
    {"trajectories": [[[x, y, z], ... n+1 points], ... one list per UAV],
     "speeds": [[v, ... n per UAV], ...]}

or a JSON list of such objects. Each trajectory starts at its UAV's start and ends at the
common target; point j lies on the slice x = x_start + (x_target - x_start) j / n (to within
1e-6); y lies in space.y and the interior points' z in uavs.altitude. "speeds" (metric, in
uavs.speed_range) is required exactly when the scenario makes speeds decision variables.

Output, one object per input object (a list for a list):

\b
    {"objectives": {"distance": .., "time": .., "threat": .., "coordination": ..},
     "violations": {"clearance": .., "length": .., "safety": .., "time_window": ..},
     "cv": .., "feasible": true|false}

coordination is reported positive (it is maximised); feasible means every violation is 0.

Exit codes: 0 done, 2 bad input (the message names the file and the JSON path).

\b
Examples:
  archipel evaluate paper plans.json
  archipel evaluate my-scenario.toml plans.json > result.json
"""


@click.command(
    cls=Command, help=HELP, short_help="Objectives and violations of given trajectories."
)
@scenario_argument()
@click.argument("traj", type=click.Path(path_type=Path))
def evaluate(scenario: Path, traj: Path) -> None:
    """Print the evaluation of the plans in TRAJ on SCENARIO (see HELP)."""
    click.echo(json.dumps(evaluate_file(scenario, traj), indent=2))
