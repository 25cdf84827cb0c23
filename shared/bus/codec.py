"""The message codec of the bus: versioned msgpack envelopes validated against a schema.

Every payload is a msgpack map ``{"v", "kind", "sender", "seq", "t", "body"}``; the body of
each kind is described by a small declarative table (:data:`SCHEMA`) that both the decoder and
the protocol document (``docs/protocol.md``, rendered by :func:`protocol_markdown`) read.
numpy arrays travel as an extension type (dtype, shape, raw little-endian bytes) and come back
as read-only ``np.frombuffer`` views; integers beyond 64 bits (the PCG64 state) as a decimal
extension. Nothing is ever pickled. :func:`decode` raises :class:`DecodeError` -- and only
that -- for any payload that is not a valid message, so a receiver can count and drop it.

Run ``python -m archipel.shared.bus.codec --markdown`` to print the protocol document.
"""

from __future__ import annotations

import argparse
import math
import re
import struct
import sys
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, fields
from functools import lru_cache, partial
from typing import TYPE_CHECKING, Any

import msgpack
import numpy as np

from archipel.shared.bus import keys as _keys

if TYPE_CHECKING:
    from archipel.shared.moea.base import State

__all__ = [
    "ALLOWED_DTYPES",
    "DEFAULT_LIMITS",
    "EXT_ARRAY",
    "EXT_BIGINT",
    "REASONS",
    "SCHEMA",
    "SCHEMA_VERSION",
    "DecodeError",
    "EncodeError",
    "Limits",
    "Message",
    "decode",
    "encode",
    "protocol_markdown",
    "state_from_body",
    "state_to_body",
]

SCHEMA_VERSION = 1
ALLOWED_DTYPES = ("<f8", "<i8", "|u1", "|b1")  # numpy spells one-byte types "|"
EXT_ARRAY = 1  # msgpack extension type codes
EXT_BIGINT = 2
MAX_NDIM = 8
MAX_DIM = 2**40  # any single array dimension
_INT64 = (-(2**63), 2**64 - 1)  # what msgpack carries natively
_BIGINT_TEXT = re.compile(r"-?(?:0|[1-9][0-9]*)")
_ARRAY_HEAD = struct.Struct("<3sBI")  # dtype (3 ASCII bytes), ndim, 4 zero bytes
_SHAPES = tuple(struct.Struct(f"<{n}Q") for n in range(MAX_NDIM + 1))
_NP_DTYPE = {d: np.dtype(d) for d in ALLOWED_DTYPES}
_NP_DTYPES = {d.encode("ascii"): t for d, t in _NP_DTYPE.items()}  # keyed by wire bytes

REASONS: dict[str, str] = {
    "too_large": "the payload is larger than Limits.max_payload",
    "not_msgpack": "the bytes are not one complete msgpack object",
    "not_map": "the top-level object is not a map",
    "version": "the schema version `v` is missing or not SCHEMA_VERSION",
    "envelope": "an envelope field is missing, unknown or of the wrong type",
    "unknown_kind": "`kind` is not in SCHEMA",
    "unexpected_kind": "`kind` is valid but not what the receiver expects",
    "field": "a body field is missing, unknown, of the wrong type or out of range",
    "array": "a malformed array extension",
    "dtype": "an array dtype outside ALLOWED_DTYPES or not the schema's",
    "shape": "array bytes != prod(shape) * itemsize, or the wrong number of dimensions",
    "dimension": "an array dimension differs from Limits or from another field's",
    "not_finite": "NaN or infinity in an array or number the schema says is finite",
    "string_too_long": "a string longer than its limit",
    "too_many_items": "a list or map with more entries than Limits.max_items",
    "too_deep": "nesting deeper than Limits.max_depth",
    "bigint": "a malformed big-integer extension",
    "unknown_ext": "a msgpack extension type other than the array and big-integer ones",
}


class DecodeError(ValueError):
    """A payload that is not a valid message. ``reason`` is one of :data:`REASONS` (a short
    stable code, good for counting drops); the message says where and what."""

    def __init__(self, reason: str, detail: str = "") -> None:
        assert reason in REASONS, reason
        self.reason = reason
        self.detail = detail
        super().__init__(f"{reason}: {detail}" if detail else reason)


class EncodeError(ValueError):
    """A body that cannot be sent: an unsupported type, or (with validation on) a body the
    receivers would reject; ``reason`` is a :data:`REASONS` code or ``"type"``."""

    def __init__(self, reason: str, detail: str) -> None:
        self.reason = reason
        super().__init__(f"{reason}: {detail}")


@dataclass(frozen=True)
class Limits:
    """What a receiver accepts. ``n_var``, ``n_obj`` and ``n_con`` are this run's problem
    dimensions (None: only check that fields agree with each other); the rest bound the work
    and memory one message can cost."""

    n_var: int | None = None
    n_obj: int | None = None
    n_con: int | None = None
    max_payload: int = 64 * 2**20
    max_str: int = 4096
    max_items: int = 100_000
    max_depth: int = 16
    max_bigint_digits: int = 100

    def __post_init__(self) -> None:
        for f in ("n_var", "n_obj", "n_con"):
            v = getattr(self, f)
            if v is not None and (not isinstance(v, int) or isinstance(v, bool) or v < 0):
                raise ValueError(f"Limits.{f} must be a non-negative int or None, got {v!r}")


DEFAULT_LIMITS = Limits()
_DIMENSIONS = ("n_var", "n_obj", "n_con")  # the Limits attributes an array shape may name


@dataclass(frozen=True)
class Message:
    """A decoded, validated message. ``body`` follows ``SCHEMA[kind]``; its arrays are
    read-only."""

    v: int
    kind: str
    sender: str
    seq: int
    t: int  # sender wall clock, unix ns
    body: dict[str, Any]


