"""Initial populations for the UAV problem: smooth terrain-following paths.

Uniform waypoints zig-zag across the whole slice (about 16 km per UAV in the paper scenario
against a 3 km limit), and neither NSGA-III nor DSNSGA-III finds a feasible plan from there
within the paper's 1100 generations. A planner starts from paths a UAV could fly: each UAV's
ground track is the straight start-target line blended, by a random weight in [0, 1], with a
random piecewise-linear track through a few random control points, and it flies a random
margin above the terrain plus the clearance. The weights spread the initial population from
near-straight to wildly detoured, so diversity stays high.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

N_CONTROLS = 3  # interior control points of the random path, evenly spaced in x
MARGIN_SHARE = 0.2  # largest margin above terrain + clearance, as a share of the altitude band


def smooth_paths(
    starts: np.ndarray,
    target: np.ndarray,
    segments: int,
    xl: np.ndarray,
    xu: np.ndarray,
    n: int,
    rng: np.random.Generator,
    slice_x: np.ndarray | None = None,
    height: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
    clearance: float = 0.0,
) -> np.ndarray:
    """n decision vectors in the UAV layout: (y, z) of interior points per UAV, then speeds.

    With ``height`` (terrain H(x, y)) and ``slice_x`` (q, m-1) of the interior points, z is
    H + clearance + a random margin; otherwise z follows the same blend as y.
    Draw order: control values (n, q, N_CONTROLS, 2), blend weights (n, q), margins (n, q)
    when following the terrain, then speeds uniformly in their bounds when the layout has them.
    """
    q = starts.shape[0]
    m = segments
    n_wp = q * (m - 1) * 2
    lo = xl[:n_wp].reshape(q, m - 1, 2)[0, 0]  # (y_lo, z_lo)
    hi = xu[:n_wp].reshape(q, m - 1, 2)[0, 0]
    frac = np.arange(1, m) / m  # (m-1,) position of each interior point along the path
    ctrl_at = np.linspace(0.0, 1.0, N_CONTROLS + 2)
    ends0 = starts[:, 1:3]  # (q, 2): start (y, z)
    ends1 = np.broadcast_to(target[1:3], (q, 2))
    straight = ends0[:, None, :] + (ends1 - ends0)[:, None, :] * frac[None, :, None]  # (q,m-1,2)

    ctrl = lo + rng.random((n, q, N_CONTROLS, 2)) * (hi - lo)
    knots = np.concatenate(
        [
            np.broadcast_to(ends0, (n, q, 2))[:, :, None],
            ctrl,
            np.broadcast_to(ends1, (n, q, 2))[:, :, None],
        ],
        axis=2,
    )  # (n, q, N_CONTROLS + 2, 2)
    # Piecewise-linear interpolation of the knots at every interior point, vectorised.
    seg = np.clip(np.searchsorted(ctrl_at, frac, side="right") - 1, 0, N_CONTROLS)
    w = ((frac - ctrl_at[seg]) / (ctrl_at[seg + 1] - ctrl_at[seg]))[None, None, :, None]
    wild = knots[:, :, seg] * (1.0 - w) + knots[:, :, seg + 1] * w  # (n, q, m-1, 2)

    lam = rng.random((n, q))[:, :, None, None]
    paths = np.clip(straight + lam * (wild - straight), lo, hi)
    if height is not None:
        ground = height(np.broadcast_to(slice_x, (n, q, m - 1)), paths[..., 0])
        margin = rng.random((n, q))[:, :, None] * MARGIN_SHARE * (hi[1] - lo[1])
        paths[..., 1] = np.clip(ground + clearance + margin, lo[1], hi[1])
    X = paths.reshape(n, n_wp)
    if xl.shape[0] > n_wp:
        X = np.concatenate(
            [X, xl[n_wp:] + rng.random((n, xl.shape[0] - n_wp)) * (xu[n_wp:] - xl[n_wp:])], axis=1
        )
    return X
