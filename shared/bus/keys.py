"""Every Zenoh key expression of archipel, in one table, all under ``archipel/<run>/``.

The table :data:`KEYS` is the single source of truth: the builders (:func:`key`,
:func:`pattern` and the named helpers), :func:`parse`, the publishers' QoS in
``shared.bus.session`` and the protocol document (``docs/protocol.md``) all read it.
Run names and island ids are restricted to ``[A-Za-z0-9_.-]+`` so that no value can inject a
chunk separator or a wildcard (``/``, ``*``, ``$``) or hide a key from ``**`` (``@``).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import NamedTuple

__all__ = [
    "KEYS",
    "MAX_NAME",
    "ROOT",
    "KeyMatch",
    "KeySpec",
    "alive",
    "alive_coordinator",
    "alive_island",
    "alive_islands",
    "all",
    "all_checkpoints",
    "all_fronts",
    "all_migrants",
    "all_stats",
    "check_name",
    "checkpoint",
    "config",
    "control",
    "coordinator_command",
    "coordinator_front",
    "coordinator_join",
    "coordinator_status",
    "events",
    "front",
    "is_name",
    "key",
    "migrants",
    "migrants_from",
    "migrants_to",
    "parse",
    "pattern",
    "spec",
    "stats",
    "topology",
]

ROOT = "archipel"
MAX_NAME = 64  # longest run name / island id; keys stay short and file names stay sane
_NAME = re.compile(r"[A-Za-z0-9_.-]+")
_FIELD = re.compile(r"\{([a-z]+)\}")


@dataclass(frozen=True)
class KeySpec:
    """One key of the protocol: its name, the path under ``archipel/<run>/`` (``{field}``
    placeholders), how it is used, who sends, which message kind travels on it and the
    congestion control of its publications."""

    name: str
    path: str
    use: str  # "put", "queryable" or "liveliness"
    sender: str
    kinds: tuple[str, ...]  # message kinds carried (request kind first for queryables)
    congestion: str  # "block", "drop" or "-" (no publication)
    what: str

    @property
    def fields(self) -> tuple[str, ...]:
        """The placeholder names, in path order."""
        return tuple(_FIELD.findall(self.path))

    @property
    def chunks(self) -> tuple[str, ...]:
        return tuple(self.path.split("/"))


KEYS: tuple[KeySpec, ...] = (
    KeySpec(
        "config", "config", "queryable", "coordinator", ("config",), "-",
        "scenario and run configuration; the query carries no payload",
    ),
    KeySpec(
        "join", "coordinator/join", "queryable", "coordinator", ("join", "join_reply"), "-",
        "an island process asks for island ids",
    ),
    KeySpec(
        "topology", "topology", "put", "coordinator", ("topology",), "block",
        "current members, migration edges and settings, versioned",
    ),
    KeySpec(
        "stats", "island/{island}/stats", "put", "island", ("stats",), "drop",
        "every generation's gen, evaluations, objective means, pc1/pc2, front size, HV, "
        "immigrant batches consumed; the rows of up to a quarter second per message",
    ),
    KeySpec(
        "front", "island/{island}/front", "put", "island", ("front",), "block",
        "the island's non-dominated set, every few generations",
    ),
    KeySpec(
        "migrants", "migrants/{src}/{dst}", "put", "island", ("migrants",), "block",
        "a batch of elites from src to dst",
    ),
    KeySpec(
        "checkpoint", "island/{island}/checkpoint", "put", "island", ("checkpoint",), "block",
        "the island's full algorithm state, on request or periodically",
    ),
    KeySpec(
        "control", "control", "put", "coordinator", ("control",), "block",
        "pause/resume/stop/set/checkpoint with a command sequence number",
    ),
    KeySpec(
        "coordinator_front", "coordinator/front", "put", "coordinator",
        ("coordinator_front",), "block", "the merged archive when it changes (throttled)",
    ),
    KeySpec(
        "status", "coordinator/status", "queryable", "coordinator", ("status",), "-",
        "run status for the CLI; the query carries no payload",
    ),
    KeySpec(
        "command", "coordinator/command", "queryable", "coordinator",
        ("command", "command_reply"), "-", "a CLI command (pause, resume, stop, set, checkpoint)",
    ),
    KeySpec(
        "events", "events", "put", "coordinator", ("events",), "block",
        "joined, left, failed, terminated, respawned, and why",
    ),
    KeySpec(
        "alive_island", "alive/island/{island}", "liveliness", "island", (), "-",
        "liveliness token held while the island process lives",
    ),
    KeySpec(
        "alive_coordinator", "alive/coordinator", "liveliness", "coordinator", (), "-",
        "liveliness token held while the coordinator lives",
    ),
)  # fmt: skip

_BY_NAME: dict[str, KeySpec] = {s.name: s for s in KEYS}


def is_name(value: object) -> bool:
    """True if ``value`` is a valid run name or island id."""
    return (
        isinstance(value, str) and 0 < len(value) <= MAX_NAME and _NAME.fullmatch(value) is not None
    )


def check_name(value: object, what: str = "name") -> str:
    """Return ``value`` if it is a valid run name / island id, else raise ValueError."""
    if isinstance(value, bool) or not isinstance(value, str | int):
        raise ValueError(f"{what} must be a string, got {type(value).__name__}")
    if isinstance(value, int):  # island indices may be given as ints
        if value < 0:
            raise ValueError(f"{what} must not be negative, got {value}")
        value = str(value)
    if not value:
        raise ValueError(f"{what} must not be empty")
    if len(value) > MAX_NAME:
        raise ValueError(f"{what} is longer than {MAX_NAME} characters: {value[:20]!r}...")
    if not _NAME.fullmatch(value):
        bad = sorted({c for c in value if not _NAME.fullmatch(c)})
        raise ValueError(
            f"{what} {value!r} has characters outside [A-Za-z0-9_.-]: {''.join(bad)!r}"
        )
    return value


def spec(name: str) -> KeySpec:
    """The :class:`KeySpec` called ``name``; ValueError for an unknown one."""
    try:
        return _BY_NAME[name]
    except KeyError:
        raise ValueError(f"unknown key {name!r}; known: {sorted(_BY_NAME)}") from None


def _build(name: str, run: str, fields: dict[str, str | int], wildcard: bool) -> str:
    s = spec(name)
    unknown = set(fields) - set(s.fields)
    if unknown:
        raise ValueError(f"key {name!r} has no field(s) {sorted(unknown)}; fields: {s.fields}")
    values: dict[str, str] = {}
    for f in s.fields:
        if f in fields and fields[f] is not None:
            values[f] = check_name(fields[f], f)
        elif wildcard:
            values[f] = "*"
        else:
            raise ValueError(f"key {name!r} needs field {f!r}")
    return f"{ROOT}/{check_name(run, 'run name')}/" + s.path.format(**values)


def key(name: str, run: str, **fields: str | int) -> str:
    """The concrete key ``name`` of ``run`` with every field given, e.g.
    ``key("stats", "r1", island="3") == "archipel/r1/island/3/stats"``."""
    return _build(name, run, fields, wildcard=False)


def pattern(name: str, run: str, **fields: str | int | None) -> str:
    """Like :func:`key`, but a missing (or None) field becomes ``*``: a subscriber pattern."""
    return _build(name, run, {k: v for k, v in fields.items() if v is not None}, wildcard=True)


# -- concrete keys ---------------------------------------------------------------------------
def config(run: str) -> str:
    """The coordinator's configuration queryable."""
    return key("config", run)


