"""The message codec: round trips of every kind, every DecodeError reason, limits, the
checkpoint helpers, fuzzing (random and mutated payloads), and the generated protocol doc."""

from __future__ import annotations

import dataclasses
import math
import struct
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from archipel.island.checkpoint import state_from_body, state_to_body
from archipel.island.identity import island_rng
from archipel.shared.bus import codec, protocol_doc
from archipel.shared.bus import keys as bus_keys
from archipel.shared.bus.codec import EncodeError, decode, encode
from archipel.shared.bus.fronts import full_front
from archipel.shared.bus.messages import SCHEMA, SCHEMA_VERSION
from archipel.shared.bus.schema import ALLOWED_DTYPES, REASONS, DecodeError, Limits
from archipel.shared.moea.registry import make_algorithm
from archipel.shared.problems.dtlz import make_dtlz

ROOT = Path(__file__).resolve().parents[1]
N_VAR, N_OBJ, N_CON = 7, 3, 2
LIMITS = Limits(n_var=N_VAR, n_obj=N_OBJ, n_con=N_CON)
CHECKPOINT_LIMITS = Limits(n_var=N_VAR, n_obj=N_OBJ, n_con=0)  # DTLZ has no constraints


def limits_for(kind: str) -> Limits:
    return CHECKPOINT_LIMITS if kind == "checkpoint" else LIMITS


def _block(k: int, seed: int = 0) -> dict[str, np.ndarray]:
    r = np.random.default_rng(seed)
    return {
        "X": r.random((k, N_VAR)),
        "F": r.normal(size=(k, N_OBJ)),
        "V": np.abs(r.normal(size=(k, N_CON))),
        "CV": np.abs(r.normal(size=k)),
    }


def _checkpoint_state():
    problem = make_dtlz("dtlz2", N_OBJ, N_VAR)
    algo = make_algorithm("dsnsga3", problem, population=12)
    state = algo.init(island_rng(5))
    for _ in range(3):
        state = algo.step(state)
    return problem, algo, state


def sample_bodies() -> dict[str, dict[str, Any]]:
    """One valid body per kind (the checkpoint from a real DSNSGA-III state)."""
    _, _, state = _checkpoint_state()
    body = state_to_body(state)
    return {
        "stats": {
            "island": "3",
            "gen": np.array([12, 13]),
            "evaluations": np.array([1300, 1400]),
            "means": np.array([[1.5, -2.0, 3.25], [1.25, -2.0, 3.0]]),
            "pc1": np.array([0.8, 0.81]),
            "pc2": np.array([0.75, 0.7]),
            "feasible_share": np.array([0.5, 1.0]),
            "front_size": np.array([17, 18]),
            "hv": np.array([0.42, 0.43]),
            "population": np.array([100, 100]),
            "immigrants": np.array([5, 0]),
            "age": np.array([0.01, 0.0]),
            "consumed_n": np.array([2, 0]),
            "consumed": [["1", 4], ["2", 0]],
            "paused": False,
        },
        "front": full_front("3", 12, _block(5)),
        "migrants": {"src": "1", "dst": "2", "batch": 7, "gen": 40, **_block(4, 1)},
        "checkpoint": {"island": "0", "gen": 3, "reason": "request", "state": body},
        "control": {"seq": 4, "command": "set", "args": {"mutation": 0.2, "name": "x", "n": None}},
        "topology": {
            "version": 2,
            "members": ["0", "1", "2"],
            "edges": [["0", "1"], ["1", "2"], ["2", "0"]],
            "migration": {"interval": 10, "size": 5, "mode": "async", "policy": "best-worst"},
        },
        "events": {
            "event": "failed",
            "island": "2",
            "reason": "liveliness token lost",
            "details": {"after_s": 1.5, "host": "h2", "nested": {"list": [1, "a", None]}},
        },
        "coordinator_front": {"version": 9, **_block(6, 2), "contributors": ["0", "2"]},
        "config": {
            "run": "run-1",
            "config": {"seed": 42, "islands": 4, "big": 2**100, "alg": {"name": "dsnsga3"}},
            "scenario": "[space]\nsize = 1\n",
        },
        "status": {"run": "run-1", "status": {"state": "running", "islands": {"0": {"gen": 4}}}},
        "command": {"command": "pause", "args": {}, "target": ["1"]},
        "command_reply": {"ok": True, "message": "paused 1 island", "seq": 5},
        "join": {"host": "node-7", "pid": 4242, "count": 2},
        "join_reply": {"run": "run-1", "ids": ["4", "5"]},
    }


SAMPLES = sample_bodies()


