"""Generate ``contested_terrain.npy`` and check that ``contested.toml`` is solvable.

The terrain is deterministic (fixed numpy Generator seed): a low-frequency sinusoidal swell, a
north-south ridge at x ~ 32 with a pass near y = 58, and seeded Gaussian hills. Grid (101, 101):
``H[i, j]`` is the metric height at grid x = i, y = j over [0, 100] x [0, 100].

The check builds an explicit witness trajectory for every UAV (straight in plan view, a
constant cruise altitude per UAV, stacked 40 m apart so they are separated at the shared
target) with one constant speed per UAV, and evaluates every constraint of docs/scenario.md
on it: clearance on bilinear terrain, length, pairwise safety, time window (weather halves speed).

Run it from anywhere: ``python scripts/make_contested_terrain.py [--check]``.
"""

from __future__ import annotations

import argparse
import itertools
import math
import tomllib
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
RASTER = ROOT / "scenarios" / "contested_terrain.npy"
SCENARIO = ROOT / "scenarios" / "contested.toml"
SEED = 20220607
SHAPE = (101, 101)


def make_terrain(seed: int = SEED) -> np.ndarray:
    """The (101, 101) float64 height grid (metric), a pure function of ``seed``."""
    rng = np.random.default_rng(seed)
    x, y = np.meshgrid(np.linspace(0, 100, SHAPE[0]), np.linspace(0, 100, SHAPE[1]), indexing="ij")
    swell = 40 + 25 * (1 + np.sin(2 * np.pi * x / 45 + 1.3 * np.sin(2 * np.pi * y / 110)))
    crest = 32 + 4 * np.sin(2 * np.pi * y / 70)
    ridge = 230 * np.exp(-(((x - crest) / 4.5) ** 2)) * (1 - 0.85 * np.exp(-(((y - 58) / 7) ** 2)))
    hills = np.zeros(SHAPE)
    for _ in range(8):
        cx, cy = rng.uniform(15, 88), rng.uniform(5, 95)
        height, spread = rng.uniform(80, 260), rng.uniform(4, 9)
        hills += height * np.exp(-(((x - cx) / spread) ** 2) - (((y - cy) / spread) ** 2))
    return swell + ridge + hills