def coordinator_join(run: str) -> str:
    """The coordinator's queryable that hands out island ids."""
    return key("join", run)


def topology(run: str) -> str:
    """Members, edges and migration settings."""
    return key("topology", run)


def stats(run: str, island: str | int) -> str:
    """Per-generation statistics of one island."""
    return key("stats", run, island=island)


def front(run: str, island: str | int) -> str:
    """The non-dominated set of one island."""
    return key("front", run, island=island)


def migrants(run: str, src: str | int, dst: str | int) -> str:
    """A migrant batch from ``src`` to ``dst``."""
    return key("migrants", run, src=src, dst=dst)


def checkpoint(run: str, island: str | int) -> str:
    """The full state of one island."""
    return key("checkpoint", run, island=island)


def control(run: str) -> str:
    """Coordinator commands to the islands."""
    return key("control", run)


def coordinator_front(run: str) -> str:
    """The coordinator's merged archive."""
    return key("coordinator_front", run)


def coordinator_status(run: str) -> str:
    """The coordinator's status queryable (for the CLI)."""
    return key("status", run)


def coordinator_command(run: str) -> str:
    """The coordinator's command queryable (for the CLI)."""
    return key("command", run)


def events(run: str) -> str:
    """Run events: joined, left, failed, ..."""
    return key("events", run)


