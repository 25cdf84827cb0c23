"""DSNSGA-III (Bai et al.): NSGA-III's mating and survival with DSNSGA-III's variation
(``segmented.SegmentedVariation``: segmented, dynamic crossover, mutation, repair)."""

from __future__ import annotations

import numpy as np

from archipel.shared.moea.base import State
from archipel.shared.moea.population import Population
from archipel.shared.moea.segmented import SegmentedVariation, pc_objectives
from archipel.shared.moea.survival import Normalisation, nsga3_survival

__all__ = ["DSNSGA3", "pc_objectives"]


class DSNSGA3(SegmentedVariation):
    """Bai et al.'s DSNSGA-III: segmented SBX with dynamic pc1/pc2, mutation, repair."""

    name = "dsnsga3"

    def survive(self, state: State, pool: Population) -> tuple[Population, Normalisation]:
        """NSGA-III survival of N members, as in NSGA-III."""
        idx, memory = nsga3_survival(
            pool.F, pool.CV, self.n, self.ref_dirs, state.memory, state.rng
        )
        return pool.take(np.sort(idx)), memory
