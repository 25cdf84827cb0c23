"""The ``set KEY=VALUE`` command: its settable keys, their validation and their effect on
the coordinator's copy of the migration settings."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from archipel.coordinator.topology import KINDS

__all__ = ["SET_KEYS", "apply_set", "parse_set"]

# `set KEY=VALUE`: canonical name, (minimum or allowed values); aliases map to the canonical
SET_KEYS: dict[str, tuple[str, Any]] = {
    "migration_interval": ("migration_interval", 1),
    "interval": ("migration_interval", 1),
    "migration.interval": ("migration_interval", 1),
    "migration_size": ("migration_size", 0),
    "size": ("migration_size", 0),
    "migration.size": ("migration_size", 0),
    "topology": ("topology", KINDS),
    "migration.topology": ("topology", KINDS),
    "k": ("k", 1),
    "migration.k": ("k", 1),
    "checkpoint_every": ("checkpoint_every", 0),
    "front_every": ("front_every", 1),
}


def parse_set(args: Mapping[str, Any]) -> dict[str, Any]:
    """Validate ``set`` arguments into canonical names; ValueError names the bad one."""
    if not args:
        raise ValueError("set needs at least one KEY=VALUE")
    out: dict[str, Any] = {}
    for k, v in args.items():
        if k not in SET_KEYS:
            known = sorted({c for c, _ in SET_KEYS.values()})
            raise ValueError(f"set: unknown key {k!r}; settable: {', '.join(known)}")
        name, rule = SET_KEYS[k]
        if isinstance(rule, tuple):
            if v not in rule:
                raise ValueError(f"set {k}: must be one of {', '.join(rule)}, got {v!r}")
        else:
            if isinstance(v, str) and v.strip().lstrip("-").isdigit():
                v = int(v)
            if isinstance(v, bool) or not isinstance(v, int) or v < rule:
                raise ValueError(f"set {k}: must be an integer >= {rule}, got {v!r}")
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