# -- schema types ----------------------------------------------------------------------------
class _Ctx:
    """Per-message validation state: the limits and the dimensions bound so far."""

    __slots__ = ("dims", "limits")

    def __init__(self, limits: Limits) -> None:
        self.limits = limits
        self.dims: dict[str, tuple[int, Any]] = {}


Path = str | tuple  # a field's location: a root name or (parent path, key or index)


def _p(path: Path) -> str:
    """Render a lazily built path (only errors need the text)."""
    if isinstance(path, str):
        return path
    parent, last = path
    return f"{_p(parent)}[{last}]" if isinstance(last, int) else f"{_p(parent)}.{last}"


def _source(src: str | tuple[Path, int]) -> str:
    """Where a dimension was bound: ``Limits.n_var`` or ``body.X axis 1``."""
    return src if isinstance(src, str) else f"{_p(src[0])} axis {src[1]}"


def _type_name(v: object) -> str:
    return type(v).__name__


class Type:
    """A schema type: ``check`` validates a decoded value (returning it, possibly
    normalised) or raises DecodeError; ``describe`` renders it for the protocol document."""

    def check(self, v: Any, ctx: _Ctx, path: Path, depth: int) -> Any:  # pragma: no cover
        raise NotImplementedError

    def describe(self) -> str:  # pragma: no cover
        raise NotImplementedError


@dataclass(frozen=True)
class Int(Type):
    """An integer (never a bool) within [min, max]."""

    min: int | None = 0
    max: int | None = 2**63 - 1

    def check(self, v: Any, ctx: _Ctx, path: Path, depth: int) -> int:
        if type(v) is not int:
            raise DecodeError("field", f"{_p(path)}: expected int, got {_type_name(v)}")
        if (self.min is not None and v < self.min) or (self.max is not None and v > self.max):
            raise DecodeError("field", f"{_p(path)}: {v} outside [{self.min}, {self.max}]")
        return v

    def describe(self) -> str:
        if self.min is None and self.max is None:
            return "int"
        if self.max is None or self.max == 2**63 - 1:
            return f"int >= {self.min}"
        return f"int in [{self.min}, {self.max}]"


@dataclass(frozen=True)
class Float(Type):
    """A float (an int is accepted and converted), finite unless said otherwise."""

    finite: bool = True
    min: float | None = None
    max: float | None = None

    def check(self, v: Any, ctx: _Ctx, path: Path, depth: int) -> float:
        if type(v) is int:
            try:
                v = float(v)
            except OverflowError:
                raise DecodeError("field", f"{_p(path)}: integer too large for a float") from None
        if type(v) is not float:
            raise DecodeError("field", f"{_p(path)}: expected float, got {_type_name(v)}")
        if self.finite and not math.isfinite(v):
            raise DecodeError("not_finite", f"{_p(path)}: {v}")
        if (self.min is not None and v < self.min) or (self.max is not None and v > self.max):
            raise DecodeError("field", f"{_p(path)}: {v} outside [{self.min}, {self.max}]")
        return v

    def describe(self) -> str:
        s = "float" + (" finite" if self.finite else "")
        if self.min is not None or self.max is not None:
            s += f" in [{self.min}, {self.max}]"
        return s


@dataclass(frozen=True)
class Bool(Type):
    def check(self, v: Any, ctx: _Ctx, path: Path, depth: int) -> bool:
        if type(v) is not bool:
            raise DecodeError("field", f"{_p(path)}: expected bool, got {_type_name(v)}")
        return v

    def describe(self) -> str:
        return "bool"


@dataclass(frozen=True)
class Str(Type):
    """A string: one of ``choices``, a valid run name / island id (``name``), or free text
    of at most ``max_len`` characters (default: Limits.max_str)."""

    choices: tuple[str, ...] | None = None
    name: bool = False
    max_len: int | None = None

    def check(self, v: Any, ctx: _Ctx, path: Path, depth: int) -> str:
        if type(v) is not str:
            raise DecodeError("field", f"{_p(path)}: expected str, got {_type_name(v)}")
        limit = self.max_len if self.max_len is not None else ctx.limits.max_str
        if len(v) > limit:
            raise DecodeError("string_too_long", f"{_p(path)}: {len(v)} > {limit} characters")
        if self.choices is not None and v not in self.choices:
            raise DecodeError("field", f"{_p(path)}: {v[:40]!r} not in {list(self.choices)}")
        if self.name and not _keys.is_name(v):
            raise DecodeError("field", f"{_p(path)}: {v[:40]!r} is not a valid id [A-Za-z0-9_.-]+")
        return v

    def describe(self) -> str:
        if self.choices is not None:
            return " \\| ".join(f'"{c}"' for c in self.choices)
        if self.name:
            return "id"
        return "str" if self.max_len is None else f"str (<= {self.max_len} chars)"


