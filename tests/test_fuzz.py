"""Bad input everywhere it enters, fuzzed with hypothesis: scenario files (the loader and
`archipel solve`), every bus message kind (decode, the inbox, checkpoint restore), the MCAP
reader, and a running `archipel run` flooded with bad payloads on every key.

This builds on the property tests next to each module (test_scenario: dict mutations of the
shipped scenarios; test_codec: random bytes, random msgpack and byte/structural mutations of
DTLZ samples; test_log_reader: one cut or one flipped byte). Here the inputs are files and
realistic messages (the paper scenario's UAV problem, bodies built the way the island and the
coordinator build them), and each mutation says what must come back: the field named in a
ScenarioError, the DecodeError reason and path, a LogError or a salvaged Log. Every example
also respects a time bound and, for decode, a memory bound. Profiles are derandomized and use
no example database, so a CI run is reproducible.
"""

from __future__ import annotations

import contextlib
import copy
import functools
import json
import math
import random
import socket
import struct
import subprocess
import sys
import textwrap
import time
import tomllib
import tracemalloc
from collections import Counter
from pathlib import Path
from typing import Any

import msgpack
import numpy as np
import pytest
import zenoh
from click.testing import CliRunner
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from support.processes import ROOT, WAIT, Watch, finish
from support.recorded_log import build_log
from support.runs import DTLZ, run_args
from support.trees import get, paths

from archipel.cli.main import main as cli_main
from archipel.coordinator.archive import Archive
from archipel.coordinator.summary import summarise
from archipel.coordinator.topology import build_topology
from archipel.island.checkpoint import state_from_body, state_to_body
from archipel.island.evolve import front_mask, generation_stats
from archipel.island.identity import island_rng
from archipel.island.migration import select_emigrants
from archipel.shared.bus import codec
from archipel.shared.bus import keys as bus_keys
from archipel.shared.bus.auth import REASONS as AUTH_REASONS
from archipel.shared.bus.codec import decode, encode
from archipel.shared.bus.fronts import full_front
from archipel.shared.bus.messages import SCHEMA
from archipel.shared.bus.schema import (
    REASONS,
    Arr,
    Bool,
    DecodeError,
    Float,
    Int,
    Limits,
    ListOf,
    MapOf,
    Nullable,
    Record,
    Scalar,
    Str,
    Tree,
    Tup,
    Type,
)
from archipel.shared.bus.session import Inbox, free_tcp_port, local_endpoint
from archipel.shared.bus.stats import StatsRows
from archipel.shared.log.reader import LogError, read_log
from archipel.shared.moea.registry import make_algorithm
from archipel.shared.problems.dtlz import make_dtlz
from archipel.shared.problems.registry import scenario_problem_config
from archipel.shared.problems.uav import UAVProblem
from archipel.shared.runconfig import RunConfig
from archipel.shared.scenario import Scenario, ScenarioError, dump_toml, load_scenario

SCENARIOS = ROOT / "scenarios"
SOURCES = {"paper": SCENARIOS / "paper.toml", "contested": SCENARIOS / "contested.toml"}
RASTER = "contested_terrain.npy"
LOAD_BOUND_S = 10.0  # one scenario load, huge arrays included, on a loaded 2-core machine
DECODE_BOUND_S = 2.0  # one decode (test_codec uses the same bound)
READ_BOUND_S = 10.0  # one MCAP read + records + summary

FUZZ = settings(
    max_examples=60,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[
        HealthCheck.too_slow,
        HealthCheck.function_scoped_fixture,
        HealthCheck.data_too_large,
    ],
)


def fuzz(n: int) -> settings:
    """The file's profile with ``n`` examples."""
    return settings(FUZZ, max_examples=n)


# == scenario files ==========================================================================
def source_dict(which: str) -> dict[str, Any]:
    """A shipped scenario as the dict tomllib reads."""
    return tomllib.loads(SOURCES[which].read_text())


def render(path: tuple[Any, ...]) -> str:
    """A dict path as the loader names the field: ``radars[2].centre[0]``."""
    out = ""
    for p in path:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else p)
    return out


# The keys the loader requires (dropping one must name it) and the tables it reads, in order.
REQUIRED = {
    (): ("name", "space", "uavs", "indicators"),
    ("space",): ("x", "y", "z"),
    ("uavs",): ("starts", "target"),
    ("weather",): ("box_min", "box_max"),
    ("indicators",): ("ideal", "reference"),
    ("radars", int): ("centre", "radius"),
    ("terrain", "peaks", int): ("x", "y", "height", "spread"),
}
TABLE_ORDER = ("space", "uavs", "terrain", "radars", "weather", "constraints", "indicators")
TOP = ("name", "description", *TABLE_ORDER, "algorithm")
VECTORS = {  # fixed-length lists: removing an item names the list
    "space.x": 2, "space.y": 2, "space.z": 2, "uavs.target": 3, "uavs.altitude": 2,
    "uavs.speed_range": 2, "weather.box_min": 3, "weather.box_max": 3,
    "constraints.time_window": 2, "constraints.cv_scales": 4, "indicators.ideal": 4,
    "indicators.reference": 4, "algorithm.pc_bounds": 2,
}  # fmt: skip


def required_at(path: tuple[Any, ...]) -> tuple[str, ...]:
    """The required keys of the table at ``path`` (list indices generalised to int)."""
    shape = tuple(int if isinstance(p, int) else p for p in path)
    return REQUIRED.get(shape, ())


def is_vector_item(path: tuple[Any, ...]) -> bool:
    """True for an item of a fixed-length list or of a start point."""
    parent = render(path[:-1])
    return parent in VECTORS or (len(path) == 4 and path[:2] == ("uavs", "starts"))


def wrong_value(value: Any, pick: int) -> Any:
    """A value of another TOML type than ``value`` (the loader checks types first)."""
    if isinstance(value, bool):
        options: list[Any] = [1, "true", [True]]
    elif isinstance(value, int | float):
        options = ["12", True, [value], {"value": value}]
    elif isinstance(value, str):
        options = [7, False, [value], {"text": value}]
    elif isinstance(value, list):
        options = ["[1, 2]", 3, True, {"items": 1}]
        if value and isinstance(value[0], dict):
            options.append(value[0])  # a single table where an array of tables belongs
    else:  # a table
        options = ["table", 5, [1, 2], [value]]
    return options[pick % len(options)]


def write_case(tmp: Path, data: bytes, name: str = "case.toml") -> Path:
    """A scenario file next to the contested raster (so raster paths resolve)."""
    folder = tmp / "scn"
    folder.mkdir(exist_ok=True)
    raster = folder / RASTER
    if not raster.exists():
        raster.symlink_to(SCENARIOS / RASTER)
    path = folder / name
    path.write_bytes(data)
    return path


def load_file(path: Path) -> Scenario | ScenarioError:
    """load_scenario within the time bound: a Scenario or a ScenarioError naming the file."""
    t0 = time.perf_counter()
    try:
        result: Scenario | ScenarioError = load_scenario(path)
    except ScenarioError as e:
        assert str(e).startswith(f"{path}: "), str(e)
        assert e.source == str(path)
        result = e
    assert time.perf_counter() - t0 < LOAD_BOUND_S
    if isinstance(result, Scenario):
        hash(result)
    return result


