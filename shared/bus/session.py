"""Zenoh sessions for archipel: the config factory, safe open/close, a writer and inboxes.

Everything that touches the zenoh API outside tests lives here, so the pitfalls of
zenoh-python 1.10 are handled once (``docs/zenoh.md`` lists them with the others):

* Exit hang: a session with a callback subscriber keeps a non-daemon Python thread and hangs
  interpreter exit unless closed. ``atexit`` runs too late (after non-daemon threads are
  joined), so :func:`open_session` registers the session with ``threading._register_atexit``,
  which runs before that join, and closes every session still open.
* ``close()`` can raise (``ZError: close operation timed out``) when a BLOCK publisher's peer
  vanished: :func:`close_session` logs and swallows it.
* fork after ``zenoh.open()`` hangs the child: start processes with :func:`mp_context`
  (``spawn``); a fork child that inherited open sessions logs an error at once.
* Early publications can be lost before routes exist: :meth:`BusWriter.wait_matching`.
* Subscriber callbacks only enqueue (:class:`Inbox`, :class:`AliveWatch`); decoding happens in
  ``drain()`` on the caller's thread, and callbacks catch every exception.
"""

from __future__ import annotations

import contextlib
import json
import logging
import multiprocessing
import os
import re
import secrets
import socket
import threading
import time
from collections import Counter, deque
from collections.abc import Callable, Iterable, Iterator, Mapping
from contextlib import contextmanager
from types import MappingProxyType
from typing import Any, NamedTuple

import zenoh

from archipel.shared.bus import codec
from archipel.shared.bus import keys as bus_keys
from archipel.shared.bus.auth import AuthError, BusAuth, ReplayGuard, Signed, Signer, challenge_of
from archipel.shared.bus.schema import DEFAULT_LIMITS, DecodeError, Limits

__all__ = [
    "BLOCK_WAIT_KEY",
    "CLUSTER",
    "INBOX_MAX_BYTES",
    "LOCAL_DEFAULTS",
    "MSGPACK",
    "AliveChange",
    "AliveWatch",
    "BusWriter",
    "Inbox",
    "TokenPresence",
    "close_session",
    "free_tcp_port",
    "is_cluster",
    "local_endpoint",
    "make_config",
    "mp_context",
    "open_session",
    "opened",
    "uses_tls",
    "query",
]

log = logging.getLogger(__name__)

MSGPACK = zenoh.Encoding("application/msgpack")
MODES = ("peer", "client", "router")

# The embedded default: peers on loopback, no multicast scouting (slow in containers, and
# two test runs on one host must not find each other).
LOCAL_DEFAULTS: Mapping[str, Any] = MappingProxyType(
    {"mode": "peer", "multicast": False, "timestamping": True, "host": "127.0.0.1"}
)

BLOCK_WAIT_KEY = "transport/link/tx/queue/congestion_control/block/wait_before_close"

# Sessions that cross machines (a router, a client of one, any endpoint off loopback): a
# silent host is declared gone after 2 s (zenoh's default lease is 10 s; a peer's *own*
# lease decides how fast others notice it), keep-alives every 500 ms, and a lost router or
# connect endpoint is retried after 0.2 s, then at most every 1 s (zenoh: 1 s, then up to
# 4 s). Clients and peers reconnect by themselves (see deploy/README.md); this only makes
# them quick. Loopback runs keep zenoh's defaults.
# A BLOCK publication that finds a link's queue full waits at most half a lease (zenoh:
# 5 s), then that link is closed: a router forwarding to a host that stopped reading
# (unplugged, frozen) does so from the receive task of the sender's link, so a longer wait
# starves the links of live nodes until their own leases expire (zenoh issue #1876).
CLUSTER: Mapping[str, Any] = MappingProxyType(
    {
        "transport/link/tx/lease": 2000,
        "transport/link/tx/keep_alive": 4,
        BLOCK_WAIT_KEY: 1_000_000,  # microseconds
        "connect/retry": {
            "period_init_ms": 200,
            "period_max_ms": 1000,
            "period_increase_factor": 2,
        },
    }
)
_LOOPBACK_HOSTS = ("127.", "localhost", "[::1]")
INBOX_MAX_BYTES = 128 * 2**20  # payload bytes an inbox holds before it drops (queue_full)