@dataclass(frozen=True)
class Arr(Type):
    """A numpy array of one dtype; ``shape`` entries are ints, problem dimensions named in
    Limits (``n_var``, ``n_obj``, ``n_con``) or row symbols (``k``, ``N``) that must agree
    across the fields of one message."""

    dtype: str
    shape: tuple[int | str, ...]
    finite: bool = True

    def check(self, v: Any, ctx: _Ctx, path: Path, depth: int) -> np.ndarray:
        if not isinstance(v, np.ndarray):
            raise DecodeError("field", f"{_p(path)}: expected array, got {_type_name(v)}")
        if v.dtype != _NP_DTYPE[self.dtype]:
            raise DecodeError("dtype", f"{_p(path)}: {v.dtype.str} instead of {self.dtype}")
        if v.ndim != len(self.shape):
            raise DecodeError(
                "shape", f"{_p(path)}: {v.ndim} dimensions instead of {len(self.shape)}"
            )
        for axis, want in enumerate(self.shape):
            got = v.shape[axis]
            if type(want) is int:
                if got != want:
                    raise DecodeError("dimension", f"{_p(path)}: axis {axis} is {got}, not {want}")
                continue
            bound = ctx.dims.get(want)
            if bound is None and want in _DIMENSIONS and getattr(ctx.limits, want) is not None:
                bound = ctx.dims[want] = (getattr(ctx.limits, want), f"Limits.{want}")
            if bound is None:
                ctx.dims[want] = (got, (path, axis))
            elif bound[0] != got:
                raise DecodeError(
                    "dimension",
                    f"{_p(path)}: axis {axis} ({want}) is {got}, "
                    f"{_source(bound[1])} says {bound[0]}",
                )
        if self.finite and v.dtype.kind == "f" and v.size and not np.isfinite(v).all():
            raise DecodeError("not_finite", f"{_p(path)}: NaN or inf")
        return v

    def describe(self) -> str:
        s = f"{self.dtype}[{', '.join(str(d) for d in self.shape)}]"
        return s + (" finite" if self.finite and self.dtype == "<f8" else "")


@dataclass(frozen=True)
class Nullable(Type):
    inner: Type

    def check(self, v: Any, ctx: _Ctx, path: Path, depth: int) -> Any:
        return None if v is None else self.inner.check(v, ctx, path, depth)

    def describe(self) -> str:
        return f"{self.inner.describe()} or nil"


def _check_depth(ctx: _Ctx, path: Path, depth: int) -> None:
    if depth > ctx.limits.max_depth:
        raise DecodeError("too_deep", f"{_p(path)}: nesting deeper than {ctx.limits.max_depth}")


def _check_len(ctx: _Ctx, path: Path, n: int, limit: int | None = None) -> None:
    limit = ctx.limits.max_items if limit is None else min(limit, ctx.limits.max_items)
    if n > limit:
        raise DecodeError("too_many_items", f"{_p(path)}: {n} entries > {limit}")


@dataclass(frozen=True)
class ListOf(Type):
    item: Type
    max_len: int | None = None

    def check(self, v: Any, ctx: _Ctx, path: Path, depth: int) -> list[Any]:
        if type(v) is not list:
            raise DecodeError("field", f"{_p(path)}: expected list, got {_type_name(v)}")
        _check_depth(ctx, path, depth + 1)
        _check_len(ctx, path, len(v), self.max_len)
        return [self.item.check(x, ctx, (path, i), depth + 1) for i, x in enumerate(v)]

    def describe(self) -> str:
        return f"list of {self.item.describe()}"


@dataclass(frozen=True)
class Tup(Type):
    """A fixed-length list, e.g. a ``[src, dst]`` pair."""

    items: tuple[Type, ...]

    def check(self, v: Any, ctx: _Ctx, path: Path, depth: int) -> list[Any]:
        if type(v) is not list or len(v) != len(self.items):
            raise DecodeError("field", f"{_p(path)}: expected a list of {len(self.items)}")
        _check_depth(ctx, path, depth + 1)
        return [
            t.check(x, ctx, (path, i), depth + 1)
            for i, (t, x) in enumerate(zip(self.items, v, strict=True))
        ]

    def describe(self) -> str:
        return "[" + ", ".join(t.describe() for t in self.items) + "]"


@dataclass(frozen=True)
class Scalar(Type):
    """nil, bool, int, float or a string of at most Limits.max_str characters."""

    def check(self, v: Any, ctx: _Ctx, path: Path, depth: int) -> Any:
        if v is None or type(v) in (bool, int, float):
            return v
        if type(v) is str:
            return Str().check(v, ctx, path, depth)
        raise DecodeError("field", f"{_p(path)}: expected a scalar, got {_type_name(v)}")

    def describe(self) -> str:
        return "scalar"


@dataclass(frozen=True)
class Tree(Type):
    """Free-form data as JSON has it (maps with string keys, lists, strings, numbers, bools,
    nil) plus integers of any size; no arrays, no bytes."""

    def check(self, v: Any, ctx: _Ctx, path: Path, depth: int) -> Any:
        if v is None or type(v) in (bool, int, float):
            return v
        if type(v) is str:
            return Str().check(v, ctx, path, depth)
        if type(v) is list:
            _check_depth(ctx, path, depth + 1)
            _check_len(ctx, path, len(v))
            return [self.check(x, ctx, (path, i), depth + 1) for i, x in enumerate(v)]
        if type(v) is dict:
            return _check_map(self, v, ctx, path, depth)
        raise DecodeError("field", f"{_p(path)}: {_type_name(v)} is not allowed in a tree")

    def describe(self) -> str:
        return "tree"


def _check_map(value: Type, v: dict[Any, Any], ctx: _Ctx, path: Path, depth: int) -> dict:
    _check_depth(ctx, path, depth + 1)
    _check_len(ctx, path, len(v))
    out = {}
    for k, x in v.items():
        if type(k) is not str:
            raise DecodeError("field", f"{_p(path)}: map key {_type_name(k)} is not a str")
        Str().check(k, ctx, (path, "<key>"), depth)
        out[k] = value.check(x, ctx, (path, k), depth + 1)
    return out


@dataclass(frozen=True)
class MapOf(Type):
    """A map with string keys and values of one type."""

    value: Type

    def check(self, v: Any, ctx: _Ctx, path: Path, depth: int) -> dict[str, Any]:
        if type(v) is not dict:
            raise DecodeError("field", f"{_p(path)}: expected map, got {_type_name(v)}")
        return _check_map(self.value, v, ctx, path, depth)

    def describe(self) -> str:
        return f"map of str to {self.value.describe()}"


@dataclass(frozen=True)
class Field:
    type: Type
    doc: str
    required: bool = True