def names_a_field(e: ScenarioError) -> bool:
    """The field is a loader path under a known top-level key, or an unknown top-level key
    the loader reports as such."""
    root = e.field.split(".")[0].split("[")[0]
    return root in TOP or e.problem.startswith("unknown field")


# Key characters: letters, digits, punctuation, symbols, spaces; no control characters and
# no empty keys (either makes the message unreadable: test_an_unknown_key_is_named_on_one_line).
KEY_CHARS = st.characters(categories=("L", "N", "P", "S", "Zs"))
MUTATIONS = ("type", "nan", "number", "drop", "extra", "move", "huge")


@fuzz(120)
@given(
    which=st.sampled_from(sorted(SOURCES)),
    op=st.sampled_from(MUTATIONS),
    data=st.data(),
)
def test_mutated_scenario_files_load_or_name_the_field(tmp_path_factory, which, op, data):
    """A mutated paper/contested file (written with dump_toml) loads, or its ScenarioError
    names the file and the very field the mutation touched."""
    d = source_dict(which)
    all_paths = paths(d)
    expect: set[str] | None = None  # the fields the error may name (None: any loader field)
    if op in ("type", "nan", "number"):
        if op == "type":
            path = data.draw(st.sampled_from(all_paths), label="path")
            new = wrong_value(get(d, path), data.draw(st.integers(0, 9), label="pick"))
            expect = {render(path)}
        else:
            numeric = [p for p in all_paths if type(get(d, p)) in (int, float)]
            path = data.draw(st.sampled_from(numeric), label="path")
            if op == "nan":
                new = float(data.draw(st.sampled_from(["nan", "inf", "-inf"])))
                expect = {render(path)}
            else:
                new = data.draw(
                    st.floats(allow_nan=False, allow_infinity=False)
                    | st.integers(-(2**63), 2**63 - 1)
                    | st.sampled_from([0, -1, 1e308, -1e308, 5e-324, 2**31])
                )
        get(d, path[:-1])[path[-1]] = new
    elif op == "drop":
        path = data.draw(st.sampled_from(all_paths), label="path")
        del get(d, path[:-1])[path[-1]]
        if isinstance(path[-1], str) and path[-1] in required_at(path[:-1]):
            expect = {render(path)}
        elif isinstance(path[-1], int) and is_vector_item(path):
            expect = {render(path[:-1])}
    elif op == "extra":
        tables = [()] + [p for p in all_paths if isinstance(get(d, p), dict)]
        at = data.draw(st.sampled_from(tables), label="table")
        key = "zz" + data.draw(st.text(KEY_CHARS, max_size=6))
        get(d, at)[key] = data.draw(st.sampled_from([1, "x", [1.5], {"a": 1}]))
        expect = {render((*at, key))}
    elif op == "move":
        src = data.draw(st.sampled_from([t for t in TABLE_ORDER if isinstance(d.get(t), dict)]))
        key = data.draw(st.sampled_from(sorted(d[src])), label="key")
        dst = data.draw(st.sampled_from([t for t in TABLE_ORDER if t != src]), label="dst")
        value = d[src].pop(key)
        target = d.setdefault(dst, {})
        if isinstance(target, list):  # radars: into its first table
            target = target[0] if target else target.append({}) or target[0]
            dst_path: tuple[Any, ...] = (dst, 0)
        else:
            dst_path = (dst,)
        if key in target:  # same key name in both tables: nothing to predict
            target[key] = value
        else:
            target[key] = value
            expect = {render((src, key)), render((*dst_path, key))}
    else:  # huge
        lists = [p for p in all_paths if isinstance(get(d, p), list) and get(d, p)]
        path = data.draw(st.sampled_from(lists), label="path")
        n = data.draw(st.sampled_from([3, 1000, 20_000]), label="n")
        old = get(d, path)
        get(d, path[:-1])[path[-1]] = [copy.deepcopy(old[0]) for _ in range(n)]
        if VECTORS.get(render(path), n) != n:
            expect = {render(path)}
    file = write_case(tmp_path_factory.getbasetemp(), dump_toml(d).encode())
    result = load_file(file)
    if isinstance(result, ScenarioError):
        assert names_a_field(result), str(result)
        if expect is not None:
            assert result.field in expect, (str(result), expect)
        if op == "nan":
            assert "finite" in result.problem or "integer" in result.problem
        if op == "drop" and expect and result.field == render(path):
            assert result.problem == "missing (required field)"
        if op == "extra":
            assert result.problem.startswith("unknown field")
    else:
        assert expect is None or op == "move", f"{op} {expect} loaded"


ENCODINGS = ("utf-16", "utf-32", "utf-8-sig", "latin-1", "cp1252")
TOKENS = ("[", "]", "[[", "]]", "=", '"', "'", "{", "}", ",", ".", "\n", "#", "nan", "inf",
          "-", "1e999", "0x", "true", '"""', "\\", "\x00", "\r", "\t", "é", "\ufeff")  # fmt: skip


@fuzz(80)
@given(
    which=st.sampled_from(sorted(SOURCES)),
    edits=st.lists(
        st.tuples(
            st.sampled_from(["flip", "insert", "delete", "token", "dropline", "dupline"]),
            st.integers(0, 10**6),
            st.integers(0, 255),
        ),
        min_size=1,
        max_size=5,
    ),
    encoding=st.sampled_from([None, None, None, *ENCODINGS]),
)
def test_damaged_bytes_and_encodings_load_or_raise_scenario_error(
    tmp_path_factory, which, edits, encoding
):
    """Byte flips, inserted TOML tokens, dropped or repeated lines, other encodings: a
    Scenario, or a ScenarioError naming the file (and a field, or saying the TOML is bad)."""
    text = SOURCES[which].read_text()
    if encoding in ("latin-1", "cp1252"):
        text = text.replace('description = "', 'description = "é ')
    raw = bytearray(text.encode(encoding or "utf-8"))
    for op, pos, byte in edits:
        lines = bytes(raw).split(b"\n")
        i = pos % (len(raw) + 1)
        if op == "flip" and raw:
            raw[i % len(raw)] ^= byte or 1
        elif op == "insert":
            raw[i:i] = bytes([byte])
        elif op == "delete" and raw:
            del raw[i % len(raw)]
        elif op == "token":
            raw[i:i] = TOKENS[byte % len(TOKENS)].encode()
        elif op == "dropline":
            del lines[pos % len(lines)]
            raw = bytearray(b"\n".join(lines))
        elif op == "dupline":
            j = pos % len(lines)
            lines.insert(j, lines[j])
            raw = bytearray(b"\n".join(lines))
    result = load_file(write_case(tmp_path_factory.getbasetemp(), bytes(raw)))
    if isinstance(result, ScenarioError):
        assert result.problem.startswith("not valid TOML") or names_a_field(result), str(result)
        if encoding in ("utf-16", "utf-32"):
            assert "not UTF-8" in result.problem