# Control gets ahead of bulk data (a stop must not queue behind checkpoints).
_PRIORITY = {"control": zenoh.Priority.DATA_HIGH, "topology": zenoh.Priority.DATA_HIGH}
_CONGESTION = {
    "block": zenoh.CongestionControl.BLOCK,
    "drop": zenoh.CongestionControl.DROP,
}


# -- configuration ---------------------------------------------------------------------------
def local_endpoint(port: int, host: str = LOCAL_DEFAULTS["host"]) -> str:
    """``tcp/<host>:<port>``, the endpoint form zenoh wants."""
    if not 0 <= int(port) <= 65535:
        raise ValueError(f"port {port} out of range")
    return f"tcp/{host}:{int(port)}"


def _endpoints(what: str, values: Iterable[str]) -> list[str]:
    out = list(values) if not isinstance(values, str) else [values]
    for e in out:
        if not isinstance(e, str) or "/" not in e:
            raise ValueError(f"{what} endpoint {e!r} is not of the form proto/address:port")
    return out


def is_cluster(mode: str, endpoints: Iterable[str]) -> bool:
    """True for a router, a client (it talks through a router) and any session with an
    endpoint off this machine's loopback: those get the :data:`CLUSTER` settings."""
    if mode in ("router", "client"):
        return True
    for e in endpoints:
        proto, _, rest = e.partition("/")
        if proto not in ("tcp", "udp", "tls", "quic", "ws"):
            continue  # unixsock-stream, vsock: this machine
        host = rest.split("?", 1)[0].split("#", 1)[0].rsplit(":", 1)[0]
        if not host.startswith(_LOOPBACK_HOSTS):
            return True
    return False


def _json_at(c: zenoh.Config, path: str) -> Any:
    """The value at ``path`` (None when zenoh has none there)."""
    try:
        return json.loads(c.get_json(path))
    except Exception:  # zenoh raises for a path below an unset section
        return None


ZENOH_CONFIG_ENV = "ARCHIPEL_ZENOH_CONFIG"  # a zenoh config file every session starts from


def zenoh_config_file() -> str | None:
    """The zenoh config file of this process (``--zenoh-config`` sets the variable, so the
    island processes a command spawns use the same file), or None."""
    return os.environ.get(ZENOH_CONFIG_ENV) or None


def make_config(
    mode: str = "peer",
    listen: Iterable[str] = (),
    connect: Iterable[str] = (),
    multicast: bool = False,
    lease_ms: int | None = None,
    timestamping: bool = True,
    extra: Mapping[str, Any] | None = None,
    config_file: str | None = None,
    cluster: bool | None = None,
) -> zenoh.Config:
    """A zenoh Config built from keyword settings (the one place configs are made).

    Values go through ``insert_json5(key, json.dumps(value))``: zenoh wants JSON5 *text*.
    ``lease_ms`` sets ``transport/link/tx/lease`` (about 2000 on clusters, so a lost host is
    noticed within ~2 s) and caps the wait of a blocked publication at half of it;
    ``extra`` maps further config paths to JSON-able values.

    ``cluster`` applies :data:`CLUSTER` (short lease, quick reconnection) first, so
    ``lease_ms`` and ``extra`` still win; None decides with :func:`is_cluster`, which keeps
    loopback peers (``archipel run``) on zenoh's defaults.

    ``config_file`` (default: :func:`zenoh_config_file`) is a zenoh JSON5 config to start
    from, for what the keywords do not cover (TLS, authentication, access control): it then
    decides everything but the mode and the endpoints given here, and timestamping, which
    archipel needs on; multicast scouting stays as the file says, and the :data:`CLUSTER`
    settings apply only where the file leaves zenoh's default. ValueError names the file
    when zenoh rejects it.
    """
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    path = config_file if config_file is not None else zenoh_config_file()
    if path:
        if not os.path.isfile(path):
            raise ValueError(f"zenoh config {path}: no such file")
        try:
            c = zenoh.Config.from_file(path)
        except Exception as e:  # zenoh raises its own ZError for a bad file
            raise ValueError(f"zenoh config {path}: {' '.join(str(e).split())[:300]}") from None
    else:
        c = zenoh.Config()
        c.insert_json5("scouting/multicast/enabled", json.dumps(bool(multicast)))
    c.insert_json5("mode", json.dumps(mode))
    listen, connect = _endpoints("listen", listen), _endpoints("connect", connect)
    if cluster if cluster is not None else is_cluster(mode, (*listen, *connect)):
        default = zenoh.Config() if path else None
        for key, value in CLUSTER.items():
            if default is None or _json_at(c, key) == _json_at(default, key):
                c.insert_json5(key, json.dumps(value))
    if listen:
        c.insert_json5("listen/endpoints", json.dumps(listen))
    if connect:
        c.insert_json5("connect/endpoints", json.dumps(connect))
    if lease_ms is not None:
        if int(lease_ms) <= 0:
            raise ValueError(f"lease_ms must be positive, got {lease_ms}")
        c.insert_json5("transport/link/tx/lease", json.dumps(int(lease_ms)))
        half = int(lease_ms) * 500  # a blocked publication never outlasts half a lease
        wait = _json_at(c, BLOCK_WAIT_KEY)
        if wait is None or wait > half:
            c.insert_json5(BLOCK_WAIT_KEY, json.dumps(half))
    c.insert_json5("timestamping/enabled", json.dumps(bool(timestamping)))
    for path, value in (extra or {}).items():
        c.insert_json5(path, json.dumps(value))
    return c


