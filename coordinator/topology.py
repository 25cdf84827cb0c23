"""Migration topologies: which island sends migrants to which, over the current members.

The coordinator recomputes a :class:`Topology` whenever the membership changes (an island joins,
leaves or dies) and publishes it, versioned, on ``archipel/<run>/topology``. A topology is a
pure function of (kind, members, version, k, seed): members are put in natural id order first
("2" < "10"), and the random kind draws from ``np.random.default_rng([seed, version])``, so a
restarted coordinator or a replay recomputes exactly the same edges.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from math import gcd
from typing import Any

import numpy as np

__all__ = [
    "KINDS",
    "Topology",
    "build_topology",
    "fully_connected",
    "natural_key",
    "natural_sorted",
    "random_regular",
    "ring",
    "unconnected",
]

KINDS: tuple[str, ...] = ("ring", "full", "random", "none")

_DIGITS = re.compile(r"(\d+)")


def natural_key(s: str) -> tuple[tuple[str | int, ...], str]:
    """Sort key that orders digit runs by value ("island2" < "island10"), then by the string.

    ``re.split`` with a capturing group alternates text and digit runs, so the parts compare
    position by position as str/str or int/int; the trailing string breaks ties ("01" vs "1").
    """
    parts = _DIGITS.split(s)
    return tuple(int(p) if i % 2 else p for i, p in enumerate(parts)), s


def natural_sorted(members: Iterable[str]) -> tuple[str, ...]:
    """Distinct member ids in natural order (duplicates dropped)."""
    return tuple(sorted(set(members), key=natural_key))


@dataclass(frozen=True)
class Topology:
    """Versioned members and directed migration edges (src, dst).

    Validated on construction: members distinct, every edge between two members, no
    self-loops and no repeated edges. Neighbour lookups are precomputed.
    """

    version: int
    members: tuple[str, ...]
    edges: tuple[tuple[str, str], ...]
    _out: dict[str, tuple[str, ...]] = field(init=False, repr=False, compare=False)
    _in: dict[str, tuple[str, ...]] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        members = tuple(str(m) for m in self.members)
        edges = tuple((str(s), str(d)) for s, d in self.edges)
        if int(self.version) < 0:
            raise ValueError(f"topology version must be >= 0, got {self.version}")
        if len(set(members)) != len(members):
            raise ValueError("topology members must be distinct")
        known = set(members)
        for s, d in edges:
            if s not in known or d not in known:
                raise ValueError(f"edge ({s!r}, {d!r}) names an island that is not a member")
            if s == d:
                raise ValueError(f"self-loop ({s!r}, {d!r}) in topology")
        if len(set(edges)) != len(edges):
            raise ValueError("repeated edge in topology")
        out: dict[str, list[str]] = {m: [] for m in members}
        inc: dict[str, list[str]] = {m: [] for m in members}
        for s, d in edges:
            out[s].append(d)
            inc[d].append(s)
        object.__setattr__(self, "version", int(self.version))
        object.__setattr__(self, "members", members)
        object.__setattr__(self, "edges", edges)
        object.__setattr__(self, "_out", {m: tuple(v) for m, v in out.items()})
        object.__setattr__(self, "_in", {m: tuple(v) for m, v in inc.items()})

    def out_neighbours(self, island: str) -> tuple[str, ...]:
        """Islands that ``island`` sends migrants to (empty if it is not a member)."""
        return self._out.get(island, ())

    def in_neighbours(self, island: str) -> tuple[str, ...]:
        """Islands that send migrants to ``island`` (empty if it is not a member)."""
        return self._in.get(island, ())

    def to_body(self) -> dict[str, Any]:
        """Plain dict for the bus: version, members list, edges as [src, dst] lists."""
        return {
            "version": self.version,
            "members": list(self.members),
            "edges": [[s, d] for s, d in self.edges],
        }

    @classmethod
    def from_body(cls, d: Mapping[str, Any]) -> Topology:
        """Inverse of :meth:`to_body`; other keys (e.g. migration settings) are ignored."""
        return cls(
            version=int(d["version"]),
            members=tuple(d["members"]),
            edges=tuple((s, t) for s, t in d["edges"]),
        )


def _edges(order: tuple[str, ...], src: np.ndarray, dst: np.ndarray) -> tuple[tuple[str, str], ...]:
    """Edges given as index arrays into ``order``, sorted by (src, dst) position (canonical)."""
    key = np.lexsort((dst, src))
    return tuple((order[s], order[d]) for s, d in zip(src[key], dst[key], strict=True))


def ring(members: Iterable[str], version: int = 0) -> Topology:
    """Each island sends to the next one in natural id order, the last to the first.

    One member: no edges; two members: both directions (a -> b -> a).
    """
    order = natural_sorted(members)
    n = len(order)
    if n < 2:
        return Topology(version, order, ())
    src = np.arange(n)
    return Topology(version, order, _edges(order, src, (src + 1) % n))


def fully_connected(members: Iterable[str], version: int = 0) -> Topology:
    """Every island sends to every other island."""
    order = natural_sorted(members)
    n = len(order)
    src, dst = np.nonzero(~np.eye(n, dtype=bool))
    return Topology(version, order, _edges(order, src, dst))


def unconnected(members: Iterable[str], version: int = 0) -> Topology:
    """No migration at all: the islands evolve independently."""
    return Topology(version, natural_sorted(members), ())


def random_regular(
    members: Iterable[str], k: int, rng: np.random.Generator, version: int = 0
) -> Topology:
    """A random k-regular digraph: every island has exactly k out- and k in-neighbours.

    k is clipped to [0, n - 1]. Construction: a random circulant digraph (island at position
    i sends to positions i + d mod n for k distinct offsets d in 1..n-1) under a random
    relabelling of the islands. This gives exact in/out-degree balance, no self-loops or
    repeated edges, and needs no retries; one offset is drawn coprime to n, so the graph is
    strongly connected (every island's migrants can reach every other island). k = n - 1 is
    the fully connected graph. Deterministic given ``rng``.
    """
    order = natural_sorted(members)
    n = len(order)
    k = max(0, min(int(k), n - 1))
    if k == 0:
        return Topology(version, order, ())
    offsets = np.arange(1, n)
    coprime = np.array([gcd(int(d), n) == 1 for d in offsets])
    first = rng.choice(offsets[coprime])
    rest = rng.permutation(offsets[offsets != first])[: k - 1]
    chosen = np.concatenate(([first], rest))
    perm = rng.permutation(n)  # position -> island index
    pos = np.arange(n)
    src = np.repeat(perm, k)
    dst = perm[(pos[:, None] + chosen[None, :]) % n].reshape(-1)
    return Topology(version, order, _edges(order, src, dst))


def build_topology(
    kind: str, members: Iterable[str], version: int, k: int = 2, seed: int = 0
) -> Topology:
    """The topology of ``kind`` (ring | full | random | none) over ``members``.

    ``random`` draws from ``np.random.default_rng([seed, version])``: a new version (new
    membership) gives new random edges, the same (seed, version, members) the same edges.
    """
    if kind == "ring":
        return ring(members, version)
    if kind == "full":
        return fully_connected(members, version)
    if kind == "random":
        return random_regular(members, k, np.random.default_rng([seed, version]), version)
    if kind == "none":
        return unconnected(members, version)
    raise ValueError(f"unknown topology kind {kind!r}; choose from {', '.join(KINDS)}")