VOCAB = sorted({k for d in map(source_dict, SOURCES) for p in paths(d) for k in p
                if isinstance(k, str)} | {"raster", "speed_range"})  # fmt: skip
toml_scalars = (
    st.booleans() | st.integers(-(2**63), 2**63 - 1) | st.floats() | st.text(KEY_CHARS, max_size=12)
)
toml_keys = st.sampled_from(VOCAB) | st.text(KEY_CHARS, min_size=1, max_size=8)
toml_docs = st.dictionaries(
    toml_keys,
    st.recursive(
        toml_scalars,
        lambda kids: st.lists(kids, max_size=5) | st.dictionaries(toml_keys, kids, max_size=5),
        max_leaves=25,
    ),
    max_size=10,
)


@fuzz(80)
@given(doc=toml_docs)
def test_random_toml_documents_load_or_name_a_field(tmp_path_factory, doc):
    """Random documents over the scenario vocabulary: ScenarioError with a field path
    (or, should one ever be valid, a Scenario)."""
    result = load_file(write_case(tmp_path_factory.getbasetemp(), dump_toml(doc).encode()))
    if isinstance(result, ScenarioError):
        assert result.field and names_a_field(result), str(result)


@fuzz(40)
@given(soup=st.lists(st.sampled_from(TOKENS) | toml_keys, max_size=40))
def test_token_soup_is_bad_toml_or_names_a_field(tmp_path_factory, soup):
    result = load_file(write_case(tmp_path_factory.getbasetemp(), "".join(soup).encode()))
    if isinstance(result, ScenarioError):
        assert result.problem.startswith("not valid TOML") or names_a_field(result), str(result)


def bad_files() -> dict[str, bytes]:
    """One bad file per kind of damage, by name."""
    paper = SOURCES["paper"].read_text()
    out = {
        "empty": b"",
        "binary": b"\xff\xfe\x00garbage",
        "bom": "\ufeff".encode() + paper.encode(),
        "utf-16": paper.encode("utf-16"),
        "no value": b"name = \n",
        "table twice": b"[space]\nx = [0, 1]\n[space]\n",
        "key twice": b"a = 1\na = 2\n",
    }
    for name, mutate in {
        "missing": lambda x: x["space"].pop("x"),
        "type": lambda x: x["uavs"].__setitem__("segments", "fifty"),
        "range": lambda x: x["radars"][2].__setitem__("radius", -5),
        "nan": lambda x: x["uavs"]["starts"].__setitem__(1, [1, 35, float("nan")]),
        "typo": lambda x: x["algorithm"].__setitem__("populaton", 100),
        "nesting": lambda x: x.__setitem__("radars", x["radars"][0]),
        "unsolvable": lambda x: x["constraints"].__setitem__("max_length", 10),
        "huge": lambda x: x["uavs"].__setitem__("starts", [[1, 20, 160]] * 20_000 + [[1, 2]]),
    }.items():
        d = source_dict("paper")
        mutate(d)
        out[name] = dump_toml(d).encode()
    return out


BAD_FILES = bad_files()


@pytest.mark.parametrize("name", sorted(BAD_FILES))
def test_solve_cli_exits_2_with_one_line(tmp_path, name):
    """`archipel solve BAD.toml`: exit code 2, exactly one line `error: <loader message>`,
    no traceback, nothing written."""
    path = write_case(tmp_path, BAD_FILES[name])
    error = load_file(path)
    assert isinstance(error, ScenarioError), error
    out = tmp_path / "out"
    t0 = time.perf_counter()
    r = CliRunner().invoke(cli_main, ["solve", str(path), "--out", str(out), "--quiet"])
    assert time.perf_counter() - t0 < LOAD_BOUND_S + 5
    assert r.exit_code == 2, (r.exit_code, r.output, r.exception)
    assert r.stderr == f"error: {error}\n"
    assert r.stdout == "" and "Traceback" not in r.output
    assert not out.exists()


@pytest.mark.parametrize("key", [b'"a\\nb"', b'""'], ids=["newline", "empty"])
def test_an_unknown_key_is_named_on_one_line(tmp_path, key):
    """A key with a newline, or an empty key, shows as such in a one-line message."""
    e = load_file(write_case(tmp_path, key + b' = 1\nname = "x"\n'))
    assert isinstance(e, ScenarioError) and "\n" not in str(e) and e.field


# == bus messages ============================================================================
def _stats_body(s: Any, population: int, pc_means: np.ndarray) -> dict[str, Any]:
    """A one-row stats body of the generation statistics ``s``."""
    rows = StatsRows()
    row = {"gen": s.gen, "evaluations": s.evaluations, "means": np.asarray(s.means),
           "pc1": s.pc1, "pc2": s.pc2, "feasible_share": s.feasible_share,
           "front_size": s.front_size, "hv": s.hv, "population": population,
           "immigrants": s.immigrants}  # fmt: skip
    rows.add(row, [["2", 0], ["1", 3]], (pc_means[0], pc_means[1]))
    return rows.body("0", False, {"version": 1})


@functools.cache
def realistic() -> tuple[dict[str, bytes], dict[str, Limits]]:
    """One payload per kind, built as the island and the coordinator build them, on the paper
    scenario's UAV problem (DSNSGA-III, N = 20, after 3 generations); the Limits a receiver
    of each kind uses."""
    sc = load_scenario(SOURCES["paper"])
    problem = UAVProblem(sc)
    algo = make_algorithm("dsnsga3", problem, population=20)
    state = algo.init(island_rng(1))
    for _ in range(3):
        state = algo.step(state)
    n_con = len(problem.constraint_names)
    lim = Limits(n_var=problem.n_var, n_obj=problem.n_obj, n_con=n_con)
    s = generation_stats(problem, state)

    def arrays(idx: np.ndarray) -> dict[str, np.ndarray]:
        p = state.pop.take(idx)
        return {k: np.ascontiguousarray(getattr(p, k), dtype=np.float64) for k in "XFV"} | {
            "CV": np.ascontiguousarray(p.CV, dtype=np.float64)
        }

    front = np.flatnonzero(front_mask(state))
    emigrants = select_emigrants(state.pop, 5, algo.ref_dirs, state.memory, island_rng(2))
    archive = Archive(200, algo.ref_dirs, problem.n_var, problem.n_obj, n_con)
    archive.add(state.pop.take(front), source="0")
    topo = build_topology("ring", ["0", "1", "2"], 3)
    config = RunConfig(problem=scenario_problem_config(sc), population=20).to_dict()
    island_row = {"id": "0", "alive": True, "state": "running", "gen": 3, "hv": s.hv,
                  "pid": 4242, "dropped": {"not_msgpack": 2}, "last_migration": None}  # fmt: skip
    bodies: dict[str, dict[str, Any]] = {
        "stats": _stats_body(s, len(state.pop), np.stack([state.means, state.means])),
        "front": full_front("0", state.gen, arrays(front)),
        "migrants": {"src": "0", "dst": "1", "batch": 3, "gen": state.gen, **arrays(emigrants)},
        "checkpoint": {
            "island": "0", "gen": state.gen, "reason": "periodic",
            "state": state_to_body(state),
        },  # fmt: skip
        "control": {"seq": 3, "command": "set", "args": {"migration_interval": 5}, "target": ["1"]},
        "topology": {
            "version": topo.version,
            "members": list(topo.members),
            "edges": [list(e) for e in topo.edges],
            "migration": {"interval": 10, "size": 5, "mode": "async"},
        },
        "events": {"event": "joined", "island": "1", "reason": "liveliness token",
                   "details": {"host": "node-1", "pid": 4242}},  # fmt: skip
        "coordinator_front": {
            "version": archive.version,
            **{k: np.ascontiguousarray(getattr(archive.population, k)) for k in "XFV"},
            "CV": np.ascontiguousarray(archive.population.CV),
            "contributors": sorted(archive.contributors),
        },
        "config": {"run": "fuzz", "config": config, "scenario": SOURCES["paper"].read_text()},
        "status": {"run": "fuzz", "status": {"state": "running", "islands": [island_row],
                                             "archive": {"size": len(archive), "hv": 0.1}}},
        "command": {"command": "pause", "args": {}, "target": ["0"]},
        "command_reply": {"ok": True, "message": "paused 1 island", "seq": 4},
        "join": {"host": "node-1", "pid": 4242, "count": 2},
        "join_reply": {"run": "fuzz", "ids": ["3", "4"]},
    }  # fmt: skip
    assert set(bodies) == set(SCHEMA)
    payloads = {k: encode(k, "coordinator", 7, b, limits=lim) for k, b in bodies.items()}
    return payloads, dict.fromkeys(SCHEMA, lim)