@dataclass(frozen=True)
class Record(Type):
    """A map with a fixed set of named fields; unknown fields are rejected (adding one is
    a schema version change)."""

    fields: dict[str, Field]
    doc: str = ""

    def check(self, v: Any, ctx: _Ctx, path: Path, depth: int) -> dict[str, Any]:
        if type(v) is not dict:
            raise DecodeError("field", f"{_p(path)}: expected map, got {_type_name(v)}")
        _check_depth(ctx, path, depth + 1)
        unknown = [k for k in v if k not in self.fields]
        if unknown:
            names = ", ".join(repr(k)[:40] for k in unknown[:3])
            raise DecodeError("field", f"{_p(path)}: unknown field(s) {names}")
        out = {}
        for name, f in self.fields.items():
            if name in v:
                out[name] = f.type.check(v[name], ctx, (path, name), depth + 1)
            elif f.required:
                raise DecodeError("field", f"{_p(path)}: missing field {name!r}")
        return out

    def describe(self) -> str:
        return "map, fields below"


def _rec(doc: str, **fields_: Field | tuple) -> Record:
    """Record from ``name=(type, doc[, required])`` pairs."""
    return Record({k: f if isinstance(f, Field) else Field(*f) for k, f in fields_.items()}, doc)


def _opt(t: Type, doc: str) -> Field:
    return Field(t, doc, required=False)


# -- the schema ------------------------------------------------------------------------------
ID = Str(name=True)
COUNT = Int(0)
REAL = Float()
SHARE = Float(min=0.0, max=1.0)
F8 = "<f8"


def _block(rows: str, what: str) -> dict[str, Field]:
    """The X, F, V, CV arrays of a set of ``rows`` solutions, all finite."""
    return {
        "X": Field(Arr(F8, (rows, "n_var")), f"decision vectors of the {what}"),
        "F": Field(Arr(F8, (rows, "n_obj")), "objectives (minimised)"),
        "V": Field(Arr(F8, (rows, "n_con")), "per-constraint violations"),
        "CV": Field(Arr(F8, (rows,)), "total constraint violation"),
    }


CONTROL_COMMANDS = ("pause", "resume", "stop", "set", "checkpoint")
EVENTS = ("joined", "left", "failed", "terminated", "respawned", "note")

STATE = _rec(
    "The algorithm state (shared.moea.base.State) as state_to_body writes it.",
    pop=(
        _rec("the population", **_block("N", "population")),
        "the population (N rows)",
    ),
    gen=(COUNT, "generation of the state"),
    n_eval=(COUNT, "evaluations so far"),
    memory=(
        _rec(
            "NSGA-III normalisation memory; not finite-checked (ideal starts at +inf)",
            ideal=(Arr(F8, ("n_obj",), finite=False), "cumulative ideal point"),
            worst=(Arr(F8, ("n_obj",), finite=False), "cumulative worst point"),
            extremes=(Nullable(Arr(F8, ("n_obj", "n_obj"), finite=False)), "extreme points"),
            nadir=(Nullable(Arr(F8, ("n_obj",), finite=False)), "nadir of the last update"),
        ),
        "NSGA-III normalisation memory (ideal may be +inf, so not finite-checked)",
    ),
    means=(Arr(F8, ("n_obj",)), "reported objective means of the population"),
    prev_means=(Nullable(Arr(F8, ("n_obj",))), "the previous generation's means"),
    pc1=(REAL, "crossover probability of the threat segments last used"),
    pc2=(REAL, "crossover probability of the other segments last used"),
    immigrants=(COUNT, "immigrants offered to the last survival"),
    rng=(Tree(), "numpy `bit_generator.state` (PCG64 or PCG64DXSM; 128-bit ints)"),
)

