"""RVEA (Cheng, Jin, Olhofer, Sendhoff 2016) on the generation loop of ``base``.

Reference: PlatEMO ``Algorithms/Multi-objective optimization/RVEA`` (``RVEA.m``,
``EnvironmentalSelection.m``, ``ReferenceVectorAdaptation.m``); pymoo 0.6.2's
``pymoo/algorithms/moo/rvea.py`` is the test oracle of the selection. One generation:

1. Mating: 2 * ceil(N / 2) parents drawn uniformly with replacement from the population
   (PlatEMO ``randi``); variation is the base loop's, NSGA-III's (SBX on every pair,
   eta_c from the settings, polynomial mutation at 1/n, eta_m), so the comparison is fair.
   N = the settings' population: every algorithm evaluates N children per generation.
2. R = P + Q + immigrants. Angle-penalised distance selection (:func:`apd_survival`) with
   theta = (g / G)^alpha, g the generation being made, G ``settings.generations``.
3. Every ceil(fr * G) generations the reference vectors are adapted to the survivors:
   V = V0 * (max F - min F) (:func:`adapted_vectors`).

The population is at most |V| and may shrink when vectors stay empty, as in both
references. V0 is NSGA-III's Das-Dennis set (``settings.partitions``: 84 vectors for four
objectives), with fewer partitions when that set outnumbers N (as PlatEMO's
``UniformPoint(N, M)``, which gives the same 84 for N = 100), so |P| <= N.

Constraint handling (PlatEMO's RVEA ``EnvironmentalSelection``): inside each reference
vector's subpopulation a feasible member always beats an infeasible one; feasible
members compare by APD, and a vector with no feasible member keeps its member of smallest
CV. That is Deb's constrained domination applied per vector. One deviation: the origin of
the angles is the minimum over the *feasible* members of R (PlatEMO: over all of R), so an
infeasible outlier cannot move it; with no feasible member it is the minimum over R.

State: the adapted vectors are V0 scaled by the survivors' range at the last adaptation, so
``State.memory`` holds that frame: ``ideal`` and ``nadir`` are the survivors' (feasible, if
any) min and max at the last adaptation (+inf and None before the first one), ``worst`` the
cumulative max over the feasible pools, ``extremes`` None. The vectors are rebuilt from it
every step, so a checkpoint resumes bit for bit without new fields; and normalising by
(ideal, nadir) then associating with ``ref_dirs`` (V0), as the island's emigrant choice
does, is association with the adapted vectors.
"""

from __future__ import annotations

from math import ceil

import numpy as np

from archipel.shared.moea.base import Algorithm, State
from archipel.shared.moea.population import Population
from archipel.shared.moea.refpoints import RefDirs, das_dennis, n_das_dennis
from archipel.shared.moea.survival import Normalisation, update_ideal_worst
from archipel.shared.problems.base import Problem
from archipel.shared.scenario.model import AlgorithmSettings

__all__ = ["RVEA", "adapted_vectors", "apd_survival", "vector_gamma"]

_TINY = 1e-64  # pymoo's floor for distances and gamma
_MIN_SCALE = 1e-6  # relative floor of an adaptation range (a flat objective)


def vector_gamma(unit: np.ndarray) -> np.ndarray:
    """gamma_i: the smallest angle between unit vector i and any other (PlatEMO: the cosine
    matrix with its diagonal set to 0, so gamma <= pi/2), floored at 1e-64 (pymoo) so that
    duplicate vectors do not divide by zero. A single vector gets pi/2."""
    cos = unit @ unit.T
    np.fill_diagonal(cos, 0.0)
    best = cos.max(axis=1)
    return np.maximum(np.arccos(np.clip(best, -1.0, 1.0)), _TINY)


def adapted_vectors(V0: np.ndarray, ideal: np.ndarray, nadir: np.ndarray | None) -> np.ndarray:
    """Unit reference vectors V0 * (nadir - ideal) (PlatEMO ``ReferenceVectorAdaptation``).

    With no frame yet (``nadir`` None or not finite) they are V0's unit vectors. A range
    below 1e-6 of the largest range (an objective flat over the survivors, e.g. threat 0
    everywhere) is raised to that, so no vector becomes zero or a duplicate of another.
    """
    V = np.asarray(V0, dtype=np.float64)
    if nadir is not None and np.isfinite(ideal).all() and np.isfinite(nadir).all():
        scale = np.asarray(nadir, dtype=np.float64) - ideal
        top = scale.max()
        if top > 0.0:
            V = V * np.maximum(scale, _MIN_SCALE * top)
    return V / np.linalg.norm(V, axis=1, keepdims=True)


