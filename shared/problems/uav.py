"""The multi-UAV trajectory planning problem of docs/scenario.md, evaluated per population.

Decision vector of one individual (``n_var`` values):

* ``X[:q*(n-1)*2]`` viewed as ``(q, n-1, 2)``: the grid (y, z) of the interior points 1..n-1 of
  each UAV (point j of UAV u lies on the slice x = x_start(u) + (x_target - x_start(u)) j / n);
* only when ``uavs.speed_range`` is set, ``X[q*(n-1)*2:]`` viewed as ``(q, n)``: the metric
  speed of each segment (segment l runs from point l-1 to point l, l = 1..n).

Objectives (minimised): distance, time, threat, -coordination (``signs`` = [1, 1, 1, -1] turns
F into the reported values). Constraints: clearance, length, safety, time_window; CV is the sum
of the violations divided by ``constraints.cv_scales``. The formulas are docs/scenario.md's; a plain
loop version lives in tests/test_uav.py and the two agree to ~1e-15.

How it is fast (paper scenario, N = 100, 150,000 clearance samples x 5 peaks: 1.0-1.8 ms per
call on one core of the development machine, bench/bench_evaluate.py):

* Internally a population is laid out (point or segment, UAV, individual): individuals are the
  innermost axis, so each per-segment step, and each radar's slab of segments, is one
  contiguous numpy pass. Buffers are preallocated per population size, the fixed start and
  target rows and the scenario constants are written once.
* Clearance. The linear part of H + clearance - z is exact and linear along a segment. An upper
  bound of the peak (and raster) part over each segment's samples and each of 32 bands of y is
  tabulated once, per band range, so one gather bounds a segment; a segment whose bound is below
  zero by a margin (1e-9 relative: far above the rounding of either side) has zero violation
  exactly and is skipped. For the others, a peak's exponent at sample t is linear in 11 features
  of the segment (its start, its step and their products), so one small matrix product gives
  all K samples' exponents, then exp, then the sum. A peak is left out only over the segments
  where its x distance alone makes every term smaller than 1e-18 of the altitude scale (far below
  one ulp of any z). A raster is premixed along x for every sample's x, so a read is one lerp.
* Threat. Only the segments whose x extent reaches a sphere are computed; the squared distances
  to the centre are taken at the points and shared by the two segments that meet there.

``evaluate`` is not re-entrant (one call at a time per problem object).
"""

from __future__ import annotations

import math
from collections import OrderedDict

import numpy as np

from archipel.shared.problems.base import Evaluation, Problem
from archipel.shared.problems.terrain import SliceTerrain, TerrainModel
from archipel.shared.problems.uav_sampling import smooth_paths
from archipel.shared.scenario.model import Scenario

OBJECTIVE_NAMES = ("distance", "time", "threat", "coordination")
CONSTRAINT_NAMES = ("clearance", "length", "safety", "time_window")

_BANDS = 32  # y bands of the clearance envelope
_CHUNK = 4096  # segments per clearance chunk: one peak's block stays in L2
_SKIP_TOL = 1e-9  # relative safety margin of the exact skip
_TINY = 1e-18  # peak terms provably below _TINY x the altitude scale are not computed
_EXP_FLOOR = -700.0  # exponents are clamped here only when the scenario can go below it
_WORKSPACES = 4  # population sizes whose buffers are kept
_N_FEATURES = 11  # 1, x0, dx, y0, dy, x0^2, x0 dx, dx^2, y0^2, y0 dy, dy^2


class _Workspace:
    """Preallocated arrays for one population size N, layout (point or segment, UAV, N)."""

    def __init__(self, pb: UAVProblem, N: int) -> None:
        q, n = pb.q, pb.n
        pts, seg = (n + 1, q, N), (n, q, N)
        self.Y, self.Z, self.Ym = np.empty(pts), np.empty(pts), np.empty(pts)
        self.Y[0], self.Z[0] = pb.starts[:, 1:2], pb.starts[:, 2:3]
        self.Y[n], self.Z[n] = pb.target[1], pb.target[2]
        for name in ("DY", "DZ", "DYm", "D", "D2", "T1", "T2", "T3", "R3", "R4"):
            setattr(self, name, np.empty(seg))
        for name in ("L0", "DL", "BND", "VIOL"):
            setattr(self, name, np.empty(seg))
        self.R1, self.R2, self.BF = np.empty(pts), np.empty(pts), np.empty(pts)
        self.BP = np.empty(pts, dtype=np.intp)
        self.I1 = np.empty(seg, dtype=np.intp)
        self.I2 = np.empty(seg, dtype=np.intp)
        self.active = np.empty(seg, dtype=bool)
        self.inside = np.empty(seg, dtype=bool)

        def wide(a: np.ndarray) -> np.ndarray:
            return np.broadcast_to(a[..., None], (*a.shape, N)).copy()

        self.DX2, self.LX0, self.LDX = wide(pb.DX2), wide(pb.Lx0), wide(pb.Ldx)
        self.ENVOFF = wide(pb.env_row)
        if pb.weather_slows:
            self.MIDX = wide(pb.mid_in_x)
        self.radars = [(sl, pl, cy, cz, wide(ex)) for sl, pl, cy, cz, ex in pb.radars]
        pr = (n - 1, len(pb.pair_a), N)
        self.P1, self.P2, self.P3 = np.empty(pr), np.empty(pr), np.empty(pr)
        self.PDX2 = wide(pb.pair_dx2)
        self.ones_seg = np.ones(n)
        self.ones_rows = np.ones(n * q)
        self.ones_pair = np.ones(pr[0] * pr[1])