def assert_same(a: Any, b: Any, path: str = "body") -> None:
    """Deep equality where arrays must keep dtype, shape and every bit."""
    if isinstance(a, np.ndarray):
        assert isinstance(b, np.ndarray), path
        assert a.dtype == b.dtype and a.shape == b.shape, path
        assert np.ascontiguousarray(a).tobytes() == b.tobytes(), path
    elif isinstance(a, dict):
        assert isinstance(b, dict) and set(a) == set(b), path
        for k in a:
            assert_same(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, list | tuple):
        assert isinstance(b, list) and len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_same(x, y, f"{path}[{i}]")
    else:
        assert type(a) is type(b) and (a == b or (a != a and b != b)), (path, a, b)


# -- round trips ---------------------------------------------------------------------------
def test_every_kind_has_a_sample():
    assert set(SAMPLES) == set(SCHEMA)


@pytest.mark.parametrize("kind", sorted(SCHEMA))
def test_round_trip_every_kind(kind):
    payload = encode(kind, "coordinator", 11, SAMPLES[kind], t=123456789)
    msg = decode(payload, expect=kind, limits=limits_for(kind))
    envelope = (msg.v, msg.kind, msg.sender, msg.seq, msg.t)
    assert envelope == (SCHEMA_VERSION, kind, "coordinator", 11, 123456789)
    assert_same(SAMPLES[kind], msg.body)
    assert decode(payload, expect={kind, "stats"}).kind == kind  # a set works too


def test_default_time_is_wall_clock():
    before = time.time_ns()
    msg = decode(encode("join", "i0", 0, SAMPLES["join"]))
    assert before <= msg.t <= time.time_ns()


def test_arrays_keep_bits_and_come_back_read_only():
    special = np.array([[0.0, -0.0, 5e-324], [np.finfo(float).max, -1.5, 1 / 3]])
    body = {**SAMPLES["migrants"], "X": np.zeros((2, N_VAR)), "F": special}
    body["V"], body["CV"] = np.zeros((2, N_CON)), np.zeros(2)
    msg = decode(encode("migrants", "1", 0, body))
    assert msg.body["F"].tobytes() == special.tobytes()
    assert math.copysign(1.0, msg.body["F"][0, 1]) == -1.0
    with pytest.raises(ValueError, match="read-only"):
        msg.body["F"][0, 0] = 1.0


def test_non_contiguous_and_big_endian_arrays_encode():
    X = np.asfortranarray(np.arange(3 * N_VAR, dtype=float).reshape(3, N_VAR))
    F = np.arange(3 * N_OBJ, dtype=">f8").reshape(3, N_OBJ)
    body = {**SAMPLES["migrants"], **_block(3), "X": X[:, :], "F": F}
    msg = decode(encode("migrants", "1", 0, body))
    assert np.array_equal(msg.body["X"], X) and np.array_equal(msg.body["F"], F)
    assert msg.body["F"].dtype.str == "<f8"


@pytest.mark.parametrize("dtype", ALLOWED_DTYPES)
@pytest.mark.parametrize("shape", [(), (0,), (3,), (2, 0), (2, 3), (1, 2, 3)])
def test_wire_arrays_of_every_allowed_dtype(dtype, shape):
    a = (np.arange(math.prod(shape)) % 2).astype(dtype).reshape(shape)
    wire = msgpack.packb(codec._to_wire({"a": a}, "x"))
    back = msgpack.unpackb(wire, ext_hook=lambda c, d: codec._ext_hook(c, d, Limits()))["a"]
    assert back.dtype.str == dtype and back.shape == shape
    assert back.tobytes() == a.tobytes() and not back.flags.writeable


@pytest.mark.parametrize(
    "n", [0, 1, -1, 2**63 - 1, -(2**63), 2**64 - 1, 2**64, -(2**63) - 1, 2**127 + 3, -(2**300)]
)
def test_big_ints_round_trip(n):
    body = {**SAMPLES["config"], "config": {"n": n, "l": [n, {"m": n}]}}
    got = decode(encode("config", "c", 0, body)).body["config"]
    assert got == {"n": n, "l": [n, {"m": n}]} and type(got["n"]) is int


def test_numpy_scalars_become_python_values():
    body = {**SAMPLES["migrants"], "batch": np.int64(3), "gen": np.uint8(4)}
    b = decode(encode("migrants", "3", 0, body)).body
    assert (type(b["batch"]), type(b["gen"])) == (int, int) and b["gen"] == 4
    body = {**SAMPLES["stats"], "paused": np.bool_(1)}
    assert type(decode(encode("stats", "3", 0, body)).body["paused"]) is bool


def test_int_accepted_where_a_float_is_due():
    ck = SAMPLES["checkpoint"]
    body = {**ck, "state": {**ck["state"], "pc1": 1}}
    b = decode(encode("checkpoint", "0", 0, body)).body
    assert b["state"]["pc1"] == 1.0 and type(b["state"]["pc1"]) is float