KINDS = sorted(SCHEMA)
MEMORY_FACTOR, MEMORY_SLACK = 3, 2 * 2**20  # decode's peak allocation <= 3 x payload + 2 MiB


def decode_total(payload: Any, *, memory: bool = False, **kw: Any) -> codec.Message | DecodeError:
    """decode returns a Message or raises DecodeError with a known reason, nothing else,
    within the time bound (and, with ``memory``, the allocation bound)."""
    if memory:
        tracemalloc.start()
    t0 = time.perf_counter()
    try:
        result: codec.Message | DecodeError = decode(payload, **kw)
    except DecodeError as e:
        assert e.reason in REASONS
        result = e
    finally:
        took = time.perf_counter() - t0
        if memory:
            peak = tracemalloc.get_traced_memory()[1]
            tracemalloc.stop()
    assert took < DECODE_BOUND_S, took
    if memory:
        size = len(payload) if isinstance(payload, bytes | bytearray) else 0
        assert peak <= MEMORY_FACTOR * size + MEMORY_SLACK, (peak, size)
    return result


def type_at(kind: str, path: tuple[Any, ...]) -> Type | None:
    """The schema type of the body value at ``path`` (None inside free-form trees)."""
    t: Type = SCHEMA[kind]
    for p in path:
        if isinstance(t, Nullable):
            t = t.inner
        if isinstance(t, Record):
            t = t.fields[p].type
        elif isinstance(t, MapOf):
            t = t.value
        elif isinstance(t, ListOf):
            t = t.item
        elif isinstance(t, Tup):
            t = t.items[p]
        else:
            return None
    return t


def wire(kind: str) -> dict[str, Any]:
    """The realistic payload of ``kind`` as a msgpack tree (extensions kept as ExtType)."""
    return msgpack.unpackb(realistic()[0][kind], raw=False)


def pack(obj: Any) -> bytes:
    return msgpack.packb(obj, use_bin_type=True)


def body_paths(kind: str, obj: dict[str, Any]) -> list[tuple[Any, ...]]:
    """Paths into the body whose schema type is known (not inside trees)."""
    return [p for p in paths(obj["body"]) if type_at(kind, p[:-1]) is not None
            and not isinstance(type_at(kind, p[:-1]), Tree | Scalar)]  # fmt: skip


def rejected(t: Type) -> list[Any]:
    """Values of another msgpack type than ``t`` accepts."""
    if isinstance(t, Nullable):
        return [v for v in rejected(t.inner) if v is not None]
    if isinstance(t, Int):
        return ["3", 2.5, True, None, [1], b"\x01"]
    if isinstance(t, Float):
        return ["0.5", True, None, [0.5], b"\x01", {"x": 1}]
    if isinstance(t, Bool):
        return [1, "true", None, [True]]
    if isinstance(t, Str):
        return [5, b"id", None, ["x"], True]
    if isinstance(t, Arr):
        return [[1.0, 2.0], "array", 1.5, None, b"\x00" * 8]
    if isinstance(t, ListOf | Tup):
        return [{"a": 1}, "list", 7, None]
    if isinstance(t, Record | MapOf):
        return [[1, 2], "map", 7, None]
    if isinstance(t, Scalar):
        return [[1], {"a": 1}, b"\x00"]
    return []


def finite_paths(kind: str, obj: dict[str, Any]) -> list[tuple[Any, ...]]:
    """Body paths of values the schema requires finite (float arrays and floats)."""
    out = []
    for p in paths(obj["body"]):
        t = type_at(kind, p)
        t = t.inner if isinstance(t, Nullable) else t
        if isinstance(t, Arr) and t.finite and t.dtype == "<f8":
            ext = get(obj["body"], p)
            if isinstance(ext, msgpack.ExtType) and len(ext.data) > 8 + 8 * ext.data[3]:
                out.append(p)
        elif isinstance(t, Float) and t.finite:
            out.append(p)
    return out


def array_paths(kind: str, obj: dict[str, Any]) -> list[tuple[Any, ...]]:
    """Body paths of array extensions."""
    return [p for p in paths(obj["body"]) if isinstance(v := get(obj["body"], p), msgpack.ExtType)
            and v.code == codec.EXT_ARRAY]  # fmt: skip


def array_ext(dtype: bytes, shape: tuple[int, ...], raw: bytes) -> msgpack.ExtType:
    head = struct.pack("<3sBI", dtype, len(shape), 0) + struct.pack(f"<{len(shape)}Q", *shape)
    return msgpack.ExtType(codec.EXT_ARRAY, head + raw)


def split_ext(ext: msgpack.ExtType) -> tuple[bytes, tuple[int, ...], bytes]:
    ndim = ext.data[3]
    shape = struct.unpack_from(f"<{ndim}Q", ext.data, 8)
    return ext.data[:3], shape, ext.data[8 + 8 * ndim :]


TARGETED = ("type", "extra", "drop", "nan", "dtype", "ndim", "bytes", "transpose", "long",
            "deep", "ext", "header")  # fmt: skip
EXPECTED_REASONS = {
    "type": {"field"},
    "extra": {"field"},
    "drop": {"field"},
    "nan": {"not_finite"},
    "dtype": {"dtype"},
    "ndim": {"shape"},
    "bytes": {"shape"},
    "transpose": {"dimension"},
    "long": {"too_many_items", "string_too_long"},
    "deep": {"too_deep"},
    "ext": {"unknown_ext", "not_msgpack", "field"},
    "header": {"not_msgpack"},
}
PLACEHOLDER = "\x00ext-here\x00"


