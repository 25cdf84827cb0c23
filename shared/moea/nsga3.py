"""NSGA-III (Deb and Jain 2014): the base loop's mating (binary tournament by CV, then a
coin) and variation (SBX on every pair, per-variable 0.5, eta_c 30; polynomial mutation at
1/n, eta_m 20; no segments, no repair: ``variation = "own"``, the default), and
reference-direction survival over R = P + Q + immigrants (``survival.nsga3_survival``).
With ``variation = "dsnsga3"`` it breeds with DSNSGA-III's variation, repair included
(``repair = true``, the default), and is DSNSGA-III bit for bit."""

from __future__ import annotations

import numpy as np

from archipel.shared.moea.base import Algorithm, State
from archipel.shared.moea.population import Population
from archipel.shared.moea.survival import Normalisation, nsga3_survival


class NSGA3(Algorithm):
    """Deb and Jain's NSGA-III with constrained tournament and feasible-first survival."""

    name = "nsga3"

    def survive(self, state: State, pool: Population) -> tuple[Population, Normalisation]:
        """NSGA-III survival of N members; the normalisation memory goes on."""
        idx, memory = nsga3_survival(
            pool.F, pool.CV, self.n, self.ref_dirs, state.memory, state.rng
        )
        return pool.take(np.sort(idx)), memory
