"""The shortest feasible zero-threat plan one solve reaches, as a plan file for `archipel
evaluate` (and the candidate for a new best known plan, experiment/best_known.py).

Runs ``island.solve.solve`` (``archipel solve``'s island 0) with the scenario's settings
(``--local-search shorten`` to switch path shortening on), takes the final population's
feasible zero-threat member of least distance and writes ``{"trajectories": ...}`` to
``--out``, printing its distance and its ratio to the best known plan.

Example: ``python bench/best_plan.py --seed 2 --local-search shorten --out plan.json``, then
``archipel evaluate paper plan.json``.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from _common import PAPER  # noqa: E402

from archipel.experiment.best_known import best_known_distance  # noqa: E402
from archipel.island.solve import solve  # noqa: E402
from archipel.shared.moea.registry import make_algorithm  # noqa: E402
from archipel.shared.problems.uav import UAVProblem  # noqa: E402
from archipel.shared.scenario import load_scenario  # noqa: E402


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    ap.add_argument("--scenario", default=str(PAPER), help="scenario TOML [paper.toml]")
    ap.add_argument("--algorithm", default="dsnsga3", help="[dsnsga3]")
    ap.add_argument("--seed", type=int, default=1, help="[1]")
    ap.add_argument("-g", "--generations", type=int, default=None, help="[the scenario's]")
    ap.add_argument("--local-search", choices=("off", "shorten"), default=None)
    ap.add_argument("--out", required=True, help="plan file to write (JSON)")
    ap.add_argument(
        "--or-least-threat",
        action="store_true",
        help="without a feasible zero-threat plan, write the feasible plan of least threat "
        "(the shortest of those) instead of failing",
    )
    args = ap.parse_args(argv)
    scenario = load_scenario(args.scenario)
    settings = scenario.algorithm
    if args.local_search is not None:
        settings = dataclasses.replace(settings, local_search=args.local_search)
    gens = args.generations or settings.generations
    settings = dataclasses.replace(settings, generations=gens)
    problem = UAVProblem(scenario)
    algo = make_algorithm(args.algorithm, problem, settings)
    pop = solve(algo, gens, args.seed).state.pop
    names = problem.objective_names
    dist, threat = pop.F[:, names.index("distance")], pop.F[:, names.index("threat")]
    ok = np.flatnonzero(pop.feasible & (threat == 0.0))
    feas = np.flatnonzero(pop.feasible)
    if not ok.size and args.or_least_threat and feas.size:
        ok = feas[threat[feas] == threat[feas].min()]
    if not ok.size:
        least = (
            f"; least threat of a feasible member {threat[feas].min():.6g}"
            if feas.size
            else "; no feasible member"
        )
        print(
            f"best_plan.py: no feasible zero-threat plan in the final population{least}",
            file=sys.stderr,
        )
        sys.exit(1)
    i = ok[np.argmin(dist[ok])]
    Path(args.out).write_text(json.dumps(problem.describe(pop.X[i])) + "\n")
    best = best_known_distance(scenario.name)
    print(
        f"{args.algorithm} seed {args.seed}, local_search {settings.local_search}: distance "
        f"{dist[i]:.2f}, threat {threat[i]:.6g}, ratio to the best known {dist[i] / best:.4f}; "
        f"plan in {args.out}"
    )


if __name__ == "__main__":
    main()