def free_tcp_port(host: str = "127.0.0.1") -> int:
    """A TCP port that was free a moment ago (bind to port 0); for tests and local runs."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def mp_context() -> multiprocessing.context.SpawnContext:
    """The multiprocessing context for anything that opens zenoh: ``spawn``, never fork."""
    return multiprocessing.get_context("spawn")


# -- open / close ----------------------------------------------------------------------------
# Strong references (zenoh.Session cannot be weakly referenced); close_session removes them.
_open_sessions: dict[int, zenoh.Session] = {}
_registry_lock = threading.Lock()
_exit_hook_installed = False


def close_session(session: zenoh.Session) -> None:
    """Close a session, logging instead of raising if zenoh's close times out."""
    try:
        if not session.is_closed():
            session.close()
    except Exception as e:  # ZError("close operation timed out") and the like
        log.warning("zenoh session close failed: %s", e)
    finally:
        with _registry_lock:
            _open_sessions.pop(id(session), None)


def _close_all() -> None:
    """Close every session still open; runs before the interpreter joins its threads."""
    with _registry_lock:
        sessions = list(_open_sessions.values())
    for s in sessions:
        close_session(s)


def _install_exit_hook() -> None:
    global _exit_hook_installed
    if _exit_hook_installed:
        return
    register = getattr(threading, "_register_atexit", None)
    try:
        if register is not None:  # runs before non-daemon threads are joined
            register(_close_all)
        else:  # pragma: no cover - every CPython >= 3.9 has it
            import atexit

            atexit.register(_close_all)
        _exit_hook_installed = True
    except RuntimeError:  # interpreter already shutting down
        pass


def _after_fork_in_child() -> None:
    if _open_sessions:
        log.error(
            "forked with %d zenoh session(s) open: zenoh does not survive fork; "
            "use shared.bus.session.mp_context() (spawn)",
            len(_open_sessions),
        )


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_after_fork_in_child)


def open_session(config: zenoh.Config | None = None) -> zenoh.Session:
    """Open a zenoh session (default: :data:`LOCAL_DEFAULTS`, no endpoints) that is closed
    at interpreter exit if the caller forgets. Prefer ``with opened(cfg) as s:`` or
    :func:`close_session` in a ``finally``."""
    if config is None:
        d = LOCAL_DEFAULTS
        config = make_config(d["mode"], multicast=d["multicast"], timestamping=d["timestamping"])
    session = zenoh.open(config)
    with _registry_lock:
        for k, old in list(_open_sessions.items()):  # forget sessions closed elsewhere
            if old.is_closed():
                del _open_sessions[k]
        _open_sessions[id(session)] = session
        _install_exit_hook()
    return session


@contextmanager
def opened(config: zenoh.Config | None = None) -> Iterator[zenoh.Session]:
    """``with opened(cfg) as session:`` -- :func:`open_session`, then :func:`close_session`
    (which, unlike ``Session.__exit__``, never raises on a close timeout)."""
    session = open_session(config)
    try:
        yield session
    finally:
        close_session(session)


