"""Benchmark: UAVProblem.evaluate on a scenario (default the paper's), N = 100, one core.

Two populations: uniformly random inside the bounds, and a 'realistic' one (the straight
start-target lines plus noise, lifted to hug the terrain, the kind an optimiser holds after a
few generations). Prints the median and min time per call and the cost per clearance sample.
Run pinned to one core, e.g. ``taskset -c 0 python bench/bench_evaluate.py``.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # one core (before numpy loads BLAS)

from archipel.shared.problems.uav import UAVProblem  # noqa: E402
from archipel.shared.scenario import load_scenario  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def random_population(problem: UAVProblem, n: int, rng: np.random.Generator) -> np.ndarray:
    """Uniform inside the variable bounds."""
    return rng.uniform(problem.xl, problem.xu, size=(n, problem.n_var))


def realistic_population(problem: UAVProblem, n: int, rng: np.random.Generator) -> np.ndarray:
    """Straight lines plus noise in y, z at 0..80 m above the clearance floor (within bounds)."""
    sc = problem.scenario
    q, nseg = problem.q, problem.n
    f = np.arange(nseg + 1) / nseg
    s, t = problem.starts, problem.target
    y = s[:, 1:2] + (t[1] - s[:, 1:2]) * f + rng.normal(0.0, 3.0, (n, q, nseg + 1))
    y = np.clip(y, *sc.space.y)
    line_z = s[:, 2:3] + (t[2] - s[:, 2:3]) * f
    floor = problem.terrain(problem.slice_x, y) + sc.constraints.clearance
    z = np.maximum(line_z, floor) + rng.uniform(0.0, 80.0, (n, q, nseg + 1))
    z = np.clip(z, *sc.uavs.altitude)
    pts = np.empty((n, q, nseg + 1, 3))
    pts[..., 0], pts[..., 1], pts[..., 2] = problem.slice_x, y, z
    speeds = None
    if problem.has_speeds:
        lo, hi = sc.uavs.speed_range  # type: ignore[misc]
        speeds = rng.uniform(lo, hi, (n, q, nseg))
    return problem.encode(pts, speeds)


def bench(
    problem: UAVProblem, X: np.ndarray, repeats: int, cold: bool = False
) -> tuple[float, float]:
    """Median and min wall time of evaluate(X) in ms (after a warm-up call).

    ``cold`` rewrites a 32 MB buffer before each call, as the rest of a generation would, so
    the evaluation starts with none of its data in the CPU caches.
    """
    problem.evaluate(X)
    scratch = np.zeros(4 << 20) if cold else None
    times = []
    for _ in range(repeats):
        if scratch is not None:
            scratch += 1.0
        t0 = time.perf_counter()
        problem.evaluate(X)
        times.append(time.perf_counter() - t0)
    return float(np.median(times)) * 1e3, float(np.min(times)) * 1e3


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario", nargs="?", default=str(ROOT / "scenarios" / "paper.toml"))
    ap.add_argument("-n", "--population", type=int, default=100)
    ap.add_argument("-r", "--repeats", type=int, default=300)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--cold", action="store_true", help="evict the caches before each call")
    args = ap.parse_args()
    problem = UAVProblem(load_scenario(args.scenario))
    rng = np.random.default_rng(args.seed)
    samples = args.population * problem.q * problem.n * problem.K
    print(
        f"scenario {problem.scenario.name}: N = {args.population}, {problem.q} UAVs, "
        f"{problem.n} segments, {samples} clearance samples x {problem.P} peaks"
        + (" + raster" if problem.terrain.has_raster else "")
        + (", cold caches" if args.cold else "")
    )
    for label, make in (("random", random_population), ("realistic", realistic_population)):
        X = make(problem, args.population, rng)
        med, best = bench(problem, X, args.repeats, args.cold)
        print(
            f"  {label:<10} median {med:6.3f} ms   min {best:6.3f} ms   "
            f"{med * 1e6 / samples:5.2f} ns/sample (median)"
        )


if __name__ == "__main__":
    main()
