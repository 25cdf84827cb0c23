"""Migration topologies: degrees, determinism, natural order and the bus body round trip."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from archipel.coordinator.topology import (
    KINDS,
    Topology,
    build_topology,
    fully_connected,
    natural_sorted,
    random_regular,
    ring,
    unconnected,
)
from archipel.island.migration import TOPOLOGY_KINDS


def ids(n: int) -> list[str]:
    """n island ids, shuffled so that the builders' ordering is exercised."""
    out = [str(i) for i in range(n)]
    np.random.default_rng(n).shuffle(out)
    return out


def degrees(t: Topology) -> tuple[Counter[str], Counter[str]]:
    return Counter(s for s, _ in t.edges), Counter(d for _, d in t.edges)


def strongly_connected(t: Topology) -> bool:
    if len(t.members) <= 1:
        return True
    for nbrs in (t.out_neighbours, t.in_neighbours):
        seen, todo = {t.members[0]}, [t.members[0]]
        while todo:
            for m in nbrs(todo.pop()):
                if m not in seen:
                    seen.add(m)
                    todo.append(m)
        if len(seen) != len(t.members):
            return False
    return True


def test_kinds_agree_with_island_settings():
    assert KINDS == TOPOLOGY_KINDS


def test_natural_order():
    assert natural_sorted(["10", "2", "1", "island10", "island9", "2"]) == (
        "1",
        "2",
        "10",
        "island9",
        "island10",
    )


def test_ring_small_cases():
    assert ring(["a"]).edges == ()
    assert set(ring(["b", "a"]).edges) == {("a", "b"), ("b", "a")}
    t = ring(["10", "2", "1"])
    assert t.members == ("1", "2", "10")
    assert set(t.edges) == {("1", "2"), ("2", "10"), ("10", "1")}
    assert t.out_neighbours("10") == ("1",)
    assert t.in_neighbours("1") == ("10",)
    assert t.out_neighbours("unknown") == ()


@settings(max_examples=60, deadline=None)
@given(n=st.integers(1, 40))
def test_ring_full_none_degrees(n):
    members = ids(n)
    r = ring(members)
    out, inc = degrees(r)
    expect = 0 if n == 1 else 1
    assert all(out[m] == expect and inc[m] == expect for m in members)
    assert strongly_connected(r)
    f = fully_connected(members)
    out, inc = degrees(f)
    assert len(f.edges) == n * (n - 1)
    assert all(out[m] == n - 1 and inc[m] == n - 1 for m in members)
    assert unconnected(members).edges == ()


@settings(max_examples=150, deadline=None)
@given(n=st.integers(1, 40), k=st.integers(0, 45), seed=st.integers(0, 2**32 - 1))
def test_random_regular_degrees(n, k, seed):
    members = ids(n)
    t = random_regular(members, k, np.random.default_rng(seed))
    kk = min(k, n - 1)
    out, inc = degrees(t)
    assert all(out[m] == kk and inc[m] == kk for m in members)
    assert all(s != d for s, d in t.edges)
    assert len(set(t.edges)) == len(t.edges) == n * kk
    if kk >= 1:
        assert strongly_connected(t)
    # deterministic given the rng, and independent of the members' input order
    again = random_regular(list(reversed(members)), k, np.random.default_rng(seed))
    assert again == t


@settings(max_examples=60, deadline=None)
@given(n=st.integers(1, 40), k=st.integers(1, 5), version=st.integers(0, 1000))
def test_build_topology_deterministic(n, k, version):
    members = ids(n)
    for kind in KINDS:
        a = build_topology(kind, members, version, k=k, seed=7)
        b = build_topology(kind, sorted(members), version, k=k, seed=7)
        assert a == b
        assert a.version == version
        assert a.members == natural_sorted(members)


def test_random_depends_on_version_and_seed():
    members = ids(12)
    base = build_topology("random", members, 1, k=2, seed=0)
    assert build_topology("random", members, 2, k=2, seed=0) != base
    assert build_topology("random", members, 1, k=2, seed=1) != base


def test_k_is_clipped():
    t = build_topology("random", ids(5), 0, k=10)
    assert set(t.edges) == set(fully_connected(ids(5)).edges)


def test_body_round_trip():
    t = build_topology("random", ids(9), 3, k=3, seed=5)
    body = t.to_body()
    assert body["version"] == 3
    assert body["members"] == list(t.members)
    assert all(isinstance(e, list) and len(e) == 2 for e in body["edges"])
    assert Topology.from_body(body | {"migration": {"interval": 10}}) == t


def test_invalid():
    with pytest.raises(ValueError, match="unknown topology kind"):
        build_topology("star", ["1", "2"], 0)
    with pytest.raises(ValueError, match="self-loop"):
        Topology(0, ("a",), (("a", "a"),))
    with pytest.raises(ValueError, match="not a member"):
        Topology(0, ("a",), (("a", "b"),))
    with pytest.raises(ValueError, match="distinct"):
        Topology(0, ("a", "a"), ())
    with pytest.raises(ValueError, match="repeated"):
        Topology(0, ("a", "b"), (("a", "b"), ("a", "b")))
