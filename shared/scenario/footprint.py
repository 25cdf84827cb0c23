"""How much memory a UAV scenario needs on one island, before anything is allocated.

:func:`uav_footprint` adds up the largest arrays :class:`~shared.problems.uav.UAVProblem`
and an algorithm allocate for a scenario and a population, by the scenario field that sizes
them (UAV pairs grow with the square of the UAV count; the clearance kernel with
``clearance_samples``; the evaluation workspace with segments x UAVs x N). The figures are
float64 array sizes; against tracemalloc's peak over construction and three DSNSGA-III
generations they were within 20% (paper, contested, 60 UAVs, 400 segments, N = 2000) or
above it (2.8x at 2000 samples, 1.6x with the raster at 1000).
"""

from __future__ import annotations

from archipel.shared.memory import population_bytes
from archipel.shared.scenario.model import Scenario

__all__ = ["uav_fields", "uav_footprint"]

F8 = 8
BANDS = 32  # the clearance envelope's y bands (shared.problems.uav._BANDS)
CHUNK = 4096  # segments per clearance chunk (shared.problems.uav._CHUNK)
SEGMENT_ARRAYS = 30  # (segment or point, UAV, N) buffers of one evaluation workspace
RASTER_COPIES = 3  # (UAV x segment, sample, ny) arrays alive while the raster is premixed


def uav_footprint(scenario: Scenario, population: int) -> dict[str, int]:
    """Bytes one island needs for ``scenario`` at ``population``, by the field that sizes
    them: ``uavs.starts`` (UAV pairs), ``uavs.segments`` (the evaluation workspace and the
    clearance envelope), ``constraints.clearance_samples`` (the clearance kernel and the
    raster premix) and ``algorithm.population`` (the population's arrays)."""
    u, c = scenario.uavs, scenario.constraints
    q, n, k, N = len(u.starts), int(u.segments), int(c.clearance_samples), int(population)
    peaks = len(scenario.terrain.peaks)
    pairs = q * (q - 1) // 2
    raster = scenario.terrain.raster
    ny = int(raster.shape[1]) if raster is not None and raster.ndim == 2 else 0
    n_var = q * (n - 1) * 2 + (q * n if u.speed_range is not None else 0)
    sizes = {
        # pair_dx2 and the four (n - 1, pairs, N) buffers of an evaluation
        "uavs.starts": (n - 1) * pairs * (1 + 4 * N) * F8,
        # (segment, UAV, N) buffers, radars' slabs and the envelope tables
        "uavs.segments": (
            (SEGMENT_ARRAYS + len(scenario.radars)) * (n + 1) * q * N + q * n * BANDS * (BANDS + 1)
        )
        * F8,
        # sample positions and each peak's exponents over them, the chunk scratch and the
        # raster premix (its gathers, differences and products are alive at once)
        "constraints.clearance_samples": (
            (2 + peaks) * n * q * k
            + (6 if ny else 2) * CHUNK * k
            + (q * n * k * (RASTER_COPIES * ny + 1) if ny else 0)
        )
        * F8,
        "algorithm.population": population_bytes(N, n_var),
    }
    return sizes


def uav_fields(scenario: Scenario, population: int) -> dict[str, str]:
    """What each field of :func:`uav_footprint` holds, for messages."""
    u, c = scenario.uavs, scenario.constraints
    q = len(u.starts)
    return {
        "uavs.starts": f"{q} UAVs",
        "uavs.segments": f"{u.segments} segments of {q} UAVs",
        "constraints.clearance_samples": f"{c.clearance_samples} samples",
        "algorithm.population": f"a population of {population}",
    }