def apd_survival(
    F: np.ndarray,
    CV: np.ndarray | None,
    unit: np.ndarray,
    gamma: np.ndarray,
    theta: float,
) -> np.ndarray:
    """RVEA's environmental selection: at most one survivor per reference vector.

    F (n, M) minimised objectives, CV (n,) violations (None: all feasible), ``unit`` (H, M)
    unit reference vectors, ``gamma`` (H,) from :func:`vector_gamma`, ``theta`` = (t/T)^alpha.
    F' = F - min F (min over the feasible rows, if any); each row goes to the vector of
    smallest angle (first on ties; a row at the origin has angle pi/2 to all and goes to
    vector 0). Per vector with members: the feasible member of least
    APD = (1 + M * theta * angle / gamma) * |F'|, else the member of least CV; ties go to the
    first row. Returns the survivors' row indices, ascending.
    """
    F = np.asarray(F, dtype=np.float64)
    n, n_obj = F.shape
    if n == 0:
        return np.zeros(0, dtype=np.intp)
    if CV is None:
        infeasible = np.zeros(n, dtype=bool)
    else:
        infeasible = np.asarray(CV, dtype=np.float64).reshape(n) > 0.0
    origin_rows = F[~infeasible] if not infeasible.all() else F
    Ft = F - origin_rows.min(axis=0)
    norm = np.sqrt(np.vecdot(Ft, Ft))
    cos = (Ft @ unit.T) / np.maximum(norm, _TINY)[:, None]
    assoc = cos.argmax(axis=1)  # the smallest angle: arccos is decreasing
    angle = np.arccos(np.clip(cos[np.arange(n), assoc], -1.0, 1.0))
    apd = (1.0 + n_obj * theta * angle / gamma[assoc]) * norm
    if infeasible.any():
        key = np.where(infeasible, np.asarray(CV, dtype=np.float64).reshape(n), apd)
    else:
        key = apd
    # per vector: feasible before infeasible, then by key, then by row (lexsort is stable)
    order = np.lexsort((key, infeasible, assoc))
    a = assoc[order]
    first = np.ones(n, dtype=bool)
    first[1:] = a[1:] != a[:-1]
    return np.sort(order[first])


class RVEA(Algorithm):
    """Reference vector guided EA: random mating, APD selection, vector adaptation."""

    name = "rvea"

    def __init__(
        self,
        problem: Problem,
        settings: AlgorithmSettings | None = None,
        population: int | None = None,
    ) -> None:
        super().__init__(problem, settings, population)
        # V0: NSGA-III's Das-Dennis points (84 for M = 4, p = 6), with fewer partitions if
        # they outnumber N (PlatEMO's UniformPoint: at most N vectors), so |P| <= N
        p = self.settings.partitions
        while p > 1 and n_das_dennis(problem.n_obj, p) > self.n:
            p -= 1
        if p != self.settings.partitions:
            self.ref_dirs = RefDirs(das_dennis(problem.n_obj, p))
        self.V0 = np.array(self.ref_dirs.Z)
        self.alpha = float(self.settings.rvea_alpha)
        self.max_gen = max(1, int(self.settings.generations))
        self.adapt_every = max(1, ceil(float(self.settings.rvea_fr) * self.max_gen))
        self._cache: tuple[bytes, np.ndarray, np.ndarray] | None = None

    # -- pieces --------------------------------------------------------------------------
    def vectors(self, memory: Normalisation) -> tuple[np.ndarray, np.ndarray]:
        """The current unit vectors and their gamma, rebuilt from the memory's frame."""
        nadir = memory.nadir
        key = memory.ideal.tobytes() + (b"" if nadir is None else nadir.tobytes())
        if self._cache is None or self._cache[0] != key:
            unit = adapted_vectors(self.V0, memory.ideal, nadir)
            self._cache = (key, unit, vector_gamma(unit))
        return self._cache[1], self._cache[2]

    def theta(self, gen: int) -> float:
        """(gen / G)^alpha, gen/G capped at 1 (a run beyond its budget keeps the last)."""
        return min(gen / self.max_gen, 1.0) ** self.alpha

    def select_parents(self, state: State) -> np.ndarray:
        """(ceil(N / 2), 2) parent indices, uniform with replacement (PlatEMO ``randi``)."""
        n_pairs = (self.n + 1) // 2
        return state.rng.integers(0, len(state.pop), size=(n_pairs, 2))

    def survive(self, state: State, pool: Population) -> tuple[Population, Normalisation]:
        """APD selection with the current vectors, then the memory (adapted if due)."""
        gen = state.gen + 1
        unit, gamma = self.vectors(state.memory)
        pop = pool.take(apd_survival(pool.F, pool.CV, unit, gamma, self.theta(gen)))
        return pop, self.update_memory(state.memory, pool, pop, gen)

    def update_memory(
        self, memory: Normalisation, pool: Population, pop: Population, gen: int
    ) -> Normalisation:
        """Cumulative worst over feasible pools; the adaptation frame every ``adapt_every``
        generations: the survivors' (feasible, if any) min and max."""
        feasible = pool.CV <= 0.0
        worst = memory.worst
        if feasible.any():
            _, worst = update_ideal_worst(pool.F[feasible], memory.ideal, memory.worst)
        ideal, nadir = memory.ideal, memory.nadir
        if gen % self.adapt_every == 0 and len(pop):
            ok = pop.CV <= 0.0
            Fs = pop.F[ok] if ok.any() else pop.F
            ideal, nadir = Fs.min(axis=0), Fs.max(axis=0)
        return Normalisation(ideal, worst, None, nadir)
