"""The wire codec of the bus: versioned msgpack envelopes, validated on the way in and out.

Every payload is a msgpack map ``{"v", "kind", "sender", "seq", "t", "body"}``; each body is
checked against its kind's schema (:data:`archipel.shared.bus.messages.SCHEMA`). numpy arrays
travel as an extension type (dtype, shape, raw little-endian bytes) and come back as
read-only ``np.frombuffer`` views; integers beyond 64 bits (the PCG64 state) as a decimal
extension. Nothing is ever pickled. :func:`decode` raises
:class:`~archipel.shared.bus.schema.DecodeError` -- and only that -- for any payload that is
not a valid message, so a receiver can count and drop it (by its ``reason``).
"""

from __future__ import annotations

import re
import struct
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from functools import lru_cache, partial
from typing import Any

import msgpack
import numpy as np

from archipel.shared.bus import keys as _keys
from archipel.shared.bus.messages import SCHEMA, SCHEMA_VERSION
from archipel.shared.bus.schema import (
    ALLOWED_DTYPES,
    DEFAULT_LIMITS,
    DecodeError,
    Limits,
    path_text,
)

__all__ = [
    "EXT_ARRAY",
    "EXT_BIGINT",
    "MAX_NDIM",
    "EncodeError",
    "Message",
    "check_envelope",
    "decode",
    "encode",
]

EXT_ARRAY = 1  # msgpack extension type codes
EXT_BIGINT = 2
MAX_NDIM = 8
MAX_DIM = 2**40  # any single array dimension
_INT64 = (-(2**63), 2**64 - 1)  # what msgpack carries natively
_BIGINT_TEXT = re.compile(r"-?(?:0|[1-9][0-9]*)")
_ARRAY_HEAD = struct.Struct("<3sBI")  # dtype (3 ASCII bytes), ndim, 4 zero bytes
_SHAPES = tuple(struct.Struct(f"<{n}Q") for n in range(MAX_NDIM + 1))
_NP_DTYPES = {d.encode("ascii"): np.dtype(d) for d in ALLOWED_DTYPES}  # keyed by wire bytes


class EncodeError(ValueError):
    """A body that cannot be sent: an unsupported type, or (with validation on) a body the
    receivers would reject; ``reason`` is a :data:`REASONS` code or ``"type"``."""

    def __init__(self, reason: str, detail: str) -> None:
        self.reason = reason
        super().__init__(f"{reason}: {detail}")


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


_ENVELOPE = ("v", "kind", "sender", "seq", "t", "body")


def _array_ext(a: np.ndarray, path: str) -> msgpack.ExtType:
    if a.dtype.byteorder == ">":
        a = a.astype(a.dtype.newbyteorder("<"))
    dt = a.dtype.str
    if dt not in ALLOWED_DTYPES:
        raise EncodeError("dtype", f"{path_text(path)}: dtype {dt} not in {ALLOWED_DTYPES}")
    if a.ndim > MAX_NDIM:
        raise EncodeError("shape", f"{path_text(path)}: more than {MAX_NDIM} dimensions")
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
        raise EncodeError("type", f"{path_text(path)}: numpy scalar {obj.dtype} is not supported")
    if isinstance(obj, Mapping):
        out = {}
        for k, v in obj.items():
            if not isinstance(k, str):
                raise EncodeError("type", f"{path_text(path)}: map key {k!r} is not a str")
            out[k] = _to_wire(v, (path, k))
        return out
    if isinstance(obj, list | tuple):
        return [_to_wire(v, (path, i)) for i, v in enumerate(obj)]
    raise EncodeError("type", f"{path_text(path)}: {type(obj).__name__} cannot be encoded")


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
def _hook(limits: Limits, arrays: bool = True) -> Callable[[int, bytes], Any]:
    """The msgpack ext_hook for these limits (cached: one per Limits value); without
    ``arrays`` an array extension becomes None, unread."""
    return partial(_ext_hook, limits=limits, arrays=arrays)


def _ext_hook(code: int, data: bytes, limits: Limits, arrays: bool = True) -> Any:
    if code == EXT_ARRAY:
        return _decode_array(data) if arrays else None
    if code == EXT_BIGINT:
        return _decode_bigint(data, limits.max_bigint_digits)
    raise DecodeError("unknown_ext", f"extension type {code}")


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