# -- writing ---------------------------------------------------------------------------------
class BusWriter:
    """One sender on the bus: owns its per-sender ``seq`` counter, declares one publisher per
    key with the QoS of :data:`shared.bus.keys.KEYS` (BLOCK for migrants, checkpoints and
    control; DROP for stats), encodes ``application/msgpack`` and stamps each sample with a
    session timestamp (the MCAP recorder's publish_time). With ``auth`` every sample and
    query reply carries its authentication tag in the attachment, and the queries it serves
    are checked (:mod:`shared.bus.auth`). Thread-safe."""

    def __init__(
        self,
        session: zenoh.Session,
        sender: str,
        *,
        limits: Limits | None = None,
        validate: bool = True,
        auth: BusAuth | None = None,
    ) -> None:
        self.session = session
        self.sender = bus_keys.check_name(sender, "sender")
        self.limits = limits
        self.validate = validate
        self.auth = auth
        self.signer = Signer(auth, self.sender) if auth is not None else None
        self._requests = ReplayGuard()
        self._seq = 0
        self._seq_lock = threading.Lock()
        self._pub_lock = threading.Lock()
        self._publishers: dict[str, zenoh.Publisher] = {}
        self._kinds: dict[str, tuple[str, ...]] = {}  # key -> the kinds that travel on it
        self._declared: list[Any] = []

    @property
    def seq(self) -> int:
        """The seq the next message will carry."""
        return self._seq

    def _encode_locked(self, kind: str, body: Mapping[str, Any]) -> tuple[int, bytes]:
        seq = self._seq
        payload = codec.encode(
            kind, self.sender, seq, body, validate=self.validate, limits=self.limits
        )
        self._seq += 1  # only once encoding succeeded: seq has no gaps
        return seq, payload

    def encode(self, kind: str, body: Mapping[str, Any]) -> bytes:
        """Encode with the next sequence number (for query replies and requests)."""
        with self._seq_lock:
            return self._encode_locked(kind, body)[1]

    def publisher(self, key: str) -> zenoh.Publisher:
        """The publisher of a concrete key, declared on first use with the key's QoS."""
        pub = self._publishers.get(key)
        if pub is not None:
            return pub
        match = bus_keys.parse(key)
        if match is None:
            raise ValueError(f"{key!r} is not an archipel key")
        spec = bus_keys.spec(match.kind)
        if spec.use != "put":
            raise ValueError(f"{key!r} is a {spec.use} key, not published")
        with self._pub_lock:
            pub = self._publishers.get(key)
            if pub is None:
                pub = self.session.declare_publisher(
                    key,
                    encoding=MSGPACK,
                    congestion_control=_CONGESTION[spec.congestion],
                    priority=_PRIORITY.get(spec.name, zenoh.Priority.DATA),
                )
                self._publishers[key] = pub
        return pub

    def put(self, key: str, kind: str, body: Mapping[str, Any]) -> int:
        """Publish one message on ``key``; returns the seq it carried. Encoding and
        publication happen under one lock, so this sender's seq order is its wire order."""
        kinds = self._kinds.get(key)
        if kinds is None:  # parsed once per key: an island puts stats every generation
            match = bus_keys.parse(key)
            if match is None:
                raise ValueError(f"{key!r} is not an archipel key")
            kinds = self._kinds[key] = bus_keys.spec(match.kind).kinds
        if kind not in kinds:
            raise ValueError(f"kind {kind!r} does not travel on {key!r}")
        pub = self.publisher(key)
        with self._seq_lock:
            seq, payload = self._encode_locked(kind, body)
            tag = self.signer.sign(key, payload) if self.signer is not None else None
            pub.put(payload, attachment=tag, timestamp=self.session.new_timestamp())
        return seq

    def reply(self, q: zenoh.Query, key: str, kind: str, body: Mapping[str, Any]) -> None:
        """Answer query ``q`` on ``key`` with a message of the next seq, its tag bound to
        the query's challenge."""
        payload = self.encode(kind, body)
        tag = None
        if self.signer is not None:
            tag = self.signer.sign(key, payload, challenge_of(_attachment(q)))
        q.reply(key, payload, encoding=MSGPACK, attachment=tag)

    def check_query(
        self, q: zenoh.Query, request: codec.Message | None, *, required: bool
    ) -> Signed | None:
        """The signature of query ``q`` (None for an unsigned one when not ``required``, or
        without auth); AuthError for a bad one, a request whose envelope names another
        sender, or a replayed request."""
        if self.auth is None:
            return None
        att, key = _attachment(q), str(q.key_expr)
        if att is None and not required:
            return None
        payload = q.payload.to_bytes() if q.payload is not None else b""
        signed = self.auth.verify(key, payload, att)
        if request is not None:
            if request.sender != signed.sender:
                raise AuthError("wrong_sender", f"{request.sender!r} signed as {signed.sender!r}")
            if not self._requests.fresh(key, signed, request.seq):
                raise AuthError("replayed", f"{key}: seq {request.seq} from {signed.sender!r}")
        return signed

    def wait_matching(self, key: str, timeout: float = 5.0) -> bool:
        """Wait until some subscriber matches ``key`` (publications sent before routes
        exist are lost); False on timeout."""
        pub = self.publisher(key)
        deadline = time.monotonic() + timeout
        while not pub.matching_status:
            if time.monotonic() > deadline:
                return False
            time.sleep(0.01)
        return True

    def serve(
        self,
        key: str,
        handler: Callable[[codec.Message | None], tuple[str, Mapping[str, Any]]],
        *,
        expect: str | Iterable[str] | None = None,
        signed: bool = True,
    ) -> zenoh.Queryable:
        """Answer queries on ``key``: ``handler(request)`` gets the decoded request (None for
        an empty query) and returns ``(kind, body)`` to reply with. It runs on zenoh's
        callback thread, so it must be quick and must not block (read a snapshot); a bad
        request, an unauthenticated one (with auth; an empty query only with ``signed``) or a
        handler exception becomes a ``reply_err`` with the reason."""
        match = bus_keys.parse(key)
        if match is None or bus_keys.spec(match.kind).use != "queryable":
            raise ValueError(f"{key!r} is not a queryable archipel key")
        if expect is None:
            kinds = bus_keys.spec(match.kind).kinds
            expect = kinds[:1] if len(kinds) > 1 else ()

        def on_query(q: zenoh.Query) -> None:
            try:
                request = None
                payload = q.payload
                most = (self.limits or DEFAULT_LIMITS).max_payload
                if payload is not None and len(payload) > most:  # refused before it is copied
                    q.reply_err(f"bad request: too_large: {len(payload)} bytes > {most}".encode())
                    return
                if payload is not None and len(raw := payload.to_bytes()):
                    try:
                        request = codec.decode(raw, expect=expect, limits=self.limits)
                    except DecodeError as e:
                        q.reply_err(f"bad request: {e}".encode())
                        return
                try:
                    self.check_query(q, request, required=signed or request is not None)
                except AuthError as e:
                    log.warning("queryable %s: refused a request (%s)", key, e)
                    q.reply_err(f"refused: {e}".encode())
                    return
                kind, body = handler(request)
                self.reply(q, key, kind, body)
            except Exception as e:  # never raise into zenoh
                log.exception("queryable %s failed", key)
                with contextlib.suppress(Exception):
                    q.reply_err(f"{type(e).__name__}: {e}".encode())

        qbl = self.session.declare_queryable(key, on_query)
        self._declared.append(qbl)
        return qbl

    def close(self) -> None:
        """Undeclare the publishers and queryables (the session stays open)."""
        with self._pub_lock:
            entities = [*self._publishers.values(), *self._declared]
            self._publishers.clear()
            self._declared.clear()
        for e in entities:
            try:
                e.undeclare()
            except Exception as exc:
                log.debug("undeclare failed: %s", exc)