def test_optional_fields_may_be_absent_or_nil():
    body = {k: v for k, v in SAMPLES["control"].items() if k != "target"}
    assert "target" not in decode(encode("control", "c", 0, body)).body
    assert decode(encode("control", "c", 0, {**body, "target": None})).body["target"] is None
    events = {**SAMPLES["events"], "island": None}
    assert decode(encode("events", "c", 0, events)).body["island"] is None


# -- checkpoints -----------------------------------------------------------------------------
def test_checkpoint_restores_state_and_rng_stream_bit_for_bit():
    problem, algo, state = _checkpoint_state()
    payload = encode(
        "checkpoint",
        "0",
        0,
        {"island": "0", "gen": 3, "reason": "r", "state": state_to_body(state)},
    )
    pcg = state.rng.bit_generator.state["state"]
    assert max(pcg["state"], pcg["inc"]) >= 2**64  # 128-bit ints (fails with p = 2**-128)
    restored = state_from_body(decode(payload, limits=CHECKPOINT_LIMITS))
    assert restored.rng.bit_generator.state == state.rng.bit_generator.state
    for attr in ("gen", "n_eval", "pc1", "pc2", "immigrants"):
        assert getattr(restored, attr) == getattr(state, attr)
    for name in ("X", "F", "V", "CV"):
        assert_same(getattr(state.pop, name), getattr(restored.pop, name))
    for name in ("ideal", "worst", "extremes", "nadir"):
        assert_same(getattr(state.memory, name), getattr(restored.memory, name))
    assert_same(state.means, restored.means)
    assert_same(state.prev_means, restored.prev_means)
    assert restored.pop.X.flags.writeable  # like a live state
    # the same stream and the same evolution, bit for bit
    a, b = state, restored
    for _ in range(4):
        a, b = algo.step(a), algo.step(b)
        assert a.pop.X.tobytes() == b.pop.X.tobytes() and a.pop.F.tobytes() == b.pop.F.tobytes()
    assert a.rng.random(5).tobytes() == b.rng.random(5).tobytes()
    # accepted as a Message, a checkpoint body or the state map
    m = decode(payload)
    s1, s2 = state_from_body(m.body), state_from_body(m.body["state"], problem.signs)
    assert s1.rng.random() == s2.rng.random() == state_from_body(m).rng.random()


def test_fresh_state_memory_with_infinities_round_trips():
    problem = make_dtlz("dtlz2", N_OBJ, N_VAR)
    state = make_algorithm("nsga3", problem, population=8).init(island_rng(1))
    assert np.isinf(state.memory.ideal).all() and state.memory.extremes is None
    body = {"island": "0", "gen": 0, "reason": "start", "state": state_to_body(state)}
    restored = state_from_body(decode(encode("checkpoint", "0", 0, body)))
    assert np.isposinf(restored.memory.ideal).all() and np.isneginf(restored.memory.worst).all()
    assert restored.memory.extremes is None and restored.prev_means is None


def test_state_from_body_checks():
    problem, _, state = _checkpoint_state()
    body = state_to_body(state)
    with pytest.raises(ValueError, match="objectives"):
        state_from_body(body, problem_signs=np.ones(N_OBJ + 1))
    with pytest.raises(ValueError, match="means disagree"):
        state_from_body(body, problem_signs=-problem.signs)
    with pytest.raises(ValueError, match="bit generator"):
        state_from_body({**body, "rng": {**body["rng"], "bit_generator": "os.system"}})
    with pytest.raises(ValueError, match="PCG64 state"):
        state_from_body({**body, "rng": {**body["rng"], "state": {"state": "x"}}})
    with pytest.raises(ValueError, match="not a checkpoint state"):
        state_from_body({k: v for k, v in body.items() if k != "pop"})
    mt = dataclasses.replace(state, rng=np.random.Generator(np.random.MT19937(1)))
    with pytest.raises(ValueError, match="cannot be checkpointed"):
        state_to_body(mt)


# -- every DecodeError reason -----------------------------------------------------------------
def _wire(base: str = "migrants", **env: Any) -> dict:
    """A valid ``base`` message as a mutable msgpack tree (arrays stay ExtType), with the
    envelope fields in ``env`` replaced."""
    payload = encode(base, "1", 3, SAMPLES[base], t=1)
    obj = msgpack.unpackb(payload)
    obj.update(env)
    return obj


def _pack(obj: Any) -> bytes:
    return msgpack.packb(obj, use_bin_type=True)