SCHEMA: dict[str, Record] = {
    "stats": _rec(
        "An island's report after each generation (island/<id>/stats).",
        island=(ID, "island id"),
        gen=(COUNT, "generation just completed"),
        evaluations=(COUNT, "evaluations so far"),
        means=(Arr(F8, ("n_obj",)), "population means of the reported objectives"),
        pc1=(REAL, "crossover probability of the threat segments"),
        pc2=(REAL, "crossover probability of the other segments"),
        feasible_share=(SHARE, "share of feasible individuals"),
        front_size=(COUNT, "size of the first front"),
        hv=(REAL, "normalised hypervolume of the feasible first front"),
        population=(COUNT, "population size"),
        immigrants=(COUNT, "immigrants offered to this generation's survival"),
        consumed=(
            ListOf(Tup((ID, COUNT))),
            "immigrant batches consumed this generation, [src, batch], in the order used",
        ),
        paused=(Bool(), "the island is paused"),
        dropped=_opt(MapOf(COUNT), "bus messages this island dropped so far, by reason"),
        pc_means=_opt(
            Arr(F8, (2, "n_obj")),
            "with pc_scope = global: the weighted means (current, previous) the dynamic "
            "crossover of this generation used, so the log alone re-executes it",
        ),
    ),
    "front": _rec(
        "An island's non-dominated set (island/<id>/front).",
        island=(ID, "island id"),
        gen=(COUNT, "generation"),
        **_block("k", "front"),
    ),
    "migrants": _rec(
        "A batch of elites (migrants/<src>/<dst>).",
        src=(ID, "sending island"),
        dst=(ID, "receiving island"),
        batch=(COUNT, "batch id, increasing per src"),
        gen=(COUNT, "the sender's generation"),
        **_block("k", "migrants"),
    ),
    "checkpoint": _rec(
        "An island's full state (island/<id>/checkpoint); restore with state_from_body.",
        island=(ID, "island id"),
        gen=(COUNT, "generation"),
        reason=(Str(), 'why: "request", "periodic", "final", ...'),
        state=(STATE, "the algorithm state"),
    ),
    "control": _rec(
        "A coordinator command to the islands (control).",
        seq=(COUNT, "coordinator command number, increasing"),
        command=(Str(CONTROL_COMMANDS), "what to do"),
        args=(MapOf(Scalar()), "arguments (for set: name -> value)"),
        target=_opt(Nullable(ListOf(ID)), "islands addressed; absent or nil: all"),
    ),
    "topology": _rec(
        "Members and migration edges (topology).",
        version=(COUNT, "increasing topology version"),
        members=(ListOf(ID), "current islands"),
        edges=(ListOf(Tup((ID, ID))), "migration edges [src, dst]"),
        migration=(
            _rec(
                "migration settings",
                interval=(Int(1), "generations between emigrations"),
                size=(COUNT, "individuals per batch"),
                mode=(Str(("async", "sync")), "async, or sync (epoch barriers)"),
                policy=_opt(Str(), "selection/replacement policy name"),
            ),
            "migration settings",
        ),
    ),
    "events": _rec(
        "Something happened to the run (events).",
        event=(Str(EVENTS), "what"),
        island=_opt(Nullable(ID), "the island concerned, if any"),
        reason=(Str(), "why, for people"),
        details=(MapOf(Tree()), "anything else"),
    ),
    "coordinator_front": _rec(
        "The merged archive (coordinator/front).",
        version=(COUNT, "increasing archive version"),
        **_block("k", "archive"),
        contributors=(ListOf(ID), "islands whose solutions are in the archive"),
    ),
    "config": _rec(
        "The run configuration (reply on config).",
        run=(ID, "run name"),
        config=(MapOf(Tree()), "the run configuration"),
        scenario=_opt(Str(max_len=4 * 2**20), "the scenario file text (TOML)"),
    ),
    "status": _rec(
        "Run status (reply on coordinator/status).",
        run=(ID, "run name"),
        status=(MapOf(Tree()), "run state, islands, archive summary"),
    ),
    "command": _rec(
        "A CLI request (query payload on coordinator/command).",
        command=(Str(CONTROL_COMMANDS), "what to do"),
        args=(MapOf(Scalar()), "arguments"),
        target=_opt(Nullable(ListOf(ID)), "islands addressed; absent or nil: all"),
    ),
    "command_reply": _rec(
        "The coordinator's answer to a command (reply on coordinator/command).",
        ok=(Bool(), "accepted"),
        message=(Str(), "for people"),
        seq=_opt(Nullable(COUNT), "the control seq issued, if any"),
    ),
    "join": _rec(
        "An island process asks for ids (query payload on coordinator/join).",
        host=(Str(max_len=255), "host name"),
        pid=(COUNT, "process id"),
        count=(Int(1, 4096), "how many islands it will run"),
    ),
    "join_reply": _rec(
        "The ids assigned (reply on coordinator/join).",
        run=(ID, "run name"),
        ids=(ListOf(ID), "assigned island ids"),
    ),
}

_ENVELOPE = ("v", "kind", "sender", "seq", "t", "body")


# -- wire format -----------------------------------------------------------------------------
def _array_ext(a: np.ndarray, path: str) -> msgpack.ExtType:
    if a.dtype.byteorder == ">":
        a = a.astype(a.dtype.newbyteorder("<"))
    dt = a.dtype.str
    if dt not in ALLOWED_DTYPES:
        raise EncodeError("dtype", f"{_p(path)}: dtype {dt} not in {ALLOWED_DTYPES}")
    if a.ndim > MAX_NDIM:
        raise EncodeError("shape", f"{_p(path)}: more than {MAX_NDIM} dimensions")
    head = _ARRAY_HEAD.pack(dt.encode("ascii"), a.ndim, 0) + _SHAPES[a.ndim].pack(*a.shape)
    return msgpack.ExtType(EXT_ARRAY, head + np.ascontiguousarray(a).tobytes())


def _to_wire(obj: Any, path: str) -> Any:
    """Plain msgpack-able data: arrays and big ints to extensions, numpy scalars to Python,
    tuples to lists; anything else is an EncodeError."""
    t = type(obj)
    if t is float or t is str or t is bool:  # the common leaves, exactly (no subclasses)
        return obj
    if obj is None or isinstance(obj, bool | str | float | bytes):
        return float(obj) if isinstance(obj, np.floating) else obj
    if isinstance(obj, int):
        if _INT64[0] <= obj <= _INT64[1]:
            return int(obj)
        return msgpack.ExtType(EXT_BIGINT, str(int(obj)).encode("ascii"))
    if isinstance(obj, np.ndarray):
        return _array_ext(obj, path)
    if isinstance(obj, np.generic):
        if isinstance(obj, np.bool_ | np.integer | np.floating):
            return _to_wire(obj.item(), path)
        raise EncodeError("type", f"{_p(path)}: numpy scalar {obj.dtype} is not supported")
    if isinstance(obj, Mapping):
        out = {}
        for k, v in obj.items():
            if not isinstance(k, str):
                raise EncodeError("type", f"{_p(path)}: map key {k!r} is not a str")
            out[k] = _to_wire(v, (path, k))
        return out
    if isinstance(obj, list | tuple):
        return [_to_wire(v, (path, i)) for i, v in enumerate(obj)]
    raise EncodeError("type", f"{_p(path)}: {type(obj).__name__} cannot be encoded")


