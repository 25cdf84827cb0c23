"""Path shortening, a memetic step for UAV plans: a few elites' paths pulled taut each generation.

Each generation (``local_search = "shorten"``) ``local_search_size`` of the N children are
replaced by shortened copies of elites, so a generation still costs N evaluations and the
budget is the paper's. The copies join the survival pool like any child: survival alone
decides whether they stay. One copy: for a random UAV (or, with probability 1/2, every UAV)
and a random window of interior points, either the points are pulled towards the straight
line between the window's ends (a weight in (0, 1]; 1 is a shortcut) or smoothed towards the
midpoint of their neighbours (a few Jacobi sweeps); then every point is lifted above the
terrain plus the clearance (checked at the points and inside each segment), pushed out of
the radar spheres, and clipped to the bounds. Elites: half of the copies come from the
feasible zero-threat members of least distance (the best first), half from feasible members
drawn uniformly (the least-CV members while none is feasible). Every random number comes
from the state's generator, in the order :func:`shorten` states, so a seed reproduces a run.
"""

from __future__ import annotations

import numpy as np

from archipel.shared.moea.population import Population
from archipel.shared.problems.base import Problem

MODES = ("off", "shorten")
SWEEPS = 8  # most Jacobi sweeps of one smoothing move
LIFT_MARGIN = 0.5  # metres above terrain + clearance a lifted point is put
RADAR_MARGIN = 1.02  # radar radii a pushed point is put from the centre


def check_problem(problem: Problem) -> None:
    """ValueError unless ``problem`` has the UAV layout the step needs (waypoints, terrain)."""
    if not all(hasattr(problem, a) for a in ("waypoints", "terrain", "slice_x", "starts")):
        raise ValueError(
            f"local_search = 'shorten' needs a UAV scenario; {problem.name} has no paths"
        )


