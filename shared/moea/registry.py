"""The algorithms by name: the one module that knows every concrete algorithm."""

from __future__ import annotations

from archipel.shared.moea.base import Algorithm
from archipel.shared.moea.dsnsga3 import DSNSGA3
from archipel.shared.moea.grea import GrEA
from archipel.shared.moea.nsga3 import NSGA3
from archipel.shared.moea.rvea import RVEA
from archipel.shared.problems.base import Problem
from archipel.shared.scenario.model import AlgorithmSettings

ALGORITHMS: dict[str, type[Algorithm]] = {cls.name: cls for cls in (NSGA3, DSNSGA3, RVEA, GrEA)}


def make_algorithm(
    name: str,
    problem: Problem,
    settings: AlgorithmSettings | None = None,
    population: int | None = None,
) -> Algorithm:
    """Build an algorithm by its CLI name."""
    try:
        cls = ALGORITHMS[name]
    except KeyError:
        raise ValueError(f"unknown algorithm {name!r}; choose from {sorted(ALGORITHMS)}") from None
    return cls(problem, settings, population)