def _ext(dtype: bytes, shape: tuple[int, ...], raw: bytes, reserved: int = 0) -> msgpack.ExtType:
    head = struct.pack("<3sBI", dtype, len(shape), reserved) + struct.pack(
        f"<{len(shape)}Q", *shape
    )
    return msgpack.ExtType(codec.EXT_ARRAY, head + raw)


def _with(path: str, value: Any, kind: str = "migrants", drop: bool = False) -> bytes:
    obj = _wire(kind)
    *parents, last = path.split(".")
    node = obj
    for p in parents:
        node = node[p]
    if drop:
        del node[last]
    else:
        node[last] = value
    return _pack(obj)


def _nested(depth: int) -> Any:
    x: Any = 1
    for _ in range(depth):
        x = {"a": x}
    return x


TEN = Limits(max_items=10)
WIDE_F = codec._to_wire(np.zeros((4, N_OBJ + 1)), "F")
LONG_MEANS = codec._to_wire(np.zeros(N_OBJ + 1), "means")
F_NAN = np.full((4, N_OBJ), 1.0)
F_NAN[1, 2] = np.nan
GOOD_F = codec._to_wire(_block(4, 1)["F"], "F")

CASES: list[tuple[str, bytes, dict]] = [
    ("too_large", encode("join", "i", 0, SAMPLES["join"]), {"limits": Limits(max_payload=20)}),
    ("not_msgpack", b"\xc1", {}),
    ("not_msgpack", encode("join", "i", 0, SAMPLES["join"])[:-3], {}),
    ("not_msgpack", encode("join", "i", 0, SAMPLES["join"]) + b"\x00", {}),
    ("not_msgpack", b"", {}),
    ("not_msgpack", "text", {}),
    ("not_msgpack", b"\x81\x91\x01\x02", {}),  # a list as a map key
    ("not_map", _pack([1, 2, 3]), {}),
    ("not_map", _pack(None), {}),
    ("version", _pack({k: v for k, v in _wire().items() if k != "v"}), {}),
    ("version", _pack(_wire(v=1)), {}),  # the previous version
    ("version", _pack(_wire(v="1")), {}),
    ("version", _pack(_wire(v=True)), {}),
    ("envelope", _pack(_wire(extra=1)), {}),
    ("envelope", _pack({k: v for k, v in _wire().items() if k != "body"}), {}),
    ("envelope", _pack(_wire(kind=5)), {}),
    ("envelope", _pack(_wire(sender="a/b")), {}),
    ("envelope", _pack(_wire(sender=7)), {}),
    ("envelope", _pack(_wire(seq=-1)), {}),
    ("envelope", _pack(_wire(seq=1.0)), {}),
    ("envelope", _pack(_wire(t="now")), {}),
    ("unknown_kind", _pack(_wire(kind="nope")), {}),
    ("unexpected_kind", encode("join", "i", 0, SAMPLES["join"]), {"expect": "migrants"}),
    ("unexpected_kind", encode("join", "i", 0, SAMPLES["join"]), {"expect": {"a", "stats"}}),
    ("field", _pack(_wire(body=[])), {}),
    ("field", _with("body.batch", None, drop=True), {}),
    ("field", _with("body.extra", 1), {}),
    ("field", _with("body.batch", "7"), {}),
    ("field", _with("body.batch", True), {}),
    ("field", _with("body.batch", -1), {}),
    ("field", _with("body.src", "a b"), {}),
    ("field", _with("body.X", [[1.0] * N_VAR] * 4), {}),
    ("field", _with("body.feasible_share", codec._to_wire(np.array([0.5, 1.5]), "s"), "stats"),
     {}),
    ("field", _with("body.front_size", codec._to_wire(np.array([1, -1]), "s"), "stats"), {}),
    ("field", _with("body.consumed", [["1"]], "stats"), {}),
    ("field", _with("body.consumed_n", codec._to_wire(np.array([1, 0]), "n"), "stats"), {}),
    ("field", _with("body.gen", codec._to_wire(np.array([13, 12]), "g"), "stats"), {}),
    ("dimension", _with("body.hv", codec._to_wire(np.array([0.4]), "h"), "stats"), {}),
    ("field", _with("body.command", "explode", "control"), {}),
    ("field", _with("body.args", {"a": [1]}, "control"), {}),
    ("field", _with("body.config", {"a": b"bytes"}, "config"), {}),
    ("field", _with("body.config", {"a": GOOD_F}, "config"), {}),
    ("field", _with("body.status", {"a": msgpack.Timestamp(1)}, "status"), {}),
    ("field", _with("body.pid", msgpack.ExtType(2, str(2**70).encode()), "join"), {}),
    ("field", _with("body.pid", msgpack.ExtType(2, b"1" + b"0" * 400), "join"),
     {"limits": Limits(max_bigint_digits=500)}),
    ("array", _with("body.X", msgpack.ExtType(codec.EXT_ARRAY, b"<f8")), {}),
    ("array", _with("body.X", _ext(b"<f8", (4, N_VAR), b"\0" * 8 * 4 * N_VAR, reserved=1)), {}),
    ("array", _with("body.X", msgpack.ExtType(codec.EXT_ARRAY, b"<f8\x02\0\0\0\0")), {}),
    ("array", _with("body.X", _ext(b"<f8", (2**41, 0), b"")), {}),
    ("array", _with("body.X", msgpack.ExtType(codec.EXT_ARRAY, b"<f8\x09" + b"\0" * 80)), {}),
    ("array", _with("body.config", {"m": _ext(b"|b1", (2,), b"\x01\x02")}, "config"), {}),
    ("dtype", _with("body.X", _ext(b"<f4", (4, N_VAR), b"\0" * 4 * 4 * N_VAR)), {}),
    ("dtype", _with("body.X", _ext(b">f8", (4, N_VAR), b"\0" * 8 * 4 * N_VAR)), {}),
    ("dtype", _with("body.X", _ext(b"\xff\xfe\xfd", (1,), b"\0" * 8)), {}),
    ("dtype", _with("body.X", _ext(b"<i8", (4, N_VAR), b"\0" * 8 * 4 * N_VAR)), {}),
    ("shape", _with("body.X", _ext(b"<f8", (4, N_VAR), b"\0" * (8 * 4 * N_VAR - 1))), {}),
    ("shape", _with("body.X", _ext(b"<f8", (4, N_VAR), b"\0" * (8 * 4 * N_VAR + 8))), {}),
    ("shape", _with("body.CV", _ext(b"<f8", (4, 1), b"\0" * 32)), {}),
    ("dimension", _with("body.CV", _ext(b"<f8", (5,), b"\0" * 40)), {}),
    ("dimension", _with("body.F", WIDE_F), {"limits": LIMITS}),
    ("dimension", _with("body.state.means", LONG_MEANS, "checkpoint"), {}),  # vs state.pop.F
    ("dimension", encode("migrants", "1", 0, SAMPLES["migrants"]), {"limits": Limits(n_var=3)}),
    ("dimension", encode("migrants", "1", 0, SAMPLES["migrants"]), {"limits": Limits(n_obj=2)}),
    ("dimension", encode("migrants", "1", 0, SAMPLES["migrants"]), {"limits": Limits(n_con=0)}),
    ("dimension", encode("stats", "1", 0, SAMPLES["stats"]), {"limits": Limits(n_obj=4)}),
    ("not_finite", _with("body.F", codec._to_wire(F_NAN, "F")), {}),
    ("not_finite", _with("body.CV", codec._to_wire(np.array([0, np.inf, 0, 0.0]), "C")), {}),
    ("not_finite", _with("body.hv", codec._to_wire(np.array([0.4, np.nan]), "h"), "stats"), {}),
    ("not_finite", _with("body.pc1", codec._to_wire(np.array([-np.inf, 0.8]), "p"), "stats"),
     {}),
    ("string_too_long", _with("body.reason", "x" * 5000, "events"), {}),
    ("string_too_long", encode("events", "c", 0, SAMPLES["events"]), {"limits": Limits(max_str=5)}),
    ("string_too_long", _with("body.details", {"k" * 5000: 1}, "events"), {}),
    ("string_too_long", _with("body.scenario", "x" * (4 * 2**20 + 1), "config"), {}),
    ("too_many_items", _with("body.members", ["1"] * 11, "topology"), {"limits": TEN}),
    ("too_many_items", _with("body.status", {str(i): i for i in range(11)}, "status"),
     {"limits": TEN}),
    ("too_many_rows", encode("migrants", "1", 0, SAMPLES["migrants"]),
     {"limits": Limits(max_rows=3)}),
    ("too_many_rows", encode("checkpoint", "0", 0, SAMPLES["checkpoint"]),
     {"limits": Limits(max_rows=11)}),
    ("too_deep", _with("body.config", _nested(20), "config"), {}),
    ("too_deep", _with("body.config", _nested(5), "config"), {"limits": Limits(max_depth=4)}),
    ("too_deep", b"\x81\xa1a" * 1100 + b"\x01", {}),  # beyond msgpack's own stack
    ("bigint", _with("body.config", {"a": msgpack.ExtType(2, b"12a")}, "config"), {}),
    ("bigint", _with("body.config", {"a": msgpack.ExtType(2, b"007")}, "config"), {}),
    ("bigint", _with("body.config", {"a": msgpack.ExtType(2, b"")}, "config"), {}),
    ("bigint", _with("body.config", {"a": msgpack.ExtType(2, b"\xff")}, "config"), {}),
    ("bigint", _with("body.config", {"a": msgpack.ExtType(2, b"9" * 101)}, "config"), {}),
    ("unknown_ext", _with("body.config", {"a": msgpack.ExtType(9, b"")}, "config"), {}),
    ("unknown_ext", b"\xd4\xfb\x00", {}),  # fixext 1 of type -5 (packb cannot make it)
]  # fmt: skip


