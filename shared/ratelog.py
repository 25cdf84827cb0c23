"""Warnings about refused input, rate-limited: a flood of forged messages must not become a
flood of log lines."""

from __future__ import annotations

import logging
import time
from collections import Counter
from collections.abc import Callable, Mapping

__all__ = ["RefusalLog"]


class RefusalLog:
    """Logs refusals per subject (e.g. "rows from island 3") at most once every ``period``
    seconds: the first at once, later ones summed into the next line."""

    def __init__(
        self,
        logger: logging.Logger,
        period: float = 10.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.logger, self.period, self.clock = logger, period, clock
        self._held: dict[str, Counter[str]] = {}
        self._last: dict[str, float] = {}

    def note(self, subject: str, refused: Mapping[str, int]) -> None:
        """Count ``refused`` (by reason) for ``subject``; log them if its period is over."""
        held = self._held.setdefault(subject, Counter())
        held.update({k: v for k, v in refused.items() if v})
        now = self.clock()
        if held and now - self._last.get(subject, -float("inf")) >= self.period:
            text = " ".join(f"{k}={v}" for k, v in sorted(held.items()))
            self.logger.warning("%s refused: %s", subject, text)
            self._last[subject] = now
            held.clear()
