"""The lines a run's end summary adds for people: whether the same seed gives the same
front again, and how large the bus log grew and how to thin or skip it."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from archipel.shared.out_folder import human_bytes

ASYNC = (
    "note: asynchronous migration: the same --seed gives another front on every run (the "
    "islands' timing decides when migrants arrive); --migration-mode sync makes the whole "
    "run a function of its seed"
)


def run_notes(summary: dict[str, Any], record: Path | None, elapsed_s: float) -> list[str]:
    """The notes for a finished run; ``record`` is its bus log (None with --no-record)."""
    notes = []
    if (summary.get("migration") or {}).get("mode", "async") == "async":
        notes.append(ASYNC)
    if record is not None and record.is_file():
        size = os.path.getsize(record)
        rate = f", {human_bytes(size / elapsed_s)}/s" if elapsed_s > 0 else ""
        notes.append(
            f"note: the bus log {record} holds {human_bytes(size)}{rate}; --front-every N "
            "and --checkpoint-every N thin it, --no-record skips it"
        )
    return notes