def bilinear(grid: np.ndarray, space: dict, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Bilinear read of ``grid`` at grid coordinates (x, y) (the model's raster convention)."""
    (x0, x1), (y0, y1) = space["x"], space["y"]
    nx, ny = grid.shape
    u = np.clip((np.asarray(x) - x0) / (x1 - x0) * (nx - 1), 0, nx - 1)
    v = np.clip((np.asarray(y) - y0) / (y1 - y0) * (ny - 1), 0, ny - 1)
    i, j = np.minimum(u.astype(int), nx - 2), np.minimum(v.astype(int), ny - 2)
    fu, fv = u - i, v - j
    return (
        grid[i, j] * (1 - fu) * (1 - fv)
        + grid[i + 1, j] * fu * (1 - fv)
        + grid[i, j + 1] * (1 - fu) * fv
        + grid[i + 1, j + 1] * fu * fv
    )


def check(scenario_path: Path = SCENARIO) -> dict:
    """Feasibility numbers of the scenario; raises AssertionError if the witness fails."""
    sc = tomllib.loads(scenario_path.read_text())
    grid = np.load(scenario_path.parent / sc["terrain"]["raster"])
    sp, u, c, w = sc["space"], sc["uavs"], sc["constraints"], sc["weather"]
    hs = sp["horizontal_scale"]
    metric = np.array([hs, hs, 1.0])
    starts, target = np.array(u["starts"], float), np.array(u["target"], float)
    q, n = len(starts), u["segments"]
    vmin, vmax = u["speed_range"]
    factor = w["speed_factor"]
    lo, hi = c["time_window"]
    band = u["altitude"]
    report: dict = {"uavs": q}

    def ground(p: np.ndarray) -> np.ndarray:
        return bilinear(grid, sp, p[..., 0], p[..., 1])

    straight = np.linalg.norm((target - starts) * metric, axis=1)
    report["straight"] = straight.round(1).tolist()
    report["start_clearance"] = (starts[:, 2] - ground(starts)).round(1).tolist()
    report["target_clearance"] = round(float(target[2] - ground(target)), 1)
    gaps = [
        np.linalg.norm((starts[a] - starts[b]) * metric)
        for a, b in itertools.combinations(range(q), 2)
    ]
    report["min_start_gap"] = round(float(min(gaps)), 1)
    assert min(gaps) >= c["safe_distance"], "starts closer than safe_distance"
    assert min(report["start_clearance"]) >= c["clearance"], "a start is below clearance"
    assert report["target_clearance"] >= c["clearance"], "the target is below clearance"

    # Witness: straight in plan, cruise altitude above the highest terrain under all the routes.
    t = np.arange(n + 1) / n
    plan = starts[:, None, :] + (target - starts)[:, None, :] * t[None, :, None]  # (q, n+1, 3)
    fine = np.linspace(0, 1, 2001)
    xy = starts[:, None, :2] + (target - starts)[:, None, :2] * fine[None, :, None]
    top = float(bilinear(grid, sp, xy[..., 0], xy[..., 1]).max())
    cruise = math.ceil(top + c["clearance"] + 20) + 40 * np.arange(q)
    report["cruise"] = cruise.tolist()
    assert band[0] <= cruise.min() and cruise.max() <= band[1], "cruise outside altitude band"
    pts = plan.copy()
    pts[:, 1:n, 2] = cruise[:, None]

    k = c["clearance_samples"]
    a, b = pts[:, :-1, :], pts[:, 1:, :]
    frac = (np.arange(1, k + 1) / k)[None, None, :, None]
    samples = a[:, :, None, :] + frac * (b - a)[:, :, None, :]
    margin = samples[..., 2] - ground(samples) - c["clearance"]
    report["clearance_margin"] = round(float(margin.min()), 1)
    assert margin.min() >= 0, "witness hits the terrain"

    seg = np.linalg.norm((b - a) * metric, axis=2)  # (q, n)
    length = seg.sum(axis=1)
    report["witness_length"] = length.round(1).tolist()
    assert length.max() <= c["max_length"], "witness too long"

    pair = [
        np.linalg.norm((pts[i, 1:n] - pts[j, 1:n]) * metric, axis=1).min()
        for i, j in itertools.combinations(range(q), 2)
    ]
    report["min_pair_distance"] = round(float(min(pair)), 1)
    assert min(pair) >= c["safe_distance"], "witness UAVs too close"

    mid = (a + b) / 2
    inside = np.all((mid >= np.array(w["box_min"])) & (mid <= np.array(w["box_max"])), axis=2)
    slow = np.where(inside, factor, 1.0)
    effort = (seg / slow).sum(axis=1)  # time = effort / v at constant speed v
    report["witness_time_range"] = [
        [round(float(e / vmax), 2), round(float(e / vmin), 2)] for e in effort
    ]
    speed = np.clip(effort / ((lo + hi) / 2), vmin, vmax)
    times = effort / speed
    report["witness_speed"] = speed.round(1).tolist()
    report["witness_time"] = times.round(2).tolist()
    assert np.all((lo <= times) & (times <= hi)), "witness misses the time window"
    straight_fast = straight / vmax
    report["straight_fastest_time"] = straight_fast.round(2).tolist()
    report["slowest_max_length_time"] = round(c["max_length"] / (vmin * min(1.0, factor)), 1)
    return report


def main() -> None:
    """Write the raster (unless ``--check``), then print the feasibility report."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="only check, do not write")
    args = parser.parse_args()
    if not args.check:
        np.save(RASTER, make_terrain())
        print(f"wrote {RASTER.relative_to(ROOT)}")
    for key, value in check().items():
        print(f"{key}: {value}")


if __name__ == "__main__":
    main()
