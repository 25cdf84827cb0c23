"""The least-threat plan of a UAV scenario on a lattice, and of those the shortest: an
exhaustive dynamic-programming search, written as a plan file for `archipel evaluate`.

The lattice: y in steps of ``--y-step`` grid units, z in steps of ``--z-step`` m over the
altitude band, at most ``--max-dy`` grid units and ``--max-dz`` m of change per segment (the
starts and the target need not lie on it). One UAV at a time, each segment costing
(threat, distance) compared lexicographically, a segment allowed only when its clearance
samples keep ``margin`` above the terrain's clearance height, a waypoint only when it keeps
the safety distance from the UAVs planned before it; every order of the UAVs is tried (a
depth-first walk over the orders, each prefix planned once) and the plan of least total
threat, then least total distance, is kept. Threat is 0 on the lattice exactly when a
zero-threat plan exists on it. With speed variables each UAV flies one speed, chosen so its
time lands in the middle of the time window as far as the speed range allows.

Example: ``python bench/lattice_plan.py --scenario scenarios/contested.toml --out plan.json``,
then ``archipel evaluate contested plan.json``.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from dataclasses import dataclass  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402
from _common import PAPER  # noqa: E402

from archipel.shared.problems.uav import UAVProblem  # noqa: E402
from archipel.shared.scenario import load_scenario  # noqa: E402

MARGIN = 1e-6  # metres kept from the clearance height and the safety distance (rounding)
TIE = 1e-7  # threats within this of the least are ties, broken by distance


@dataclass(frozen=True)
class Lattice:
    """The grid of waypoint values and the allowed change per segment, as index offsets."""

    y: np.ndarray  # (Ny,) grid units
    z: np.ndarray  # (Nz,) metres
    dy: np.ndarray  # (Ay,) index offsets
    dz: np.ndarray  # (Az,) index offsets
    max_dy: float
    max_dz: float


@dataclass
class Edges:
    """Costs of every lattice segment into slice j+1, indexed by destination (iy, iz) and
    offset (a, b): the source is (iy - dy[a], iz - dz[b]); inf where not allowed."""

    threat: np.ndarray  # (Ny, Nz, Ay, Az)
    dist: np.ndarray


def make_lattice(pb: UAVProblem, y_step: float, z_step: float, max_dy: float, max_dz: float):
    """The lattice over the scenario's space and altitude band."""
    sc = pb.scenario
    y0, y1 = map(float, sc.space.y)
    z0, z1 = map(float, sc.uavs.altitude)
    y = np.arange(y0, y1 + 1e-9, y_step)
    z = np.arange(z0, z1 + 1e-9, z_step)
    ay = int(math.floor(max_dy / y_step + 1e-9))
    az = int(math.floor(max_dz / z_step + 1e-9))
    return Lattice(y, z, np.arange(-ay, ay + 1), np.arange(-az, az + 1), max_dy, max_dz)


def segment_costs(
    pb: UAVProblem, xa: float, xb: float, ya: np.ndarray, za: np.ndarray, yb, zb
) -> tuple[np.ndarray, np.ndarray]:
    """(threat, distance) of segments (xa, ya, za) -> (xb, yb, zb), grid x/y, metric z,
    broadcast; threat inf where a clearance sample is too low. The same formulas as
    ``UAVProblem.evaluate`` (threat: chord length inside each radar sphere)."""
    hs, K = pb.hs, pb.K
    ya, za, yb, zb = (np.asarray(v, dtype=np.float64) for v in (ya, za, yb, zb))
    dxm = hs * (xb - xa)
    dym = hs * (yb - ya)
    dzm = zb - za
    d2 = dxm * dxm + dym * dym + dzm * dzm
    d = np.sqrt(d2)
    threat = np.zeros(np.broadcast_shapes(d.shape, ya.shape, za.shape))
    inv2d = 0.5 / np.maximum(d, 1e-300)
    for r in pb.scenario.radars:
        cx, cy, cz = hs * r.centre[0], hs * r.centre[1], float(r.centre[2])
        if max(hs * min(xa, xb) - cx, cx - hs * max(xa, xb)) > float(r.radius):
            continue  # the segments' x extent misses the sphere: threat 0 exactly
        rr = float(r.radius) ** 2
        e0 = (hs * xa - cx) ** 2 + (hs * ya - cy) ** 2 + (za - cz) ** 2 - rr
        e1 = (hs * xb - cx) ** 2 + (hs * yb - cy) ** 2 + (zb - cz) ** 2 - rr
        p = (e0 - e1 + d2) * inv2d
        h = np.sqrt(np.maximum(p * p - e0, 0.0))
        threat += np.maximum(np.minimum(d, p + h) - np.maximum(p - h, 0.0), 0.0)
    low = np.zeros(threat.shape, dtype=bool)
    for k in range(1, K + 1):
        t = k / K
        yt = ya + t * (yb - ya)  # the terrain depends on y only: computed on the y shape
        height = pb.terrain(np.full(yt.shape, xa + t * (xb - xa)), yt)
        low |= height + (pb.clearance + MARGIN) > za + t * dzm
    threat[low] = np.inf
    return threat, d


