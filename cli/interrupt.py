"""Ctrl-C while no command handles it (the command line still loading, or the command
finished): one line and exit 130, as a Ctrl-C during a command gives, not a traceback or
click's "Aborted!" and 1."""

from __future__ import annotations

import sys
from types import FrameType

EXIT_INTERRUPTED = 130


def interrupted(signum: int, frame: FrameType | None) -> None:
    """The SIGINT handler outside a command: say so and exit with 130 (nothing is open yet,
    or the command has finished)."""
    sys.stderr.write("interrupted\n")
    raise SystemExit(EXIT_INTERRUPTED)
