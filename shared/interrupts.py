"""SIGINT/SIGTERM as a flag, for processes that stop cleanly on the first signal."""

from __future__ import annotations

import signal
import threading
from types import FrameType
from typing import Any


class Interrupts:
    """SIGINT/SIGTERM as a flag: the first asks the run to stop cleanly (``requested``),
    a second raises KeyboardInterrupt to stop waiting. Restores the old handlers on exit."""

    def __init__(self) -> None:
        self.requested: str | None = None
        self.event = threading.Event()  # set with ``requested``, for loops that wait on it
        self._old: dict[int, Any] = {}

    def _handler(self, signum: int, frame: FrameType | None) -> None:
        if self.requested is not None:
            raise KeyboardInterrupt
        self.requested = "Ctrl-C" if signum == signal.SIGINT else signal.Signals(signum).name
        self.event.set()

    def __enter__(self) -> Interrupts:
        for s in (signal.SIGINT, signal.SIGTERM):
            self._old[s] = signal.signal(s, self._handler)
        return self

    def __exit__(self, *exc: object) -> None:
        for s, h in self._old.items():
            signal.signal(s, h)