def inner_edges(pb: UAVProblem, lat: Lattice, xa: float, xb: float) -> Edges:
    """Every lattice segment between two interior slices at grid x ``xa`` and ``xb``."""
    ny, nz = lat.y.size, lat.z.size
    iy = np.arange(ny)[:, None, None, None]
    iz = np.arange(nz)[None, :, None, None]
    sy = iy - lat.dy[None, None, :, None]
    sz = iz - lat.dz[None, None, None, :]
    ok = (sy >= 0) & (sy < ny) & (sz >= 0) & (sz < nz)
    ya = lat.y[np.clip(sy, 0, ny - 1)]
    za = lat.z[np.clip(sz, 0, nz - 1)]
    threat, dist = segment_costs(pb, xa, xb, ya, za, lat.y[iy], lat.z[iz])
    threat[~np.broadcast_to(ok, threat.shape)] = np.inf
    return Edges(threat, dist)


def reachable(lat: Lattice, y: float, z: float) -> np.ndarray:
    """(Ny, Nz) bool: lattice points within one segment's change of (y, z)."""
    return (np.abs(lat.y - y) <= lat.max_dy + 1e-9)[:, None] & (
        np.abs(lat.z - z) <= lat.max_dz + 1e-9
    )[None, :]


class Planner:
    """Plans one UAV at a time on the lattice; the interior segment costs are computed once
    per pair of slice x values and shared by the UAVs that fly them."""

    def __init__(self, pb: UAVProblem, lat: Lattice, cache: bool = True) -> None:
        self.pb, self.lat = pb, lat
        self.cache: dict[tuple[float, float], Edges] | None = {} if cache else None

    def edges(self, xa: float, xb: float) -> Edges:
        if self.cache is None:
            return inner_edges(self.pb, self.lat, xa, xb)
        key = (round(xa, 12), round(xb, 12))
        if key not in self.cache:
            self.cache[key] = inner_edges(self.pb, self.lat, xa, xb)
        return self.cache[key]

    def plan(self, u: int, others: list[tuple[int, np.ndarray]]) -> tuple[float, float, np.ndarray]:
        """(threat, distance, points (n+1, 3) grid/metric z) of UAV ``u``'s least-threat then
        shortest lattice path keeping the safety distance at points 1..n-1 from ``others``
        ((uav, points) planned before); threat inf when none exists."""
        pb, lat = self.pb, self.lat
        n, hs = pb.n, pb.hs
        sx = pb.slice_x[u]
        start, target = pb.starts[u], pb.target
        Y, Z = np.meshgrid(lat.y, lat.z, indexing="ij")
        ny, nz = Y.shape

        def allowed(j: int) -> np.ndarray:
            ok = np.ones((ny, nz), dtype=bool)
            for v, pts in others:
                dxm = hs * (sx[j] - pb.slice_x[v][j])
                dd = dxm * dxm + (hs * (Y - pts[j, 1])) ** 2 + (Z - pts[j, 2]) ** 2
                ok &= dd >= (pb.safe + MARGIN) ** 2
            return ok

        T, D = segment_costs(pb, sx[0], sx[1], start[1], start[2], Y, Z)
        T = np.where(reachable(lat, start[1], start[2]) & allowed(1), T, np.inf)
        back = []
        ay, az = lat.dy.size, lat.dz.size
        py = np.arange(ny)[:, None, None, None] - lat.dy[None, None, :, None]
        pz = np.arange(nz)[None, :, None, None] - lat.dz[None, None, None, :]
        valid = (py >= 0) & (py < ny) & (pz >= 0) & (pz < nz)
        py, pz = np.clip(py, 0, ny - 1), np.clip(pz, 0, nz - 1)
        for j in range(1, n - 1):
            e = self.edges(sx[j], sx[j + 1])
            Tc = np.where(valid, T[py, pz], np.inf) + e.threat
            Dc = D[py, pz] + e.dist
            flat_T = Tc.reshape(ny, nz, ay * az)
            tmin = flat_T.min(axis=2)
            Dm = np.where(flat_T <= tmin[..., None] + TIE, Dc.reshape(ny, nz, -1), np.inf)
            arg = Dm.argmin(axis=2)
            T = np.take_along_axis(flat_T, arg[..., None], axis=2)[..., 0]
            D = np.take_along_axis(Dm, arg[..., None], axis=2)[..., 0]
            T = np.where(allowed(j + 1), T, np.inf)
            back.append(arg)
        tl, dl = segment_costs(pb, sx[n - 1], sx[n], Y, Z, target[1], target[2])
        Tf = np.where(reachable(lat, target[1], target[2]), T + tl, np.inf)
        Df = D + dl
        tmin = Tf.min()
        if not np.isfinite(tmin):
            return math.inf, math.inf, np.zeros((n + 1, 3))
        cand = np.where(Tf <= tmin + TIE, Df, np.inf)
        iy, iz = np.unravel_index(int(cand.argmin()), cand.shape)
        total_t, total_d = float(Tf[iy, iz]), float(Df[iy, iz])
        pts = np.zeros((n + 1, 3))
        pts[:, 0] = sx
        pts[0, 1:], pts[n, 1:] = start[1:], target[1:]
        for j in range(n - 1, 0, -1):
            pts[j, 1:] = lat.y[iy], lat.z[iz]
            if j > 1:
                a, b = divmod(int(back[j - 2][iy, iz]), az)
                iy, iz = iy - lat.dy[a], iz - lat.dz[b]
        return total_t, total_d, pts