def _decode_array(data: bytes) -> np.ndarray:
    if len(data) < _ARRAY_HEAD.size:
        raise DecodeError("array", "array header truncated")
    dt_raw, ndim, reserved = _ARRAY_HEAD.unpack_from(data)
    if reserved:
        raise DecodeError("array", "reserved header bytes are not zero")
    dtype = _NP_DTYPES.get(dt_raw)
    if dtype is None:
        raise DecodeError("dtype", f"array dtype {dt_raw!r} not in {ALLOWED_DTYPES}")
    if ndim > MAX_NDIM:
        raise DecodeError("array", f"{ndim} dimensions > {MAX_NDIM}")
    offset = _ARRAY_HEAD.size + 8 * ndim
    if len(data) < offset:
        raise DecodeError("array", "array shape truncated")
    shape = _SHAPES[ndim].unpack_from(data, _ARRAY_HEAD.size)
    count = 1
    for d in shape:
        if d > MAX_DIM:
            raise DecodeError("array", f"array dimension > {MAX_DIM}")
        count *= d
    if count * dtype.itemsize != len(data) - offset:
        raise DecodeError(
            "shape",
            f"array of shape {shape} and {dtype.str} needs {count * dtype.itemsize} bytes, "
            f"got {len(data) - offset}",
        )
    a = np.frombuffer(data, dtype=dtype, count=count, offset=offset).reshape(shape)
    if dtype.kind == "b" and count and np.frombuffer(data, np.uint8, count, offset).max() > 1:
        raise DecodeError("array", "bool array holds bytes other than 0 and 1")
    a.flags.writeable = False  # frombuffer over bytes is read-only already; say so anyway
    return a


def _decode_bigint(data: bytes, max_digits: int) -> int:
    if len(data) > max_digits + 1:
        raise DecodeError("bigint", f"more than {max_digits} digits")
    try:
        text = data.decode("ascii")
    except UnicodeDecodeError:
        raise DecodeError("bigint", "not ASCII") from None
    if not _BIGINT_TEXT.fullmatch(text):
        raise DecodeError("bigint", f"{text[:20]!r} is not a decimal integer")
    if len(text.lstrip("-")) > max_digits:
        raise DecodeError("bigint", f"more than {max_digits} digits")
    return int(text)


@lru_cache(maxsize=32)
def _hook(limits: Limits) -> Callable[[int, bytes], Any]:
    """The msgpack ext_hook for these limits (cached: one per Limits value)."""
    return partial(_ext_hook, limits=limits)


def _ext_hook(code: int, data: bytes, limits: Limits) -> Any:
    if code == EXT_ARRAY:
        return _decode_array(data)
    if code == EXT_BIGINT:
        return _decode_bigint(data, limits.max_bigint_digits)
    raise DecodeError("unknown_ext", f"extension type {code}")


# -- encode / decode -------------------------------------------------------------------------
def encode(
    kind: str,
    sender: str,
    seq: int,
    body: Mapping[str, Any],
    t: int | None = None,
    *,
    validate: bool = True,
    limits: Limits | None = None,
) -> bytes:
    """The payload of one message. With ``validate`` (the default) the result is decoded
    again, so a sender cannot emit what its receivers would drop (EncodeError instead)."""
    if kind not in SCHEMA:
        raise EncodeError("unknown_kind", f"{kind!r}; known: {sorted(SCHEMA)}")
    if not _keys.is_name(sender):
        raise EncodeError("envelope", f"sender {sender!r} is not a valid id")
    if type(seq) is not int or not 0 <= seq < 2**63:
        raise EncodeError("envelope", f"seq must be an int in [0, 2**63), got {seq!r}")
    t = time.time_ns() if t is None else t
    if type(t) is not int or not 0 <= t < 2**63:
        raise EncodeError("envelope", f"t must be unix ns as an int, got {t!r}")
    wire = {
        "v": SCHEMA_VERSION,
        "kind": kind,
        "sender": sender,
        "seq": seq,
        "t": t,
        "body": _to_wire(body, "body"),
    }
    data = msgpack.packb(wire, use_bin_type=True)
    if validate:
        try:
            decode(data, expect=kind, limits=limits)
        except DecodeError as e:
            raise EncodeError(e.reason, f"receivers would reject this {kind}: {e.detail}") from e
    return data


def _unpack(payload: bytes | bytearray | memoryview, limits: Limits) -> Any:
    try:
        return msgpack.unpackb(
            payload,
            raw=False,
            strict_map_key=True,
            use_list=True,
            ext_hook=_hook(limits),
            # refuse a long list or map before msgpack builds its items (1 MB of empty
            # lists would otherwise cost ~65 MB before any check runs)
            max_array_len=4 * limits.max_items,  # above max_items: _check names the field
            max_map_len=4 * limits.max_items,
        )
    except DecodeError:
        raise
    except ValueError as e:  # ExtraData, FormatError, StackError, bad UTF-8 are ValueErrors
        if isinstance(e, msgpack.StackError) or "recursion limit" in str(e):
            raise DecodeError("too_deep", "nesting beyond msgpack's stack") from None
        if "exceeds max_" in str(e):  # "<n> exceeds max_array_len(<limit>)"
            n = int(str(e).split()[0]) if str(e).split()[0].isdigit() else 0
            if n > len(payload):  # a length no payload of this size can hold
                raise DecodeError("not_msgpack", f"a header claims {n} entries") from None
            raise DecodeError("too_many_items", f"a list or map of {n} entries") from None
        raise DecodeError("not_msgpack", f"{type(e).__name__}: {str(e)[:200]}") from None
    except Exception as e:  # unhashable map keys (TypeError) and anything else msgpack raises
        raise DecodeError("not_msgpack", f"{type(e).__name__}: {str(e)[:200]}") from None