def alive_island(run: str, island: str | int) -> str:
    """The liveliness token of one island."""
    return key("alive_island", run, island=island)


def alive_coordinator(run: str) -> str:
    """The liveliness token of the coordinator."""
    return key("alive_coordinator", run)


# -- subscriber patterns ---------------------------------------------------------------------
def all(run: str) -> str:  # shadows the builtin inside this module only; keys.all(run)
    """Everything of the run (what the recorder subscribes to)."""
    return f"{ROOT}/{check_name(run, 'run name')}/**"


def all_stats(run: str) -> str:
    """Statistics of every island."""
    return pattern("stats", run)


def all_fronts(run: str) -> str:
    """Fronts of every island."""
    return pattern("front", run)


def all_checkpoints(run: str) -> str:
    """Checkpoints of every island."""
    return pattern("checkpoint", run)


def all_migrants(run: str) -> str:
    """Every migrant batch."""
    return pattern("migrants", run)


def migrants_to(run: str, me: str | int) -> str:
    """Migrant batches for island ``me`` from any source."""
    return pattern("migrants", run, dst=me)


def migrants_from(run: str, src: str | int) -> str:
    """Migrant batches sent by island ``src`` to anyone."""
    return pattern("migrants", run, src=src)


def alive_islands(run: str) -> str:
    """Every island's liveliness token."""
    return pattern("alive_island", run)


def alive(run: str) -> str:
    """Every liveliness token of the run (islands and coordinator)."""
    return f"{ROOT}/{check_name(run, 'run name')}/alive/**"


# -- classification --------------------------------------------------------------------------
class KeyMatch(NamedTuple):
    """What :func:`parse` found: the key's name and its fields (always including ``run``)."""

    kind: str
    fields: dict[str, str]


def parse(key_expr: object) -> KeyMatch | None:
    """Classify a concrete key: ``parse("archipel/r1/migrants/2/5")`` is
    ``KeyMatch("migrants", {"run": "r1", "src": "2", "dst": "5"})``. None for anything that
    is not one of ours (other root, unknown path, wildcard, invalid name)."""
    if not isinstance(key_expr, str):
        key_expr = str(key_expr)  # a zenoh.KeyExpr
    chunks = key_expr.split("/")
    if len(chunks) < 3 or chunks[0] != ROOT or not is_name(chunks[1]):
        return None
    rest = chunks[2:]
    for s in KEYS:
        if len(s.chunks) != len(rest):
            continue
        fields = {"run": chunks[1]}
        for want, got in zip(s.chunks, rest, strict=True):
            m = _FIELD.fullmatch(want)
            if m:
                if not is_name(got):
                    break
                fields[m.group(1)] = got
            elif want != got:
                break
        else:
            return KeyMatch(s.name, fields)
    return None