def search_orders(
    planner: Planner, q: int, log, seconds: float, first: tuple[int, float, float, Any] | None
) -> tuple[float, float, list[int], list, bool]:
    """Depth-first over every order of the UAVs, each prefix planned once: the order and
    plans of least total threat, then least total distance. Each UAV planned alone bounds
    what it costs in any order (the others only take lattice points away), which prunes the
    walk and ends it when a plan meets the bound, or after ``seconds`` (then not every order
    was tried: the last item is False). ``first``: (UAV, threat, distance, points) of a UAV
    planned before all the others, which then take every order after it."""
    end = time.monotonic() + seconds
    alone = [
        first[1:3] if first is not None and u == first[0] else planner.plan(u, [])[:2]
        for u in range(q)
    ]
    for u, (tu, du) in enumerate(alone):
        how = "first" if first is not None and u == first[0] else "alone"
        log(f"UAV {u} {how}: threat {tu:.4f}, distance {du:.2f}")
    if any(math.isinf(tu) for tu, _ in alone):
        return math.inf, math.inf, [], [], True
    bound_t, bound_d = sum(a[0] for a in alone), sum(a[1] for a in alone)
    log(f"bound: threat {bound_t:.4f}, distance {bound_d:.2f}")
    best: list = [math.inf, math.inf, [], []]
    done = [0]

    def walk(order: list[int], plans: list, t: float, d: float) -> bool:
        """True once a plan meets the bound (nothing can beat it)."""
        if len(order) == q:
            done[0] += 1
            if t < best[0] - TIE or (t <= best[0] + TIE and d < best[1]):
                best[:] = [t, d, list(order), list(plans)]
                log(f"order {order}: threat {t:.4f}, distance {d:.2f} (best so far)")
            return t <= bound_t + TIE and d <= bound_d + 1e-6
        for u in range(q):
            if u in order:
                continue
            if time.monotonic() > end:
                return True
            tu, du, pts = planner.plan(u, list(zip(order, plans, strict=True)))
            rest = [v for v in range(q) if v not in order and v != u]
            lt = t + tu + sum(alone[v][0] for v in rest)
            ld = d + du + sum(alone[v][1] for v in rest)
            if math.isinf(tu) or lt > best[0] + TIE or (lt >= best[0] - TIE and ld >= best[1]):
                continue
            if walk([*order, u], [*plans, pts], t + tu, d + du):
                return True
        return False

    if first is None:
        stopped = walk([], [], 0.0, 0.0)
    else:
        stopped = walk([first[0]], [first[3]], first[1], first[2])
    complete = not stopped or time.monotonic() <= end
    log(
        f"{done[0]} complete orders; "
        + ("every order tried or the bound met" if complete else f"stopped after {seconds:g} s")
    )
    return best[0], best[1], best[2], best[3], complete


