"""One island's per-generation statistics as the coordinator keeps them, in bounded memory.

Rows go into a float64 array, one column per statistic, with the ``consumed`` text beside
it, and arrive as blocks of rows (one stats message's generations). The store holds at most
``capacity`` rows: when full, it keeps every second generation of those it holds (the
generations that are multiples of a doubled stride) and from then on takes only the
generations on that stride, plus always the latest row. So a long run's history is
down-sampled instead of growing with run length. Rows read back as dicts (same keys, same
order; integer columns as int), so the CSV and JSON writers see no difference.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from typing import Any

import numpy as np

__all__ = ["HISTORY_ROWS", "History"]

TEXT = "consumed"  # the one text column: the batches consumed, "src:batch ..."
INTS = frozenset({"gen", "evaluations", "front_size", "immigrants", "population"})
HISTORY_ROWS = 4096  # rows kept per island (a 1,100-generation run fits whole)


class History:
    """Rows of numbers (plus ``consumed``) under the keys of the first block, bounded by
    ``capacity`` rows; ``stride`` is the generation spacing of the rows kept."""

    def __init__(self, capacity: int = HISTORY_ROWS) -> None:
        if capacity < 2:
            raise ValueError(f"history capacity must be at least 2, got {capacity}")
        self.capacity = capacity
        self.keys: tuple[str, ...] = ()
        self._num: tuple[str, ...] = ()  # the numeric keys, in column order
        self._gen = 0  # the column of gen
        self._data = np.empty((0, 0))
        self._text: list[str] = []
        self._n = 0
        self.stride = 1
        self.appended = 0  # rows ever appended (a replay asks whether a message added one)

    def __len__(self) -> int:
        return self._n

    def append(self, row: Mapping[str, Any]) -> None:
        """Add one row; its keys must be those of the first row, in the same order."""
        keys = tuple(row)
        num = [k for k in keys if k != TEXT]
        self.extend(
            keys, np.array([[row[k] for k in num]], dtype=np.float64), [str(row.get(TEXT, ""))]
        )

    def extend(self, keys: tuple[str, ...], block: np.ndarray, text: Sequence[str]) -> None:
        """Add rows: ``block`` holds the numeric columns (``keys`` without ``consumed``, in
        order), ``text`` each row's consumed batches; generations increase."""
        if not self.keys:
            self.keys = keys
            self._num = tuple(k for k in keys if k != TEXT)
            self._gen = self._num.index("gen")
            self._data = np.empty((min(64, self.capacity), len(self._num)))
        elif keys != self.keys:
            raise ValueError(f"history row keys {keys} differ from {self.keys}")
        m = len(block)
        if not m:
            return
        self.appended += m
        if self._n and int(self._data[self._n - 1, self._gen]) % self.stride:
            self._n -= 1  # an off-stride row is kept only while it is the latest
            self._text.pop()
        take = self._on_stride(block)
        while self._n + take.size > self.capacity:
            self.stride *= 2
            keep = np.flatnonzero(
                self._data[: self._n, self._gen].astype(np.int64) % self.stride == 0
            )
            self._data[: keep.size] = self._data[keep]
            self._text = [self._text[i] for i in keep]
            self._n = int(keep.size)
            take = self._on_stride(block)
        need = self._n + take.size
        if need > self._data.shape[0]:
            size = min(self.capacity, max(need, 2 * self._data.shape[0]))
            grown = np.empty((size, self._data.shape[1]))
            grown[: self._n] = self._data[: self._n]
            self._data = grown
        self._data[self._n : need] = block[take]
        self._text.extend(text[i] for i in take.tolist())
        self._n = need

    def _on_stride(self, block: np.ndarray) -> np.ndarray:
        """The rows of ``block`` to store: those on the stride, and its last."""
        on = block[:, self._gen].astype(np.int64) % self.stride == 0
        on[-1] = True
        return np.flatnonzero(on)

    def last_gen(self) -> int:
        """The generation of the latest row (-1 when empty)."""
        return int(self._data[self._n - 1, self._gen]) if self._n else -1

    def drop_from(self, gen: int) -> None:
        """Forget the rows of generation ``gen`` and later (an island restarted there)."""
        if not self._n:
            return
        keep = np.flatnonzero(self.column("gen") < gen)
        self._data[: keep.size] = self._data[keep]
        self._text = [self._text[i] for i in keep]
        self._n = int(keep.size)

    def column(self, key: str) -> np.ndarray:
        """One numeric column (a copy), e.g. ``time_s`` or ``hv`` for a plot."""
        if not self._n:
            return np.empty(0)
        return self._data[: self._n, self._num.index(key)].copy()

    def __getitem__(self, i: int) -> dict[str, Any]:
        """Row ``i`` (negative counts from the end) as the dict it was appended as."""
        if not -self._n <= i < self._n:
            raise IndexError(f"history row {i} of {self._n}")
        i %= self._n
        values = iter(self._data[i].tolist())
        out: dict[str, Any] = {}
        for k in self.keys:
            if k == TEXT:
                out[k] = self._text[i]
            else:
                v = next(values)
                out[k] = int(v) if k in INTS else v
        return out

    def __iter__(self) -> Iterator[dict[str, Any]]:
        return (self[i] for i in range(self._n))