@pytest.mark.parametrize(("reason", "payload", "kw"), CASES)
def test_decode_error_reasons(reason, payload, kw):
    with pytest.raises(DecodeError) as info:
        decode(payload, **kw)
    assert info.value.reason == reason, str(info.value)
    assert str(info.value).startswith(reason)


_ENVELOPE_REASONS = {"too_large", "not_msgpack", "not_map", "version", "envelope"}
_ENVELOPE_REASONS |= {"unknown_kind", "unexpected_kind"}


@pytest.mark.parametrize(("reason", "payload", "kw"), CASES)
def test_the_envelope_check_refuses_what_decode_refuses_in_the_envelope(reason, payload, kw):
    """check_envelope (the recorder's cheap check) finds every envelope error decode finds
    and leaves the body alone, except that it must be one complete msgpack object."""
    kw = {k: v for k, v in kw.items() if k in ("expect", "limits")}
    if reason in _ENVELOPE_REASONS and reason != "not_msgpack":
        with pytest.raises(DecodeError) as info:
            codec.check_envelope(payload, **kw)
        assert info.value.reason == reason, str(info.value)
    elif reason not in _ENVELOPE_REASONS and reason not in ("too_deep", "unknown_ext"):
        assert codec.check_envelope(payload, **kw) in SCHEMA


