"""Stopping rules for a run, checked by the coordinator each time it looks at the islands.

Rules are checked in a fixed order (generations, evaluations, wall time, hypervolume
stagnation) and the first that fires gives the reason, a sentence for people that also goes
into the ``events`` message. The result is latched: once a rule has fired, every later
:meth:`Termination.update` returns the same reason.

Hypervolume stagnation is measured on the generation clock of the slowest live island (the
minimum generation over the live islands), not on coordinator updates, so it does not depend
on how often the coordinator checks: the merged hypervolume is sampled whenever that minimum
advances, and the rule fires when the relative gain hv_now / hv_then - 1, between the sample
of at least ``hv_window`` generations ago (the most recent such) and now, is below
``hv_threshold``. It never fires before the window is full, nor while either hypervolume is 0
(no feasible solution yet). If the minimum generation goes back (a late island joined), the
samples are cleared and the window starts again, so a newcomer gets a whole window.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass
from numbers import Integral, Real

__all__ = ["TerminationRules", "Termination"]


@dataclass
class TerminationRules:
    """When to stop; a rule set to None is off (all None: run until told to stop).

    ``generations``: every live island reached this generation. ``evaluations``: the total
    over islands reached this. ``wall_time``: seconds since the start. ``hv_window``:
    generations of the slowest island over which the merged hypervolume must gain at least
    ``hv_threshold`` (relative) to go on.
    """

    generations: int | None = None
    evaluations: int | None = None
    wall_time: float | None = None
    hv_window: int | None = None
    hv_threshold: float = 1e-4

    def __post_init__(self) -> None:
        for name in ("generations", "evaluations", "hv_window"):
            v = getattr(self, name)
            if v is not None and (isinstance(v, bool) or not isinstance(v, Integral) or v < 1):
                raise ValueError(f"termination.{name} must be an integer >= 1 or unset, got {v!r}")
        w = self.wall_time
        if w is not None and (
            isinstance(w, bool) or not isinstance(w, Real) or not w > 0 or math.isinf(w)
        ):
            raise ValueError(f"termination.wall_time must be a finite number > 0 s, got {w!r}")
        t = self.hv_threshold
        if isinstance(t, bool) or not isinstance(t, Real) or not 0 <= t < math.inf:
            raise ValueError(f"termination.hv_threshold must be a finite number >= 0, got {t!r}")


class Termination:
    """The running state of the stopping rules (start time, hypervolume samples, reason).

    ``start`` is the run's start time on the same clock as ``now``; by default the ``now``
    of the first update. Memory is bounded by the window (one sample per generation).
    """

    def __init__(self, rules: TerminationRules, start: float | None = None) -> None:
        self.rules = rules
        self.start = start
        self.reason: str | None = None
        self._samples: deque[tuple[int, float]] = deque()  # (slowest generation, hv)

    def update(
        self,
        now: float,
        generations_by_island: Mapping[str, int],
        evaluations_total: int,
        hv: float,
    ) -> str | None:
        """Record the current state and return why the run must stop, or None to go on.

        ``generations_by_island`` holds the live islands only; ``hv`` is the merged
        archive's hypervolume now (0 while nothing is feasible).
        """
        if self.start is None:
            self.start = now
        slowest = min(generations_by_island.values()) if generations_by_island else None
        stagnation = self._sample(slowest, hv)
        if self.reason is not None:
            return self.reason
        r = self.rules
        if r.generations is not None and slowest is not None and slowest >= r.generations:
            self.reason = f"generations: every island reached {r.generations}"
        elif r.evaluations is not None and evaluations_total >= r.evaluations:
            self.reason = f"evaluations: {evaluations_total} >= {r.evaluations}"
        elif r.wall_time is not None and now - self.start >= r.wall_time:
            self.reason = f"wall time: {now - self.start:.1f} s >= {r.wall_time:.1f} s"
        elif stagnation is not None:
            self.reason = stagnation
        return self.reason

    def _sample(self, slowest: int | None, hv: float) -> str | None:
        """Add a hypervolume sample when the slowest generation advanced; return the
        stagnation reason if the window is full and the gain is below the threshold."""
        window = self.rules.hv_window
        if window is None or slowest is None or not math.isfinite(hv):
            return None
        s = self._samples
        if s and slowest < s[-1][0]:
            s.clear()  # a late joiner: start the window again
        if not s or slowest > s[-1][0]:
            s.append((slowest, float(hv)))
        else:  # same generation: keep the newest merged value
            s[-1] = (slowest, float(hv))
        # keep one sample at or before the window start, drop the older ones
        while len(s) >= 2 and s[1][0] <= slowest - window:
            s.popleft()
        g0, hv0 = s[0]
        if g0 > slowest - window or hv0 <= 0.0 or hv <= 0.0:
            return None
        gain = hv / hv0 - 1.0
        if gain < self.rules.hv_threshold:
            return (
                f"hypervolume stagnation: relative gain {gain:.1e} < "
                f"{self.rules.hv_threshold:.0e} over {slowest - g0} generations"
            )
        return None
