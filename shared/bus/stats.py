"""Island statistics column-wise: the rows an island gathers between two stats messages.

An island reports every generation, but sends the rows of several generations in one
``stats`` message (one array per statistic, a row per generation), so a receiver decodes
arrays instead of one message per generation. :class:`StatsRows` is the island's side;
:func:`rows_of` turns a received body back into one dict per generation, for readers of a
log that walk generation by generation (``replay --verify``, the log summary).
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

__all__ = ["FLOATS", "INTS", "StatsRows", "rows_of"]

INTS = ("gen", "evaluations", "front_size", "population", "immigrants")
FLOATS = ("pc1", "pc2", "feasible_share", "hv")


class StatsRows:
    """Rows of statistics not sent yet; :meth:`body` makes one stats body of them."""

    def __init__(self, clock: Any = time.monotonic) -> None:
        self.clock = clock
        self.rows: list[Mapping[str, Any]] = []
        self.consumed: list[Sequence[list[Any]]] = []
        self.pc_means: list[np.ndarray | None] = []
        self.pc_basis: list[np.ndarray | None] = []
        self.at: list[float] = []

    def __len__(self) -> int:
        return len(self.rows)

    def add(
        self,
        stats: Mapping[str, Any],
        consumed: Sequence[list[Any]],
        pc_means: tuple[np.ndarray, np.ndarray] | None = None,
        pc_basis: np.ndarray | None = None,
    ) -> None:
        """One generation's statistics (``state_stats``), its consumed batches, the pc means
        it used and its formula (10) means for the other islands (pc_scope = global)."""
        self.rows.append(stats)
        self.consumed.append(consumed)
        self.pc_means.append(None if pc_means is None else np.array(pc_means, dtype=np.float64))
        self.pc_basis.append(None if pc_basis is None else np.array(pc_basis, dtype=np.float64))
        self.at.append(self.clock())

    def body(
        self, island: str, paused: bool, dropped: Mapping[str, int] | None = None
    ) -> dict[str, Any]:
        """The stats body of the rows held (at least one), which are then forgotten."""
        rows, now = self.rows, self.clock()
        n_obj = len(rows[0]["means"])
        body: dict[str, Any] = {"island": island}
        for k in INTS:
            body[k] = np.array([r[k] for r in rows], dtype=np.int64)
        body["means"] = np.array([r["means"] for r in rows], dtype=np.float64).reshape(-1, n_obj)
        for k in FLOATS:
            body[k] = np.array([r[k] for r in rows], dtype=np.float64)
        body["age"] = np.maximum(0.0, now - np.array(self.at, dtype=np.float64))
        body["consumed_n"] = np.array([len(c) for c in self.consumed], dtype=np.int64)
        body["consumed"] = [list(x) for c in self.consumed for x in c]
        body["paused"] = bool(paused)
        if dropped is not None:
            body["dropped"] = dict(dropped)
        if any(p is not None for p in self.pc_means):
            nan = np.full((2, n_obj), np.nan)
            body["pc_means"] = np.array([nan if p is None else p for p in self.pc_means])
        if any(p is not None for p in self.pc_basis):
            nan = np.full(n_obj, np.nan)
            body["pc_basis"] = np.array([nan if p is None else p for p in self.pc_basis])
        self.rows, self.consumed, self.pc_means, self.pc_basis, self.at = [], [], [], [], []
        return body


def rows_of(body: Mapping[str, Any]) -> list[dict[str, Any]]:
    """One dict per generation of a stats body: the island, its ints and floats as Python
    numbers, ``means`` (and ``pc_means`` and ``pc_basis`` where used) as arrays, ``consumed`` as
    [src, batch] pairs, and the body's ``paused`` and ``dropped``."""
    cols = {k: body[k].tolist() for k in (*INTS, *FLOATS)}
    ends = np.cumsum(body["consumed_n"]).tolist()
    pcs, basis = body.get("pc_means"), body.get("pc_basis")
    out = []
    start = 0
    for i, end in enumerate(ends):
        row: dict[str, Any] = {"island": body["island"]}
        row.update({k: v[i] for k, v in cols.items()})
        row["means"] = body["means"][i]
        row["consumed"] = [list(x) for x in body["consumed"][start:end]]
        row["paused"] = body["paused"]
        row["dropped"] = body.get("dropped") or {}
        if pcs is not None and not np.isnan(pcs[i]).all():
            row["pc_means"] = pcs[i]
        if basis is not None and not np.isnan(basis[i]).all():
            row["pc_basis"] = basis[i]
        out.append(row)
        start = end
    return out
