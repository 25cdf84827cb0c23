"""The problem protocol: what an algorithm may ask of a problem, over whole populations."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np


@dataclass(frozen=True)
class Evaluation:
    """Objectives (minimised), per-constraint violations (>= 0) and total violation CV."""

    F: np.ndarray  # (N, M)
    V: np.ndarray  # (N, C)
    CV: np.ndarray  # (N,)


class Problem(Protocol):
    """A box-bounded, possibly constrained many-objective problem.

    ``evaluate`` takes a whole population X (N x n_var) at once. ``signs`` turns the minimised
    F into the values a person reads (``reported = F * signs``), e.g. -1 for a maximised
    objective. ``hv_ideal`` and ``hv_reference`` are the fixed corners of the hypervolume
    box in minimised objective space (ideal < reference in every objective); every
    hypervolume of archipel is normalised by :meth:`hv_box`. A problem that subclasses
    ``Problem`` inherits :meth:`hv_box`, built from those two; one that does not subclass
    it defines ``hv_box`` itself.
    """

    name: str
    n_var: int
    n_obj: int
    xl: np.ndarray
    xu: np.ndarray
    objective_names: tuple[str, ...]
    constraint_names: tuple[str, ...]
    signs: np.ndarray
    hv_ideal: np.ndarray
    hv_reference: np.ndarray

    def evaluate(self, X: np.ndarray) -> Evaluation: ...

    def hv_box(self) -> tuple[np.ndarray, np.ndarray]:
        """The (ideal, reference) box of the hypervolume as float arrays, fixed for the
        problem so that hypervolumes of different runs and islands compare."""
        return np.asarray(self.hv_ideal, float), np.asarray(self.hv_reference, float)


class Segmentable(Protocol):
    """A problem whose variables split into blocks with a 'threat' part (DSNSGA-III).

    ``blocks`` (n_var,) gives each variable's block (one per UAV); ``threat_mask(X)``
    (N x n_var, bool) marks the variables that lie in the threat area for each individual;
    ``pc_objectives`` names the objective indices that drive pc1 (threat area) and pc2.
    """

    blocks: np.ndarray
    pc_objectives: tuple[tuple[int, int], tuple[int, int]]

    def threat_mask(self, X: np.ndarray) -> np.ndarray: ...


class Repairable(Protocol):
    """A problem that can re-draw infeasible parts of a population (the paper's repair)."""

    def repair(self, X: np.ndarray, rng: np.random.Generator) -> np.ndarray: ...
