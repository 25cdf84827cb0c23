"""Island identity and seeding: the seed index of an island id and its random streams.

Every island draws from children of ``SeedSequence(seed)``: the spawn key names the island
(its seed index) and, beyond the evolution stream, the purpose. The live island, ``solve``,
``replay --verify`` and the experiment runner all take their streams from here, so a given
id, seed and stream always give the same numbers.
"""

from __future__ import annotations

import zlib

import numpy as np

__all__ = ["EMIGRATION", "EVOLUTION", "island_index", "island_rng"]

EVOLUTION = 0  # the algorithm's stream: initial population, variation, survival ties
EMIGRATION = 1  # who emigrates, so that the topology never perturbs the evolution stream


def island_index(island: str) -> int:
    """The seed index of an island: its id as an integer, or (for a non-numeric id) a
    stable 31-bit hash of it, so every id gets its own reproducible stream."""
    try:
        i = int(island)
        if i >= 0:
            return i
    except ValueError:
        pass
    return zlib.crc32(island.encode()) & 0x7FFFFFFF


def island_rng(seed: int, index: int = 0, stream: int = EVOLUTION) -> np.random.Generator:
    """Stream ``stream`` of the island with seed index ``index`` (a single-island solve is
    island 0).

    The evolution stream is the child of ``SeedSequence(seed)`` with spawn key ``(index,)``,
    which equals ``SeedSequence(seed).spawn(n)[index]`` for any n > index, so it does not
    depend on how many islands a run has; another stream has spawn key ``(index, stream)``."""
    key = (index,) if stream == EVOLUTION else (index, stream)
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=key))