class UAVProblem(Problem):
    """Problem, Segmentable and Repairable over a Scenario (see the module docstring)."""

    objective_names = OBJECTIVE_NAMES
    constraint_names = CONSTRAINT_NAMES
    pc_objectives = ((2, 1), (0, 3))  # pc1: (threat, time); pc2: (distance, coordination)

    def __init__(self, scenario: Scenario) -> None:
        self.scenario = scenario
        sc, u, c = scenario, scenario.uavs, scenario.constraints
        self.name = f"uav:{sc.name}"
        self.q = q = u.count
        self.n = n = int(u.segments)
        self.K = int(c.clearance_samples)
        self.hs = hs = float(sc.space.horizontal_scale)
        self.starts = np.array(u.starts, dtype=np.float64).reshape(q, 3)
        self.target = np.array(u.target, dtype=np.float64)
        self.terrain = TerrainModel(sc.terrain, sc.space)
        self.has_speeds = u.speed_range is not None
        self.n_waypoint_vars = q * (n - 1) * 2
        self.n_var = self.n_waypoint_vars + (q * n if self.has_speeds else 0)
        self.n_obj = 4
        self.n_constr = 4
        self.signs = np.array([1.0, 1.0, 1.0, -1.0])
        self.cv_scales = np.array(c.cv_scales, dtype=np.float64)
        # the hypervolume box of the scenario (reported values) in minimised objective space
        self.hv_ideal = np.array(sc.indicators.ideal, dtype=np.float64) * self.signs
        self.hv_reference = np.array(sc.indicators.reference, dtype=np.float64) * self.signs

        # Bounds: (y, z) per interior point, then speeds; blocks = the UAV of each variable.
        wl = np.tile([sc.space.y[0], u.altitude[0]], q * (n - 1))
        wu = np.tile([sc.space.y[1], u.altitude[1]], q * (n - 1))
        blocks = [np.repeat(np.arange(q), (n - 1) * 2)]
        if u.speed_range is not None:
            wl = np.concatenate([wl, np.full(q * n, u.speed_range[0])])
            wu = np.concatenate([wu, np.full(q * n, u.speed_range[1])])
            blocks.append(np.repeat(np.arange(q), n))
        self.xl, self.xu = wl.astype(np.float64), wu.astype(np.float64)
        self.blocks = np.concatenate(blocks).astype(np.intp)

        # Slices: point j of UAV u at x = xs + (xt - xs) j / n (docs/scenario.md), (q, n+1).
        xs = self.starts[:, 0:1]
        j = np.arange(n + 1, dtype=np.float64)
        self.slice_x = xs + (self.target[0] - xs) * j / n
        self.slice_x[:, 0] = self.starts[:, 0]
        self.slice_x[:, n] = self.target[0]
        self.waypoint_terrain = SliceTerrain(self.terrain, self.slice_x[:, 1:n])
        # Segment geometry in the internal layout (segment, UAV): start x and x step, grid.
        self.X0 = np.ascontiguousarray(self.slice_x[:, :-1].T)  # (n, q)
        self.DXg = np.ascontiguousarray(np.diff(self.slice_x, axis=1).T)  # (n, q)
        self.DX2 = (hs * self.DXg) ** 2

        self._init_time()
        self._init_pairs()
        self._init_clearance()
        self._init_threat()
        self._workspaces: OrderedDict[int, _Workspace] = OrderedDict()

    # ----------------------------------------------------------------------------------------
    # Constants of the scenario

    def _init_time(self) -> None:
        sc = self.scenario
        w = sc.weather
        self.speed = float(sc.uavs.speed)
        self.weather_slows = w is not None and w.speed_factor != 1.0
        # the one speed that makes time exactly distance / speed (None: time is its own)
        self.fixed_speed = None if self.has_speeds or self.weather_slows else self.speed
        if w is not None:
            xm = 0.5 * (self.slice_x[:, :-1] + self.slice_x[:, 1:]).T  # (n, q)
            self.mid_in_x = (w.box_min[0] <= xm) & (xm <= w.box_max[0])
        lo, hi = sc.constraints.time_window
        self.t_lo, self.t_hi = float(lo), float(hi)

    def _init_pairs(self) -> None:
        q, n, hs = self.q, self.n, self.hs
        a, b = np.triu_indices(q, k=1)
        self.pair_a, self.pair_b = a.astype(np.intp), b.astype(np.intp)
        xi = self.slice_x[:, 1:n].T  # (n-1, q)
        self.pair_dx2 = (hs * (xi[:, a] - xi[:, b])) ** 2  # (n-1, npairs)
        # Coordination at point 0 (the fixed starts); the shared target adds 0 at point n.
        s = self.starts
        self.coord_start = float(
            sum(
                math.dist(
                    (hs * s[i, 0], hs * s[i, 1], s[i, 2]), (hs * s[k, 0], hs * s[k, 1], s[k, 2])
                )
                for i, k in zip(a, b, strict=True)
            )
        )
        self.safe = float(self.scenario.constraints.safe_distance)

    def _init_clearance(self) -> None:
        """Constants of the clearance kernel and the y-band envelope of the terrain."""
        sc, tm, K = self.scenario, self.terrain, self.K
        q, n = self.q, self.n
        qn = q * n
        clr = float(sc.constraints.clearance)
        self.clearance = clr
        self.t = t = np.arange(1, K + 1, dtype=np.float64) / K  # sample parameters, t_K = 1
        self.TLT = np.stack([np.ones(K), t])  # (2, K): linear part [l0, dl] @ TLT
        self.Lx0 = tm.base + tm.slope_x * self.X0 + clr  # (n, q)
        self.Ldx = tm.slope_x * self.DXg
        # The exponent of peak i at sample t, log h_i - |(x(t), y(t)) - c_i|^2 / s_i^2, is linear
        # in the features phi of the segment (start x0, y0 relative to the middle of the space,
        # step dx, dy): E (segments x K) = phi.T @ GT[i].
        self.xc = 0.5 * (sc.space.x[0] + sc.space.x[1])
        self.yc = 0.5 * (sc.space.y[0] + sc.space.y[1])
        self.x0c_flat = (self.X0 - self.xc).ravel()  # by segment position pos = s q + u
        self.dx_flat = self.DXg.ravel()
        self.P = P = tm.n_peaks
        G = np.zeros((P, _N_FEATURES, K))
        for p in range(P):
            w = tm.peak_inv_s[p] ** 2
            xp, yp = tm.peak_x[p] - self.xc, tm.peak_y[p] - self.yc
            G[p, 0] = math.log(abs(tm.peak_h[p])) - (xp * xp + yp * yp) * w
            G[p, 1], G[p, 2] = 2 * xp * w, 2 * xp * w * t
            G[p, 3], G[p, 4] = 2 * yp * w, 2 * yp * w * t
            G[p, 5], G[p, 6], G[p, 7] = -w, -2 * w * t, -w * t * t
            G[p, 8], G[p, 9], G[p, 10] = -w, -2 * w * t, -w * t * t
        self.GT = G
        self.peak_neg = tm.peak_h < 0

        y0, y1 = map(float, sc.space.y)
        zscale = max(abs(float(v)) for v in (*sc.space.z, *sc.uavs.altitude, clr, 1.0))
        xk = self.X0[..., None] + t * self.DXg[..., None]  # (n, q, K) sample x
        # amax[i, s, u] = max over the segment's samples of |h_i| exp(-((x - x_i)/s_i)^2). Peak
        # i is computed over the segment positions [peak_pos[0, i], peak_pos[1, i]) outside of
        # which amax < _TINY x zscale for every UAV.
        self.peak_pos = np.zeros((2, P), dtype=np.intp)
        self.clamp_exp = False
        amax = np.zeros((P, n, q))
        if P:
            inv = tm.peak_inv_s[:, None, None, None]
            ux = (xk[None] - tm.peak_x[:, None, None, None]) * inv
            amax = (np.abs(tm.peak_h)[:, None, None, None] * np.exp(-ux * ux)).max(axis=-1)
            relevant = (amax > _TINY * zscale).any(axis=2)  # (P, n)
            for p in range(P):
                s_idx = np.flatnonzero(relevant[p])
                if s_idx.size:
                    self.peak_pos[:, p] = (s_idx[0] * q, (s_idx[-1] + 1) * q)
            # numpy's exp is ~20x slower below -708 (subnormal results): clamp only if needed
            dy = np.maximum(np.abs(y0 - tm.peak_y), np.abs(y1 - tm.peak_y)) * tm.peak_inv_s
            dxm = (np.abs(ux) * relevant[:, :, None, None]).max(axis=(1, 2, 3))
            lowest = np.log(np.abs(tm.peak_h)) - dxm**2 - dy**2
            self.clamp_exp = bool(np.any(lowest < _EXP_FLOOR + 10.0))
        self.peak_bounds = self.peak_pos.ravel()

        # Envelope: an upper bound of (peaks + raster) over each segment's samples and y band,
        # then env_table[pos, lo, hi] = max over bands lo..hi, so one gather bounds a segment.
        B = _BANDS
        edges = np.linspace(y0, y1, B + 1)
        edges[0], edges[-1] = -np.inf, np.inf  # bands clip, so the ends must cover everything
        self.band_y0, self.band_scale = y0, B / (y1 - y0)
        env = np.zeros((n, q, B))
        up = tm.peak_h > 0  # a negative peak only lowers H: bounded by 0
        if up.any():
            py = tm.peak_y[up, None]
            dist = np.maximum(np.maximum(edges[None, :-1] - py, py - edges[None, 1:]), 0.0)
            dist = dist * tm.peak_inv_s[up, None]
            env += np.einsum("pnq,pb->nqb", amax[up], np.exp(-dist * dist))
        if tm.has_raster:
            xa = np.minimum(self.X0, self.X0 + self.DXg)
            xb = np.maximum(self.X0, self.X0 + self.DXg)
            for s in range(n):
                for uu in range(q):
                    env[s, uu] += tm.raster_box_max(xa[s, uu], xb[s, uu], edges)
            self._init_raster(xk.reshape(qn, K))
        env_scale = float(np.abs(env).max()) if env.size else 0.0
        table = np.full((qn, B, B), -np.inf)
        envf = env.reshape(qn, B)
        for lo in range(B):
            table[:, lo, lo:] = np.maximum.accumulate(envf[:, lo:], axis=1)
        self.env_table = table.ravel()
        self.env_row = (np.arange(qn).reshape(n, q) * (B * B)).astype(np.intp)
        lin_scale = abs(tm.base) + abs(tm.slope_x) * 2 * max(map(abs, sc.space.x))
        lin_scale += abs(tm.slope_y) * 2 * max(map(abs, sc.space.y)) + clr
        self.skip_tol = _SKIP_TOL * (1.0 + zscale + lin_scale + env_scale)

        # Kernel scratch (independent of N); row 0 of the features is the constant 1.
        ch = _CHUNK
        self._kPhi = np.empty((_N_FEATURES, ch))
        self._kPhi[0] = 1.0
        self._kE = np.empty(ch * K)
        self._kS = np.empty(ch * K)
        self._kLM = np.empty(2 * ch)
        self._kV = np.empty(ch)
        self._kOnes = np.ones(K)

    def _init_raster(self, xk: np.ndarray) -> None:
        """Premix the raster along x at every sample x: rows (pos, k) of height at each y node."""
        tm = self.terrain
        nx, ny = tm.raster_shape
        ix, fx, _, _ = tm.raster_coords(xk, np.zeros_like(xk))  # (q n, K)
        r = tm.raster
        assert r is not None
        rows = r[ix] + fx[..., None] * (r[ix + 1] - r[ix])  # (q n, K, ny)
        self.r_mix = rows.ravel()
        self.r_row = (np.arange(xk.size).reshape(xk.shape) * ny).astype(np.intp)
        ch, K = _CHUNK, self.K
        self._rF = np.empty(ch * K)
        self._rA = np.empty(ch * K)
        self._rI = np.empty(ch * K, dtype=np.intp)
        self._rJ = np.empty(ch * K, dtype=np.intp)

    def _init_threat(self) -> None:
        """Per radar: the slab of segments whose x extent can reach the sphere, and constants."""
        hs = self.hs
        xa = hs * np.minimum(self.X0, self.X0 + self.DXg)  # (n, q) metric
        xb = hs * np.maximum(self.X0, self.X0 + self.DXg)
        xpts = hs * self.slice_x.T  # (n+1, q) metric x of the points
        self.radars = []
        for r in self.scenario.radars:
            cx, cy, cz = hs * r.centre[0], hs * r.centre[1], float(r.centre[2])
            rad = float(r.radius)
            gap = np.maximum(np.maximum(xa - cx, cx - xb), 0.0)
            rows = np.flatnonzero((gap <= rad * (1 + 1e-9) + 1e-9).any(axis=1))
            if rows.size == 0:
                continue
            lo, hi = int(rows[0]), int(rows[-1]) + 1
            ex = (xpts[lo : hi + 1] - cx) ** 2 - rad * rad  # x part of |P - C|^2 - r^2
            self.radars.append((slice(lo, hi), slice(lo, hi + 1), cy, cz, ex))
        # threat area (threat_mask): radar centres (metric) and squared radii x factor
        f = float(self.scenario.algorithm.threat_radius_factor)
        self.threat_centres = np.array(
            [(hs * r.centre[0], hs * r.centre[1], r.centre[2]) for r in self.scenario.radars]
        ).reshape(-1, 3)
        self.threat_r2 = np.array([(f * r.radius) ** 2 for r in self.scenario.radars])

    def _workspace(self, N: int) -> _Workspace:
        ws = self._workspaces.get(N)
        if ws is None:
            ws = _Workspace(self, N)
            self._workspaces[N] = ws
            while len(self._workspaces) > _WORKSPACES:
                self._workspaces.popitem(last=False)
        else:
            self._workspaces.move_to_end(N)
        return ws

    # ----------------------------------------------------------------------------------------
    # Layout

    def _check(self, X: np.ndarray) -> np.ndarray:
        X = np.asarray(X, dtype=np.float64)
        if X.ndim != 2 or X.shape[1] != self.n_var:
            raise ValueError(f"X must have shape (N, {self.n_var}), got {X.shape}")
        return X

    def waypoints(self, X: np.ndarray) -> np.ndarray:
        """The (y, z) of interior points, a view (N, q, n-1, 2)."""
        X = self._check(X)
        return X[:, : self.n_waypoint_vars].reshape(X.shape[0], self.q, self.n - 1, 2)

    def speeds(self, X: np.ndarray) -> np.ndarray | None:
        """The per-segment speeds (N, q, n), or None when speed is not a variable."""
        if not self.has_speeds:
            return None
        X = self._check(X)
        return X[:, self.n_waypoint_vars :].reshape(X.shape[0], self.q, self.n)

    def points(self, X: np.ndarray) -> np.ndarray:
        """All trajectory points in grid coordinates, start and target included: (N, q, n+1, 3)."""
        W = self.waypoints(X)
        N, q, n = W.shape[0], self.q, self.n
        out = np.empty((N, q, n + 1, 3))
        out[..., 0] = self.slice_x
        out[:, :, 0, 1:] = self.starts[:, 1:]
        out[:, :, n, 1:] = self.target[1:]
        out[:, :, 1:n, 1:] = W
        return out

    def encode(self, points: np.ndarray, speeds: np.ndarray | None = None) -> np.ndarray:
        """Inverse of ``points``: (N, q, n+1, 3) [and speeds (N, q, n)] -> X (N, n_var).

        A single individual, (q, n+1, 3) [and (q, n)], gives X of shape (n_var,). The x
        coordinates and the start/target points are not checked here (the CLI does).
        """
        pts = np.asarray(points, dtype=np.float64)
        single = pts.ndim == 3
        if single:
            pts = pts[None]
        q, n = self.q, self.n
        if pts.shape[1:] != (q, n + 1, 3):
            raise ValueError(f"points must have shape (N, {q}, {n + 1}, 3), got {pts.shape}")
        N = pts.shape[0]
        parts = [pts[:, :, 1:n, 1:].reshape(N, -1)]
        if self.has_speeds:
            if speeds is None:
                raise ValueError("this scenario has speed variables: speeds are required")
            v = np.asarray(speeds, dtype=np.float64)
            if single:
                v = v[None]
            if v.shape != (N, q, n):
                raise ValueError(f"speeds must have shape (N, {q}, {n}), got {v.shape}")
            parts.append(v.reshape(N, -1))
        elif speeds is not None:
            raise ValueError("this scenario has no speed variables: speeds must be None")
        X = np.concatenate(parts, axis=1)
        return X[0] if single else X

    # ----------------------------------------------------------------------------------------
    # Evaluation

    def evaluate(self, X: np.ndarray) -> Evaluation:
        """Objectives F (N, 4), violations V (N, 4) and CV (N,) of a whole population."""
        X = self._check(X)
        N, q, n, hs = X.shape[0], self.q, self.n, self.hs
        if N == 0:
            return Evaluation(np.empty((0, 4)), np.empty((0, 4)), np.empty(0))
        ws = self._workspace(N)
        Y, Z = ws.Y, ws.Z
        W = X[:, : self.n_waypoint_vars].reshape(N, q, n - 1, 2)
        Y[1:n] = W[..., 0].transpose(2, 1, 0)
        Z[1:n] = W[..., 1].transpose(2, 1, 0)
        DY, DZ, DYm, D, T1 = ws.DY, ws.DZ, ws.DYm, ws.D, ws.T1
        np.subtract(Y[1:], Y[:-1], out=DY)
        np.subtract(Z[1:], Z[:-1], out=DZ)
        np.multiply(Y, hs, out=ws.Ym)
        np.subtract(ws.Ym[1:], ws.Ym[:-1], out=DYm)
        # segment lengths d = |(hs dx, hs dy, dz)|
        D2 = ws.D2
        np.multiply(DYm, DYm, out=D2)
        np.multiply(DZ, DZ, out=T1)
        D2 += T1
        D2 += ws.DX2
        np.sqrt(D2, out=D)
        F = np.empty((N, 4))
        V = np.empty((N, 4))
        L = (ws.ones_seg @ D.reshape(n, q * N)).reshape(q, N)  # length per UAV
        F[:, 0] = L.sum(axis=0)
        if not self.has_speeds and not self.weather_slows:
            tu = L * (1.0 / self.speed)
        else:
            inv = T1
            if self.has_speeds:
                S = X[:, self.n_waypoint_vars :].reshape(N, q, n)
                np.divide(1.0, S.transpose(2, 1, 0), out=inv)
            else:
                inv.fill(1.0 / self.speed)
            if self.weather_slows:
                self._weather_scale(ws, inv)
            inv *= D
            tu = (ws.ones_seg @ inv.reshape(n, q * N)).reshape(q, N)
        F[:, 1] = tu.sum(axis=0)
        F[:, 2] = self._threat(ws)
        coord, safety = self._pairs(ws)
        F[:, 3] = -coord
        V[:, 0] = self._clearance(ws)
        np.subtract(L, self.scenario.constraints.max_length, out=L)
        np.maximum(L, 0.0, out=L)
        V[:, 1] = L.sum(axis=0)
        V[:, 2] = safety
        tw = np.maximum(self.t_lo - tu, 0.0)
        tw += np.maximum(tu - self.t_hi, 0.0)
        V[:, 3] = tw.sum(axis=0)
        CV = V @ (1.0 / self.cv_scales)
        return Evaluation(F, V, CV)

    def _weather_scale(self, ws: _Workspace, inv: np.ndarray) -> None:
        """Divide 1/v by the weather factor where a segment's midpoint is inside the box."""
        w = self.scenario.weather
        assert w is not None
        Y, Z = ws.Y, ws.Z
        ym, zm, inside = ws.T2, ws.T3, ws.inside
        np.add(Y[:-1], Y[1:], out=ym)
        ym *= 0.5
        np.add(Z[:-1], Z[1:], out=zm)
        zm *= 0.5
        np.greater_equal(ym, w.box_min[1], out=inside)
        inside &= ym <= w.box_max[1]
        inside &= zm >= w.box_min[2]
        inside &= zm <= w.box_max[2]
        inside &= ws.MIDX
        np.multiply(inv, 1.0 / w.speed_factor, out=inv, where=inside)

    def _pairs(self, ws: _Workspace) -> tuple[np.ndarray, np.ndarray]:
        """Coordination (sum of pair distances, points 0..n) and safety violation (1..n-1)."""
        n, N = self.n, ws.Y.shape[2]
        if self.q < 2:
            return np.full(N, self.coord_start), np.zeros(N)
        a, b = self.pair_a, self.pair_b
        dy, dz, tmp = ws.P1, ws.P2, ws.P3
        Yi, Zi = ws.Ym[1:n], ws.Z[1:n]
        np.take(Yi, a, axis=1, out=dy, mode="clip")
        np.take(Yi, b, axis=1, out=tmp, mode="clip")
        dy -= tmp
        np.take(Zi, a, axis=1, out=dz, mode="clip")
        np.take(Zi, b, axis=1, out=tmp, mode="clip")
        dz -= tmp
        np.multiply(dy, dy, out=dy)
        np.multiply(dz, dz, out=dz)
        dy += dz
        dy += ws.PDX2
        np.sqrt(dy, out=dy)
        flat = dy.reshape(-1, N)
        coord = ws.ones_pair @ flat
        coord += self.coord_start
        np.subtract(self.safe, dy, out=tmp)
        np.maximum(tmp, 0.0, out=tmp)
        return coord, ws.ones_pair @ tmp.reshape(-1, N)

    def _threat(self, ws: _Workspace) -> np.ndarray:
        """Sum over segments and radars of the metric chord length inside the sphere.

        With e_j = |P_j - C|^2 - r^2 at the points (shared by adjacent segments) and d the
        segment length, the centre projects onto the segment's line at p = (e_0 - e_1 + d^2)
        / (2 d) from P_0, the line meets the sphere at p +- h with h^2 = p^2 - e_0, and the
        chord inside the segment is max(0, min(d, p + h) - max(0, p - h)). Only segments whose
        x extent reaches the sphere are computed (the others are exactly 0).
        """
        N = ws.Y.shape[2]
        total = np.zeros(N)
        if not ws.radars:
            return total
        inv2d = ws.T3
        np.maximum(ws.D, 1e-300, out=inv2d)
        np.divide(0.5, inv2d, out=inv2d)
        for sl, pl, cy, cz, ex in ws.radars:
            e, t = ws.R1[pl], ws.R2[pl]
            np.subtract(ws.Ym[pl], cy, out=e)
            e *= e
            np.subtract(ws.Z[pl], cz, out=t)
            t *= t
            e += t
            e += ex  # e_j = |P_j - C|^2 - r^2
            e0 = e[:-1]
            p, h = ws.R3[sl], ws.R4[sl]
            np.subtract(e0, e[1:], out=p)
            p += ws.D2[sl]
            p *= inv2d[sl]  # projection of the centre, from P_0
            np.multiply(p, p, out=h)
            h -= e0
            np.maximum(h, 0.0, out=h)
            np.sqrt(h, out=h)
            hi, lo = t[:-1], e0  # reuse (e is no longer needed)
            np.add(p, h, out=hi)
            np.minimum(hi, ws.D[sl], out=hi)
            np.subtract(p, h, out=lo)
            np.maximum(lo, 0.0, out=lo)
            hi -= lo
            np.maximum(hi, 0.0, out=hi)
            rows = hi.shape[0] * hi.shape[1]
            total += ws.ones_rows[:rows] @ hi.reshape(rows, N)
        return total

    def _clearance(self, ws: _Workspace) -> np.ndarray:
        """Sum over samples of max(0, H + clearance - z), skipping provably zero segments."""
        Y, Z = ws.Y, ws.Z
        N = Y.shape[2]
        tm = self.terrain
        L0, DL, bound = ws.L0, ws.DL, ws.BND
        # linear part of H + c - z at sample t: L0 + t DL
        np.subtract(ws.LX0, Z[:-1], out=L0)
        np.subtract(ws.LDX, ws.DZ, out=DL)
        if tm.slope_y != 0.0:
            np.multiply(Y[:-1], tm.slope_y, out=bound)
            L0 += bound
            np.multiply(ws.DY, tm.slope_y, out=bound)
            DL += bound
        # max over samples of the linear part (t in {1/K, ..., 1}) ...
        np.multiply(DL, self.t[0], out=bound)
        np.maximum(bound, DL, out=bound)
        bound += L0
        # ... plus the envelope of peaks/raster over the y bands the segment covers
        bf, bp = ws.BF, ws.BP
        np.subtract(Y, self.band_y0, out=bf)
        bf *= self.band_scale
        np.maximum(bf, 0.0, out=bf)
        np.minimum(bf, _BANDS - 1.0, out=bf)
        bp[...] = bf  # truncation == floor for values >= 0
        blo, bhi = ws.I1, ws.I2
        np.minimum(bp[:-1], bp[1:], out=blo)
        np.maximum(bp[:-1], bp[1:], out=bhi)
        blo *= _BANDS
        blo += bhi
        blo += ws.ENVOFF
        env = ws.T1
        np.take(self.env_table, blo, out=env, mode="clip")
        bound += env
        np.greater(bound, -self.skip_tol, out=ws.active)
        idx = np.flatnonzero(ws.active)
        if idx.size == 0:
            return np.zeros(N)
        viol = ws.VIOL  # per segment, scattered into (n, q, N) then summed per individual
        viol.fill(0.0)
        vflat = viol.reshape(-1)
        for start in range(0, idx.size, _CHUNK):
            sel = idx[start : start + _CHUNK]
            vals = self._kV[: sel.size]
            self._clearance_chunk(ws, sel, vals)
            vflat[sel] = vals
        return ws.ones_rows @ viol.reshape(-1, N)

    def _clearance_chunk(self, ws: _Workspace, sel: np.ndarray, viol: np.ndarray) -> None:
        """Exact clearance violation of the segments ``sel`` (sorted flat indices, (n, q, N)).

        Works in (segment, sample) layout so that each peak's range of segments is a
        contiguous block of rows (every ufunc pass is contiguous, which numpy needs for SIMD).
        """
        m, K, P = sel.size, self.K, self.P
        N = ws.Y.shape[2]
        pos = sel // N  # segment position s q + u, sorted
        S = self._kS[: m * K].reshape(m, K)
        LM = self._kLM[: 2 * m].reshape(2, m)
        np.take(ws.L0.reshape(-1), sel, out=LM[0], mode="clip")
        np.take(ws.DL.reshape(-1), sel, out=LM[1], mode="clip")
        np.matmul(LM.T, self.TLT, out=S)  # linear part l0 + t dl at the K samples
        if P:
            phi = self._kPhi[:, :m]
            x0, dx, y0, dy = phi[1], phi[2], phi[3], phi[4]
            np.take(self.x0c_flat, pos, out=x0, mode="clip")
            np.take(self.dx_flat, pos, out=dx, mode="clip")
            np.take(ws.Y.reshape(-1), sel, out=y0, mode="clip")  # start point: same flat index
            y0 -= self.yc
            np.take(ws.DY.reshape(-1), sel, out=dy, mode="clip")
            np.multiply(x0, x0, out=phi[5])
            np.multiply(x0, dx, out=phi[6])
            np.multiply(dx, dx, out=phi[7])
            np.multiply(y0, y0, out=phi[8])
            np.multiply(y0, dy, out=phi[9])
            np.multiply(dy, dy, out=phi[10])
            ab = np.searchsorted(pos, self.peak_bounds)
            for p in range(P):
                lo, hi = int(ab[p]), int(ab[P + p])
                if hi <= lo:
                    continue
                Ep = self._kE[: (hi - lo) * K].reshape(hi - lo, K)
                np.matmul(phi[:, lo:hi].T, self.GT[p], out=Ep)  # exponents
                if self.clamp_exp:
                    np.maximum(Ep, _EXP_FLOOR, out=Ep)
                np.exp(Ep, out=Ep)
                if self.peak_neg[p]:
                    S[lo:hi] -= Ep
                else:
                    S[lo:hi] += Ep
        if self.terrain.has_raster:
            S += self._raster_samples(ws, sel, pos)
        np.maximum(S, 0.0, out=S)
        np.matmul(S, self._kOnes, out=viol)

    def _raster_samples(self, ws: _Workspace, sel: np.ndarray, pos: np.ndarray) -> np.ndarray:
        """Bilinear raster height at the K samples of the segments ``sel``: (m, K), a buffer."""
        tm = self.terrain
        m, K = sel.size, self.K
        ny = tm.raster_shape[1]
        LM = self._kLM[: 2 * m].reshape(2, m)  # (y0, dy) of the segments
        np.take(ws.Y.reshape(-1), sel, out=LM[0], mode="clip")
        np.take(ws.DY.reshape(-1), sel, out=LM[1], mode="clip")
        f = self._rF[: m * K].reshape(m, K)
        np.matmul(LM.T, self.TLT, out=f)  # sample y
        f -= tm.raster_y0
        f *= tm.raster_sy
        np.maximum(f, 0.0, out=f)
        np.minimum(f, ny - 1.0, out=f)
        iy = self._rI[: m * K].reshape(m, K)
        iy[...] = f  # truncation == floor for values >= 0
        np.minimum(iy, ny - 2, out=iy)
        f -= iy  # fraction along y
        k = self._rJ[: m * K].reshape(m, K)
        np.take(self.r_row, pos, axis=0, out=k, mode="clip")
        k += iy
        a = self._rA[: m * K].reshape(m, K)
        np.take(self.r_mix, k, out=a, mode="clip")
        k += 1
        b = self._kE[: m * K].reshape(m, K)
        np.take(self.r_mix, k, out=b, mode="clip")
        b -= a
        b *= f
        a += b
        return a

    def threat_mask(self, X: np.ndarray) -> np.ndarray:
        """(N, n_var) bool: the variables of waypoints in the threat area.

        A waypoint (u, j), j = 1..n-1, is in the threat area when it lies inside the weather
        box (grid coordinates, bounds included) or within threat_radius_factor x radius of a
        radar centre (metric distance, bound included). Both its y and z are marked. When
        speeds are variables, the speed of segment l (from point l-1 to point l) is marked when
        its end point P_l is in the threat area: the waypoint l for l < n, and for the last
        segment the (fixed) target.
        """
        W = self.waypoints(X)
        N, q, n = W.shape[0], self.q, self.n
        inside = self._threat_points(self.slice_x[:, 1:n], W[..., 0], W[..., 1])
        mask = np.repeat(inside[..., None], 2, axis=-1).reshape(N, -1)
        if self.has_speeds:
            tgt = self._threat_points(
                self.target[None, 0:1], self.target[None, 1:2], self.target[None, 2:3]
            )  # (1, 1)
            sp = np.concatenate([inside, np.broadcast_to(tgt, (N, q, 1))], axis=2)
            mask = np.concatenate([mask, sp.reshape(N, -1)], axis=1)
        return mask

    def _threat_points(self, x: np.ndarray, y: np.ndarray, z: np.ndarray) -> np.ndarray:
        """Grid points (broadcast) inside the weather box or near a radar (bool)."""
        hs = self.hs
        shape = np.broadcast_shapes(np.shape(x), np.shape(y), np.shape(z))
        out = np.zeros(shape, dtype=bool)
        w = self.scenario.weather
        if w is not None:
            out |= (
                (x >= w.box_min[0])
                & (x <= w.box_max[0])
                & (y >= w.box_min[1])
                & (y <= w.box_max[1])
                & (z >= w.box_min[2])
                & (z <= w.box_max[2])
            )
        for (cx, cy, cz), r2 in zip(self.threat_centres, self.threat_r2, strict=True):
            dx = hs * x - cx
            dy = hs * y - cy
            dz = z - cz
            out |= dx * dx + dy * dy + dz * dz <= r2
        return out

    def terrain_height(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Terrain height (metric) at grid (x, y), any broadcast shapes (for pictures)."""
        return self.terrain(x, y)

    def describe(self, x: np.ndarray) -> dict[str, list]:
        """One solution as a person reads it: trajectories in grid coordinates (and speeds)."""
        X = np.asarray(x, dtype=np.float64).reshape(1, -1)
        out: dict[str, list] = {"trajectories": self.points(X)[0].tolist()}
        speeds = self.speeds(X)
        if speeds is not None:
            out["speeds"] = speeds[0].tolist()
        return out

    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """The initial population: smooth terrain-following paths (docs/decisions.md)."""
        return smooth_paths(
            self.starts,
            self.target,
            self.n,
            self.xl,
            self.xu,
            n,
            rng,
            slice_x=self.slice_x[:, 1 : self.n],
            height=self.terrain,
            clearance=self.clearance,
        )

    def repair(self, X: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Re-draw the altitude of waypoints that are too low (the paper's regeneration).

        Each interior waypoint (u, j) with z < H(x, y) + clearance gets z drawn uniformly in
        [lo, h_max] with lo = H + clearance clipped to the altitude band [h_min, h_max] (so
        z = h_max when the terrain leaves no room). Only the waypoints are checked, not the
        samples between them. One uniform number is drawn per waypoint, used or not, so the
        stream advances by the same amount whatever X is. Returns a new array.
        """
        Xn = self._check(X).copy()
        W = Xn[:, : self.n_waypoint_vars].reshape(Xn.shape[0], self.q, self.n - 1, 2)
        zlo, zhi = map(float, self.scenario.uavs.altitude)
        floor = self.waypoint_terrain(W[..., 0]) + self.clearance
        low = W[..., 1] < floor
        lo = np.clip(floor, zlo, zhi)
        u = rng.random(W.shape[:-1])
        W[..., 1] = np.where(low, lo + u * (zhi - lo), W[..., 1])
        return Xn