def test_the_envelope_check_refuses_garbage_and_trailing_bytes():
    good = encode("stats", "1", 0, SAMPLES["stats"])
    assert codec.check_envelope(good, expect="stats") == "stats"
    for bad in (b"\xc1 garbage", good[:-1], good + b"\x00", np.random.default_rng(0).bytes(999)):
        with pytest.raises(DecodeError):
            codec.check_envelope(bad)


def test_a_block_at_the_row_limit_is_accepted():
    """max_rows bounds the rows of fronts, batches and populations, not the other arrays."""
    assert decode(encode("migrants", "1", 0, SAMPLES["migrants"]), limits=Limits(max_rows=4))
    assert decode(encode("checkpoint", "0", 0, SAMPLES["checkpoint"]), limits=Limits(max_rows=12))
    assert decode(encode("stats", "1", 0, SAMPLES["stats"]), limits=Limits(max_rows=1))


def test_every_reason_is_exercised():
    assert {r for r, _, _ in CASES} == set(REASONS)


def test_limits_validate_themselves():
    with pytest.raises(ValueError, match="n_var"):
        Limits(n_var=-1)
    with pytest.raises(ValueError, match="n_obj"):
        Limits(n_obj=True)


def test_payload_types_accepted():
    payload = encode("join", "i", 0, SAMPLES["join"])
    for p in (payload, bytearray(payload), memoryview(payload)):
        assert decode(p).body == SAMPLES["join"]


def test_dimension_errors_name_the_fields():
    with pytest.raises(DecodeError, match=r"body.F: axis 1 \(n_obj\) is 4, Limits.n_obj says 3"):
        decode(_with("body.F", codec._to_wire(np.zeros((4, 4)), "F")), limits=LIMITS)
    with pytest.raises(DecodeError, match=r"body.CV: axis 0 \(k\) is 5, body.X axis 0 says 4"):
        decode(_with("body.CV", _ext(b"<f8", (5,), b"\0" * 40)))


# -- encode errors -----------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("args", "reason"),
    [
        (("nope", "s", 0, {}), "unknown_kind"),
        (("join", "a/b", 0, SAMPLES["join"]), "envelope"),
        (("join", "s", -1, SAMPLES["join"]), "envelope"),
        (("join", "s", 2**63, SAMPLES["join"]), "envelope"),
        (("join", "s", 0, {**SAMPLES["join"], "pid": object()}), "type"),
        (("join", "s", 0, {**SAMPLES["join"], 1: 2}), "type"),
        (("join", "s", 0, {**SAMPLES["join"], "pid": np.complex128(1)}), "type"),
        (("join", "s", 0, {**SAMPLES["join"], "count": 0}), "field"),
        (("migrants", "s", 0, {**SAMPLES["migrants"], "X": np.zeros((4, N_VAR), "f4")}), "dtype"),
        (("migrants", "s", 0, {**SAMPLES["migrants"], "F": F_NAN}), "not_finite"),
        (("migrants", "s", 0, {**SAMPLES["migrants"], "CV": np.zeros(3)}), "dimension"),
    ],
)
def test_encode_errors(args, reason):
    with pytest.raises(EncodeError) as info:
        encode(*args)
    assert info.value.reason == reason