@fuzz(300)
@given(kind=st.sampled_from(KINDS), op=st.sampled_from(TARGETED), data=st.data())
def test_targeted_mutations_of_realistic_messages_give_their_reason(kind, op, data):
    """One defect in a realistic message -- a wrong type, an extra or a missing field, NaN
    where finite is required, a wrong dtype, number of dimensions, byte count or dimension,
    too many items or too long a string, too deep, an unknown extension, a header claiming a
    huge length -- is rejected with that defect's reason, and the detail names the field."""
    obj = wire(kind)
    body = obj["body"]
    lim = realistic()[1][kind]
    where: str | None = None  # the path the detail must start with
    raw: bytes | None = None
    if op == "type":
        cands = [p for p in body_paths(kind, obj) if rejected(type_at(kind, p))]
        path = data.draw(st.sampled_from(cands), label="path")
        get(body, path[:-1])[path[-1]] = data.draw(st.sampled_from(rejected(type_at(kind, path))))
        where = render(("body", *path))
    elif op in ("extra", "drop"):
        recs = [()] + [p for p in paths(body) if isinstance(type_at(kind, p), Record)]
        at = data.draw(st.sampled_from(recs), label="record")
        rec = type_at(kind, at)
        assert isinstance(rec, Record)
        if op == "extra":
            name = data.draw(st.text(max_size=10).filter(lambda s: s not in rec.fields))
            get(body, at)[name] = data.draw(st.sampled_from([1, "x", None, [1]]))
        else:
            present = [k for k, f in rec.fields.items() if f.required and k in get(body, at)]
            if not present:
                return
            del get(body, at)[data.draw(st.sampled_from(present))]
        where = render(("body", *at))
    elif op == "nan":
        cands = finite_paths(kind, obj)
        if not cands:
            return
        path = data.draw(st.sampled_from(cands), label="path")
        bad = float(data.draw(st.sampled_from(["nan", "inf", "-inf"])))
        value = get(body, path)
        if isinstance(value, msgpack.ExtType):
            dt, shape, values = split_ext(value)
            i = data.draw(st.integers(0, len(values) // 8 - 1), label="index")
            values = values[: 8 * i] + struct.pack("<d", bad) + values[8 * i + 8 :]
            get(body, path[:-1])[path[-1]] = array_ext(dt, shape, values)
        else:
            get(body, path[:-1])[path[-1]] = bad
        where = render(("body", *path))
    elif op in ("dtype", "ndim", "bytes", "transpose"):
        cands = array_paths(kind, obj)
        if op == "transpose":  # a 2-D array whose two dimensions differ
            cands = [p for p in cands if len(set(split_ext(get(body, p))[1])) == 2
                     and len(split_ext(get(body, p))[1]) == 2]  # fmt: skip
        if not cands:
            return
        path = data.draw(st.sampled_from(cands), label="path")
        dt, shape, values = split_ext(get(body, path))
        if op == "dtype":
            others = [d for d in (b"<i8", b"|u1", b"<f4", b">f8", b"<c8") if d != dt]
            other = data.draw(st.sampled_from(others))  # another dtype than the schema's
            size = {b"<i8": 8, b"|u1": 1}.get(other, 8)
            n = math.prod(shape)
            ext = array_ext(other, shape, b"\x00" * (n * size))
        elif op == "ndim":
            ext = array_ext(dt, (*shape, 1) if len(shape) < 2 else (math.prod(shape),), values)
        elif op == "bytes":
            cut = data.draw(st.integers(1, 16), label="cut")
            ext = array_ext(
                dt, shape, values[:-cut] if len(values) >= cut else values + b"\0" * cut
            )
        else:
            ext = array_ext(dt, shape[::-1], values)
        get(body, path[:-1])[path[-1]] = ext
        where = render(("body", *path)) if op in ("ndim", "transpose") else None
    elif op == "long":
        cands = [p for p in paths(body) if isinstance(type_at(kind, p), ListOf | MapOf | Str)]
        if not cands:
            return
        path = data.draw(st.sampled_from(cands), label="path")
        t = type_at(kind, path)
        n = lim.max_items + 1
        if isinstance(t, Str):
            value: Any = "x" * ((t.max_len or lim.max_str) + 1)
        elif isinstance(t, MapOf):
            value = {f"k{i}": 0 for i in range(n)}
        else:
            value = [get(body, path)[0] if get(body, path) else "0"] * n
        get(body, path[:-1])[path[-1]] = value
        where = render(("body", *path))
    elif op == "deep":  # beyond msgpack's stack anywhere, or beyond max_depth in a tree
        trees = [p for p in paths(body) if isinstance(type_at(kind, p), Tree)]
        path = data.draw(st.sampled_from(paths(body)), label="path")
        depth = 100_000
        if trees and data.draw(st.booleans(), label="in a tree"):
            path, depth = data.draw(st.sampled_from(trees), label="tree"), lim.max_depth + 1
        get(body, path[:-1])[path[-1]] = PLACEHOLDER
        raw = pack(obj).replace(pack(PLACEHOLDER), b"\x91" * depth + pack(0), 1)
    elif op == "ext":
        path = data.draw(st.sampled_from(paths(body)), label="path")
        code = data.draw(st.integers(-128, 127).filter(lambda c: c not in (1, 2)), label="code")
        size = data.draw(st.sampled_from([0, 1, 4, 8, 12, 40]), label="size")
        get(body, path[:-1])[path[-1]] = PLACEHOLDER
        head = {1: b"\xd4", 2: b"\xd5", 4: b"\xd6", 8: b"\xd7"}.get(size)
        ext = (head or b"\xc7" + bytes([size])) + struct.pack("b", code) + b"\x07" * size
        raw = pack(obj).replace(pack(PLACEHOLDER), ext, 1)
    else:  # header: a container or string claiming far more than the payload holds
        path = data.draw(st.sampled_from(paths(body)), label="path")
        get(body, path[:-1])[path[-1]] = PLACEHOLDER
        claim = data.draw(st.sampled_from([b"\xdd", b"\xdf", b"\xdb", b"\xc6", b"\xc9"]))
        raw = pack(obj).replace(pack(PLACEHOLDER), claim + b"\xff\xff\xff\xf0", 1)
    payload = raw if raw is not None else pack(obj)
    result = decode_total(payload, memory=op not in ("long", "deep"), expect=kind, limits=lim)
    if op == "header" and isinstance(result, codec.Message):
        pytest.fail("a header claiming 4 GB decoded")
    assert isinstance(result, DecodeError), f"{op} on {kind} decoded"
    assert result.reason in EXPECTED_REASONS[op], (op, str(result))
    if where is not None and result.reason not in ("not_msgpack", "unknown_ext"):
        assert result.detail.startswith(where), (where, str(result))


@fuzz(200)
@given(
    kind=st.sampled_from(KINDS),
    edits=st.lists(
        st.tuples(st.sampled_from(["flip", "cut", "insert", "delete", "splice"]),
                  st.integers(0, 10**7), st.integers(0, 255)),
        min_size=1, max_size=6,
    ),
)  # fmt: skip
def test_byte_mutations_of_realistic_messages_stay_in_bounds(kind, edits):
    """Bit flips, truncation, inserted and deleted bytes, spliced-in parts of other kinds'
    payloads: a Message or a DecodeError, within the time and memory bounds."""
    payloads, limits = realistic()
    data = bytearray(payloads[kind])
    for op, pos, byte in edits:
        if not data:
            break
        i = pos % len(data)
        if op == "flip":
            data[i] ^= 1 << (byte % 8)
        elif op == "cut":
            del data[i:]
        elif op == "insert":
            data.insert(i, byte)
        elif op == "delete":
            del data[i]
        else:
            other = payloads[KINDS[byte % len(KINDS)]]
            j = pos % len(other)
            data[i:i] = other[j : j + 1 + byte]
    decode_total(bytes(data), memory=True, limits=limits[kind])


@fuzz(150)
@given(
    blob=st.binary(max_size=2000)
    | st.builds(pack, st.recursive(
        st.none() | st.booleans() | st.integers(-(2**63), 2**64 - 1) | st.floats()
        | st.text(max_size=30) | st.binary(max_size=30),
        lambda kids: st.lists(kids, max_size=6) | st.dictionaries(st.text(max_size=6), kids,
                                                                   max_size=6),
        max_leaves=40,
    )),
    kind=st.sampled_from(KINDS),
)  # fmt: skip
def test_random_bytes_and_objects_as_every_kind(blob, kind):
    """Random bytes and random msgpack objects, decoded as each kind with its receiver's
    Limits, stay in bounds; random data never decodes."""
    result = decode_total(blob, memory=True, expect=kind, limits=realistic()[1][kind])
    assert isinstance(result, DecodeError)


def test_a_payload_of_empty_lists_is_rejected_in_bounded_memory():
    """1 MB of empty lists would make msgpack allocate ~65 MB (and ~1.5 s) before the
    codec's checks run; the list length limit refuses it first."""
    payload = b"\xdd" + struct.pack(">I", 10**6) + b"\x90" * 10**6
    result = decode_total(payload, memory=True)
    assert isinstance(result, DecodeError) and result.reason == "too_many_items"


class _Sample:
    """What Inbox.callback reads from a zenoh sample."""

    def __init__(self, key: str, payload: bytes) -> None:
        self.key_expr, self.kind = key, zenoh.SampleKind.PUT
        methods = {"to_bytes": lambda _self: payload, "__len__": lambda _self: len(payload)}
        self.payload = type("P", (), methods)()


RUN = "fuzz"
INBOX_KEYS = [
    *(bus_keys.stats(RUN, i) for i in "09"),
    *(bus_keys.front(RUN, i) for i in "09"),
    bus_keys.checkpoint(RUN, "0"),
    bus_keys.migrants(RUN, "0", "1"),
    bus_keys.migrants(RUN, "1", "0"),
    bus_keys.control(RUN),
    bus_keys.topology(RUN),
    bus_keys.events(RUN),
    bus_keys.coordinator_front(RUN),
    "archipel/other/x",
]


@fuzz(100)
@given(
    batch=st.lists(
        st.tuples(st.sampled_from(INBOX_KEYS), st.sampled_from(KINDS), st.integers(0, 10**6),
                  st.integers(0, 255), st.booleans()),
        min_size=1, max_size=30,
    ),
    expect=st.sampled_from([None, "stats", ("front", "migrants")]),
)  # fmt: skip
def test_inbox_counts_every_message_it_does_not_deliver(batch, expect):
    """An Inbox fed realistic messages (some damaged) on right and wrong keys delivers only
    valid messages that match their key, and counts each other one under a reason."""
    payloads, limits = realistic()
    box = Inbox("fuzz", expect=expect, limits=limits["stats"], maxsize=20, log_interval=1e9)
    for key, kind, pos, byte, damage in batch:
        data = bytearray(payloads[kind])
        if damage:
            data[pos % len(data)] ^= byte or 1
        box.callback(_Sample(key, bytes(data)))
    out = box.drain()
    assert box.received + box.dropped["queue_full"] == len(batch)
    assert len(out) + sum(box.dropped.values()) == len(batch)
    assert set(box.dropped) <= {*REASONS, "queue_full", "key_mismatch"}
    for m in out:
        assert expect is None or m.kind in ({expect} if isinstance(expect, str) else set(expect))


@fuzz(60)
@given(data=st.data())
def test_damaged_checkpoints_restore_or_raise_value_error(data):
    """A checkpoint that still decodes after damage restores to a State or raises
    ValueError (the island's resume path), never another exception."""
    payloads, limits = realistic()
    raw = bytearray(payloads["checkpoint"])
    obj = msgpack.unpackb(bytes(raw), raw=False)
    rng = obj["body"]["state"]["rng"]
    path = data.draw(st.sampled_from(paths(rng)), label="rng path")
    get(rng, path[:-1])[path[-1]] = data.draw(
        st.none() | st.integers(-(2**63), 2**63) | st.text(max_size=12)
        | st.sampled_from(["PCG64DXSM", "MT19937", "Philox", ""])
    )  # fmt: skip
    msg = decode_total(pack(obj), limits=limits["checkpoint"])
    if isinstance(msg, DecodeError):
        return
    problem = UAVProblem(load_scenario(SOURCES["paper"]))
    signs = data.draw(st.sampled_from([None, problem.signs, problem.signs[:2]]))
    with contextlib.suppress(ValueError):
        state_from_body(msg, signs)


# == the MCAP reader =========================================================================
@pytest.fixture(scope="module")
def mcap_file(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, bytes, list[int]]:
    """A recorded run (the log reader tests' known content, small chunks), its bytes and the
    offsets of its top-level records."""
    path = tmp_path_factory.mktemp("mcap") / "bus.mcap"
    build_log(path, chunk_size=1024)
    data = path.read_bytes()
    starts, at = [], 8  # after the magic
    while at + 9 <= len(data) - 8:
        starts.append(at)
        at += 9 + struct.unpack_from("<Q", data, at + 1)[0]
    return path, data, starts


def read_total(path: Path, original: bytes) -> None:
    """read_log gives a Log (complete only when the bytes are the original ones) or a
    LogError naming the file; the records and the summary of a Log never raise."""
    t0 = time.perf_counter()
    try:
        lg = read_log(path)
    except LogError as e:
        assert str(e).startswith(f"{path.name}: "), str(e)
        return
    if path.read_bytes() != original:
        assert not lg.complete and lg.salvaged and lg.note, "a damaged file read as complete"
    n = sum(1 for _ in lg.records())
    assert n == lg.message_count
    summarise(path, log=lg)
    assert time.perf_counter() - t0 < READ_BOUND_S


@fuzz(80)
@given(
    op=st.sampled_from(["length", "opcode", "zero", "overwrite", "insert", "delete", "dup",
                        "swap", "append", "chunk_size", "compression"]),
    data=st.data(),
)  # fmt: skip
def test_damaged_mcap_files_salvage_or_raise_log_error(mcap_file, tmp_path_factory, op, data):
    """Record lengths set huge or off by a few, unknown opcodes, zeroed or overwritten
    ranges, inserted and deleted bytes, duplicated or swapped records, trailing garbage,
    a chunk claiming a huge size or an unknown compression: a salvaged Log or a LogError."""
    path, original, starts = mcap_file
    raw = bytearray(original)
    i = data.draw(st.integers(0, len(starts) - 1), label="record")
    at = starts[i]
    end = starts[i + 1] if i + 1 < len(starts) else len(raw) - 8
    if op == "length":
        value = data.draw(st.sampled_from([2**63, 2**64 - 1, 0, 1]) | st.integers(-9, 9), label="v")
        old = struct.unpack_from("<Q", raw, at + 1)[0]
        struct.pack_into("<Q", raw, at + 1, (old + value) % 2**64 if abs(value) < 10 else value)
    elif op == "opcode":
        raw[at] = data.draw(st.integers(0, 255), label="opcode")
    elif op in ("zero", "overwrite"):
        lo = data.draw(st.integers(at, end - 1), label="lo")
        hi = data.draw(st.integers(lo + 1, min(end, lo + 64)), label="hi")
        fill = (
            bytes(hi - lo)
            if op == "zero"
            else data.draw(st.binary(min_size=hi - lo, max_size=hi - lo))
        )
        raw[lo:hi] = fill
    elif op == "insert":
        pos = data.draw(st.integers(0, len(raw)), label="pos")
        raw[pos:pos] = data.draw(st.binary(min_size=1, max_size=32), label="bytes")
    elif op == "delete":
        lo = data.draw(st.integers(0, len(raw) - 1), label="lo")
        del raw[lo : lo + data.draw(st.integers(1, 64), label="n")]
    elif op == "dup":
        raw[end:end] = raw[at:end]
    elif op == "swap":
        j = data.draw(st.integers(0, len(starts) - 1), label="other")
        if j == i:
            return
        (a, b), (c, d) = sorted([(at, end), (starts[j], starts[j + 1] if j + 1 < len(starts)
                                                else len(raw) - 8)])  # fmt: skip
        raw[a:d] = raw[c:d] + raw[b:c] + raw[a:b]
    elif op == "append":
        raw += data.draw(st.binary(min_size=1, max_size=100), label="tail")
    else:  # chunk fields: uncompressed size (huge) or the compression name
        chunks = [s for s in starts if raw[s] == 0x06]
        at = data.draw(st.sampled_from(chunks), label="chunk")
        body = at + 9
        if op == "chunk_size":
            struct.pack_into("<Q", raw, body + 16, data.draw(st.sampled_from([2**31, 2**62])))
        else:
            n = struct.unpack_from("<I", raw, body + 28)[0]
            name = data.draw(st.sampled_from([b"lz4", b"zst", b"\xff\xfe\x00", b"gzip"]))
            raw[body + 28 : body + 32 + n] = struct.pack("<I", len(name)) + name
    p = tmp_path_factory.getbasetemp() / "damaged.mcap"
    p.write_bytes(bytes(raw))
    read_total(p, original)


# == a running run, flooded ==================================================================
FLOOD_RUN = "flood"
N_VAR, N_OBJ = 13, 4  # DTLZ2 with 4 objectives
COORDINATOR_KEYS = ("stats", "front", "checkpoint", "migrants")  # what the coordinator hears
LOSS = 0.95  # share of the flood zenoh must deliver (it lost ~1% at load average 16 here)


def flood_keys(run: str) -> dict[str, str]:
    """Every key a run publishes on, plus two no member uses, and the kind each carries."""
    return {
        bus_keys.stats(run, "0"): "stats",
        bus_keys.stats(run, "7"): "stats",
        bus_keys.front(run, "1"): "front",
        bus_keys.checkpoint(run, "0"): "checkpoint",
        bus_keys.migrants(run, "0", "1"): "migrants",
        bus_keys.migrants(run, "1", "0"): "migrants",
        bus_keys.migrants(run, "7", "1"): "migrants",
        bus_keys.control(run): "control",
        bus_keys.topology(run): "topology",
        bus_keys.events(run): "events",
        bus_keys.coordinator_front(run): "coordinator_front",
    }


def dtlz_payloads() -> dict[str, bytes]:
    """Valid messages of every kind for the run's problem (DTLZ2, 4 objectives)."""
    problem = make_dtlz("dtlz2", N_OBJ, N_VAR)
    algo = make_algorithm("dsnsga3", problem, population=20)
    state = algo.init(island_rng(3))
    state = algo.step(state)
    payloads, _ = realistic()
    out = {}
    for kind, raw in payloads.items():
        obj = msgpack.unpackb(raw, raw=False)
        body = codec.decode(raw).body
        if kind in ("front", "migrants", "coordinator_front"):
            p = state.pop.take(np.arange(6))
            body = {**body, "X": p.X, "F": p.F, "V": p.V, "CV": p.CV}
        elif kind == "checkpoint":
            body = {**body, "state": state_to_body(state)}
        elif kind == "stats":
            body = {
                **body,
                "means": state.means[None],
                "pc_means": np.stack([state.means] * 2)[None],
            }
        out[kind] = encode(kind, obj["sender"], 0, body, validate=False)
    return out


def flood_corpus(run: str, n: int, seed: int = 5) -> list[tuple[str, bytes]]:
    """``n`` (key, payload) pairs every receiver of the key must drop: random bytes, random
    msgpack, valid messages of the wrong kind and damaged ones (bytes, NaN, wrong
    dimensions, extensions), by the mutation operators above driven by a fixed seed."""
    rng = random.Random(seed)
    keys = flood_keys(run)
    valid = dtlz_payloads()
    lim = Limits(n_var=N_VAR, n_obj=N_OBJ, n_con=0)
    out: list[tuple[str, bytes]] = []
    while len(out) < n:
        key = rng.choice(sorted(keys))
        kind = keys[key] if rng.random() < 0.7 else rng.choice(KINDS)
        data = bytearray(valid[kind])
        how = rng.randrange(6)
        if how == 0:
            data = bytearray(rng.randbytes(rng.randrange(200)))
        elif how == 1:
            data = bytearray(
                pack(
                    {
                        "v": 1,
                        "kind": kind,
                        "sender": "x",
                        "seq": 0,
                        "t": 0,
                        "body": {"junk": [rng.random()] * rng.randrange(5)},
                    }
                )
            )
        elif how == 2:
            for _ in range(rng.randrange(1, 4)):
                data[rng.randrange(len(data))] ^= 1 << rng.randrange(8)
        elif how == 3:
            del data[rng.randrange(1, len(data)) :]
        elif how == 4:
            data[rng.randrange(len(data)) :][:0] = b"\xd4\x09\x00"  # unknown extension
            data = bytearray(data[:-1]) if rng.random() < 0.5 else data
        else:
            obj = msgpack.unpackb(bytes(data), raw=False)
            if "X" in obj["body"]:
                obj["body"]["X"] = array_ext(b"<f8", (1, N_VAR + 1), b"\0" * 8 * (N_VAR + 1))
            else:
                obj["body"]["zz"] = float("nan")
            data = bytearray(pack(obj))
        payload = bytes(data)
        try:
            codec.decode(payload, expect=keys[key], limits=lim)
        except DecodeError:
            out.append((key, payload))
    return out


FLOODER = textwrap.dedent(
    """
    import os, sys, time
    import msgpack, zenoh
    from archipel.shared.bus import keys
    from archipel.shared.bus.auth import BusAuth
    from archipel.shared.bus.session import close_session, make_config, open_session
    endpoint, run, corpus = sys.argv[1], sys.argv[2], sys.argv[3]
    auth = BusAuth(run, bytes.fromhex(os.environ["ARCHIPEL_SECRET"]))  # a member with bugs
    items = msgpack.unpackb(open(corpus, "rb").read())
    s = open_session(make_config("peer", connect=[endpoint]))
    block = zenoh.CongestionControl.BLOCK
    pubs = {k: s.declare_publisher(k, congestion_control=block) for k, _ in items}
    while not list(s.info.peers_zid()):  # the coordinator
        time.sleep(0.05)
    print("ready", flush=True)
    sys.stdin.readline()  # go: the islands are running
    deadline = time.monotonic() + 10  # routes to the coordinator and both islands
    while len(list(s.info.peers_zid())) < 3 and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(0.5)
    for i, (key, payload) in enumerate(items):
        pubs[key].put(payload, attachment=auth.sign("flooder", bytes(8), key, payload))
        if i % 500 == 499:
            time.sleep(0.01)  # a flood, not a blast: the inboxes hold 10,000
    for key in (keys.config(run), keys.coordinator_join(run), keys.coordinator_status(run),
                keys.coordinator_command(run)):
        for payload, _ in zip((p for k, p in items), range(10)):
            for r in s.get(key, payload=payload, timeout=2):
                pass
    print("sent", len(items), flush=True)
    time.sleep(0.5)
    close_session(s)
    """
)


@pytest.mark.slow
@pytest.mark.timeout(240)
def test_a_flooded_run_completes_with_every_drop_counted(procs, tmp_path):  # noqa: F811
    """3000 payloads no receiver may accept, on every key of a running run (and as queries on
    its queryables): the run still reaches its generation limit on every island with every
    generation in its history (on the stride a long run's bounded history keeps), nothing
    fails, and the drops are counted in the status and in summary.json: by the coordinator
    exactly once for each payload that reached its process (its own recorder is the
    witness), by each island at most once per payload sent to a key it listens to."""
    gens = 12_000  # >= 20 s here (<= 600 generations/s); the flood takes 1-6 s
    e, out = local_endpoint(free_tcp_port()), tmp_path / "out"
    args = run_args(e, FLOOD_RUN, out, *DTLZ, "--islands", "2", "--population", "20")
    p = procs.start([*args, "--generations", str(gens)], "run")
    corpus = flood_corpus(FLOOD_RUN, 3000)
    per_key = Counter(k for k, _ in corpus)
    kinds = {k: bus_keys.parse(k).kind for k in per_key}
    to_coordinator = sum(n for k, n in per_key.items() if kinds[k] in COORDINATOR_KEYS)
    to_island = {
        i: sum(n for k, n in per_key.items() if kinds[k] in ("control", "topology")
               or (kinds[k] == "migrants" and k.endswith(f"/{i}")))
        for i in ("0", "1")
    }  # fmt: skip
    (tmp_path / "corpus.msgpack").write_bytes(pack([[k, v] for k, v in corpus]))
    port = int(e.rsplit(":", 1)[1])
    deadline = time.monotonic() + WAIT  # the coordinator listens (zenoh backs off retries)
    while time.monotonic() < deadline:
        with contextlib.suppress(OSError), socket.create_connection(("127.0.0.1", port), 0.2):
            break
        time.sleep(0.05)
    flooder = subprocess.Popen(
        [sys.executable, "-c", FLOODER, e, FLOOD_RUN, str(tmp_path / "corpus.msgpack")],
        cwd=ROOT, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
        start_new_session=True,
    )  # fmt: skip
    flooder.tag, flooder.files = "flooder", ()  # type: ignore[attr-defined]
    procs.procs.append(flooder)  # killed at teardown like the run
    assert flooder.stdout is not None and flooder.stdin is not None
    assert flooder.stdout.readline().strip() == "ready"
    w = Watch(procs, e, FLOOD_RUN)
    w.until(lambda s: min((i["gen"] for i in s["islands"]), default=0) >= 20, "islands running")
    flooder.stdin.write("go\n")
    flooder.stdin.flush()
    assert flooder.stdout.readline().strip() == "sent 3000"
    assert finish(procs, flooder, timeout=30) == 0
    at_end = w.until(lambda s: True, "a status after the flood")
    assert all(i["alive"] and i["gen"] < gens for i in at_end["islands"]), "the flood outlasted"
    st_ = w.until(
        lambda s: sum(s["dropped"]["coordinator"].values()) >= LOSS * to_coordinator,
        "the coordinator's drop counters",
    )
    assert st_["state"] == "running" and all(i["alive"] for i in st_["islands"])
    assert finish(procs, p, timeout=180) == 0, procs.output(p)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["termination"].startswith("generations")
    by_coordinator = summary["dropped_by_coordinator"]
    assert set(by_coordinator) <= set(REASONS) | set(AUTH_REASONS)
    assert sum(st_["dropped"]["coordinator"].values()) <= sum(by_coordinator.values())
    # the run's own recorder subscribes in the coordinator's session: what it holds of the
    # flood, and the invalid payloads it counted and left out (by key), reached the
    # coordinator process, and each of those must be counted exactly once
    assert summary["recorder"]["dropped"] == 0
    left_out = Counter(summary["recorder"]["invalid_dropped_by_key"])
    sent = Counter(corpus)
    got = Counter((r.topic, r.data) for r in read_log(out / "bus.mcap").records(decode=False))
    arrived = Counter({k: min(n, got[k]) for k, n in sent.items()})
    assert sum(arrived.values()) + left_out.total() >= LOSS * len(corpus)
    assert set(left_out) <= set(per_key)
    assert sum(by_coordinator.values()) == sum(
        n for (key, _), n in arrived.items() if kinds[key] in COORDINATOR_KEYS
    ) + sum(n for key, n in left_out.items() if kinds[key] in COORDINATOR_KEYS)
    for i, want in to_island.items():
        isl = summary["islands"][i]
        assert isl["generations"] == gens and isl["state"] == "finished", isl
        assert LOSS * want <= sum(isl["dropped"].values()) <= want, (i, isl["dropped"], want)
        history = [r["gen"] for r in json.loads((out / "islands" / i / "history.json").read_text())]
        stride = history[1] - history[0]  # a long run's history keeps every stride-th row
        want = list(range(0, gens + 1, stride))
        assert stride in (1, 2, 4, 8) and history == want + ([gens] if want[-1] != gens else [])
    events = json.loads((out / "events.json").read_text())
    assert not [x for x in events if x["event"] in ("failed", "respawned")]
    assert [x["event"] for x in events].count("left") == 2
