"""Run secrets and message authentication: who may speak on a run's bus.

A run secret is 32 random bytes shared by the coordinator, its islands and ``ctl``. Every
message carries, in its zenoh attachment (the msgpack payload and the MCAP log stay as
they are), ``version | incarnation (8) | challenge (8) | len(sender) | sender | tag (32)``:
the tag is HMAC-SHA256 over (run, key, incarnation, challenge, payload) under a key derived
from the secret and the sender id. The incarnation is random per writer, so a receiver
rejects a replayed message by its seq (per key, sender and incarnation, seq must increase);
the challenge is random per query and echoed by the reply, which binds a reply to its query.

A :class:`BusAuth` of ``None`` (``--insecure``, or a TLS run without a secret) sends no tags
and checks none.
"""

from __future__ import annotations

import binascii
import hashlib
import hmac
import os
import secrets
import struct
import threading
from collections import OrderedDict
from pathlib import Path
from typing import NamedTuple

from archipel.shared.errors import InputError

__all__ = [
    "REASONS",
    "SECRET_ENV",
    "AuthError",
    "BusAuth",
    "ReplayGuard",
    "Signed",
    "Signer",
    "challenge_of",
    "load_secret",
    "new_secret",
    "parse_secret",
    "resolve_secret",
    "run_auth",
]

SECRET_ENV = "ARCHIPEL_SECRET"  # the run secret as hex, for processes started by hand
SECRET_BYTES = 32
VERSION = 1
NO_CHALLENGE = bytes(8)
_HEAD = struct.Struct("!B8s8sB")
_TAG = 32
RECHECK_MIN = 4096  # payloads at least this large are remembered once verified ...
RECHECK_BYTES = 64 << 20  # ... up to this many bytes of them, so a second check compares
# bytes instead of hashing again (the coordinator's recorder and inboxes check one sample)


# drop reasons of authentication (next to the codec's, in every drop counter)
REASONS: dict[str, str] = {
    "unauthenticated": "no tag, a malformed one, or one that does not match (another "
    "secret, run, key, sender or payload; a reply to another query)",
    "wrong_sender": "the envelope's sender is not the tag's, or may not send on the key "
    "(the coordinator's keys, the island of an island's key)",
    "replayed": "the seq does not increase for this key, sender and incarnation",
}


class AuthError(Exception):
    """A message that is not authenticated; ``reason`` is the drop reason."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason, self.detail = reason, detail


class Signed(NamedTuple):
    """What a valid attachment says: the sender, its writer's incarnation, the challenge."""

    sender: str
    incarnation: bytes
    challenge: bytes


def new_secret() -> bytes:
    """A fresh run secret."""
    return secrets.token_bytes(SECRET_BYTES)


def parse_secret(data: bytes | str, where: str) -> bytes:
    """A secret from hex text (64 or more hex digits) or, for a file, raw bytes (at least 32
    of them); InputError naming ``where`` otherwise."""
    text = data.decode("ascii", "replace") if isinstance(data, bytes) else data
    try:
        value = binascii.unhexlify(text.strip())
    except (binascii.Error, ValueError):
        value = b""
    if len(value) >= SECRET_BYTES:
        return value
    if isinstance(data, bytes) and len(data) >= SECRET_BYTES:
        return data
    raise InputError(f"{where}: not a run secret (64 hex digits or 32 raw bytes)")


def load_secret(path: Path | None, *, create: bool = False) -> tuple[bytes | None, bool]:
    """The run secret of ``--secret-file PATH`` (created with mode 0600 when missing and
    ``create``), else of :data:`SECRET_ENV`, else None; and whether the file was created."""
    if path is not None:
        if path.exists():
            try:
                return parse_secret(path.read_bytes(), f"--secret-file {path}"), False
            except OSError as e:
                raise InputError(f"--secret-file {path}: {e.strerror}") from None
        if not create:
            raise InputError(f"--secret-file {path}: no such file")
        secret = new_secret()
        try:
            fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
            with os.fdopen(fd, "w") as f:
                f.write(secret.hex() + "\n")
        except OSError as e:
            raise InputError(f"--secret-file {path}: {e.strerror}") from None
        return secret, True
    env = os.environ.get(SECRET_ENV)
    if env:
        return parse_secret(env, SECRET_ENV), False
    return None, False


