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

or a JSON list of such objects: a result folder's best.json is one as it is (its
"best_for", "objectives", "violations", "cv" and "feasible" are read and ignored). TRAJ may
also be a plans file of `archipel plans` as it is (format "archipel-plans/1"): each
member's "grid" points and "speeds" are evaluated, and its "metric" points and decision
vector "x", when present, must agree with them (edit "grid" and drop the other two). Each
trajectory starts at its UAV's start and ends at the
common target; point j lies on the slice x = x_start + (x_target - x_start) j / n (to within
1e-6); y lies in space.y and the interior points' z in uavs.altitude. "speeds" (metric, in
uavs.speed_range) is required exactly when the scenario makes speeds decision variables.

Output, one object per input object or member (a list for a list or a plans file),
with the input's "best_for" and "row" first when it has them:

\b
    {"objectives": {"distance": .., "time": .., "threat": .., "coordination": ..},
     "violations": {"clearance": .., "length": .., "safety": .., "time_window": ..},
     "cv": .., "feasible": true|false}

coordination is reported positive (it is maximised); feasible means every violation is 0.
The objectives of best.json and of a plans file come back to within 1e-12 relative (the
sums over segments run in batches, and their last bit depends on how many plans are
evaluated together).

Exit codes: 0 done, 2 bad input (the message names the file and the JSON path).

\b
Examples:
  archipel evaluate paper plans.json
  archipel evaluate my-scenario.toml plans.json > result.json
  archipel evaluate paper results/solve/best.json
"""


@click.command(
    cls=Command, help=HELP, short_help="Objectives and violations of given trajectories."
)
@scenario_argument()
@click.argument("traj", type=click.Path(path_type=Path))
def evaluate(scenario: Path, traj: Path) -> None:
    """Print the evaluation of the plans in TRAJ on SCENARIO (see HELP)."""
    click.echo(json.dumps(evaluate_file(scenario, traj), indent=2))