def query(
    session: zenoh.Session,
    key: str,
    *,
    request: bytes | None = None,
    expect: str | Iterable[str] | None = None,
    limits: Limits | None = None,
    timeout: float = 2.0,
    all_replies: bool = False,
    signer: Signer | None = None,
) -> list[codec.Message]:
    """Query ``key`` and decode the replies (blocking, so never from a callback).
    Error replies and undecodable replies raise ValueError / DecodeError. zenoh keeps only
    the latest reply per key by default; ``all_replies`` turns that consolidation off (for a
    queryable that answers with several messages on one key). With ``signer`` the query is
    signed with a fresh challenge and only replies signed for it, by the sender their
    envelope names, are kept (others are logged and skipped). Consolidation stays as asked:
    turning it off for every signed query made status queries wait out their whole
    timeout (a 3-generation paper run took 66 s instead of 6 s)."""
    kw = {"consolidation": zenoh.ConsolidationMode.NONE} if all_replies else {}
    challenge = tag = None
    if signer is not None:
        challenge = secrets.token_bytes(8)
        tag = signer.sign(key.split("?", 1)[0], request or b"", challenge)
    replies = session.get(
        key,
        payload=request,
        encoding=MSGPACK if request is not None else None,
        timeout=timeout,
        target=zenoh.QueryTarget.ALL,
        attachment=tag,
        **kw,
    )
    out = []
    for r in replies:
        if r.ok is None:
            err = r.err.payload.to_bytes().decode("utf-8", "replace") if r.err else "?"
            raise ValueError(f"query {key} failed: {err}")
        size, most = len(r.ok.payload), (limits or DEFAULT_LIMITS).max_payload
        if size > most:  # refused before it is copied
            raise DecodeError("too_large", f"reply on {key}: {size} bytes > {most}")
        payload = r.ok.payload.to_bytes()
        if signer is not None:
            try:
                who = signer.auth.verify(str(r.ok.key_expr), payload, _attachment(r.ok), challenge)
            except AuthError as e:
                log.warning("query %s: skipped a reply (%s)", key, e)
                continue
        msg = codec.decode(payload, expect=expect, limits=limits)
        if signer is not None and msg.sender != who.sender:
            log.warning("query %s: skipped a reply of %r signed by %r", key, msg.sender, who.sender)
            continue
        out.append(msg)
    return out


