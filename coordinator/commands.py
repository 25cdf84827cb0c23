"""The ``set KEY=VALUE`` command: its settable keys, the values receivers accept and their
effect on the coordinator's copy of the migration settings."""

from __future__ import annotations

import re
from collections.abc import Mapping
from typing import Any

from archipel.coordinator.topology import KINDS

__all__ = ["SET_KEYS", "SET_RANGES", "apply_set", "parse_set"]

# The integer settings and their accepted ranges: those of the run options (`archipel run
# --migration-interval` ...), so a run is never set to what it could not have started with
# (a topology message carries at most 64-bit integers, and islands take these as they are).
SET_RANGES: dict[str, tuple[int, int]] = {
    "migration_interval": (1, 1_000_000),
    "migration_size": (0, 100_000),
    "k": (1, 4096),
    "checkpoint_every": (0, 1_000_000),
    "front_every": (1, 1_000_000),
}
# `set KEY=VALUE`: key or alias -> canonical name
SET_KEYS: dict[str, str] = {
    "migration_interval": "migration_interval",
    "interval": "migration_interval",
    "migration.interval": "migration_interval",
    "migration_size": "migration_size",
    "size": "migration_size",
    "migration.size": "migration_size",
    "topology": "topology",
    "migration.topology": "topology",
    "k": "k",
    "migration.k": "k",
    "checkpoint_every": "checkpoint_every",
    "front_every": "front_every",
}


_DECIMAL = re.compile(r"-?[0-9]{1,30}")  # ASCII digits only: "²".isdigit() is True


def _integer(v: Any) -> int | None:
    """``v`` as an int when it is one or its decimal text, else None."""
    if isinstance(v, str) and _DECIMAL.fullmatch(v.strip()):
        return int(v)
    return v if type(v) is int else None


def parse_set(args: Mapping[str, Any]) -> dict[str, Any]:
    """Validate ``set`` arguments into canonical names; ValueError names the bad key and
    what it accepts."""
    if not args:
        raise ValueError("set needs at least one KEY=VALUE")
    out: dict[str, Any] = {}
    for k, v in args.items():
        if k not in SET_KEYS:
            known = sorted(set(SET_KEYS.values()))
            raise ValueError(f"set: unknown key {k!r}; settable: {', '.join(known)}")
        name = SET_KEYS[k]
        if name == "topology":
            if v not in KINDS:
                raise ValueError(f"set {k}: must be one of {', '.join(KINDS)}, got {v!r:.40}")
        else:
            low, high = SET_RANGES[name]
            n = _integer(v)
            if n is None or not low <= n <= high:
                raise ValueError(
                    f"set {k}: must be an integer in [{low}, {high}], got {str(v)[:40]!r}"
                )
            v = n
        out[name] = v
    return out


def apply_set(migration: dict[str, Any], args: Mapping[str, Any]) -> None:
    """Update the coordinator's copy of the migration settings a ``set`` command changes."""
    for k, v in args.items():
        if k == "migration_interval":
            migration["interval"] = v
        elif k == "migration_size":
            migration["size"] = v
        elif k in ("topology", "k"):
            migration[k] = v
