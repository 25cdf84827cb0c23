"""The frozen, validated scenario model: every number of docs/scenario.md is a field here.

Grid coordinates (x, y, z) as in the paper; the metric point is (hs*x, hs*y, z) with
hs = ``space.horizontal_scale``. Lengths, radii and speeds are metric.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Space:
    """Bounds of the mission space in grid coordinates, and the grid-to-metric scale."""

    x: tuple[float, float]
    y: tuple[float, float]
    z: tuple[float, float]
    horizontal_scale: float = 10.0


@dataclass(frozen=True)
class Peak:
    """A Gaussian hill: h * exp(-((x - x0)/s)^2 - ((y - y0)/s)^2), grid x/y, metric h."""

    x: float
    y: float
    height: float
    spread: float


@dataclass(frozen=True)
class Terrain:
    """H(x, y) = base + slope_x x + slope_y y + sum(peaks) [+ bilinear raster]. Metric z."""

    base: float = 0.0
    slope_x: float = 0.0
    slope_y: float = 0.0
    peaks: tuple[Peak, ...] = ()
    # Optional height grid, shape (nx, ny), over the whole space: raster[i, j] is the height
    # at x = x0 + i (x1 - x0)/(nx - 1), y = y0 + j (y1 - y0)/(ny - 1); read bilinearly.
    raster: np.ndarray | None = field(default=None, compare=False)
    raster_path: str | None = None


@dataclass(frozen=True)
class Radar:
    """A threat sphere: centre in grid coordinates, metric radius."""

    centre: tuple[float, float, float]
    radius: float


@dataclass(frozen=True)
class Weather:
    """An axis-aligned box in grid coordinates; speed is multiplied by speed_factor inside."""

    box_min: tuple[float, float, float]
    box_max: tuple[float, float, float]
    speed_factor: float = 1.0


@dataclass(frozen=True)
class UAVs:
    """The fleet: starts, common target, segment count, altitude band and speed."""

    starts: tuple[tuple[float, float, float], ...]
    target: tuple[float, float, float]
    segments: int = 50
    altitude: tuple[float, float] = (100.0, 600.0)
    speed: float = 200.0
    # When set, each segment's speed is a decision variable in this metric range.
    speed_range: tuple[float, float] | None = None

    @property
    def count(self) -> int:
        return len(self.starts)


@dataclass(frozen=True)
class Constraints:
    """Hard constraints of docs/scenario.md and the scales that sum them into CV."""

    clearance: float = 30.0
    clearance_samples: int = 10
    max_length: float = 3000.0
    safe_distance: float = 20.0
    time_window: tuple[float, float] = (5.0, 15.0)
    # CV = clearance/s0 + length/s1 + safety/s2 + time_window/s3
    cv_scales: tuple[float, float, float, float] = (30.0, 3000.0, 20.0, 15.0)


@dataclass(frozen=True)
class Indicators:
    """The fixed box used to normalise the hypervolume: reported values (coordination > 0)."""

    ideal: tuple[float, float, float, float]
    reference: tuple[float, float, float, float]


@dataclass(frozen=True)
class AlgorithmSettings:
    """DSNSGA-III / NSGA-III defaults (docs/scenario.md, paper Section 5); the CLI may override."""

    population: int = 100
    generations: int = 1100
    partitions: int = 6  # Das-Dennis p: 84 reference points for 4 objectives
    eta_c: float = 30.0
    eta_m: float = 20.0
    mutation_probability: float = 0.1  # the paper's 0.1 (DSNSGA-III)
    # "individual": a child is mutated with that probability, then each of its variables with
    # probability 1/n (pymoo's prob / prob_var); "variable": every variable with it.
    mutation_scope: str = "individual"
    pc_initial: float = 0.8
    pc_bounds: tuple[float, float] = (0.1, 1.0)
    pc_rule: str = "formula"  # "formula" (eqs. 11-14) or "prose"
    # formula (10)'s means: "normalised" (each objective by the population's own ideal and
    # nadir, as the paper writes it) or "raw" (the reported values)
    pc_means: str = "normalised"
    pc_scope: str = "local"  # "local" or "global" (island runs)
    # How DSNSGA-III's SBX treats an opened segment: "block" draws one spread factor per
    # segment and keeps each child on its own parent's side, so a child path stays smooth;
    # "variable" is pymoo's per-variable SBX (probability 0.5 per variable, random exchange).
    segment_sbx: str = "block"
    # DSNSGA-III's threat / non-threat segments; off, each UAV's path is one segment (pc2)
    segments: bool = True
    # the baselines' variation: "own" (NSGA-III's SBX on every pair, mutation 1/n, no
    # repair) or "dsnsga3" (DSNSGA-III's segmented crossover, mutation and repair)
    variation: str = "own"
    threat_radius_factor: float = 1.25
    repair: bool = True  # DSNSGA-III's repair (baselines: with variation = "dsnsga3" only)
    runs: int = 20  # independent runs per experiment (paper Section 5)
    rvea_alpha: float = 2.0  # RVEA baseline: penalty exponent alpha
    rvea_fr: float = 0.1  # RVEA baseline: reference-vector adaptation frequency
    grea_div: int = 10  # GrEA baseline: grid divisions (4 objectives)
    # "shorten": each generation, local_search_size of the N children are shortened copies of
    # elites (shared/moea/local_search.py); "off": the paper's algorithms unchanged.
    local_search: str = "off"
    local_search_size: int = 10


@dataclass(frozen=True)
class Scenario:
    """A whole problem instance, as loaded from a TOML file."""

    name: str
    space: Space
    uavs: UAVs
    terrain: Terrain
    radars: tuple[Radar, ...]
    weather: Weather | None
    constraints: Constraints
    indicators: Indicators
    algorithm: AlgorithmSettings = AlgorithmSettings()
    description: str = ""
    source: str | None = field(default=None, compare=False)  # the file it came from