def pick_elites(pop: Population, problem: Problem, k: int, rng: np.random.Generator) -> np.ndarray:
    """k row indices of ``pop``: ceil(k/2) by least distance among feasible zero-threat
    members (cycling when fewer), the rest uniform among feasible ones.
    Draws: k // 2 integers (``rng.integers``)."""
    names = problem.objective_names
    dist, threat = pop.F[:, names.index("distance")], pop.F[:, names.index("threat")]
    feasible = np.flatnonzero(pop.feasible)
    if feasible.size == 0:
        feasible = np.argsort(pop.CV, kind="stable")[: max(1, k)]
    zero = feasible[threat[feasible] == 0.0]
    ranked = zero if zero.size else feasible
    ranked = ranked[np.argsort(dist[ranked], kind="stable")]
    head = ranked[np.arange((k + 1) // 2) % ranked.size]
    tail = feasible[rng.integers(0, feasible.size, k // 2)]
    return np.concatenate([head, tail]).astype(np.intp)


def _lift(problem: Problem, Y: np.ndarray, Z: np.ndarray, x: np.ndarray) -> None:
    """Raise interior points (in place) so points and segment checks clear the terrain."""
    clear = float(problem.clearance) + LIFT_MARGIN
    zmax = float(problem.xu[1])
    inner = slice(1, -1)
    floor = problem.terrain(x[:, 1:-1], Y[..., inner]) + clear
    np.maximum(Z[..., inner], floor, out=Z[..., inner])
    t = problem.t[:, None, None, None]  # the clearance samples of a segment, (K, 1, 1, 1)
    xs = x[:, :-1] + t * (x[:, 1:] - x[:, :-1])
    ys = Y[..., :-1] + t * (Y[..., 1:] - Y[..., :-1])
    zs = Z[..., :-1] + t * (Z[..., 1:] - Z[..., :-1])
    deficit = np.maximum(problem.terrain(xs, ys) + clear - zs, 0.0).max(axis=0)  # (k, q, n)
    if deficit.any():
        up = np.zeros_like(Z)
        up[..., :-1] = deficit
        np.maximum(up[..., 1:], deficit, out=up[..., 1:])
        Z[..., inner] += up[..., inner]
    np.minimum(Z, zmax, out=Z)


def _push_out(problem: Problem, Y: np.ndarray, Z: np.ndarray, x: np.ndarray) -> None:
    """Move interior points inside a radar sphere (in place) radially out of it."""
    hs = float(problem.hs)
    for radar in problem.scenario.radars:
        cx, cy, cz = radar.centre
        r = RADAR_MARGIN * float(radar.radius)
        dx = hs * (x[:, 1:-1] - cx)
        dy = hs * (Y[..., 1:-1] - cy)
        dz = Z[..., 1:-1] - cz
        d = np.sqrt(dx * dx + dy * dy + dz * dz)
        inside = d < r
        if not inside.any():
            continue
        # keep x (fixed by the slice): scale the (y, z) offset to reach the sphere's surface
        ryz = np.sqrt(np.maximum(r * r - dx * dx, 0.0))
        cur = np.maximum(np.sqrt(dy * dy + dz * dz), 1e-9)
        scale = np.where(inside, ryz / cur, 1.0)
        Y[..., 1:-1] = np.where(inside, cy + dy * scale / hs, Y[..., 1:-1])
        Z[..., 1:-1] = np.where(inside, cz + dz * scale, Z[..., 1:-1])


def shorten(problem: Problem, X: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Shortened copies of the decision vectors X (k, n_var), one random move each.

    Draws, each a (k,) array in this order: every-UAV coin, UAV, window start, window end,
    move kind, pull weight, sweeps."""
    k = X.shape[0]
    pts = problem.points(X)  # (k, q, n+1, 3)
    q, m = pts.shape[1], pts.shape[2]
    x = problem.slice_x  # (q, n+1)
    Y, Z = pts[..., 1].copy(), pts[..., 2].copy()
    every = rng.random(k) < 0.5
    uav = rng.integers(0, q, k)
    a = rng.integers(0, m - 2, k)  # window ends a < b, moved points a+1..b-1
    b = np.minimum(a + 2 + rng.integers(0, m - 2, k), m - 1)
    pull = rng.random(k) < 0.5
    w = 1.0 - rng.random(k)  # (0, 1]
    sweeps = rng.integers(1, SWEEPS + 1, k)
    j = np.arange(m)
    inwin = (j[None, :] > a[:, None]) & (j[None, :] < b[:, None])  # (k, m)
    moved = (every[:, None] | (np.arange(q)[None, :] == uav[:, None]))[:, :, None] & inwin[
        :, None, :
    ]  # (k, q, m)
    for V in (Y, Z):
        ends_a = np.take_along_axis(V, np.broadcast_to(a[:, None, None], (k, q, 1)), axis=2)
        ends_b = np.take_along_axis(V, np.broadcast_to(b[:, None, None], (k, q, 1)), axis=2)
        frac = ((j[None, :] - a[:, None]) / (b - a)[:, None])[:, None, :]
        line = ends_a + frac * (ends_b - ends_a)
        target = V + w[:, None, None] * (line - V)
        smooth = V.copy()
        for s in range(SWEEPS):
            mid = smooth.copy()
            mid[..., 1:-1] = 0.5 * (smooth[..., :-2] + smooth[..., 2:])
            go = moved & (s < sweeps)[:, None, None]
            smooth = np.where(go, smooth + w[:, None, None] * (mid - smooth), smooth)
        V[...] = np.where(moved, np.where(pull[:, None, None], target, smooth), V)
    ylo, yhi = float(problem.xl[0]), float(problem.xu[0])
    zlo, zhi = float(problem.xl[1]), float(problem.xu[1])
    np.clip(Y, ylo, yhi, out=Y)
    for _ in range(2):
        _lift(problem, Y, Z, x)
        _push_out(problem, Y, Z, x)
    _lift(problem, Y, Z, x)
    np.clip(Y, ylo, yhi, out=Y)
    np.clip(Z, zlo, zhi, out=Z)
    out = X.copy()
    n_wp = q * (m - 2) * 2
    out[:, :n_wp] = np.stack([Y[..., 1:-1], Z[..., 1:-1]], axis=-1).reshape(k, n_wp)
    return out


def with_local_search(
    Q: np.ndarray, pop: Population, problem: Problem, k: int, rng: np.random.Generator
) -> np.ndarray:
    """The children Q with their last k rows replaced by shortened elites of ``pop``."""
    k = min(k, Q.shape[0])
    if k <= 0:
        return Q
    elites = pick_elites(pop, problem, k, rng)
    return np.concatenate([Q[: Q.shape[0] - k], shorten(problem, pop.X[elites], rng)])
