"""Terrain height H(x, y): grid x, y in, metric height out, vectorised over any array shape.

H = base + slope_x x + slope_y y + sum_i h_i exp(-((x - x_i)/s_i)^2 - ((y - y_i)/s_i)^2)
    [+ bilinear raster]   (docs/scenario.md, shared.scenario.model.Terrain)

Everything that does not depend on the query point (peak arrays, reciprocal spreads, the raster's
cell scale) is computed once in the constructor. The UAV problem's fast clearance kernel uses the
same attributes, and the bounds here (``raster_box_max``) to skip samples that cannot violate.
"""

from __future__ import annotations

import numpy as np

from archipel.shared.scenario.model import Space, Terrain


class TerrainModel:
    """A scenario's terrain, ready to evaluate: ``model(x, y)`` broadcasts like a ufunc.

    The raster (when present) covers the whole space; a point outside the space reads the raster
    at the nearest point of the space (edge clamping), the analytic part is evaluated as is.
    """

    def __init__(self, terrain: Terrain, space: Space) -> None:
        self.base = float(terrain.base)
        self.slope_x = float(terrain.slope_x)
        self.slope_y = float(terrain.slope_y)
        peaks = [p for p in terrain.peaks if p.height != 0.0]
        self.peak_x = np.array([p.x for p in peaks], dtype=np.float64)
        self.peak_y = np.array([p.y for p in peaks], dtype=np.float64)
        self.peak_h = np.array([p.height for p in peaks], dtype=np.float64)
        self.peak_s = np.array([p.spread for p in peaks], dtype=np.float64)
        self.peak_inv_s = 1.0 / self.peak_s
        self.n_peaks = len(peaks)
        self.raster: np.ndarray | None = None
        if terrain.raster is not None:
            r = np.ascontiguousarray(terrain.raster, dtype=np.float64)
            if r.ndim != 2 or r.shape[0] < 2 or r.shape[1] < 2:
                raise ValueError(f"terrain raster must be 2-D and at least 2 x 2, got {r.shape}")
            self.raster = r
            self.raster_flat = r.ravel()
            nx, ny = r.shape
            self.raster_shape = (nx, ny)
            self.raster_x0, self.raster_y0 = float(space.x[0]), float(space.y[0])
            # node index per grid unit: u = (x - x0) * sx, node i at u = i
            self.raster_sx = (nx - 1) / (float(space.x[1]) - float(space.x[0]))
            self.raster_sy = (ny - 1) / (float(space.y[1]) - float(space.y[0]))

    @property
    def has_raster(self) -> bool:
        return self.raster is not None

    def __call__(self, x: np.ndarray | float, y: np.ndarray | float) -> np.ndarray:
        return self.height(x, y)

    def height(self, x: np.ndarray | float, y: np.ndarray | float) -> np.ndarray:
        """H(x, y) in metres at grid points (x, y); broadcasts x against y."""
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        h = self.linear(x, y) + self.peaks(x, y)
        if self.raster is not None:
            h += self.raster_height(x, y)
        return h

    def linear(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """The plane base + slope_x x + slope_y y."""
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        return self.base + self.slope_x * x + self.slope_y * y

    def peaks(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Sum of the Gaussian peaks (one pass per peak; peaks are few)."""
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        out = np.zeros(np.broadcast_shapes(x.shape, y.shape))
        for xi, yi, hi, inv in zip(
            self.peak_x, self.peak_y, self.peak_h, self.peak_inv_s, strict=True
        ):
            u = (x - xi) * inv
            v = (y - yi) * inv
            out += hi * np.exp(-(u * u) - v * v)
        return out

    def raster_coords(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, ...]:
        """Cell indices and fractions of grid points: (ix, fx, iy, fy), edge-clamped."""
        assert self.raster is not None
        nx, ny = self.raster_shape
        ux = np.clip(
            (np.asarray(x, dtype=np.float64) - self.raster_x0) * self.raster_sx, 0.0, nx - 1.0
        )
        uy = np.clip(
            (np.asarray(y, dtype=np.float64) - self.raster_y0) * self.raster_sy, 0.0, ny - 1.0
        )
        ix = np.minimum(ux.astype(np.intp), nx - 2)
        iy = np.minimum(uy.astype(np.intp), ny - 2)
        return ix, ux - ix, iy, uy - iy

    def raster_height(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Bilinear read of the raster (0 when the terrain has none)."""
        if self.raster is None:
            return np.zeros(np.broadcast_shapes(np.shape(x), np.shape(y)))
        ix, fx, iy, fy = self.raster_coords(x, y)
        ix, fx, iy, fy = np.broadcast_arrays(ix, fx, iy, fy)
        return self.bilinear(ix, fx, iy, fy)

    def bilinear(
        self, ix: np.ndarray, fx: np.ndarray, iy: np.ndarray, fy: np.ndarray
    ) -> np.ndarray:
        """Raster value from cell indices and fractions (see ``raster_coords``)."""
        assert self.raster is not None
        ny = self.raster_shape[1]
        k = ix * ny + iy
        r = self.raster_flat
        a = r[k] + fy * (r[k + 1] - r[k])  # along y at x node ix
        b = r[k + ny] + fy * (r[k + ny + 1] - r[k + ny])  # at x node ix + 1
        return a + fx * (b - a)

    def raster_box_max(self, x_lo: float, x_hi: float, y_edges: np.ndarray) -> np.ndarray:
        """Upper bound of the raster over [x_lo, x_hi] x [y_edges[b], y_edges[b+1]], per b.

        A bilinear value is a convex combination of its cell's 4 nodes, so the maximum over
        the nodes of every cell meeting the box bounds it (to rounding; callers add a margin).
        """
        assert self.raster is not None
        nx, ny = self.raster_shape
        ilo = int(np.clip(np.floor((x_lo - self.raster_x0) * self.raster_sx), 0, nx - 1))
        ihi = int(np.clip(np.ceil((x_hi - self.raster_x0) * self.raster_sx), 0, nx - 1))
        column = self.raster[ilo : ihi + 1].max(axis=0)  # (ny,)
        edges = np.asarray(y_edges, dtype=np.float64)
        jlo = np.clip(np.floor((edges[:-1] - self.raster_y0) * self.raster_sy), 0, ny - 1).astype(
            np.intp
        )
        jhi = np.clip(np.ceil((edges[1:] - self.raster_y0) * self.raster_sy), 0, ny - 1).astype(
            np.intp
        )
        return np.array([column[a : b + 1].max() for a, b in zip(jlo, jhi, strict=True)])


class SliceTerrain:
    """H at points whose x never changes (the UAV slices): the x factor of every peak and the
    x part of the plane are computed once, so a query costs one exp per point and peak."""

    def __init__(self, model: TerrainModel, x: np.ndarray) -> None:
        self.model = model
        self.x = np.asarray(x, dtype=np.float64)
        self.lin_x = model.base + model.slope_x * self.x
        self.x_part = [
            h * np.exp(-(((self.x - xi) * inv) ** 2))
            for xi, h, inv in zip(model.peak_x, model.peak_h, model.peak_inv_s, strict=True)
        ]

    def __call__(self, y: np.ndarray) -> np.ndarray:
        """H(x, y) for y broadcasting against x (e.g. (N, *x.shape))."""
        m = self.model
        y = np.asarray(y, dtype=np.float64)
        h = np.broadcast_to(self.lin_x, y.shape).copy()
        if m.slope_y:
            h += m.slope_y * y
        d = np.empty_like(h)
        for yi, inv, xp in zip(m.peak_y, m.peak_inv_s, self.x_part, strict=True):
            np.subtract(y, yi, out=d)
            d *= inv
            np.square(d, out=d)
            np.negative(d, out=d)
            np.exp(d, out=d)
            d *= xp
            h += d
        if m.raster is not None:
            h += m.raster_height(np.broadcast_to(self.x, y.shape), y)
        return h
