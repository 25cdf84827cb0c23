"""The MCAP recorder: every message of a run's bus, as received, in one MCAP file.

A :class:`Recorder` subscribes to ``archipel/<run>/**`` (and to the liveliness tokens under
``archipel/<run>/alive/**``) on a zenoh session it is given, and writes:

* one MCAP channel per concrete key, registered on the key's first message, message encoding
  ``msgpack`` (registered in the MCAP spec), schema id 0 (msgpack is self-describing);
* each message's payload bytes unchanged -- a malformed message is kept as evidence and
  counted by the reader, but at most ``invalid_rate`` bytes a second of payloads that are
  not an archipel envelope of a kind their key carries (:func:`codec.check_envelope`, which
  does not decode bodies), one second's worth at once; a payload over
  ``limits.max_payload`` is never copied; both are counted, with their bytes, in the stats
  and the ``archipel.recorder`` metadata -- with ``log_time`` = receive time,
  ``publish_time`` = the sample's zenoh timestamp (the sender's HLC, as unix ns) when present,
  else the receive time, and ``sequence`` = a per-channel counter from 0;
* liveliness changes as small msgpack maps ``{"key", "alive"}`` on a channel of their own,
  :func:`liveliness_topic` (``archipel/<run>/alive``; no protocol key has that exact name);
* a metadata record ``archipel`` (run name, recorder version, host, pid, start time and the
  run configuration as JSON), the scenario file as an attachment, and at close a metadata
  record ``archipel.recorder`` with the counts;
* zstd chunks of about ``chunk_size`` bytes, and a chunk flushed at least every
  ``flush_interval`` seconds, so a killed recorder loses at most about a second of messages;
  the reader (:mod:`shared.log.reader`) salvages the complete chunks of such a file.

Zenoh callbacks only append ``(key, payload, receive ns, timestamp)`` to a bounded deque
(atomic appends, no lock on the fast path; never blocking, never raising); one writer thread
pops and writes, through a quicker message path than mcap's (:class:`_FastWriter`, same
bytes). A full queue (default one million messages or 1 GiB of payload) drops the message and
counts it (``dropped``). :meth:`Recorder.close`
flushes the queue and finishes the file (summary, footer). The library never touches signal
handlers; the standalone command uses :func:`stop_on_signals` / :func:`record_until_signal`.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import signal
import socket
import struct
import threading
import time
import weakref
from collections import Counter, deque
from collections.abc import Callable, Iterable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import IO, Any

import msgpack
import zenoh
from mcap.opcode import Opcode
from mcap.records import MessageIndex
from mcap.well_known import MessageEncoding
from mcap.writer import CompressionType, Writer

from archipel.shared.bus import codec
from archipel.shared.bus import keys as bus_keys
from archipel.shared.bus.auth import AuthError, BusAuth
from archipel.shared.bus.schema import DEFAULT_LIMITS, DecodeError, Limits

__all__ = [
    "DEFAULT_CHUNK_SIZE",
    "DEFAULT_FLUSH_INTERVAL",
    "DEFAULT_INVALID_RATE",
    "DEFAULT_MAX_QUEUE",
    "DEFAULT_MAX_QUEUE_BYTES",
    "LIVELINESS_CHANNEL_TAG",
    "METADATA_NAME",
    "RECORDER_VERSION",
    "Recorder",
    "RecorderStats",
    "liveliness_topic",
    "record_until_signal",
    "stop_on_signals",
]

log = logging.getLogger(__name__)

RECORDER_VERSION = "1"
METADATA_NAME = "archipel"  # the metadata record written at start
CONFIG_METADATA_NAME = "archipel.config"  # a configuration learnt after the start
CLOSE_METADATA_NAME = "archipel.recorder"  # the counts, written at close
LIVELINESS_CHANNEL_TAG = "liveliness"  # channel metadata {"archipel": ...} of the alive channel
DEFAULT_CHUNK_SIZE = 128 * 1024  # bytes of uncompressed records per chunk
DEFAULT_FLUSH_INTERVAL = 1.0  # seconds: the most a killed recorder can lose
DEFAULT_MAX_QUEUE = 1_000_000  # messages waiting for the writer before drops start
DEFAULT_MAX_QUEUE_BYTES = 1 << 30  # payload bytes waiting for the writer before drops start
DEFAULT_INVALID_RATE = 1 << 20  # bytes a second of invalid payloads written, at most
_IDLE_SLEEP = 0.005  # writer thread poll period when the queue is empty
# close() first waits for the bus to be quiet this long (at most SETTLE_MAX_S): zenoh runs
# the callbacks of a session's own publications on its own threads, so what the coordinator
# published just before (its last 'left' events) would otherwise arrive after the close
SETTLE_S = 0.1
SETTLE_MAX_S = 1.0
_BATCH = 4096  # items the writer takes between checks of the flush timer
_MAX_CHANNELS = 65535
_PUT = zenoh.SampleKind.PUT

try:
    _ARCHIPEL_VERSION = version("archipel")
except PackageNotFoundError:  # pragma: no cover - running from a source tree
    _ARCHIPEL_VERSION = "0"
try:
    _MCAP_VERSION = version("mcap")
except PackageNotFoundError:  # pragma: no cover
    _MCAP_VERSION = "?"


def liveliness_topic(run: str) -> str:
    """The MCAP topic of the run's liveliness changes: ``archipel/<run>/alive``."""
    return f"{bus_keys.ROOT}/{bus_keys.check_name(run, 'run name')}/alive"


