"""Fake zenoh samples and a fake session: the callbacks of a subscriber (the recorder's, an
inbox's) fed plain objects, so a test knows exactly what they received."""

from __future__ import annotations

from typing import Any

import zenoh


class _Payload:
    """A sample's payload: its bytes, or the error ``to_bytes`` raises; ``copies`` counts
    the ``to_bytes`` calls (zenoh's ``len`` copies nothing)."""

    def __init__(self, data: bytes | Exception) -> None:
        self.data = data
        self.copies = 0

    def __len__(self) -> int:
        return 0 if isinstance(self.data, Exception) else len(self.data)

    def to_bytes(self) -> bytes:
        self.copies += 1
        if isinstance(self.data, Exception):
            raise self.data
        return self.data


class _NTP:
    """An NTP64 time as zenoh gives it."""

    def __init__(self, ns: int) -> None:
        self.ns = ns

    def as_nanos(self) -> int:
        return self.ns


class FakeTimestamp:
    """A zenoh timestamp at ``ns`` nanoseconds."""

    def __init__(self, ns: int) -> None:
        self.ns = ns

    def get_time_as_ntp64(self) -> _NTP:
        return _NTP(self.ns)


class FakeSample:
    """A received sample: key, payload, kind (PUT by default), optional timestamp and
    attachment (an authentication tag)."""

    def __init__(
        self,
        key: str,
        data: bytes | Exception,
        kind: Any = zenoh.SampleKind.PUT,
        ts: FakeTimestamp | None = None,
        attachment: bytes | None = None,
    ) -> None:
        self.key_expr, self.payload, self.kind, self.timestamp = key, _Payload(data), kind, ts
        self.encoding = "application/msgpack"
        self.attachment = _Payload(attachment) if attachment is not None else None


class _Sub:
    """A declared subscriber that remembers its undeclaration."""

    def __init__(self) -> None:
        self.undeclared = False

    def undeclare(self) -> None:
        self.undeclared = True


class FakeSession:
    """Records the callbacks the recorder declares (data and liveliness)."""

    def __init__(self) -> None:
        self.callbacks: dict[str, Any] = {}
        self.subs: list[_Sub] = []
        self.history: bool | None = None

    def declare_subscriber(self, key: str, cb: Any, history: bool | None = None) -> _Sub:
        self.callbacks[key] = cb
        if history is not None:
            self.history = history
        self.subs.append(_Sub())
        return self.subs[-1]

    def liveliness(self) -> FakeSession:
        return self
