"""One island's per-generation statistics as the coordinator keeps them for the whole run.

Rows go into a float64 array that grows by doubling, one column per statistic, with the
``consumed`` text beside it: about 0.15 KiB a row where a dict per row took 1.3 KiB, which
matters at many islands times many generations. Rows read back as the dicts they came in
as (same keys, same order; integer columns as int), so the CSV and JSON writers see no
difference.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from typing import Any

import numpy as np

__all__ = ["History"]

TEXT = "consumed"  # the one text column: the batches consumed, "src:batch ..."
INTS = frozenset({"gen", "evaluations", "front_size", "immigrants", "population"})


class History:
    """Rows of numbers (plus ``consumed``) with the keys of the first row appended."""

    def __init__(self) -> None:
        self.keys: tuple[str, ...] = ()
        self._num: tuple[str, ...] = ()  # the numeric keys, in column order
        self._data = np.empty((0, 0))
        self._text: list[str] = []
        self._n = 0
        self.appended = 0  # rows ever appended (a replay asks whether a message added one)

    def __len__(self) -> int:
        return self._n

    def append(self, row: Mapping[str, Any]) -> None:
        """Add one row; its keys must be those of the first row, in the same order."""
        keys = tuple(row)
        if not self.keys:
            self.keys = keys
            self._num = tuple(k for k in keys if k != TEXT)
            self._data = np.empty((64, len(self._num)))
        elif keys != self.keys:
            raise ValueError(f"history row keys {keys} differ from {self.keys}")
        if self._n == self._data.shape[0]:
            self._data = np.concatenate([self._data, np.empty_like(self._data)])
        self._data[self._n] = [row[k] for k in self._num]
        self._text.append(str(row.get(TEXT, "")))
        self._n += 1
        self.appended += 1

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
