"""A population as four aligned arrays; never per-individual objects."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from archipel.shared.problems.base import Evaluation, Problem


@dataclass(frozen=True)
class Population:
    """Decision variables X (N x D), objectives F (N x M, minimised), violations V (N x C)
    and total violation CV (N,)."""

    X: np.ndarray
    F: np.ndarray
    V: np.ndarray
    CV: np.ndarray

    def __len__(self) -> int:
        return self.X.shape[0]

    @classmethod
    def evaluated(cls, problem: Problem, X: np.ndarray) -> Population:
        """Evaluate X on the problem and hold the result."""
        ev: Evaluation = problem.evaluate(X)
        return cls(X, ev.F, ev.V, ev.CV)

    @classmethod
    def empty(cls, n_var: int, n_obj: int, n_con: int) -> Population:
        return cls(np.empty((0, n_var)), np.empty((0, n_obj)), np.empty((0, n_con)), np.empty(0))

    def take(self, idx: np.ndarray) -> Population:
        """The sub-population at the given indices (a copy)."""
        return Population(self.X[idx], self.F[idx], self.V[idx], self.CV[idx])

    @staticmethod
    def concat(*parts: Population) -> Population:
        """Stack populations row-wise, in the given order."""
        return Population(
            np.concatenate([p.X for p in parts]),
            np.concatenate([p.F for p in parts]),
            np.concatenate([p.V for p in parts]),
            np.concatenate([p.CV for p in parts]),
        )

    @property
    def feasible(self) -> np.ndarray:
        return self.CV <= 0.0