def _attachment(sample: Any) -> bytes | None:
    """The attachment bytes of a sample, query or reply (None when there is none)."""
    att = sample.attachment
    return att.to_bytes() if att is not None else None


# -- receiving -------------------------------------------------------------------------------
class _DropLog:
    """Log a drop reason at WARNING the first time, then at most once per ``interval``
    seconds with the count suppressed meanwhile."""

    def __init__(self, name: str, interval: float) -> None:
        self.name, self.interval = name, interval
        self._last: dict[str, float] = {}
        self._quiet: Counter[str] = Counter()

    def __call__(self, reason: str, detail: str) -> None:
        now = time.monotonic()
        last = self._last.get(reason)
        if last is not None and now - last < self.interval:
            self._quiet[reason] += 1
            return
        self._last[reason] = now
        more = self._quiet.pop(reason, 0)
        suffix = f" ({more} more since the last report)" if more else ""
        log.warning("%s: dropped a message (%s): %s%s", self.name, reason, detail[:300], suffix)


class _Raw(NamedTuple):
    key: str
    payload: bytes
    received_ns: int
    attachment: bytes | None


class Inbox:
    """Messages from subscriptions, queued by callbacks and decoded by :meth:`drain`.

    Pass :attr:`callback` to ``session.declare_subscriber``. The callback only copies the
    payload into a bounded queue and never raises; :meth:`drain` (on the caller's thread)
    decodes, validates against ``expect``/``limits`` (only the body ``fields`` named, if
    given) and checks that the ids in the body match the key (``migrants/<src>/<dst>`` must
    carry that src and dst). With ``auth`` it first checks the tag (``unauthenticated``),
    then that the envelope's sender is the tag's and the key's (``wrong_sender``: the
    coordinator on its keys, the island of the key on an island's) and that its seq
    increases (``replayed``). Every rejected message is counted in :attr:`dropped` by reason
    -- a :data:`shared.bus.schema.REASONS` code, one of those, or ``delete``,
    ``queue_full``, ``callback_error``, ``key_mismatch`` -- and logged, rate-limited. A
    payload over ``limits.max_payload`` is dropped (``too_large``) before it is copied; the
    queue holds at most ``maxsize`` messages and ``max_bytes`` payload bytes.
    """

    def __init__(
        self,
        name: str = "inbox",
        *,
        expect: str | Iterable[str] | None = None,
        limits: Limits | None = None,
        maxsize: int = 10_000,
        max_bytes: int = INBOX_MAX_BYTES,
        check_keys: bool = True,
        log_interval: float = 10.0,
        fields: tuple[str, ...] | None = None,
        auth: BusAuth | None = None,
    ) -> None:
        self.name = name
        self.auth = auth
        self._replays = ReplayGuard()
        self.expect = expect
        self.limits = limits
        self.fields = fields  # validate and keep only these body fields (codec.decode)
        self.maxsize = maxsize
        self.max_bytes = max_bytes
        self.max_payload = (limits or DEFAULT_LIMITS).max_payload
        self.check_keys = check_keys
        self.dropped: Counter[str] = Counter()
        self.received = 0
        self._q: deque[_Raw] = deque()
        self._in_bytes = 0  # payload bytes queued so far (callbacks) and taken (drain)
        self._out_bytes = 0
        self._lock = threading.Lock()
        self._log = _DropLog(name, log_interval)
        self._subs: list[Any] = []

    def subscribe(self, session: zenoh.Session, key_expr: str) -> Inbox:
        """Declare a subscriber on ``key_expr`` that feeds this inbox; returns self."""
        self._subs.append(session.declare_subscriber(key_expr, self.callback))
        return self

    def close(self) -> None:
        """Undeclare the subscribers made by :meth:`subscribe`."""
        subs, self._subs = self._subs, []
        for s in subs:
            try:
                s.undeclare()
            except Exception as e:
                log.debug("undeclare failed: %s", e)

    def drop(self, reason: str, detail: str = "") -> None:
        """Count and log one dropped message."""
        with self._lock:
            self.dropped[reason] += 1
            self._log(reason, detail)

    def callback(self, sample: zenoh.Sample) -> None:
        """The zenoh subscriber callback: enqueue, never block, never raise."""
        try:
            if sample.kind != zenoh.SampleKind.PUT:
                self.drop("delete", str(sample.key_expr))
                return
            size = len(sample.payload)  # zenoh's length: nothing is copied yet
            if size > self.max_payload:
                self.drop("too_large", f"{sample.key_expr}: {size} bytes > {self.max_payload}")
                return
            if len(self._q) >= self.maxsize:
                self.drop("queue_full", f"{self.maxsize} messages waiting")
                return
            if self._in_bytes - self._out_bytes + size > self.max_bytes:
                self.drop("queue_full", f"{self.max_bytes} payload bytes waiting")
                return
            raw = _Raw(
                str(sample.key_expr),
                sample.payload.to_bytes(),
                time.time_ns(),
                _attachment(sample) if self.auth is not None else None,
            )
            self._q.append(raw)
            self._in_bytes += size
        except Exception as e:  # a callback must never raise into zenoh
            with contextlib.suppress(Exception):
                self.drop("callback_error", f"{type(e).__name__}: {e}")

    def __len__(self) -> int:
        return len(self._q)

    def _check_key(self, key: str, msg: codec.Message) -> str | None:
        m = bus_keys.parse(key)
        if m is None:
            return f"{key!r} is not an archipel key"
        spec = bus_keys.spec(m.kind)
        if msg.kind not in spec.kinds:
            return f"{msg.kind} on {key}"
        for name in ("island", "src", "dst"):
            if name in m.fields and name in msg.body and msg.body[name] != m.fields[name]:
                return f"body {name}={msg.body[name]!r} on key {key}"
        return None

    def drain(self, max_items: int | None = None) -> list[codec.Message]:
        """Decode and return the queued messages in arrival order (at most ``max_items``),
        dropping and counting the invalid ones."""
        out: list[codec.Message] = []
        while self._q and (max_items is None or len(out) < max_items):
            raw = self._q.popleft()
            self._out_bytes += len(raw.payload)
            self.received += 1
            signed = None
            if self.auth is not None:
                try:
                    signed = self.auth.verify(raw.key, raw.payload, raw.attachment)
                except AuthError as e:
                    self.drop(e.reason, e.detail)
                    continue
            try:
                msg = codec.decode(
                    raw.payload, expect=self.expect, limits=self.limits, fields=self.fields
                )
            except DecodeError as e:
                self.drop(e.reason, f"{raw.key}: {e.detail}")
                continue
            if signed is not None:
                problem = _sender_problem(raw.key, msg, signed)
                if problem is not None:
                    self.drop("wrong_sender", problem)
                    continue
                if not self._replays.fresh(raw.key, signed, msg.seq):
                    self.drop("replayed", f"{raw.key}: seq {msg.seq} from {msg.sender!r}")
                    continue
            if self.check_keys:
                problem = self._check_key(raw.key, msg)
                if problem is not None:
                    self.drop("key_mismatch", problem)
                    continue
            out.append(msg)
        return out


