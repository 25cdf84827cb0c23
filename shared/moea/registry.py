"""The algorithms by name: the one module that knows every concrete algorithm."""

from __future__ import annotations

from archipel.shared.moea.base import Algorithm
from archipel.shared.moea.dsnsga3 import DSNSGA3
from archipel.shared.moea.grea import GrEA
from archipel.shared.moea.nsga3 import NSGA3
from archipel.shared.moea.rvea import RVEA
from archipel.shared.moea.segmented import SegmentedVariation
from archipel.shared.problems.base import Problem
from archipel.shared.scenario.model import AlgorithmSettings

ALGORITHMS: dict[str, type[Algorithm]] = {cls.name: cls for cls in (NSGA3, DSNSGA3, RVEA, GrEA)}
VARIATIONS = ("own", "dsnsga3")


def with_segmented_variation(cls: type[Algorithm]) -> type[Algorithm]:
    """``cls`` (its mating and survival) breeding with DSNSGA-III's variation."""
    if issubclass(cls, SegmentedVariation):
        return cls
    return type(f"{cls.__name__}Segmented", (SegmentedVariation, cls), {"name": cls.name})


def make_algorithm(
    name: str,
    problem: Problem,
    settings: AlgorithmSettings | None = None,
    population: int | None = None,
) -> Algorithm:
    """Build an algorithm by its CLI name; a baseline breeds with DSNSGA-III's variation
    when ``settings.variation`` is "dsnsga3"."""
    try:
        cls = ALGORITHMS[name]
    except KeyError:
        raise ValueError(f"unknown algorithm {name!r}; choose from {sorted(ALGORITHMS)}") from None
    if settings is not None and settings.variation == "dsnsga3":
        cls = with_segmented_variation(cls)
    return cls(problem, settings, population)