class BusAuth:
    """Signs and checks the messages of one run under its secret. A large payload checked
    once is remembered with its attachment (a bounded cache, attachment -> key and payload),
    and checked again by comparing bytes."""

    def __init__(self, run: str, secret: bytes) -> None:
        if len(secret) < SECRET_BYTES:
            raise ValueError(f"a run secret has at least {SECRET_BYTES} bytes")
        self.run = run
        self._secret = secret
        self._prefix = b"archipel/%d\0%s\0" % (VERSION, run.encode())
        self._keyed: dict[str, hmac.HMAC] = {}
        self._checked: OrderedDict[bytes, tuple[str, bytes]] = OrderedDict()  # attachment ->
        self._checked_bytes = 0
        self._lock = threading.Lock()

    def _mac(self, sender: str) -> hmac.HMAC:
        """The HMAC state of ``sender``'s key with the run prefix fed (copied per message)."""
        base = self._keyed.get(sender)
        if base is None:
            key = hmac.digest(self._secret, b"archipel sender\0" + sender.encode(), "sha256")
            base = hmac.new(key, self._prefix, hashlib.sha256)
            if len(self._keyed) < 10_000:  # only senders that signed or verified are kept
                self._keyed[sender] = base
        return base.copy()

    def _tag(self, sender: str, key: str, head: bytes, payload: bytes) -> bytes:
        h = self._mac(sender)
        h.update(key.encode())
        h.update(b"\0")
        h.update(head)
        h.update(payload)
        return h.digest()

    def sign(
        self,
        sender: str,
        incarnation: bytes,
        key: str,
        payload: bytes,
        challenge: bytes = NO_CHALLENGE,
    ) -> bytes:
        """The attachment of ``payload`` sent by ``sender`` on ``key``."""
        name = sender.encode()
        head = _HEAD.pack(VERSION, incarnation, challenge, len(name)) + name
        return head + self._tag(sender, key, head, payload)

    def verify(
        self, key: str, payload: bytes, attachment: bytes | None, challenge: bytes | None = None
    ) -> Signed:
        """Check an attachment; the :class:`Signed` it carries, or AuthError. A reply must
        echo the query's ``challenge``."""
        if not attachment or len(attachment) < _HEAD.size + 1 + _TAG:
            raise AuthError("unauthenticated", f"{key}: no authentication tag")
        version, incarnation, chal, n = _HEAD.unpack_from(attachment)
        end = _HEAD.size + n
        if version != VERSION or len(attachment) != end + _TAG:
            raise AuthError("unauthenticated", f"{key}: a malformed authentication tag")
        try:
            sender = attachment[_HEAD.size : end].decode("ascii")
        except UnicodeDecodeError:
            raise AuthError("unauthenticated", f"{key}: a malformed sender") from None
        if not self._seen(attachment, key, payload):
            want = self._tag(sender, key, attachment[:end], payload)
            if not hmac.compare_digest(want, attachment[end:]):
                raise AuthError(
                    "unauthenticated", f"{key}: the tag does not match (sender {sender!r})"
                )
            self._remember(attachment, key, payload)
        if challenge is not None and chal != challenge:
            raise AuthError("unauthenticated", f"{key}: a reply to another query")
        return Signed(sender, incarnation, chal)

    def _seen(self, attachment: bytes, key: str, payload: bytes) -> bool:
        """True when this very attachment was verified for these key and payload bytes."""
        if len(payload) < RECHECK_MIN:
            return False
        with self._lock:
            hit = self._checked.get(attachment)
        return hit is not None and hit[0] == key and hit[1] == payload

    def _remember(self, attachment: bytes, key: str, payload: bytes) -> None:
        if len(payload) < RECHECK_MIN:
            return
        with self._lock:
            if attachment in self._checked:
                return
            self._checked[attachment] = (key, payload)
            self._checked_bytes += len(payload)
            while self._checked_bytes > RECHECK_BYTES:
                _, (_, old) = self._checked.popitem(last=False)
                self._checked_bytes -= len(old)


class ReplayGuard:
    """The last seq seen per (key, sender, incarnation): a message whose seq does not
    increase is a replay. Bounded: the oldest entries are forgotten first."""

    def __init__(self, maxsize: int = 100_000) -> None:
        self.maxsize = maxsize
        self._last: OrderedDict[tuple[str, str, bytes], int] = OrderedDict()

    def fresh(self, key: str, signed: Signed, seq: int) -> bool:
        """True (and remembered) when ``seq`` is newer than the last from this writer."""
        k = (key, signed.sender, signed.incarnation)
        last = self._last.get(k)
        if last is not None and seq <= last:
            return False
        self._last[k] = seq
        self._last.move_to_end(k)
        if len(self._last) > self.maxsize:
            self._last.popitem(last=False)
        return True


def challenge_of(attachment: bytes | None) -> bytes:
    """The challenge a query's attachment carries (none for an unsigned query)."""
    if attachment and len(attachment) >= _HEAD.size:
        return _HEAD.unpack_from(attachment)[2]
    return NO_CHALLENGE


class Signer:
    """One sender's signing identity: the run's :class:`BusAuth`, the sender id and a
    random incarnation of this writer (a restarted sender gets a new one)."""

    def __init__(self, auth: BusAuth, sender: str) -> None:
        self.auth, self.sender = auth, sender
        self.incarnation = secrets.token_bytes(8)

    def sign(self, key: str, payload: bytes, challenge: bytes = NO_CHALLENGE) -> bytes:
        """The attachment of ``payload`` on ``key``."""
        return self.auth.sign(self.sender, self.incarnation, key, payload, challenge)


def resolve_secret(
    path: Path | None, insecure: bool, *, tls: bool, create: bool = False
) -> tuple[bytes | None, str | None]:
    """The run secret a command uses and a note to print (the file it created), from
    ``--secret-file``, :data:`SECRET_ENV` or ``--insecure``. A plain run (no ``tls``)
    without one is refused (InputError) unless ``insecure`` says so."""
    if insecure:
        return None, None
    secret, created = load_secret(path, create=create)
    if secret is None and not tls:
        raise InputError(
            "a plain (non-TLS) run needs its run secret: --secret-file PATH or "
            f"{SECRET_ENV}=<hex> (or --insecure to run without authentication)"
        )
    note = None
    if created:
        note = f"created the run secret in {path} (mode 0600); give it to islands and ctl"
    return secret, note


def run_auth(run: str, secret: bytes | None) -> BusAuth | None:
    """The run's authentication, or None without a secret."""
    return BusAuth(run, secret) if secret is not None else None