def _sender_problem(key: str, msg: codec.Message, signed: Signed) -> str | None:
    """Why the sender of an authenticated message may not send it on ``key`` (None if it
    may): the tag's sender must be the envelope's, the coordinator on the coordinator's
    keys, the island of an island's key."""
    if msg.sender != signed.sender:
        return f"{key}: envelope sender {msg.sender!r}, signed by {signed.sender!r}"
    m = bus_keys.parse(key)
    if m is None:
        return None  # check_keys reports it
    who = bus_keys.spec(m.kind).sender
    want = "coordinator" if who == "coordinator" else m.fields.get("island", m.fields.get("src"))
    if want is not None and msg.sender != want:
        return f"{key}: sent by {msg.sender!r}"
    return None


class AliveChange(NamedTuple):
    """A liveliness token appeared (``alive``) or went away: ``kind`` is ``alive_island``
    or ``alive_coordinator`` and ``fields`` the key's fields (``island``)."""

    key: str
    kind: str
    fields: dict[str, str]
    alive: bool
    received_ns: int


class TokenPresence:
    """Whether one liveliness token (say the coordinator's) is visible from this session
    now, kept by a subscriber with history: no query is needed to ask."""

    def __init__(self, session: zenoh.Session, key: str) -> None:
        self._present = threading.Event()
        self._sub = session.liveliness().declare_subscriber(key, self._callback, history=True)

    def _callback(self, sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.PUT:
            self._present.set()
        else:
            self._present.clear()

    @property
    def present(self) -> bool:
        """True while the token is in sight."""
        return self._present.is_set()

    def wait(self, timeout: float) -> bool:
        """Wait up to ``timeout`` seconds for the token; True once it is there."""
        return self._present.wait(timeout)

    def close(self) -> None:
        try:
            self._sub.undeclare()
        except Exception as e:
            log.debug("undeclare failed: %s", e)


class AliveWatch:
    """Liveliness changes under ``archipel/<run>/alive/**``, queued by the callback and
    returned by :meth:`drain` (join on PUT, leave or crash on DELETE)."""

    def __init__(self, session: zenoh.Session, run: str, *, history: bool = True) -> None:
        self._q: deque[AliveChange] = deque()
        self.ignored = 0
        self._sub = session.liveliness().declare_subscriber(
            bus_keys.alive(run), self.callback, history=history
        )

    def callback(self, sample: zenoh.Sample) -> None:
        try:
            key = str(sample.key_expr)
            m = bus_keys.parse(key)
            if m is None or not m.kind.startswith("alive_"):
                self.ignored += 1
                return
            alive = sample.kind == zenoh.SampleKind.PUT
            self._q.append(AliveChange(key, m.kind, m.fields, alive, time.time_ns()))
        except Exception:
            self.ignored += 1

    def drain(self) -> list[AliveChange]:
        out = []
        while self._q:
            out.append(self._q.popleft())
        return out

    def close(self) -> None:
        try:
            self._sub.undeclare()
        except Exception as e:
            log.debug("undeclare failed: %s", e)


def zenoh_error(e: BaseException) -> str:
    """A zenoh error as one line, without the Rust source locations it carries."""
    text = re.sub(r"\s+at /[^\s\]]+", "", str(e)).strip().rstrip(".")
    return " ".join(text.split())[:300]


def wait_connected(session: zenoh.Session, timeout: float) -> bool:
    """True once the session sees a peer or a router (a peer-mode session opens even when
    its connect endpoints are down, and keeps retrying in the background)."""
    deadline = time.monotonic() + timeout
    while True:
        info = session.info
        if list(info.peers_zid()) or list(info.routers_zid()):
            return True
        if time.monotonic() >= deadline:
            return False
        time.sleep(0.02)


def token_alive(session: zenoh.Session, key: str, wait: float) -> bool:
    """Whether some session on the bus holds the liveliness token ``key`` now (a liveliness
    query answered within ``wait`` seconds)."""
    return any(r.ok is not None for r in session.liveliness().get(key, timeout=wait))


def uses_tls(endpoints: Iterable[str], config_file: str | None = None) -> bool:
    """True when the session's endpoints (given, or the zenoh config file's, by default
    :func:`zenoh_config_file`) are TLS or QUIC: the links are encrypted and authenticated."""
    eps = list(endpoints)
    path = config_file if config_file is not None else zenoh_config_file()
    if path and os.path.isfile(path):
        try:
            c = zenoh.Config.from_file(path)
        except Exception:  # make_config reports a bad file
            c = None
        for section in ("listen/endpoints", "connect/endpoints"):
            found = _json_at(c, section) if c is not None else None
            if isinstance(found, list):
                eps += [e for e in found if isinstance(e, str)]
            elif isinstance(found, dict):  # per-mode endpoints
                eps += [e for v in found.values() if isinstance(v, list) for e in v]
    return bool(eps) and all(e.split("/", 1)[0] in ("tls", "quic") for e in eps)
