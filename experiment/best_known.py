"""The best known plans of the paper and contested scenarios: the yardstick of plan quality.

``reference/paper-best-known-plan.json`` (three UAVs, 51 grid points each, ``archipel
evaluate``'s input) is feasible, has threat 0 and total distance 3392.51 m (coordination
23999.3) on ``scenarios/paper.toml``. archipel found it: DSNSGA-III with path shortening,
seed 8, N = 100, 1100 generations, written by ``python bench/best_plan.py --seed 8
--local-search shorten --out plan.json``. The plan it replaced, ``reference/
paper-lattice-plan.json`` (3482.32 m, threat 0, coordination 23056.3), came from an
exhaustive dynamic-programming search over a lattice of the decision space: y in steps of 1
grid unit, z in steps of 10 m, at most 3 grid units and 50 m of change per segment; one UAV
at a time, each keeping the safety distance from those planned before it, every order of the
three tried. They are for measuring only: nothing seeds a run with them or reads them while
optimising.

The ``contested`` scenario's best known plan is ``reference/contested-lattice-plan.json``:
feasible, threat 0, total distance 7671.72 m (six UAVs; time 57.00 s, coordination
204278.4), from the same kind of lattice search on a coarser lattice with larger moves (y
in steps of 2 grid units, z of 20 m, at most 10 units and 160 m a segment; threat first,
then distance; each UAV one speed, putting its time in the middle of the window; 13 of the
720 orders tried in the 1200 s given, the best 0, 2, 1, 4, 5, 3), written by ``python
bench/lattice_plan.py --scenario scenarios/contested.toml --y-step 2 --z-step 20
--max-dy 10 --max-dz 160 --seconds 1200 --out plan.json``. On the paper's lattice (1 unit,
10 m, at most 3 units and 50 m) no zero-threat plan exists: UAV 0 alone has threat 146.57
at least (its start is 24 m outside the radar at [25, 15, 340]), 177.05 in every order
tried with the others; with up to 10 units and 150 m a segment for UAV 0 alone it is 0.
So zero-threat feasible plans exist on ``contested``; DSNSGA-III with path shortening
(N = 120, 1100 generations) found none on seeds 1 and 2:
``reference/contested-least-threat-plan.json`` is the feasible plan of least threat it
found, threat 2755.91, distance 10854.56 m (six UAVs), time 65.08 s, coordination
112247.7, written by ``python bench/best_plan.py --scenario scenarios/contested.toml
--seed 2 --local-search shorten --or-least-threat --out plan.json``.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

PLAN = Path(__file__).parent / "reference" / "paper-best-known-plan.json"
LATTICE_PLAN = Path(__file__).parent / "reference" / "paper-lattice-plan.json"
LATTICE_DISTANCE = 3482.32  # the lattice search's plan, the yardstick before PLAN
CONTESTED_PLAN = Path(__file__).parent / "reference" / "contested-least-threat-plan.json"
CONTESTED_LATTICE_PLAN = Path(__file__).parent / "reference" / "contested-lattice-plan.json"
CONTESTED_THREAT = 2755.91  # of CONTESTED_PLAN; its distance 10854.56 m
CONTESTED_DISTANCE = 10854.56
#: scenario name -> total distance (m) of its best known feasible zero-threat plan
BEST_KNOWN_DISTANCE = {"paper": 3392.51, "contested": 7671.72}


def best_known_distance(scenario_name: str) -> float:
    """The best known zero-threat feasible distance of a built-in scenario (NaN if none)."""
    return BEST_KNOWN_DISTANCE.get(scenario_name, math.nan)


def zero_threat_distance(F: np.ndarray, CV: np.ndarray, objective_names: tuple[str, ...]) -> float:
    """The least total distance among feasible solutions with threat exactly 0 (NaN if none);
    F in minimised units (distance and threat are minimised, so the same as reported)."""
    d = F[:, objective_names.index("distance")]
    ok = (CV <= 0.0) & (F[:, objective_names.index("threat")] == 0.0)
    return float(d[ok].min()) if ok.any() else math.nan
