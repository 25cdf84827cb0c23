"""DTLZ1-DTLZ4 (Deb, Thiele, Laumanns, Zitzler 2002), vectorised, for validating the MOEAs.

Any number of objectives M >= 2 with n_var = M + k - 1 (k = 5 for DTLZ1, 10 otherwise); the
formulas are pymoo 0.6.2's (``pymoo/problems/many/dtlz.py``), DTLZ4 with alpha = 100. Each
problem carries reference samples of its Pareto front for IGD (``pareto_front``) and an
ideal/reference box for a normalised hypervolume (``hv_ideal``, ``hv_reference``): 1.1 times
the front's nadir from the ideal 0, i.e. 0.55 for DTLZ1 (nadir 0.5) and 1.1 for DTLZ2-4
(nadir 1): the common convention, applied with the same 10 % margin to both front shapes.
"""

from __future__ import annotations

from math import comb

import numpy as np

from archipel.shared.moea.refpoints import das_dennis
from archipel.shared.problems.base import Evaluation, Problem

__all__ = ["DTLZ", "DTLZ1", "DTLZ2", "DTLZ3", "DTLZ4", "make_dtlz"]


class DTLZ(Problem):
    """Common part of DTLZ1-4: bounds [0, 1]^n, the g functions and the front samples.

    Position variables are x[:, :M-1], distance variables x[:, M-1:] (k of them).
    """

    default_k: int = 10
    #: nadir of the Pareto front (every coordinate), used for the HV reference point.
    front_nadir: float = 1.0
    #: x_M value at which g = 0, i.e. a point lies on the Pareto front.
    optimal_distance: float = 0.5

    def __init__(self, n_obj: int = 3, n_var: int | None = None) -> None:
        if n_obj < 2:
            raise ValueError(f"{type(self).__name__}: n_obj must be >= 2, got {n_obj}")
        if n_var is None:
            n_var = n_obj + self.default_k - 1
        if n_var < n_obj:
            raise ValueError(
                f"{type(self).__name__}: n_var must be >= n_obj (k >= 1), got {n_var} < {n_obj}"
            )
        self.name = type(self).__name__
        self.n_obj = int(n_obj)
        self.n_var = int(n_var)
        self.k = self.n_var - self.n_obj + 1
        self.xl = np.zeros(self.n_var)
        self.xu = np.ones(self.n_var)
        self.objective_names = tuple(f"f{i + 1}" for i in range(self.n_obj))
        self.constraint_names: tuple[str, ...] = ()
        self.signs = np.ones(self.n_obj)
        self.hv_ideal = np.zeros(self.n_obj)
        self.hv_reference = np.full(self.n_obj, 1.1 * self.front_nadir)

    def __repr__(self) -> str:
        return f"{self.name}(n_obj={self.n_obj}, n_var={self.n_var})"

    # -- pieces -------------------------------------------------------------------------------

    def _split(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        X = np.asarray(X, dtype=np.float64)
        if X.ndim != 2 or X.shape[1] != self.n_var:
            raise ValueError(f"{self.name}: X must be (N, {self.n_var}); got {X.shape}")
        return X[:, : self.n_obj - 1], X[:, self.n_obj - 1 :]

    def _g_rastrigin(self, XM: np.ndarray) -> np.ndarray:
        """DTLZ1/3's multimodal distance function, 100 (k + sum((x-.5)^2 - cos(20 pi (x-.5))))."""
        d = XM - 0.5
        return 100 * (self.k + np.sum(np.square(d) - np.cos(20 * np.pi * d), axis=1))

    @staticmethod
    def _g_sphere(XM: np.ndarray) -> np.ndarray:
        """DTLZ2/4's distance function, sum((x - 0.5)^2)."""
        return np.sum(np.square(XM - 0.5), axis=1)

    @staticmethod
    def _spherical(Xp: np.ndarray, g: np.ndarray, alpha: float = 1.0) -> np.ndarray:
        """f_i = (1+g) prod_{j < M-1-i} cos(t_j) * sin(t_{M-1-i}) (i > 0), t = x^alpha pi/2."""
        theta = np.power(Xp, alpha) * np.pi / 2.0
        n = Xp.shape[0]
        ones = np.ones((n, 1))
        prefix = np.cumprod(np.hstack([ones, np.cos(theta)]), axis=1)  # prefix[:, j] = prod_<j
        tail = np.hstack([ones, np.sin(theta)[:, ::-1]])
        return (1.0 + g)[:, None] * prefix[:, ::-1] * tail

    def evaluate(self, X: np.ndarray) -> Evaluation:
        """Objectives of a whole population X (N, n_var); no constraints (V is (N, 0))."""
        F = self._objectives(*self._split(X))
        n = F.shape[0]
        return Evaluation(F=F, V=np.zeros((n, 0)), CV=np.zeros(n))

    def _objectives(self, Xp: np.ndarray, XM: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    # -- the front ----------------------------------------------------------------------------

    def _partitions(self, n_points: int) -> int:
        """The largest Das-Dennis p with at most n_points points (at least p = 1)."""
        p = 1
        while comb(p + 1 + self.n_obj - 1, self.n_obj - 1) <= n_points:
            p += 1
        return p

    def pareto_front(self, n_points: int = 1000) -> np.ndarray:
        """Reference points on the Pareto front for IGD: Das-Dennis directions mapped onto it.

        Uses the largest Das-Dennis set with at most ``n_points`` points (H = C(p+M-1, M-1),
        e.g. 969 for M = 4 and n_points = 1000; never fewer than M points).
        """
        W = das_dennis(self.n_obj, self._partitions(n_points))
        return self._front_from_simplex(W)

    def _front_from_simplex(self, W: np.ndarray) -> np.ndarray:
        """Project simplex points onto the unit sphere's positive orthant (DTLZ2-4)."""
        return W / np.linalg.norm(W, axis=1, keepdims=True)

    def optimal_solutions(self, position: np.ndarray) -> np.ndarray:
        """Pareto-optimal X for given position variables (N, M-1): x_M = 0.5."""
        position = np.asarray(position, dtype=np.float64)
        n = position.shape[0]
        return np.hstack([position, np.full((n, self.k), self.optimal_distance)])


class DTLZ1(DTLZ):
    """Linear front sum(f) = 0.5, with a multimodal g (11^k - 1 local fronts)."""

    default_k = 5
    front_nadir = 0.5

    def _objectives(self, Xp: np.ndarray, XM: np.ndarray) -> np.ndarray:
        g = self._g_rastrigin(XM)
        n = Xp.shape[0]
        ones = np.ones((n, 1))
        prefix = np.cumprod(np.hstack([ones, Xp]), axis=1)
        tail = np.hstack([ones, (1.0 - Xp)[:, ::-1]])
        return (0.5 * (1.0 + g))[:, None] * prefix[:, ::-1] * tail

    def _front_from_simplex(self, W: np.ndarray) -> np.ndarray:
        return 0.5 * W


class DTLZ2(DTLZ):
    """Spherical front sum(f^2) = 1, unimodal g."""

    def _objectives(self, Xp: np.ndarray, XM: np.ndarray) -> np.ndarray:
        return self._spherical(Xp, self._g_sphere(XM))


class DTLZ3(DTLZ):
    """Spherical front with DTLZ1's multimodal g."""

    def _objectives(self, Xp: np.ndarray, XM: np.ndarray) -> np.ndarray:
        return self._spherical(Xp, self._g_rastrigin(XM))


class DTLZ4(DTLZ):
    """Spherical front, biased density: position variables enter as x^alpha (alpha = 100)."""

    def __init__(self, n_obj: int = 3, n_var: int | None = None, alpha: float = 100.0) -> None:
        super().__init__(n_obj, n_var)
        self.alpha = float(alpha)

    def _objectives(self, Xp: np.ndarray, XM: np.ndarray) -> np.ndarray:
        return self._spherical(Xp, self._g_sphere(XM), self.alpha)


_PROBLEMS: dict[str, type[DTLZ]] = {"dtlz1": DTLZ1, "dtlz2": DTLZ2, "dtlz3": DTLZ3, "dtlz4": DTLZ4}


def make_dtlz(name: str, n_obj: int, n_var: int | None = None) -> DTLZ:
    """DTLZ problem by name ("dtlz1".."dtlz4", any case) with n_obj objectives."""
    try:
        cls = _PROBLEMS[name.strip().lower()]
    except KeyError:
        raise ValueError(
            f"unknown DTLZ problem {name!r}; choose one of {sorted(_PROBLEMS)}"
        ) from None
    return cls(n_obj=n_obj, n_var=n_var)