def test_encode_rejects_bad_time_and_can_skip_validation():
    with pytest.raises(EncodeError):
        encode("join", "s", 0, SAMPLES["join"], t=-5)
    payload = encode("migrants", "s", 0, {**SAMPLES["migrants"], "F": F_NAN}, validate=False)
    with pytest.raises(DecodeError, match="not_finite"):
        decode(payload)
    with pytest.raises(EncodeError, match="dimension"):
        encode("migrants", "s", 0, SAMPLES["migrants"], limits=Limits(n_var=2))


# -- fuzzing ---------------------------------------------------------------------------------
TIME_BOUND = 2.0  # seconds for one decode, generous for a loaded CI machine


def _decode_total(payload: Any, **kw: Any) -> codec.Message | None:
    """decode must return a Message or raise DecodeError, never anything else, quickly."""
    t0 = time.perf_counter()
    try:
        msg = decode(payload, **kw)
    except DecodeError as e:
        assert e.reason in REASONS
        msg = None
    assert time.perf_counter() - t0 < TIME_BOUND
    if msg is not None:
        assert msg.kind in SCHEMA and msg.v == SCHEMA_VERSION
    return msg


FUZZ = settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])

scalars = (
    st.none()
    | st.booleans()
    | st.integers(min_value=-(2**63), max_value=2**64 - 1)
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=20)
    | st.binary(max_size=20)
    | st.builds(msgpack.ExtType, st.integers(0, 127), st.binary(max_size=40))
)
trees = st.recursive(
    scalars,
    lambda kids: (
        st.lists(kids, max_size=5) | st.dictionaries(st.text(max_size=8), kids, max_size=5)
    ),
    max_leaves=30,
)


@FUZZ
@given(st.binary(max_size=400))
def test_fuzz_random_bytes(data):
    _decode_total(data)


@FUZZ
@given(trees)
def test_fuzz_random_msgpack_objects(obj):
    _decode_total(_pack(obj))


@FUZZ
@given(
    kind=st.sampled_from(sorted(SCHEMA)),
    v=st.sampled_from([1, 1, 1, 2, "1"]),
    sender=st.sampled_from(["1", "coordinator", "", "a/b", 3]),
    seq=st.integers(-2, 2**64 - 1),
    body=st.dictionaries(st.text(max_size=12), trees, max_size=6),
)
def test_fuzz_envelopes_with_random_bodies(kind, v, sender, seq, body):
    obj = {"v": v, "kind": kind, "sender": sender, "seq": seq, "t": 1, "body": body}
    _decode_total(_pack(obj))


@FUZZ
@given(
    kind=st.sampled_from(sorted(SCHEMA)),
    edits=st.lists(
        st.tuples(st.sampled_from(["flip", "cut", "insert", "delete"]), st.integers(0, 10**6),
                  st.integers(0, 255)),
        min_size=1, max_size=4,
    ),
)  # fmt: skip
def test_fuzz_byte_mutations_of_valid_messages(kind, edits):
    data = bytearray(encode(kind, "s", 1, SAMPLES[kind]))
    for op, pos, byte in edits:
        if not data:
            break
        i = pos % len(data)
        if op == "flip":
            data[i] ^= byte or 1
        elif op == "cut":
            del data[i:]
        elif op == "insert":
            data.insert(i, byte)
        else:
            del data[i]
    _decode_total(bytes(data), limits=limits_for(kind))


def _nodes(obj: Any, path: tuple = ()) -> list[tuple]:
    """Every path into a msgpack tree (maps and lists)."""
    out = [path]
    if isinstance(obj, dict):
        for k, v in obj.items():
            out += _nodes(v, (*path, k))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            out += _nodes(v, (*path, i))
    return out


def _get(obj: Any, path: tuple) -> Any:
    for p in path:
        obj = obj[p]
    return obj


