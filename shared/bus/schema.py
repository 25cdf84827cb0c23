"""Schema combinators of the bus: declarative types that validate decoded message bodies.

A body schema is built from these types (:class:`Record`, :class:`Arr`, :class:`Int`, ...);
``validate`` checks a decoded value against :class:`Limits` and returns it (possibly
normalised) or raises :class:`DecodeError` -- and only that -- with a stable reason code from
:data:`REASONS`; ``describe`` renders a type for the protocol document. The message table
built from them is :mod:`archipel.shared.bus.messages`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from archipel.shared.bus import keys as _keys

__all__ = [
    "ALLOWED_DTYPES",
    "DEFAULT_LIMITS",
    "REASONS",
    "Arr",
    "Bool",
    "DecodeError",
    "Field",
    "Float",
    "Int",
    "Limits",
    "ListOf",
    "MapOf",
    "Nullable",
    "Record",
    "Scalar",
    "Str",
    "Tree",
    "Tup",
    "Type",
    "optional",
    "path_text",
    "record",
]

ALLOWED_DTYPES = ("<f8", "<i8", "|u1", "|b1")  # numpy spells one-byte types "|"
_NP_DTYPE = {d: np.dtype(d) for d in ALLOWED_DTYPES}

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
    "too_many_rows": "an array with more rows (k, N) than Limits.max_rows",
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


@dataclass(frozen=True)
class Limits:
    """What a receiver accepts. ``n_var``, ``n_obj`` and ``n_con`` are this run's problem
    dimensions (None: only check that fields agree with each other); ``max_rows`` bounds the
    solutions of a front, batch or population (None: no bound); the rest bound the work and
    memory one message can cost."""

    n_var: int | None = None
    n_obj: int | None = None
    n_con: int | None = None
    max_rows: int | None = None
    max_payload: int = 64 * 2**20
    max_str: int = 4096
    max_items: int = 100_000
    max_depth: int = 16
    max_bigint_digits: int = 100

    def __post_init__(self) -> None:
        for f in ("n_var", "n_obj", "n_con", "max_rows"):
            v = getattr(self, f)
            if v is not None and (not isinstance(v, int) or isinstance(v, bool) or v < 0):
                raise ValueError(f"Limits.{f} must be a non-negative int or None, got {v!r}")


DEFAULT_LIMITS = Limits()
_DIMENSIONS = ("n_var", "n_obj", "n_con")  # the Limits attributes an array shape may name
_ROWS = ("k", "N")  # the row symbols Limits.max_rows bounds


class _Ctx:
    """Per-message validation state: the limits and the dimensions bound so far."""

    __slots__ = ("dims", "limits")

    def __init__(self, limits: Limits) -> None:
        self.limits = limits
        self.dims: dict[str, tuple[int, Any]] = {}


Path = str | tuple  # a field's location: a root name or (parent path, key or index)


def path_text(path: Path) -> str:
    """Render a lazily built path (only errors need the text): ``body.X``, ``body.consumed[2]``."""
    if isinstance(path, str):
        return path
    parent, last = path
    return (
        f"{path_text(parent)}[{last}]" if isinstance(last, int) else f"{path_text(parent)}.{last}"
    )


def _source(src: str | tuple[Path, int]) -> str:
    """Where a dimension was bound: ``Limits.n_var`` or ``body.X axis 1``."""
    return src if isinstance(src, str) else f"{path_text(src[0])} axis {src[1]}"


def _type_name(v: object) -> str:
    return type(v).__name__


class Type:
    """A schema type: ``check`` validates a decoded value (returning it, possibly
    normalised) or raises DecodeError; ``describe`` renders it for the protocol document."""

    def check(self, v: Any, ctx: _Ctx, path: Path, depth: int) -> Any:  # pragma: no cover
        raise NotImplementedError

    def validate(self, v: Any, limits: Limits = DEFAULT_LIMITS, path: Path = "body") -> Any:
        """Check a whole decoded value (a fresh set of bound dimensions) under ``limits``."""
        return self.check(v, _Ctx(limits), path, 1)

    def describe(self) -> str:  # pragma: no cover
        raise NotImplementedError


@dataclass(frozen=True)
class Int(Type):
    """An integer (never a bool) within [min, max]."""

    min: int | None = 0
    max: int | None = 2**63 - 1

    def check(self, v: Any, ctx: _Ctx, path: Path, depth: int) -> int:
        if type(v) is not int:
            raise DecodeError("field", f"{path_text(path)}: expected int, got {_type_name(v)}")
        if (self.min is not None and v < self.min) or (self.max is not None and v > self.max):
            raise DecodeError("field", f"{path_text(path)}: {v} outside [{self.min}, {self.max}]")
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
                raise DecodeError(
                    "field", f"{path_text(path)}: integer too large for a float"
                ) from None
        if type(v) is not float:
            raise DecodeError("field", f"{path_text(path)}: expected float, got {_type_name(v)}")
        if self.finite and not math.isfinite(v):
            raise DecodeError("not_finite", f"{path_text(path)}: {v}")
        if (self.min is not None and v < self.min) or (self.max is not None and v > self.max):
            raise DecodeError("field", f"{path_text(path)}: {v} outside [{self.min}, {self.max}]")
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
            raise DecodeError("field", f"{path_text(path)}: expected bool, got {_type_name(v)}")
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
            raise DecodeError("field", f"{path_text(path)}: expected str, got {_type_name(v)}")
        limit = self.max_len if self.max_len is not None else ctx.limits.max_str
        if len(v) > limit:
            raise DecodeError(
                "string_too_long", f"{path_text(path)}: {len(v)} > {limit} characters"
            )
        if self.choices is not None and v not in self.choices:
            raise DecodeError("field", f"{path_text(path)}: {v[:40]!r} not in {list(self.choices)}")
        if self.name and not _keys.is_name(v):
            raise DecodeError(
                "field", f"{path_text(path)}: {v[:40]!r} is not a valid id [A-Za-z0-9_.-]+"
            )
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
    across the fields of one message; ``min`` and ``max`` bound every element."""

    dtype: str
    shape: tuple[int | str, ...]
    finite: bool = True
    min: float | None = None
    max: float | None = None

    def check(self, v: Any, ctx: _Ctx, path: Path, depth: int) -> np.ndarray:
        if not isinstance(v, np.ndarray):
            raise DecodeError("field", f"{path_text(path)}: expected array, got {_type_name(v)}")
        if v.dtype != _NP_DTYPE[self.dtype]:
            raise DecodeError("dtype", f"{path_text(path)}: {v.dtype.str} instead of {self.dtype}")
        if v.ndim != len(self.shape):
            raise DecodeError(
                "shape", f"{path_text(path)}: {v.ndim} dimensions instead of {len(self.shape)}"
            )
        for axis, want in enumerate(self.shape):
            got = v.shape[axis]
            if type(want) is int:
                if got != want:
                    raise DecodeError(
                        "dimension", f"{path_text(path)}: axis {axis} is {got}, not {want}"
                    )
                continue
            rows = ctx.limits.max_rows
            if rows is not None and got > rows and want in _ROWS:
                raise DecodeError(
                    "too_many_rows", f"{path_text(path)}: {got} rows > {rows} ({want})"
                )
            bound = ctx.dims.get(want)
            if bound is None and want in _DIMENSIONS and getattr(ctx.limits, want) is not None:
                bound = ctx.dims[want] = (getattr(ctx.limits, want), f"Limits.{want}")
            if bound is None:
                ctx.dims[want] = (got, (path, axis))
            elif bound[0] != got:
                raise DecodeError(
                    "dimension",
                    f"{path_text(path)}: axis {axis} ({want}) is {got}, "
                    f"{_source(bound[1])} says {bound[0]}",
                )
        if self.finite and v.dtype.kind == "f" and v.size and not np.isfinite(v).all():
            raise DecodeError("not_finite", f"{path_text(path)}: NaN or inf")
        if v.size and (
            (self.min is not None and v.min() < self.min)
            or (self.max is not None and v.max() > self.max)
        ):
            raise DecodeError("field", f"{path_text(path)}: outside [{self.min}, {self.max}]")
        return v

    def describe(self) -> str:
        s = f"{self.dtype}[{', '.join(str(d) for d in self.shape)}]"
        s += " finite" if self.finite and self.dtype == "<f8" else ""
        if self.min is not None and self.max is not None:
            s += f" in [{self.min}, {self.max}]"
        elif self.min is not None:
            s += f" >= {self.min}"
        return s