def _json_text(value: Any) -> str:
    """JSON text of configuration data; anything JSON cannot hold (numpy, paths) becomes
    its ``str`` -- metadata is for people and for rebuilding the run, not a wire format."""

    def default(o: Any) -> Any:
        tolist = getattr(o, "tolist", None)
        return tolist() if callable(tolist) else str(o)

    return json.dumps(value, default=default, sort_keys=True)


_MESSAGE_HEAD = struct.Struct("<BQHIQQ")  # opcode, length, channel, sequence, log, publish


class _FastWriter(Writer):
    """mcap's Writer with a quicker path for chunked messages.

    ``Writer.add_message`` builds a Message record object and writes it field by field
    (several microseconds a message in CPython, most of the writer's cost). :meth:`add_message_fast`
    appends the same bytes with one ``struct.pack`` straight into the chunk being built and
    keeps the same statistics and message index, so the file is byte-for-byte what
    ``add_message`` would write. It touches the private state of mcap 1.6's Writer; when
    that is not there (another mcap version), it falls back to ``add_message``."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        cb = getattr(self, "_Writer__chunk_builder", None)
        parts = ("message_indices", "record_writer", "num_messages", "message_start_time")
        self._fast = (
            cb is not None
            and all(hasattr(cb, a) for a in parts)
            and hasattr(cb.record_writer, "_buffer")
            and hasattr(self, "_Writer__statistics")
            and isinstance(getattr(self, "_Writer__chunk_size", None), int)
            and callable(getattr(self, "_Writer__finalize_chunk", None))
        )
        if self._fast:
            self._cb: Any = cb
            self._st = self._Writer__statistics  # type: ignore[attr-defined]
            self._limit: int = self._Writer__chunk_size  # type: ignore[attr-defined]
            self._finalize = self._Writer__finalize_chunk  # type: ignore[attr-defined]

    def add_message_fast(
        self, channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int
    ) -> None:
        """Exactly ``add_message(channel_id, log_time, data, publish_time, sequence)``."""
        if not self._fast:
            self.add_message(channel_id, log_time, data, publish_time, sequence)
            return
        st, cb = self._st, self._cb
        if st.message_count == 0 or log_time < st.message_start_time:
            st.message_start_time = log_time
        if log_time > st.message_end_time:
            st.message_end_time = log_time
        st.channel_message_counts[channel_id] += 1
        st.message_count += 1
        if cb.num_messages == 0 or log_time < cb.message_start_time:
            cb.message_start_time = log_time
        if log_time > cb.message_end_time:
            cb.message_end_time = log_time
        index = cb.message_indices.get(channel_id)
        if index is None:
            index = cb.message_indices[channel_id] = MessageIndex(channel_id, [])
        buf = cb.record_writer._buffer  # replaced at every chunk end: look it up each time
        index.records.append((log_time, buf.tell()))
        buf.write(
            _MESSAGE_HEAD.pack(
                Opcode.MESSAGE, 22 + len(data), channel_id, sequence, log_time, publish_time
            )
        )
        buf.write(data)
        cb.num_messages += 1
        if buf.tell() > self._limit:
            self._finalize()


@dataclass(frozen=True)
class RecorderStats:
    """What a recorder has done so far. ``channels`` maps each topic to (messages, payload
    bytes) written; ``dropped`` counts messages lost to a full queue or a writer failure;
    ``late`` those zenoh delivered after :meth:`Recorder.close` began (callbacks already under
    way when the subscribers went: after the end of the recording, not lost from it);
    ``unauthenticated`` the samples without a valid tag (with ``auth``: not written);
    ``durable`` is how many messages were in finished, flushed chunks at the last
    flush (what survives a kill); ``error`` is the writer's failure, if any. ``invalid``
    counts the invalid payloads written; ``invalid_dropped`` (and ``invalid_dropped_bytes``,
    ``invalid_dropped_by_key``) those left out: over the size limit, or beyond the rate."""

    path: str
    messages: int
    bytes: int
    channels: dict[str, tuple[int, int]]
    dropped: int
    dropped_by_key: dict[str, int]
    deletes: int
    liveliness: int
    queued: int
    durable: int
    elapsed_s: float
    closed: bool
    error: str | None = None
    late: int = 0
    invalid: int = 0
    invalid_dropped: int = 0
    invalid_dropped_bytes: int = 0
    invalid_dropped_by_key: dict[str, int] = field(default_factory=dict)
    unauthenticated: int = 0

    def as_dict(self) -> dict[str, Any]:
        """Plain data (JSON-able)."""
        d = asdict(self)
        d["channels"] = {k: list(v) for k, v in self.channels.items()}
        return d


@dataclass
class _Control:
    """A writer-thread action queued among the messages (the Writer is not thread-safe)."""

    action: str  # "metadata" or "attachment"
    args: dict[str, Any] = field(default_factory=dict)


_live: weakref.WeakSet[Recorder] = weakref.WeakSet()
_exit_hook_installed = False


def _close_live_recorders() -> None:
    """Interpreter exit: finish every recorder still open (best effort), so a forgotten
    close() still leaves a complete file."""
    for rec in list(_live):
        with contextlib.suppress(Exception):
            rec.close()


def _install_exit_hook() -> None:
    global _exit_hook_installed
    if _exit_hook_installed:
        return
    import atexit

    atexit.register(_close_live_recorders)
    _exit_hook_installed = True


class Recorder:
    """Record ``archipel/<run>/**`` of ``session`` into the MCAP file ``path``.

    ``config`` (the run configuration, ideally ``RunConfig.to_dict()``) goes into the
    ``archipel`` metadata record as JSON; ``scenario_text`` becomes the attachment
    ``scenario_name`` (default ``scenario.toml``). The file is created at once (an existing
    file is an error unless ``overwrite``), so a bad path fails here and not later.
    Subscribing starts recording; :meth:`close` (idempotent, also a context manager exit)
    stops and finishes the file. The session stays the caller's.
    """

    def __init__(
        self,
        session: Any,
        run: str,
        path: str | os.PathLike[str],
        config: Mapping[str, Any] | None = None,
        scenario_text: str | None = None,
        scenario_name: str | None = None,
        *,
        overwrite: bool = False,
        chunk_size: int = DEFAULT_CHUNK_SIZE,
        flush_interval: float = DEFAULT_FLUSH_INTERVAL,
        max_queue: int = DEFAULT_MAX_QUEUE,
        max_queue_bytes: int = DEFAULT_MAX_QUEUE_BYTES,
        liveliness: bool = True,
        compression: str = "zstd",
        limits: Limits | None = None,
        invalid_rate: float = DEFAULT_INVALID_RATE,
        auth: BusAuth | None = None,
    ) -> None:
        self.run = bus_keys.check_name(run, "run name")
        self.auth = auth  # with it, samples without a valid tag are counted, not written
        self._unauthenticated = 0
        self.path = Path(path)
        if chunk_size < 1024:
            raise ValueError(f"chunk_size must be at least 1024 bytes, got {chunk_size}")
        if not flush_interval > 0:
            raise ValueError(f"flush_interval must be positive, got {flush_interval}")
        if max_queue < 1 or max_queue_bytes < 1:
            raise ValueError("max_queue and max_queue_bytes must be positive")
        if not invalid_rate >= 0:
            raise ValueError(f"invalid_rate must be >= 0, got {invalid_rate}")
        comp = {
            "zstd": CompressionType.ZSTD,
            "lz4": CompressionType.LZ4,
            "none": CompressionType.NONE,
        }
        if compression not in comp:
            raise ValueError(f"compression must be one of {sorted(comp)}, got {compression!r}")
        self.flush_interval = float(flush_interval)
        self.max_queue = int(max_queue)
        self.max_queue_bytes = int(max_queue_bytes)
        self.limits = limits or DEFAULT_LIMITS
        self.max_payload = self.limits.max_payload
        self.invalid_rate = float(invalid_rate)
        self._alive_topic = liveliness_topic(self.run)

        # queue: the callbacks append, the writer thread pops (deque ops are atomic); bytes
        # in and out are counted by one side each, so neither needs a lock on the fast path
        self._lock = threading.Lock()  # drop counters and close
        self._queue: deque[Any] = deque()
        self._in_bytes = 0  # callbacks only
        self._out_bytes = 0  # writer thread only
        self._dropped = 0
        self._dropped_by_key: Counter[str] = Counter()
        self._deletes = 0
        self._accepting = True
        self._closing = False  # set by close(): later callbacks are late, not dropped
        self._late = 0
        self._seen_keys: set[str] = set()  # touched by callbacks only (encoding on first use)
        self._invalid = 0  # writer thread
        self._invalid_dropped = 0  # under the lock (callbacks and writer)
        self._invalid_dropped_bytes = 0
        self._invalid_dropped_by_key: Counter[str] = Counter()
        self._kinds: dict[str, tuple[str, ...]] = {}  # writer thread: topic -> kinds on it
        self._allowance = self.invalid_rate  # bytes of invalid payloads that may be written
        self._allowance_t = time.monotonic()

        # writer-thread state
        self._channels: dict[str, int] = {}
        self._sequence: dict[int, int] = {}
        self._chan_stats: dict[str, list[int]] = {}
        self._messages = 0
        self._bytes = 0
        self._liveliness = 0
        self._durable = 0
        self._good = 0  # file size at the last flush that succeeded: whole records up to it
        self._error: str | None = None
        self._stop = threading.Event()
        self._closed = False
        self._close_lock = threading.Lock()
        self._t0 = self._last_rx = time.monotonic()
        self._started_ns = time.time_ns()

        self._file: IO[bytes] = open(self.path, "wb" if overwrite else "xb")  # noqa: SIM115
        try:
            self._writer = _FastWriter(
                self._file,
                chunk_size=int(chunk_size),
                compression=comp[compression],
                enable_crcs=True,
                enable_data_crcs=True,  # DataEnd CRC: a full read proves every byte
            )
            self._writer.start(
                profile="", library=f"archipel-recorder/{RECORDER_VERSION} mcap/{_MCAP_VERSION}"
            )
            meta = {
                "run": self.run,
                "recorder_version": RECORDER_VERSION,
                "archipel_version": _ARCHIPEL_VERSION,
                "host": socket.gethostname(),
                "pid": str(os.getpid()),
                "started_ns": str(self._started_ns),
                "key_expr": bus_keys.all(self.run),
                "liveliness_topic": self._alive_topic,
            }
            if config is not None:
                meta["config"] = _json_text(dict(config))
            if scenario_text is not None:
                meta["scenario_name"] = scenario_name or "scenario.toml"
            self._writer.add_metadata(METADATA_NAME, meta)
            if scenario_text is not None:
                self._write_attachment(scenario_name or "scenario.toml", scenario_text)
            self._file.flush()
            self._good = self._file.tell()
        except BaseException:
            self._file.close()
            raise

        self._thread = threading.Thread(
            target=self._writer_loop, name=f"mcap-recorder-{self.run}", daemon=True
        )
        self._thread.start()
        self._subs: list[Any] = []
        try:
            self._subs.append(session.declare_subscriber(bus_keys.all(self.run), self._on_sample))
            if liveliness:
                self._subs.append(
                    session.liveliness().declare_subscriber(
                        bus_keys.alive(self.run), self._on_liveliness, history=True
                    )
                )
        except BaseException:
            self.close()
            raise
        _live.add(self)
        _install_exit_hook()

    # -- context manager ---------------------------------------------------------------------
    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- zenoh callbacks (zenoh threads: append and return) ----------------------------------
    def _enqueue(self, key: str, item: Any, size: int) -> None:
        if self._closing:
            with self._lock:
                self._late += 1
            return
        if (
            not self._accepting
            or len(self._queue) >= self.max_queue
            or self._in_bytes - self._out_bytes + size > self.max_queue_bytes
        ):
            with self._lock:
                self._dropped += 1
                self._dropped_by_key[key] += 1
            return
        self._queue.append(item)
        self._in_bytes += size
        self._last_rx = time.monotonic()

    def _leave_out(self, key: str, size: int) -> None:
        """Count an invalid payload of ``size`` bytes on ``key`` that is not written."""
        with self._lock:
            self._invalid_dropped += 1
            self._invalid_dropped_bytes += size
            self._invalid_dropped_by_key[key] += 1

    def _valid(self, topic: str, payload: bytes) -> bool:
        """Whether ``payload`` is an archipel message of a kind ``topic`` carries: a valid
        envelope, its body not decoded (writer thread; the receivers validate bodies)."""
        kinds = self._kinds.get(topic)
        if kinds is None:
            m = bus_keys.parse(topic)
            kinds = self._kinds[topic] = bus_keys.spec(m.kind).kinds if m is not None else ()
        if not kinds:
            return False
        try:
            codec.check_envelope(payload, expect=kinds, limits=self.limits)
        except DecodeError:
            return False
        return True

    def _admit_invalid(self, size: int) -> bool:
        """Whether an invalid payload of ``size`` bytes fits the invalid rate now; the
        allowance refills at ``invalid_rate`` bytes a second up to one second's worth."""
        now = time.monotonic()
        rate = self.invalid_rate
        self._allowance = min(rate, self._allowance + (now - self._allowance_t) * rate)
        self._allowance_t = now
        if size > self._allowance:
            return False
        self._allowance -= size
        return True

    def _callback_failed(self) -> None:
        with contextlib.suppress(Exception), self._lock:
            self._dropped += 1
            self._dropped_by_key["<callback error>"] += 1

    def _on_sample(self, sample: Any) -> None:
        """Subscriber callback: copy the payload and times into the queue; never raises."""
        try:
            recv = time.time_ns()
            key = str(sample.key_expr)
            if sample.kind != _PUT:
                self._deletes += 1  # the protocol has no DELETEs; counted, not recorded
                return
            size = len(sample.payload)  # zenoh's length: nothing is copied yet
            if size > self.max_payload:
                self._leave_out(key, size)
                return
            payload = sample.payload.to_bytes()
            if self.auth is not None:
                att = sample.attachment
                try:
                    self.auth.verify(key, payload, att.to_bytes() if att is not None else None)
                except AuthError:
                    self._unauthenticated += 1  # callbacks only: no lock needed
                    return
            enc = None
            if key not in self._seen_keys:
                self._seen_keys.add(key)
                enc = str(sample.encoding)
            self._enqueue(key, (key, payload, recv, sample.timestamp, enc), len(payload))
        except Exception:  # a callback must never raise into zenoh
            self._callback_failed()

    def _on_liveliness(self, sample: Any) -> None:
        """Liveliness callback: a token appeared (PUT) or went away (DELETE)."""
        try:
            recv = time.time_ns()
            key = str(sample.key_expr)
            body = msgpack.packb({"key": key, "alive": sample.kind == _PUT}, use_bin_type=True)
            topic = self._alive_topic
            self._enqueue(topic, (topic, body, recv, sample.timestamp, None), len(body))
        except Exception:  # a callback must never raise into zenoh
            self._callback_failed()

    # -- writer thread -----------------------------------------------------------------------
    def _channel(self, topic: str, encoding: str | None) -> int:
        meta: dict[str, str] = {}
        if topic == self._alive_topic:
            meta["archipel"] = LIVELINESS_CHANNEL_TAG
        elif encoding:
            meta["zenoh_encoding"] = encoding
        cid = self._writer.register_channel(
            topic=topic, message_encoding=MessageEncoding.MessagePack, schema_id=0, metadata=meta
        )
        self._channels[topic] = cid
        self._sequence[cid] = 0
        self._chan_stats[topic] = [0, 0]
        return cid

    def _write_attachment(self, name: str, text: str | bytes, media_type: str = "") -> None:
        data = text.encode("utf-8") if isinstance(text, str) else bytes(text)
        if not media_type:
            media_type = "application/toml" if name.endswith(".toml") else "text/plain"
        now = time.time_ns()
        self._writer.add_attachment(
            create_time=0, log_time=now, name=name, media_type=media_type, data=data
        )

    def _write_batch(self, queue: deque[Any], limit: int) -> int:
        """Write up to ``limit`` queued items; returns how many were taken."""
        w = self._writer
        add = w.add_message_fast
        channels, sequence, chan_stats = self._channels, self._sequence, self._chan_stats
        alive_topic = self._alive_topic
        popleft = queue.popleft
        taken = n = nbytes = left_out = 0
        while taken < limit:
            try:
                item = popleft()
            except IndexError:
                break
            taken += 1
            if type(item) is _Control:
                self._do_control(item)
                continue
            topic, payload, recv, ts, enc = item
            size = len(payload)
            if topic != alive_topic and not self._valid(topic, payload):
                if not self._admit_invalid(size):
                    self._leave_out(topic, size)
                    left_out += size
                    continue
                self._invalid += 1
            nbytes += size
            cid = channels.get(topic)
            if cid is None:
                if len(channels) >= _MAX_CHANNELS:  # MCAP channel ids are 16-bit
                    with self._lock:
                        self._dropped += 1
                        self._dropped_by_key["<too many channels>"] += 1
                    continue
                cid = self._channel(topic, enc)
            pub = recv
            if ts is not None:
                try:
                    pub = ts.get_time_as_ntp64().as_nanos()
                except Exception:
                    pub = recv
            seq = sequence[cid]
            sequence[cid] = (seq + 1) & 0xFFFFFFFF  # MCAP sequence numbers are 32-bit
            add(cid, recv, payload, pub, seq)
            st = chan_stats[topic]
            st[0] += 1
            st[1] += size
            n += 1
            if topic == alive_topic:
                self._liveliness += 1
        self._out_bytes += nbytes + left_out
        self._messages += n
        self._bytes += nbytes
        return taken

    def _do_control(self, c: _Control) -> None:
        if c.action == "metadata":
            self._writer.add_metadata(c.args["name"], c.args["data"])
        elif c.action == "attachment":
            self._write_attachment(c.args["name"], c.args["data"], c.args.get("media_type", ""))

    def _writer_loop(self) -> None:
        last_flush = time.monotonic()
        unflushed = False
        queue = self._queue
        try:
            while True:
                stopping = self._stop.is_set()  # read before draining: nothing is left behind
                taken = self._write_batch(queue, _BATCH) if queue else 0
                if taken:
                    self._file.flush()  # completed chunks reach the kernel at once
                    self._good = self._file.tell()
                    unflushed = True
                now = time.monotonic()
                if unflushed and now - last_flush >= self.flush_interval:
                    self._writer.flush()  # finish the open chunk: what a kill can lose
                    self._file.flush()
                    self._good = self._file.tell()
                    self._durable = self._messages
                    last_flush, unflushed = now, False
                if stopping and not taken and not queue:
                    return
                if not taken:
                    self._stop.wait(_IDLE_SLEEP)
        except Exception as e:  # disk full, closed file...: stop accepting, report at close
            self._error = f"{type(e).__name__}: {e}"
            log.error(
                "recorder %s: writing %s failed: %s; recording stopped (the file is readable "
                "up to its last whole chunk)",
                self.run,
                self.path,
                self._error,
            )
            self._accepting = False
            with self._lock:
                self._dropped += len(queue)
            queue.clear()

    # -- public ------------------------------------------------------------------------------
    def add_metadata(self, name: str, data: Mapping[str, Any]) -> None:
        """Queue an MCAP metadata record (values become strings; maps and lists JSON)."""
        flat = {str(k): v if isinstance(v, str) else _json_text(v) for k, v in data.items()}
        self._enqueue("<metadata>", _Control("metadata", {"name": name, "data": flat}), 0)

    def add_config(
        self,
        config: Mapping[str, Any] | None,
        scenario_text: str | None = None,
        scenario_name: str | None = None,
    ) -> None:
        """Record a run configuration (and scenario) learnt after the start, e.g. from the
        coordinator's ``config`` queryable: metadata ``archipel.config`` plus an attachment."""
        meta: dict[str, Any] = {"run": self.run}
        if config is not None:
            meta["config"] = _json_text(dict(config))
        if scenario_text is not None:
            meta["scenario_name"] = scenario_name or "scenario.toml"
            args = {"name": scenario_name or "scenario.toml", "data": scenario_text}
            self._enqueue("<attachment>", _Control("attachment", args), len(scenario_text))
        self.add_metadata(CONFIG_METADATA_NAME, meta)

    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def error(self) -> str | None:
        """The writer thread's failure, if any (the file is then incomplete)."""
        return self._error

    def stats(self) -> RecorderStats:
        """A snapshot of the counts (cheap; safe from any thread)."""
        chans = {k: (v[0], v[1]) for k, v in dict(self._chan_stats).items()}
        with self._lock:
            dropped, by_key = self._dropped, dict(self._dropped_by_key)
            invalid_dropped = self._invalid_dropped
            invalid_dropped_bytes = self._invalid_dropped_bytes
            invalid_by_key = dict(self._invalid_dropped_by_key)
        queued = len(self._queue)
        return RecorderStats(
            path=str(self.path),
            messages=self._messages,
            bytes=self._bytes,
            channels=chans,
            dropped=dropped,
            dropped_by_key=by_key,
            deletes=self._deletes,
            liveliness=self._liveliness,
            queued=queued,
            durable=self._durable,
            elapsed_s=time.monotonic() - self._t0,
            closed=self._closed,
            error=self._error,
            late=self._late,
            invalid=self._invalid,
            invalid_dropped=invalid_dropped,
            invalid_dropped_bytes=invalid_dropped_bytes,
            invalid_dropped_by_key=invalid_by_key,
            unauthenticated=self._unauthenticated,
        )

    def close(self) -> RecorderStats:
        """Stop recording and finish the file: once the bus has been quiet SETTLE_S (at
        most SETTLE_MAX_S), undeclare the subscribers, write what is queued, add the
        ``archipel.recorder`` counts, write summary and footer, fsync and close. Idempotent;
        never raises for a writer failure (see :attr:`error`)."""
        with self._close_lock:
            if self._closed:
                return self.stats()
            deadline = time.monotonic() + SETTLE_MAX_S
            while time.monotonic() - self._last_rx < SETTLE_S and time.monotonic() < deadline:
                time.sleep(0.01)
            for sub in getattr(self, "_subs", []):
                try:
                    sub.undeclare()
                except Exception as e:
                    log.debug("undeclare failed: %s", e)
            self._subs = []
            self._stop.set()
            self._thread.join()
            self._closing = True  # later callbacks count as late
            if self._error is None:
                try:
                    while self._queue:  # a callback that raced the undeclare
                        self._write_batch(self._queue, _BATCH)
                    st = self.stats()
                    self._writer.add_metadata(
                        CLOSE_METADATA_NAME,
                        {
                            "messages": str(st.messages),
                            "bytes": str(st.bytes),
                            "channels": str(len(st.channels)),
                            "dropped": str(st.dropped),
                            "deletes": str(st.deletes),
                            "liveliness": str(st.liveliness),
                            "invalid": str(st.invalid),
                            "invalid_dropped": str(st.invalid_dropped),
                            "invalid_dropped_bytes": str(st.invalid_dropped_bytes),
                            "unauthenticated": str(st.unauthenticated),
                            "stopped_ns": str(time.time_ns()),
                        },
                    )
                    self._writer.finish()
                    self._durable = self._messages
                    self._file.flush()
                    os.fsync(self._file.fileno())
                except Exception as e:
                    self._error = f"{type(e).__name__}: {e}"
                    log.error("recorder %s: finishing %s failed: %s", self.run, self.path, e)
            with contextlib.suppress(Exception):
                self._file.close()
            if self._error is not None:  # cut what a failed write left after the last record
                with contextlib.suppress(OSError):
                    os.truncate(self.path, self._good)
            self._closed = True
            _live.discard(self)
            return self.stats()

    def run_until(
        self,
        stop: threading.Event,
        duration: float | None = None,
        progress: Callable[[RecorderStats], None] | None = None,
        progress_every: float = 1.0,
    ) -> RecorderStats:
        """Record until ``stop`` is set (or ``duration`` seconds pass), calling ``progress``
        every ``progress_every`` seconds, then :meth:`close`; returns the final stats."""
        deadline = None if duration is None else time.monotonic() + duration
        try:
            while not stop.is_set():
                wait = progress_every
                if deadline is not None:
                    left = deadline - time.monotonic()
                    if left <= 0:
                        break
                    wait = min(wait, left)
                if stop.wait(wait):
                    break
                if progress is not None:
                    progress(self.stats())
        finally:
            final = self.close()
        return final


@contextmanager
def stop_on_signals(
    signals: Iterable[int] = (signal.SIGINT, signal.SIGTERM),
) -> Iterator[threading.Event]:
    """``with stop_on_signals() as stop:`` -- handlers that only set ``stop`` (so the main
    thread finishes the file itself, outside the handler); the previous handlers come back
    on exit. Main thread only (Python's rule for signal handlers). For commands, not
    libraries."""
    stop = threading.Event()

    def handler(signum: int, frame: Any) -> None:
        stop.set()

    previous = {}
    try:
        for s in signals:
            previous[s] = signal.signal(s, handler)
        yield stop
    finally:
        for s, h in previous.items():
            signal.signal(s, h)


def record_until_signal(
    recorder: Recorder,
    duration: float | None = None,
    progress: Callable[[RecorderStats], None] | None = None,
) -> RecorderStats:
    """Record until SIGINT/SIGTERM (or ``duration``), then finish the file; the standalone
    recorder's main loop."""
    with stop_on_signals() as stop:
        return recorder.run_until(stop, duration, progress)
