"""Key expressions: builders, wildcards, validation, and parse as their inverse."""

import pytest
import zenoh
from hypothesis import given
from hypothesis import strategies as st

from archipel.shared.bus import keys
from archipel.shared.bus.messages import SCHEMA

NAMES = st.text(alphabet="abcXYZ019_.-", min_size=1, max_size=keys.MAX_NAME)


def test_concrete_keys():
    assert keys.config("r1") == "archipel/r1/config"
    assert keys.topology("r1") == "archipel/r1/topology"
    assert keys.stats("r1", 3) == "archipel/r1/island/3/stats"
    assert keys.front("r1", "a") == "archipel/r1/island/a/front"
    assert keys.migrants("r1", 2, 5) == "archipel/r1/migrants/2/5"
    assert keys.checkpoint("r1", "0") == "archipel/r1/island/0/checkpoint"
    assert keys.control("r1") == "archipel/r1/control"
    assert keys.coordinator_front("r1") == "archipel/r1/coordinator/front"
    assert keys.coordinator_status("r1") == "archipel/r1/coordinator/status"
    assert keys.coordinator_command("r1") == "archipel/r1/coordinator/command"
    assert keys.coordinator_join("r1") == "archipel/r1/coordinator/join"
    assert keys.events("r1") == "archipel/r1/events"
    assert keys.alive_island("r1", 4) == "archipel/r1/alive/island/4"
    assert keys.alive_coordinator("r1") == "archipel/r1/alive/coordinator"


def test_wildcards():
    assert keys.all("r1") == "archipel/r1/**"
    assert keys.all_stats("r1") == "archipel/r1/island/*/stats"
    assert keys.all_fronts("r1") == "archipel/r1/island/*/front"
    assert keys.all_checkpoints("r1") == "archipel/r1/island/*/checkpoint"
    assert keys.migrants_to("r1", "7") == "archipel/r1/migrants/*/7"
    assert keys.migrants_from("r1", "7") == "archipel/r1/migrants/7/*"
    assert keys.all_migrants("r1") == "archipel/r1/migrants/*/*"
    assert keys.alive("r1") == "archipel/r1/alive/**"
    assert keys.alive_islands("r1") == "archipel/r1/alive/island/*"
    assert keys.pattern("stats", "r1", island=None) == keys.all_stats("r1")


def test_wildcards_match_concrete_keys_in_zenoh():
    inc = lambda p, k: zenoh.KeyExpr(p).includes(zenoh.KeyExpr(k))  # noqa: E731
    assert inc(keys.migrants_to("r", "b"), keys.migrants("r", "a", "b"))
    assert not inc(keys.migrants_to("r", "b"), keys.migrants("r", "b", "a"))
    assert inc(keys.all_stats("r"), keys.stats("r", 9))
    assert not inc(keys.all_stats("r"), keys.front("r", 9))
    assert inc(keys.alive("r"), keys.alive_coordinator("r"))
    for s in keys.KEYS:
        fields = {f: "x1" for f in s.fields}
        k = keys.key(s.name, "run-1", **fields)
        zenoh.KeyExpr(k)  # canonical: the constructor rejects anything else
        assert inc(keys.all("run-1"), k)
        assert not inc(keys.all("run-2"), k)


@pytest.mark.parametrize(
    "bad", ["", "a/b", "a*", "$x", "@x", "a b", "é", "a\n", "x" * (keys.MAX_NAME + 1)]
)
def test_invalid_names_are_rejected(bad):
    with pytest.raises(ValueError, match="run name"):
        keys.config(bad)
    with pytest.raises(ValueError, match="island"):
        keys.stats("r1", bad)
    assert not keys.is_name(bad)


def test_invalid_types_and_fields():
    with pytest.raises(ValueError, match="negative"):
        keys.stats("r", -1)
    with pytest.raises(ValueError, match="string"):
        keys.stats("r", True)
    with pytest.raises(ValueError, match="string"):
        keys.stats("r", 1.5)
    with pytest.raises(ValueError, match="needs field"):
        keys.key("stats", "r")
    with pytest.raises(ValueError, match="no field"):
        keys.key("config", "r", island="1")
    with pytest.raises(ValueError, match="unknown key"):
        keys.key("nope", "r")


def test_parse_every_key():
    for s in keys.KEYS:
        fields = {f: f"v{i}" for i, f in enumerate(s.fields)}
        m = keys.parse(keys.key(s.name, "r.1", **fields))
        assert m == (s.name, {"run": "r.1", **fields})
        kind, got = m  # unpacks as (kind, fields)
        assert kind == s.name and got["run"] == "r.1"


@pytest.mark.parametrize(
    "key",
    [
        "other/r1/config",
        "archipel/r1",
        "archipel/r1/nope",
        "archipel/r1/island/3",
        "archipel/r1/island/3/stats/x",
        "archipel/r1/island/*/stats",
        "archipel/*/config",
        "archipel/r1/migrants/a",
        "archipel/r1/migrants/a/b/c",
        "archipel/r 1/config",
        "archipel/@r/config",
        "archipel/r1/alive/island",
        "",
    ],
)
def test_parse_rejects_foreign_keys(key):
    assert keys.parse(key) is None


def test_parse_accepts_zenoh_keyexpr():
    assert keys.parse(zenoh.KeyExpr("archipel/r/migrants/1/2")).fields == {
        "run": "r",
        "src": "1",
        "dst": "2",
    }


@given(run=NAMES, a=NAMES, b=NAMES)
def test_parse_inverts_key(run, a, b):
    assert keys.parse(keys.migrants(run, a, b)) == ("migrants", {"run": run, "src": a, "dst": b})
    assert keys.parse(keys.stats(run, a)) == ("stats", {"run": run, "island": a})


@given(st.text(max_size=80))
def test_parse_never_raises(text):
    m = keys.parse(text)
    assert m is None or m.kind in {s.name for s in keys.KEYS}


def test_table_is_consistent():
    names = [s.name for s in keys.KEYS]
    assert len(names) == len(set(names))
    paths = [s.path for s in keys.KEYS]
    assert len(paths) == len(set(paths))
    for s in keys.KEYS:
        assert s.use in {"put", "queryable", "liveliness"}
        assert s.congestion in ({"block", "drop"} if s.use == "put" else {"-"})
        assert all(k in SCHEMA for k in s.kinds), s
        assert bool(s.kinds) == (s.use != "liveliness")
    # every message kind travels somewhere
    assert {k for s in keys.KEYS for k in s.kinds} == set(SCHEMA)
    assert keys.spec("migrants").congestion == "block"
    assert keys.spec("checkpoint").congestion == "block"
    assert keys.spec("stats").congestion == "drop"