def decode(
    payload: bytes | bytearray | memoryview,
    expect: str | Iterable[str] | None = None,
    limits: Limits | None = None,
) -> Message:
    """Validate and decode one payload; ``expect`` restricts the accepted kinds and
    ``limits`` the dimensions and sizes (None: :data:`DEFAULT_LIMITS`). Raises only
    :class:`DecodeError`."""
    lim = DEFAULT_LIMITS if limits is None else limits
    if not isinstance(payload, bytes | bytearray | memoryview):
        raise DecodeError("not_msgpack", f"payload is {type(payload).__name__}, not bytes")
    size = payload.nbytes if isinstance(payload, memoryview) else len(payload)
    if size > lim.max_payload:
        raise DecodeError("too_large", f"{size} bytes > {lim.max_payload}")
    obj = _unpack(payload, lim)
    if type(obj) is not dict:
        raise DecodeError("not_map", f"top level is {_type_name(obj)}")
    v = obj.get("v")
    if type(v) is not int or v != SCHEMA_VERSION:
        raise DecodeError("version", f"v is {v!r}, this build speaks {SCHEMA_VERSION}")
    unknown = [k for k in obj if k not in _ENVELOPE]
    if unknown:
        raise DecodeError("envelope", f"unknown envelope field(s) {unknown[:3]!r}"[:200])
    missing = [k for k in _ENVELOPE if k not in obj]
    if missing:
        raise DecodeError("envelope", f"missing {missing}")
    kind, sender, seq, t, body = (obj[k] for k in ("kind", "sender", "seq", "t", "body"))
    if type(kind) is not str:
        raise DecodeError("envelope", f"kind is {_type_name(kind)}")
    if kind not in SCHEMA:
        raise DecodeError("unknown_kind", repr(kind[:40]))
    if expect is not None:
        wanted = {expect} if isinstance(expect, str) else set(expect)
        if kind not in wanted:
            raise DecodeError("unexpected_kind", f"{kind!r}, expected {sorted(wanted)}")
    if not _keys.is_name(sender):
        raise DecodeError("envelope", f"sender {str(sender)[:40]!r} is not a valid id")
    if type(seq) is not int or not 0 <= seq < 2**63:
        raise DecodeError("envelope", f"seq {seq!r} is not an int in [0, 2**63)"[:200])
    if type(t) is not int or not 0 <= t < 2**63:
        raise DecodeError("envelope", f"t {t!r} is not unix ns"[:200])
    checked = SCHEMA[kind].check(body, _Ctx(lim), "body", 1)
    return Message(v, kind, sender, seq, t, checked)


# -- checkpoints -----------------------------------------------------------------------------
_BIT_GENERATORS: dict[str, Callable[[], np.random.BitGenerator]] = {
    "PCG64": np.random.PCG64,
    "PCG64DXSM": np.random.PCG64DXSM,
}


def _f8(a: np.ndarray | None) -> np.ndarray | None:
    return None if a is None else np.ascontiguousarray(a, dtype=np.float64)


def state_to_body(state: State) -> dict[str, Any]:
    """The ``state`` map of a checkpoint message: population, counters, normalisation
    memory, means, pc and the exact bit generator state."""
    rng = state.rng.bit_generator.state
    if rng.get("bit_generator") not in _BIT_GENERATORS:
        raise ValueError(
            f"bit generator {rng.get('bit_generator')!r} cannot be checkpointed; "
            f"use one of {sorted(_BIT_GENERATORS)}"
        )
    p, m = state.pop, state.memory
    return {
        "pop": {"X": _f8(p.X), "F": _f8(p.F), "V": _f8(p.V), "CV": _f8(p.CV)},
        "gen": int(state.gen),
        "n_eval": int(state.n_eval),
        "memory": {
            "ideal": _f8(m.ideal),
            "worst": _f8(m.worst),
            "extremes": _f8(m.extremes),
            "nadir": _f8(m.nadir),
        },
        "means": _f8(state.means),
        "prev_means": _f8(state.prev_means),
        "pc1": float(state.pc1),
        "pc2": float(state.pc2),
        "immigrants": int(state.immigrants),
        "rng": rng,
    }


def _copy(a: np.ndarray | None) -> np.ndarray | None:
    return None if a is None else np.array(a, dtype=np.float64)  # writable, like a live state


def state_from_body(
    body: Message | Mapping[str, Any], problem_signs: np.ndarray | None = None
) -> State:
    """Rebuild the State of a checkpoint (a Message, a checkpoint body or its ``state`` map).

    The Generator continues the recorded stream bit for bit. With ``problem_signs``, the
    objective count and the recorded means are checked against the problem (ValueError).
    """
    from archipel.shared.moea.base import State
    from archipel.shared.moea.population import Population
    from archipel.shared.moea.survival import Normalisation

    if isinstance(body, Message):
        body = body.body
    if "state" in body and "pop" not in body:
        body = body["state"]
    try:
        s = STATE.check(dict(body), _Ctx(DEFAULT_LIMITS), "state", 1)
    except DecodeError as e:
        raise ValueError(f"not a checkpoint state: {e}") from e
    rng_state = s["rng"]
    name = rng_state.get("bit_generator") if isinstance(rng_state, dict) else None
    if name not in _BIT_GENERATORS:
        raise ValueError(f"unsupported bit generator {name!r}; known {sorted(_BIT_GENERATORS)}")
    bg = _BIT_GENERATORS[name]()
    try:
        bg.state = rng_state
    except (ValueError, TypeError, KeyError, OverflowError) as e:
        raise ValueError(f"bad {name} state: {e}") from e
    p, m = s["pop"], s["memory"]
    pop = Population(_copy(p["X"]), _copy(p["F"]), _copy(p["V"]), _copy(p["CV"]))
    means = _copy(s["means"])
    if problem_signs is not None:
        signs = np.asarray(problem_signs, dtype=np.float64)
        if signs.shape != means.shape:
            raise ValueError(f"checkpoint has {means.size} objectives, the problem {signs.size}")
        if len(pop) and not np.allclose((pop.F * signs).mean(axis=0), means):
            raise ValueError("checkpoint means disagree with the population and problem signs")
    return State(
        pop=pop,
        gen=s["gen"],
        n_eval=s["n_eval"],
        memory=Normalisation(
            _copy(m["ideal"]), _copy(m["worst"]), _copy(m.get("extremes")), _copy(m.get("nadir"))
        ),
        means=means,
        prev_means=_copy(s["prev_means"]),
        pc1=s["pc1"],
        pc2=s["pc2"],
        immigrants=s["immigrants"],
        rng=np.random.Generator(bg),
    )