def _unpack(payload: bytes | bytearray | memoryview, limits: Limits, arrays: bool = True) -> Any:
    try:
        return msgpack.unpackb(
            payload,
            raw=False,
            strict_map_key=True,
            use_list=True,
            ext_hook=_hook(limits, arrays),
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


def _envelope(payload: bytes | bytearray | memoryview) -> dict[str, Any]:
    """The envelope fields of one msgpack map, the body skipped unbuilt; DecodeError
    unless the payload is exactly one map."""
    try:
        u = msgpack.Unpacker(
            raw=False,
            strict_map_key=True,
            max_buffer_size=max(len(payload), 1),  # bounds every length in the payload
        )
        u.feed(payload)
        n = u.read_map_header()
        fields: dict[str, Any] = {}
        for _ in range(n):
            key = u.unpack()
            if key == "body":
                u.skip()
                fields[key] = None
            else:
                fields[key] = u.unpack()
        if u.tell() != len(payload):
            raise ValueError("bytes after the map")
    except msgpack.UnpackValueError as e:
        if "Unexpected type header" in str(e) or "is not a map" in str(e):
            raise DecodeError("not_map", "top level is not a map") from None
        raise DecodeError("not_msgpack", f"{type(e).__name__}: {str(e)[:200]}") from None
    except Exception as e:  # OutOfData, ExtraData, bad UTF-8, unhashable keys...
        raise DecodeError("not_msgpack", f"{type(e).__name__}: {str(e)[:200]}") from None
    return fields


def check_envelope(
    payload: bytes | bytearray | memoryview,
    expect: str | Iterable[str] | None = None,
    limits: Limits | None = None,
) -> str:
    """The kind of a payload whose envelope is valid (size, version, fields, kind, sender,
    seq, t) and whose body is one complete msgpack object, without building or validating
    the body: a check cheap enough for every message (the recorder's). DecodeError else."""
    lim = DEFAULT_LIMITS if limits is None else limits
    size = payload.nbytes if isinstance(payload, memoryview) else len(payload)
    if size > lim.max_payload:
        raise DecodeError("too_large", f"{size} bytes > {lim.max_payload}")
    obj = _envelope(payload)
    _check_envelope(obj, expect)
    return obj["kind"]


def _check_envelope(obj: dict[str, Any], expect: str | Iterable[str] | None) -> None:
    """The envelope checks of :func:`decode` on an unpacked map."""
    v = obj.get("v")
    if type(v) is not int or v != SCHEMA_VERSION:
        raise DecodeError("version", f"v is {v!r}, this build speaks {SCHEMA_VERSION}")
    unknown = [k for k in obj if k not in _ENVELOPE]
    if unknown:
        raise DecodeError("envelope", f"unknown envelope field(s) {unknown[:3]!r}"[:200])
    missing = [k for k in _ENVELOPE if k not in obj]
    if missing:
        raise DecodeError("envelope", f"missing {missing}")
    kind, sender, seq, t = (obj[k] for k in ("kind", "sender", "seq", "t"))
    if type(kind) is not str:
        raise DecodeError("envelope", f"kind is {type(kind).__name__}")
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


def decode(
    payload: bytes | bytearray | memoryview,
    expect: str | Iterable[str] | None = None,
    limits: Limits | None = None,
    *,
    fields: tuple[str, ...] | None = None,
) -> Message:
    """Validate and decode one payload; ``expect`` restricts the accepted kinds and
    ``limits`` the dimensions and sizes (None: :data:`DEFAULT_LIMITS`). ``fields`` names
    the only body fields to validate and return, arrays left unbuilt: for a receiver that
    reads a few scalars of messages it does not use (the coordinator's migrant notices:
    validating a whole batch costs some 20 times its unpacking). Raises only
    :class:`DecodeError`."""
    lim = DEFAULT_LIMITS if limits is None else limits
    if not isinstance(payload, bytes | bytearray | memoryview):
        raise DecodeError("not_msgpack", f"payload is {type(payload).__name__}, not bytes")
    size = payload.nbytes if isinstance(payload, memoryview) else len(payload)
    if size > lim.max_payload:
        raise DecodeError("too_large", f"{size} bytes > {lim.max_payload}")
    obj = _unpack(payload, lim, arrays=fields is None)
    if type(obj) is not dict:
        raise DecodeError("not_map", f"top level is {type(obj).__name__}")
    _check_envelope(obj, expect)
    kind, sender, seq, t, body = (obj[k] for k in ("kind", "sender", "seq", "t", "body"))
    if fields is None:
        checked = SCHEMA[kind].validate(body, lim, "body")
    else:
        checked = _some_fields(kind, body, fields, lim)
    return Message(SCHEMA_VERSION, kind, sender, seq, t, checked)


def _some_fields(kind: str, body: Any, names: tuple[str, ...], lim: Limits) -> dict[str, Any]:
    """The body fields ``names`` of a ``kind`` message, each validated by its schema type."""
    if type(body) is not dict:
        raise DecodeError("field", f"body: expected map, got {type(body).__name__}")
    schema = SCHEMA[kind].fields
    out = {}
    for name in names:
        f = schema[name]
        if name in body:
            out[name] = f.type.validate(body[name], lim, ("body", name))
        elif f.required:
            raise DecodeError("field", f"body: missing field {name!r}")
    return out
