"""Island fronts as deltas: what an island sends, and how a receiver rebuilds each front.

An island numbers the members of its fronts (ids of one ``stream``: one island process) and
sends a front as its member ids in order plus the rows of the members the previous front of
the stream did not hold (``fresh``); a full front carries every row. ``seq`` counts the
stream's fronts. A receiver keeps each island's last front and rebuilds the next one from it;
a delta that does not follow the front it holds (another stream, a gap in ``seq``) cannot be
rebuilt and is counted until a full front resynchronises the receiver.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from archipel.shared.moea.population import Population

__all__ = ["BLOCK", "FULL_EVERY", "FrontReducer", "FrontSender", "full_front"]

FULL_EVERY = 100  # a full front every this many fronts of a stream, besides the first
BLOCK = ("X", "F", "V", "CV")


def _keys(X: np.ndarray) -> list[bytes]:
    """One hashable key per decision vector (a member's identity within a stream)."""
    X = np.ascontiguousarray(X, dtype=np.float64)
    return [row.tobytes() for row in X]


def full_front(
    island: str, gen: int, rows: Mapping[str, np.ndarray], stream: int = 0, seq: int = 0
) -> dict[str, Any]:
    """A full front body of ``rows`` (X, F, V, CV), members numbered 0, 1, ...: what a
    writer that keeps no stream (a simulator, a test) sends."""
    k = len(rows["X"])
    return {
        "island": island,
        "gen": int(gen),
        "stream": stream,
        "seq": seq,
        "full": True,
        "ids": np.arange(k, dtype=np.int64),
        "fresh": np.ones(k, dtype=bool),
        **{c: rows[c] for c in BLOCK},
    }


class FrontSender:
    """An island's side: numbers members and writes front bodies (full or delta)."""

    def __init__(self, stream: int, full_every: int = FULL_EVERY) -> None:
        self.stream, self.full_every = stream, full_every
        self.seq = -1
        self.next_id = 0
        self.held: dict[bytes, list[int]] = {}  # the last front's members, by X row

    def body(self, island: str, gen: int, front: Population, full: bool = False) -> dict[str, Any]:
        """The next front message body of ``front`` (full on request, on the stream's first
        front and every ``full_every`` fronts)."""
        self.seq += 1
        full = full or self.seq % self.full_every == 0
        ids = np.empty(len(front), dtype=np.int64)
        fresh = np.ones(len(front), dtype=bool)
        held, now = self.held, {}
        for i, k in enumerate(_keys(front.X)):
            old = held.get(k)
            if old:
                ids[i] = old.pop()
                fresh[i] = full
            else:
                ids[i] = self.next_id
                self.next_id += 1
            now.setdefault(k, []).append(int(ids[i]))
        self.held = now
        rows = front.take(np.flatnonzero(fresh))
        return {
            "island": island,
            "gen": int(gen),
            "stream": self.stream,
            "seq": self.seq,
            "full": bool(full),
            "ids": ids,
            "fresh": fresh,
            **{k: np.ascontiguousarray(getattr(rows, k), dtype=np.float64) for k in BLOCK},
        }


@dataclass
class _Held:
    """A receiver's last front of one island."""

    stream: int
    seq: int
    ids: np.ndarray
    rows: dict[str, np.ndarray]


class FrontReducer:
    """A receiver's side: the last front of every island, and the whole fronts rebuilt.
    ``gaps`` counts the deltas it could not rebuild, by island; ``behind`` holds the islands
    whose next full front it waits for."""

    def __init__(self) -> None:
        self.held: dict[str, _Held] = {}
        self.gaps: Counter[str] = Counter()
        self.behind: set[str] = set()

    def apply(self, b: Mapping[str, Any]) -> dict[str, Any] | None:
        """The whole front ``b`` stands for (island, gen, stream, seq and X, F, V, CV of every
        member in order); None for an older front of the stream, a repeated delta, or a delta
        that does not follow the front held (then the island is ``behind``). A full front
        always resynchronises."""
        island = b["island"]
        last = self.held.get(island)
        same = last is not None and last.stream == b["stream"]
        if same and (b["seq"] < last.seq or (b["seq"] == last.seq and not b["full"])):
            return None
        fresh = np.asarray(b["fresh"], dtype=bool)
        ids = np.asarray(b["ids"], dtype=np.int64)
        if b["full"]:
            rows = {k: np.asarray(b[k]) for k in BLOCK}
        elif same and b["seq"] == last.seq + 1:
            rows = self._rebuild(last, ids, fresh, b)
        else:
            rows = None
        if rows is None:
            self.gaps[island] += 1
            self.behind.add(island)
            return None
        self.behind.discard(island)
        self.held[island] = _Held(int(b["stream"]), int(b["seq"]), ids, rows)
        return {
            "island": island,
            "gen": b["gen"],
            "stream": b["stream"],
            "seq": b["seq"],
            **rows,
        }

    @staticmethod
    def _rebuild(
        last: _Held, ids: np.ndarray, fresh: np.ndarray, b: Mapping[str, Any]
    ) -> dict[str, np.ndarray] | None:
        """The rows of a delta: fresh ones from ``b``, the others from ``last`` by id (None
        when an id is not in it)."""
        order = np.argsort(last.ids, kind="stable")
        kept = ids[~fresh]
        pos = np.searchsorted(last.ids, kept, sorter=order)
        pos = np.minimum(pos, max(len(order) - 1, 0))
        if len(kept) and (not len(order) or (last.ids[order[pos]] != kept).any()):
            return None
        at = order[pos] if len(kept) else np.empty(0, dtype=np.int64)
        rows = {}
        for k in BLOCK:
            old, new = last.rows[k], np.asarray(b[k])
            out = np.empty((len(ids), *new.shape[1:]), np.float64)
            out[fresh] = new
            out[~fresh] = old[at]
            out.flags.writeable = False
            rows[k] = out
        return rows