@dataclass(frozen=True)
class Nullable(Type):
    inner: Type

    def check(self, v: Any, ctx: _Ctx, path: Path, depth: int) -> Any:
        return None if v is None else self.inner.check(v, ctx, path, depth)

    def describe(self) -> str:
        return f"{self.inner.describe()} or nil"


def _check_depth(ctx: _Ctx, path: Path, depth: int) -> None:
    if depth > ctx.limits.max_depth:
        raise DecodeError(
            "too_deep", f"{path_text(path)}: nesting deeper than {ctx.limits.max_depth}"
        )


def _check_len(ctx: _Ctx, path: Path, n: int, limit: int | None = None) -> None:
    limit = ctx.limits.max_items if limit is None else min(limit, ctx.limits.max_items)
    if n > limit:
        raise DecodeError("too_many_items", f"{path_text(path)}: {n} entries > {limit}")


@dataclass(frozen=True)
class ListOf(Type):
    item: Type
    max_len: int | None = None

    def check(self, v: Any, ctx: _Ctx, path: Path, depth: int) -> list[Any]:
        if type(v) is not list:
            raise DecodeError("field", f"{path_text(path)}: expected list, got {_type_name(v)}")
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
            raise DecodeError("field", f"{path_text(path)}: expected a list of {len(self.items)}")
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
        raise DecodeError("field", f"{path_text(path)}: expected a scalar, got {_type_name(v)}")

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
        raise DecodeError("field", f"{path_text(path)}: {_type_name(v)} is not allowed in a tree")

    def describe(self) -> str:
        return "tree"


