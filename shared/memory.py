"""Memory: what this machine has available, byte counts for people, and which field of an
input needs more than that.

:data:`ISLAND_BASE_BYTES` is an island process before its problem; the problem's own arrays
are estimated from its sizes (``shared.scenario.footprint`` for UAV scenarios,
:func:`population_bytes` for the population of any problem).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path

__all__ = [
    "HEADROOM",
    "ISLAND_BASE_BYTES",
    "POPULATION_COPIES",
    "available_memory",
    "over_memory",
    "human_bytes",
    "population_bytes",
]

F8 = 8
POPULATION_COPIES = 8  # population-sized X arrays alive in a generation (pop, offspring, pool)
# An island process before its problem: Python, numpy, moocore and a zenoh session, measured
# as 92 MiB resident (DTLZ2, N = 100) on this project's machine; rounded up.
ISLAND_BASE_BYTES = 110 * 2**20
# The estimates are array sizes; a process holds more (fragmentation, C libraries' own
# buffers: a 100,000-segment scenario estimated at 12 GiB was resident at 14 GiB and rising).
HEADROOM = 1.5


def human_bytes(n: float) -> str:
    """``18.3 GiB``, ``512 MiB``, ``4 KiB``: a byte count for people."""
    for unit, size in (("TiB", 2**40), ("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if n >= size:
            return f"{n / size:.1f} {unit}"
    return f"{int(n)} B"


def available_memory() -> int:
    """Bytes this machine can still give (MemAvailable, or all of its memory when the
    kernel does not say)."""
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except OSError:
        pass
    return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")


def population_bytes(population: int, n_var: int) -> int:
    """The population-sized arrays of one generation (decision vectors dominate)."""
    return POPULATION_COPIES * int(population) * int(n_var) * F8


def over_memory(
    sizes: Mapping[str, int],
    available: int,
    what: Mapping[str, str] | None = None,
    hint: str = "",
) -> tuple[str, str] | None:
    """None when :data:`HEADROOM` times the total of ``sizes`` (bytes by input field) fits
    in ``available`` bytes, else the field that needs the most and a sentence: what it holds
    (``what``), its memory and the total, against what is available, then ``hint``."""
    total = sum(sizes.values())
    if total * HEADROOM <= available:
        return None
    field, most = max(sizes.items(), key=lambda kv: kv[1])
    held = f" for {what[field]}" if what and field in what else ""
    return field, (
        f"needs {human_bytes(most)} of memory{held} ({human_bytes(total)} in all), more than "
        f"{1 / HEADROOM:.0%} of the {human_bytes(available)} this machine has available{hint}"
    )