# -- the protocol document -------------------------------------------------------------------
def _esc(s: str) -> str:
    return s.replace("|", "\\|")


def _field_rows(rec: Record, prefix: str = "") -> list[str]:
    rows = []
    for name, f in rec.fields.items():
        t = f.type
        inner = t.inner if isinstance(t, Nullable) else t
        req = "yes" if f.required else "no"
        rows.append(f"| `{prefix}{name}` | {_esc_type(t)} | {req} | {_esc(f.doc)} |")
        if isinstance(inner, Record):
            rows.extend(_field_rows(inner, f"{prefix}{name}."))
    return rows


def _esc_type(t: Type) -> str:
    d = t.describe()
    if "\\|" not in d:  # choices come escaped already
        d = _esc(d)
    return f"`{d}`"


def protocol_markdown() -> str:
    """docs/protocol.md, rendered from :data:`shared.bus.keys.KEYS` and :data:`SCHEMA`."""
    lim = DEFAULT_LIMITS
    out = [
        "# The archipel bus protocol",
        "",
        "<!-- Generated by `python -m archipel.shared.bus.codec --markdown` from",
        "shared/bus/keys.py and shared/bus/codec.py. Do not edit: tests/test_codec.py fails",
        "when this file drifts. -->",
        "",
        f"Schema version **{SCHEMA_VERSION}**. Every key lives under `{_keys.ROOT}/<run>/`;",
        f"run names and island ids match `[A-Za-z0-9_.-]+` (at most {_keys.MAX_NAME} characters),",
        "so they can never carry `/`, `*`, `$` or `@`.",
        "Payloads use the Zenoh encoding `application/msgpack`; the MCAP recorder stores them",
        "unchanged (message encoding `msgpack`).",
        "",
        "## Keys",
        "",
        "| key | use | sender | message kinds | congestion | what |",
        "|---|---|---|---|---|---|",
    ]
    for s in _keys.KEYS:
        kinds = ", ".join(f"`{k}`" for k in s.kinds) or "(no payload)"
        out.append(
            f"| `{s.path.replace('{', '<').replace('}', '>')}` | {s.use} | {s.sender} | {kinds} "
            f"| {s.congestion} | {_esc(s.what)} |"
        )
    out += [
        "",
        "Queryables: the request kind (if any) is the query payload, the reply kind is the",
        "reply payload; a failed request gets `reply_err` with a UTF-8 reason. Liveliness",
        "tokens carry no payload; their PUT/DELETE is the join/leave signal.",
        "",
        "## Envelope",
        "",
        "Every payload is one msgpack map with exactly these fields:",
        "",
        "| field | type | meaning |",
        "|---|---|---|",
        f"| `v` | int | schema version, {SCHEMA_VERSION} |",
        "| `kind` | str | one of the kinds below |",
        "| `sender` | id | the sending process (island id, `coordinator`, ...) |",
        "| `seq` | int >= 0 | per-sender sequence number, +1 per message |",
        "| `t` | int >= 0 | sender wall clock, unix ns |",
        "| `body` | map | the kind's fields |",
        "",
        "## Arrays and big integers",
        "",
        f"- A numpy array is msgpack extension type **{EXT_ARRAY}**: 3 ASCII bytes of dtype",
        "  (" + ", ".join(f"`{d}`" for d in ALLOWED_DTYPES) + "), 1 byte ndim "
        f"(<= {MAX_NDIM}), 4 zero bytes,",
        "  ndim little-endian uint64 dimensions, then the C-order raw bytes (exactly",
        "  prod(shape) * itemsize of them). Decoded arrays are read-only views. A type",
        "  `<f8[k, n_var]` names its dimensions: `n_var`, `n_obj`, `n_con` are checked",
        "  against the receiver's Limits when it knows them, and every name must agree",
        "  across the fields of one message (`k` rows of X, F, V and CV).",
        f"- An integer outside the 64-bit range is extension type **{EXT_BIGINT}**: its decimal",
        "  ASCII text (e.g. the 128-bit PCG64 state).",
        "- `tree`: maps with string keys, lists, strings, numbers, bools, nil (no arrays).",
        "- Records reject unknown fields: adding one is a schema version change.",
        "",
        "## Message kinds",
    ]
    for kind, rec in SCHEMA.items():
        out += [
            "",
            f"### `{kind}`",
            "",
            rec.doc,
            "",
            "| field | type | required | meaning |",
            "|---|---|---|---|",
            *_field_rows(rec),
        ]
    out += [
        "",
        "## Limits (receiver defaults)",
        "",
        "| limit | default |",
        "|---|---|",
    ]
    for f in fields(Limits):
        out.append(f"| `{f.name}` | {getattr(lim, f.name)} |")
    out += [
        "",
        "## Decode errors",
        "",
        "A receiver drops a bad message and counts it under one of these reasons:",
        "",
        "| reason | meaning |",
        "|---|---|",
        *(f"| `{r}` | {_esc(m)} |" for r, m in REASONS.items()),
        "",
    ]
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    """``python -m archipel.shared.bus.codec --markdown``: print the protocol document."""
    ap = argparse.ArgumentParser(prog="python -m archipel.shared.bus.codec", description=__doc__)
    ap.add_argument("--markdown", action="store_true", help="print docs/protocol.md")
    args = ap.parse_args(argv)
    if not args.markdown:
        ap.print_help()
        return 2
    sys.stdout.write(protocol_markdown())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
