"""The best known plan of the paper scenario: the yardstick of plan quality.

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

The ``contested`` scenario has no best known plan: no zero-threat feasible plan is known
there (DSNSGA-III with path shortening, N = 120, 1100 generations, ended seeds 1 and 2
without one), so its gap to a best known plan is not defined (NaN) and the report leaves
the section out. Its reference is ``reference/contested-least-threat-plan.json``, the
feasible plan of least threat archipel found: threat 2755.91, distance 10854.56 m (six
UAVs), time 65.08 s, coordination 112247.7, every constraint met, written by ``python
bench/best_plan.py --scenario scenarios/contested.toml --seed 2 --local-search shorten
--or-least-threat --out plan.json``. A run that reaches threat 0 there, or less threat than
it, has beaten it.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

PLAN = Path(__file__).parent / "reference" / "paper-best-known-plan.json"
LATTICE_PLAN = Path(__file__).parent / "reference" / "paper-lattice-plan.json"
LATTICE_DISTANCE = 3482.32  # the lattice search's plan, the yardstick before PLAN
CONTESTED_PLAN = Path(__file__).parent / "reference" / "contested-least-threat-plan.json"
CONTESTED_THREAT = 2755.91  # of CONTESTED_PLAN; its distance 10854.56 m
CONTESTED_DISTANCE = 10854.56
#: scenario name -> total distance (m) of its best known feasible zero-threat plan
BEST_KNOWN_DISTANCE = {"paper": 3392.51}


def best_known_distance(scenario_name: str) -> float:
    """The best known zero-threat feasible distance of a built-in scenario (NaN if none)."""
    return BEST_KNOWN_DISTANCE.get(scenario_name, math.nan)


def zero_threat_distance(F: np.ndarray, CV: np.ndarray, objective_names: tuple[str, ...]) -> float:
    """The least total distance among feasible solutions with threat exactly 0 (NaN if none);
    F in minimised units (distance and threat are minimised, so the same as reported)."""
    d = F[:, objective_names.index("distance")]
    ok = (CV <= 0.0) & (F[:, objective_names.index("threat")] == 0.0)
    return float(d[ok].min()) if ok.any() else math.nan
