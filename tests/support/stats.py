"""One-generation stats bodies for tests that need a valid statistics message."""

from __future__ import annotations

from typing import Any

import numpy as np

from archipel.shared.bus.stats import StatsRows


def stats_body(
    island: str,
    gen: int,
    n_obj: int = 3,
    *,
    consumed: list[list[Any]] | None = None,
    paused: bool = False,
    **values: Any,
) -> dict[str, Any]:
    """A stats body of one row of ``island`` at ``gen``; ``values`` replace the row's."""
    row = {
        "gen": gen, "evaluations": 10 * gen, "means": np.zeros(n_obj), "pc1": 0.8, "pc2": 0.8,
        "feasible_share": 1.0, "front_size": 1, "hv": 0.0, "population": 10, "immigrants": 0,
    }  # fmt: skip
    row.update(values)
    rows = StatsRows()
    rows.add(row, consumed or [])
    return rows.body(island, paused)
