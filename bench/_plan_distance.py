"""The best zero-threat feasible distance an ``archipel run`` of a UAV scenario reached, and
when: from the island fronts its ``bus.mcap`` recorded (one every ``--front-every``
generations per island, the last at its end) and its merged ``front.csv``."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from archipel.experiment.best_known import zero_threat_distance
from archipel.shared.log.reader import read_log


@dataclass(frozen=True)
class DistanceTrace:
    """Per recorded island front, in generation order: generation, coordinator time (s since
    the start) and the best zero-threat feasible distance of every front up to it (NaN: none
    yet); ``final`` is the least over all fronts and the merged front."""

    gen: np.ndarray
    time_s: np.ndarray
    best: np.ndarray
    final: float

    def gen_to(self, target: float) -> float:
        """The first generation whose best is at most ``target`` (NaN: never)."""
        hit = np.flatnonzero(self.best <= target)
        return float(self.gen[hit[0]]) if hit.size else math.nan

    def time_to(self, target: float) -> float:
        """Seconds from the start to the first front at most ``target`` (NaN: never)."""
        t = self.time_s[self.best <= target]
        return float(np.nanmin(t)) if np.isfinite(t).any() else math.nan

    def best_at(self, gens: np.ndarray) -> np.ndarray:
        """The best reached by each of ``gens`` (NaN before the first zero-threat plan)."""
        idx = np.searchsorted(self.gen, gens, side="right") - 1
        return np.where(idx >= 0, self.best[np.maximum(idx, 0)], np.nan)


def merged_front_distance(out: Path, names: tuple[str, ...]) -> float:
    """The least zero-threat feasible distance of the run's merged ``front.csv``."""
    head = (out / "front.csv").read_text().split("\n", 1)[0].split(",")
    cols = [head.index(n) for n in names] + [head.index("cv")]
    data = np.loadtxt(out / "front.csv", delimiter=",", skiprows=1, usecols=cols, ndmin=2)
    return zero_threat_distance(data[:, :-1], data[:, -1], names)


def distance_trace(
    out: Path, names: tuple[str, ...], islands: dict[str, list[dict[str, Any]]], start_s: float
) -> DistanceTrace:
    """The trace of the run in ``out``; ``islands`` are its islands' histories (the time of a
    front is its island's statistics time at that generation)."""
    when = {i: {int(r["gen"]): float(r["time_s"]) for r in rows} for i, rows in islands.items()}
    rows: list[tuple[int, float, float]] = []
    for rec in read_log(out / "bus.mcap").records():
        m = rec.message
        if m is None or m.kind != "front":
            continue
        b = m.body
        t = when.get(str(b["island"]), {}).get(int(b["gen"]), math.nan) - start_s
        rows.append((int(b["gen"]), t, zero_threat_distance(b["F"], b["CV"], names)))
    rows.sort()
    gen = np.array([r[0] for r in rows], dtype=np.int64)
    time_s = np.array([r[1] for r in rows])
    best = np.fmin.accumulate(np.array([r[2] for r in rows])) if rows else np.zeros(0)
    seen = [x for x in (*best[-1:], merged_front_distance(out, names)) if not math.isnan(x)]
    return DistanceTrace(gen, time_s, best, float(min(seen)) if seen else math.nan)