def fit_speeds(pb: UAVProblem, points: np.ndarray) -> np.ndarray | None:
    """One speed per UAV (q, n) putting its time at the middle of the window as far as the
    speed range allows; None when speed is not a variable."""
    if not pb.has_speeds:
        return None
    sc, hs = pb.scenario, pb.hs
    seg = np.diff(points * np.array([hs, hs, 1.0]), axis=1)  # (q, n, 3) metric
    w = np.linalg.norm(seg, axis=2)  # time x speed per segment, before the weather
    if sc.weather is not None:
        mid = 0.5 * (points[:, 1:] + points[:, :-1])
        lo, hi = np.asarray(sc.weather.box_min), np.asarray(sc.weather.box_max)
        inside = ((mid >= lo) & (mid <= hi)).all(axis=2)
        w = np.where(inside, w / sc.weather.speed_factor, w)
    v0, v1 = map(float, sc.uavs.speed_range)
    v = np.clip(w.sum(axis=1) / (0.5 * (pb.t_lo + pb.t_hi)), v0, v1)
    return np.repeat(v[:, None], pb.n, axis=1)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    ap.add_argument("--scenario", default=str(PAPER), help="scenario TOML [paper.toml]")
    ap.add_argument("--y-step", type=float, default=1.0, help="grid units [1]")
    ap.add_argument("--z-step", type=float, default=10.0, help="metres [10]")
    ap.add_argument("--max-dy", type=float, default=3.0, help="grid units per segment [3]")
    ap.add_argument("--max-dz", type=float, default=50.0, help="metres per segment [50]")
    ap.add_argument(
        "--alone",
        type=int,
        nargs="+",
        metavar="UAV",
        help="only plan these UAVs, each alone (no safety distance from the others): the least "
        "threat each can have on the lattice; writes no plan",
    )
    ap.add_argument(
        "--first",
        type=int,
        metavar="UAV",
        help="plan this UAV before the others (which take every order after it), with the "
        "moves of --first-max-dy/--first-max-dz",
    )
    ap.add_argument("--first-max-dy", type=float, default=3.0, help="grid units [3]")
    ap.add_argument("--first-max-dz", type=float, default=50.0, help="metres [50]")
    ap.add_argument(
        "--seconds",
        type=float,
        default=math.inf,
        help="stop trying orders after this long and keep the best plan so far [no limit]",
    )
    ap.add_argument("--out", help="plan file to write (JSON); required without --alone")
    args = ap.parse_args(argv)
    if args.alone is None and args.out is None:
        ap.error("--out is required without --alone")
    pb = UAVProblem(load_scenario(args.scenario))
    lat = make_lattice(pb, args.y_step, args.z_step, args.max_dy, args.max_dz)
    t0 = time.perf_counter()

    def log(msg: str) -> None:
        print(f"{time.perf_counter() - t0:8.1f}s {msg}", flush=True)

    log(
        f"{pb.name}: {pb.q} UAVs, lattice {lat.y.size} x {lat.z.size}, "
        f"{lat.dy.size * lat.dz.size} moves per segment"
    )
    if args.alone is not None:
        planner = Planner(pb, lat, cache=False)  # each UAV once: the cache would only fill memory
        for u in args.alone:
            tu, du, _ = planner.plan(u, [])
            log(f"UAV {u} alone: threat {tu:.4f}, distance {du:.2f}")
        return
    first = None
    if args.first is not None:
        wide = make_lattice(pb, args.y_step, args.z_step, args.first_max_dy, args.first_max_dz)
        tu, du, pts = Planner(pb, wide, cache=False).plan(args.first, [])
        log(
            f"UAV {args.first} first, up to {args.first_max_dy:g} grid units and "
            f"{args.first_max_dz:g} m a segment: threat {tu:.4f}, distance {du:.2f}"
        )
        first = (args.first, tu, du, pts)
    threat, dist, order, plans, complete = search_orders(
        Planner(pb, lat), pb.q, log, args.seconds, first
    )
    if not order:
        print("lattice_plan.py: no lattice plan keeps clearance and safety", file=sys.stderr)
        sys.exit(1)
    points = np.zeros((pb.q, pb.n + 1, 3))
    for u, pts in zip(order, plans, strict=True):
        points[u] = pts
    speeds = fit_speeds(pb, points)
    X = pb.encode(points, speeds)
    ev = pb.evaluate(X[None])
    F, V, cv = ev.F[0], ev.V[0], float(ev.CV[0])
    plan = pb.describe(X)
    Path(args.out).write_text(json.dumps(plan) + "\n")
    names = dict(zip(pb.objective_names, F * pb.signs, strict=True))
    viol = dict(zip(pb.constraint_names, V, strict=True))
    print(
        f"order {order}: threat {names['threat']:.6g}, distance {names['distance']:.2f}, time "
        f"{names['time']:.2f}, coordination {names['coordination']:.1f}; CV {cv:.3g} "
        f"({', '.join(f'{k} {v:.3g}' for k, v in viol.items())}); plan in {args.out}; "
        f"{time.perf_counter() - t0:.0f} s"
        + ("" if complete else f"; not every order tried (--seconds {args.seconds:g})")
    )


if __name__ == "__main__":
    main()