def _check_map(value: Type, v: dict[Any, Any], ctx: _Ctx, path: Path, depth: int) -> dict:
    _check_depth(ctx, path, depth + 1)
    _check_len(ctx, path, len(v))
    out = {}
    for k, x in v.items():
        if type(k) is not str:
            raise DecodeError("field", f"{path_text(path)}: map key {_type_name(k)} is not a str")
        Str().check(k, ctx, (path, "<key>"), depth)
        out[k] = value.check(x, ctx, (path, k), depth + 1)
    return out


@dataclass(frozen=True)
class MapOf(Type):
    """A map with string keys and values of one type."""

    value: Type

    def check(self, v: Any, ctx: _Ctx, path: Path, depth: int) -> dict[str, Any]:
        if type(v) is not dict:
            raise DecodeError("field", f"{path_text(path)}: expected map, got {_type_name(v)}")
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
    a schema version change). ``rule``, if any, checks what spans fields (it returns what is
    wrong, or None) and ``rule_doc`` says it for the protocol document."""

    fields: dict[str, Field]
    doc: str = ""
    rule: Callable[[dict[str, Any]], str | None] | None = None
    rule_doc: str = ""

    def check(self, v: Any, ctx: _Ctx, path: Path, depth: int) -> dict[str, Any]:
        if type(v) is not dict:
            raise DecodeError("field", f"{path_text(path)}: expected map, got {_type_name(v)}")
        _check_depth(ctx, path, depth + 1)
        unknown = [k for k in v if k not in self.fields]
        if unknown:
            names = ", ".join(repr(k)[:40] for k in unknown[:3])
            raise DecodeError("field", f"{path_text(path)}: unknown field(s) {names}")
        out = {}
        for name, f in self.fields.items():
            if name in v:
                out[name] = f.type.check(v[name], ctx, (path, name), depth + 1)
            elif f.required:
                raise DecodeError("field", f"{path_text(path)}: missing field {name!r}")
        wrong = self.rule(out) if self.rule is not None else None
        if wrong is not None:
            raise DecodeError("field", f"{path_text(path)}: {wrong}")
        return out

    def describe(self) -> str:
        return "map, fields below"


def record(
    doc: str,
    *,
    rule: Callable[[dict[str, Any]], str | None] | None = None,
    rule_doc: str = "",
    **fields_: Field | tuple,
) -> Record:
    """Record from ``name=(type, doc[, required])`` pairs, with an optional cross-field rule."""
    fields = {k: f if isinstance(f, Field) else Field(*f) for k, f in fields_.items()}
    return Record(fields, doc, rule, rule_doc)


def optional(t: Type, doc: str) -> Field:
    """A field that may be absent."""
    return Field(t, doc, required=False)