def _mutate_ext(ext: msgpack.ExtType, how: int, pos: int) -> msgpack.ExtType:
    data = bytearray(ext.data)
    if how == 0 and len(data) >= 16:  # a wrong dimension
        struct.pack_into("<Q", data, 8, pos % 9)
    elif how == 1 and len(data) > 16:  # NaN injection into the raw values
        i = 8 + 8 * data[3] + 8 * (pos % max(1, (len(data) - 8 - 8 * data[3]) // 8))
        if i + 8 <= len(data):
            data[i : i + 8] = struct.pack("<d", float("nan"))
    elif how == 2:
        del data[pos % (len(data) + 1) :]
    else:
        data[:3] = [b"<f4", b"<i8", b"|b1", b"<u1", b">f8"][pos % 5]
    return msgpack.ExtType(ext.code, bytes(data))


@FUZZ
@given(
    kind=st.sampled_from(sorted(SCHEMA)),
    data=st.data(),
)
def test_fuzz_structural_mutations_of_valid_messages(kind, data):
    obj = msgpack.unpackb(encode(kind, "s", 1, SAMPLES[kind]))
    for _ in range(data.draw(st.integers(1, 3))):
        paths = [p for p in _nodes(obj) if p]
        if not paths:
            break
        path = data.draw(st.sampled_from(paths))
        parent, last = _get(obj, path[:-1]), path[-1]
        op = data.draw(st.sampled_from(["replace", "delete", "swap", "ext", "nan", "wrap"]))
        if op == "replace":
            parent[last] = data.draw(trees)
        elif op == "delete":
            del parent[last]
        elif op == "swap":
            siblings = list(parent) if isinstance(parent, dict) else list(range(len(parent)))
            other = data.draw(st.sampled_from(siblings))
            parent[last], parent[other] = parent[other], parent[last]
        elif op == "ext":
            exts = [p for p in _nodes(obj) if p and isinstance(_get(obj, p), msgpack.ExtType)]
            if exts:
                p = data.draw(st.sampled_from(exts))
                host = _get(obj, p[:-1])
                host[p[-1]] = _mutate_ext(host[p[-1]], data.draw(st.integers(0, 3)),
                                          data.draw(st.integers(0, 1000)))  # fmt: skip
        elif op == "nan":
            parent[last] = float(data.draw(st.sampled_from(["nan", "inf", "-inf"])))
        else:
            parent[last] = [parent[last]]
    _decode_total(_pack(obj), limits=limits_for(kind))


@pytest.mark.parametrize("field", ["X", "F", "V", "CV"])
def test_nan_injection_into_every_finite_array(field):
    body = {**SAMPLES["migrants"]}
    a = np.array(body[field])
    a.flat[a.size // 2] = np.nan
    payload = encode("migrants", "s", 0, {**body, field: a}, validate=False)
    with pytest.raises(DecodeError, match="not_finite"):
        decode(payload)


def test_large_payload_decodes_fast():
    k = 20_000
    body = {**SAMPLES["migrants"], **_block(k)}
    payload = encode("migrants", "s", 0, body)
    t0 = time.perf_counter()
    assert decode(payload, limits=LIMITS).body["X"].shape == (k, N_VAR)
    assert time.perf_counter() - t0 < 1.0


# -- the protocol document ---------------------------------------------------------------------
def test_protocol_doc_is_generated_from_the_code():
    doc = (ROOT / "docs" / "protocol.md").read_text(encoding="utf-8")
    assert doc == protocol_doc.protocol_markdown(), (
        "docs/protocol.md is stale: "
        "python -m archipel.shared.bus.protocol_doc --markdown > docs/protocol.md"
    )


def test_protocol_doc_covers_every_key_and_kind():
    doc = protocol_doc.protocol_markdown()
    for kind in SCHEMA:
        assert f"### `{kind}`" in doc
    for s in bus_keys.KEYS:
        assert s.path.replace("{", "<").replace("}", ">") in doc
    for reason in REASONS:
        assert f"`{reason}`" in doc


def test_markdown_cli():
    out = subprocess.run(
        [sys.executable, "-m", "archipel.shared.bus.protocol_doc", "--markdown"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
        timeout=60,
    ).stdout
    assert out == protocol_doc.protocol_markdown()


def test_decoding_only_some_fields_checks_those_and_leaves_the_arrays_unbuilt():
    lim = Limits(n_var=3, n_obj=2, n_con=0)
    body = {"src": "1", "dst": "2", "batch": 4, "gen": 9, "X": np.zeros((2, 3))}
    body |= {"F": np.zeros((2, 2)), "V": np.zeros((2, 0)), "CV": np.zeros(2)}
    p = codec.encode("migrants", "1", 0, body, limits=lim)
    notice = ("src", "dst", "batch", "gen")
    m = codec.decode(p, expect="migrants", limits=lim, fields=notice)
    assert m.body == {"src": "1", "dst": "2", "batch": 4, "gen": 9}
    bad = codec.encode("migrants", "1", 0, {**body, "X": np.zeros((2, 5))}, validate=False)
    assert codec.decode(bad, expect="migrants", limits=lim, fields=notice).body["batch"] == 4
    with pytest.raises(DecodeError) as e:  # a named field is still checked
        codec.decode(
            codec.encode("migrants", "1", 0, {**body, "batch": -1}, validate=False),
            expect="migrants",
            limits=lim,
            fields=notice,
        )
    assert e.value.reason == "field" and "body.batch" in str(e.value)
