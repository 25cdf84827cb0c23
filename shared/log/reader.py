"""Reading recorded runs: a validating MCAP scan that salvages unfinished files, and a JSON
mirror for viewers that cannot decode msgpack (the run's summary is
``coordinator/summary.py``).

One scanner serves every file. It reads the file front to back with mcap's
:class:`~mcap.stream_reader.StreamReader` (``emit_chunks=True, validate_crcs=True``, which
checks the data-section CRC at DataEnd; a subclass also refuses unknown opcodes instead of
skipping them) and takes each chunk on its own: decompress, check the chunk CRC, split it
into records (what ``mcap.stream_reader.breakup_chunk(chunk, validate_crc=True)`` does, with
one ``struct`` call per message instead of a read per field), all or nothing. So:

* a finished file gets a *full* validation: every chunk's CRC, the data-section CRC in the
  DataEnd record (the recorder writes it), each attachment's CRC, the summary-section CRC in
  the footer (checked here; mcap's readers skip it), the closing magic, and the message count
  of the Statistics record against the messages read;
* an unfinished file (a killed recorder: no footer) or a damaged one is *salvaged*: every
  complete, intact chunk before the first truncated or corrupt record is kept, the scan stops
  there, and the :class:`Log` says so (``salvaged``, ``stopped_at`` = the byte offset where
  the intact part ends, ``problem`` and a one-line ``note``). With ``strict=True`` the same
  sentence is raised as :class:`LogError`.

Nothing but :class:`LogError` ever leaves :func:`read_log` for a bad file: a file that is not
MCAP, or ends before its header, cannot be salvaged at all and raises it.
"""

from __future__ import annotations

import base64
import io
import json
import math
import os
import struct
import zlib
from collections import defaultdict
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import msgpack
import numpy as np
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import EndOfFile, InvalidMagic, RecordLengthLimitExceeded
from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Message,
    MessageIndex,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)
from mcap.stream_reader import CRCValidationError, StreamReader
from mcap.well_known import MessageEncoding
from mcap.writer import CompressionType, Writer

from archipel.shared.bus import codec
from archipel.shared.bus import keys as bus_keys
from archipel.shared.bus.schema import DecodeError, Limits

__all__ = [
    "MAGIC",
    "Log",
    "LogAttachment",
    "LogChannel",
    "LogError",
    "Record",
    "export_json",
    "jsonable",
    "read_log",
]

MAGIC = b"\x89MCAP0\r\n"
MAX_CHUNK_BYTES = 1 << 30  # an uncompressed chunk larger than this is taken as corrupt
_FOOTER_CRC_SPAN = 1 + 8 + 8 + 8  # opcode, length, summary_start, summary_offset_start
_LIVELINESS = "liveliness"  # the recorder's channel metadata {"archipel": "liveliness"}


class LogError(Exception):
    """A log that cannot be read (or, with ``strict``, not read completely); the message
    is one line naming the file, what is wrong and where."""


@dataclass(frozen=True)
class LogChannel:
    """One MCAP channel: ``kind`` is the protocol key name (``stats``, ``migrants``...),
    ``liveliness`` for the recorder's alive channel, or ``other``."""

    id: int
    topic: str
    message_encoding: str
    metadata: dict[str, str]
    kind: str


@dataclass(frozen=True)
class LogAttachment:
    """An attachment record (the scenario file, for instance)."""

    name: str
    media_type: str
    create_time: int
    log_time: int
    data: bytes

    @property
    def text(self) -> str:
        """The data as UTF-8 text (undecodable bytes replaced)."""
        return self.data.decode("utf-8", "replace")


@dataclass(frozen=True)
class Record:
    """One recorded message. ``message`` is the decoded :class:`~shared.bus.codec.Message`
    when the payload is a valid protocol message, else None with ``error`` saying why (the
    :class:`~shared.bus.DecodeError` text; ``reason`` is its code). Liveliness changes
    carry ``liveliness`` = ``{"key": ..., "alive": bool}`` instead."""

    topic: str
    kind: str
    channel_id: int
    sequence: int
    log_time: int
    publish_time: int
    data: bytes
    message: codec.Message | None = None
    error: str | None = None
    reason: str | None = None
    liveliness: dict[str, Any] | None = None


def _channel_kind(topic: str, metadata: Mapping[str, str]) -> str:
    if metadata.get("archipel") == _LIVELINESS:
        return _LIVELINESS
    m = bus_keys.parse(topic)
    return m.kind if m is not None else "other"


class _UnknownRecord(Exception):
    """A record with an opcode this reader does not know."""


class _StrictStreamReader(StreamReader):
    """mcap's StreamReader, except that an unknown opcode is an error instead of being
    skipped: archipel files never hold one, so it means a damaged byte, and skipping it
    would silently step over a chunk. (Overrides the private ``_read_record`` of mcap
    1.6; if a later mcap renames it, unknown records are skipped again and the damage is
    still caught by the data-section CRC.)"""

    def _read_record(self, opcode: int, length: int) -> Any:
        stream = getattr(self, "_stream", None)
        if opcode == Opcode.MESSAGE_INDEX and isinstance(stream, ReadDataStream):
            # only the channel id is used: skip parsing one entry per message (the bytes
            # still go through the stream, so the data-section CRC covers them)
            raw = stream.read(length)
            if len(raw) < 6:
                raise EndOfFile()
            return MessageIndex(_U16.unpack_from(raw)[0], [])
        rec = super()._read_record(opcode, length)
        if rec is None:
            raise _UnknownRecord(f"unknown record type {opcode:#04x} ({length} bytes)")
        return rec


_U16 = struct.Struct("<H")
_RECORD_HEAD = struct.Struct("<BQ")  # opcode, length
_MESSAGE_FIELDS = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time


def _decompress(chunk: Chunk) -> bytes:
    """The chunk's records, decompressed and checked against its CRC (raises _Corrupt)."""
    if chunk.compression == "zstd":
        data = zstandard.decompress(chunk.data, chunk.uncompressed_size)
    elif chunk.compression == "lz4":
        import lz4.frame

        data = lz4.frame.decompress(chunk.data)
    elif chunk.compression == "":
        data = bytes(chunk.data)
    else:
        raise _Corrupt(f"unknown compression {chunk.compression[:20]!r}")
    if len(data) != chunk.uncompressed_size:
        raise _Corrupt(f"{len(data)} bytes, the header says {chunk.uncompressed_size}")
    if chunk.uncompressed_crc != 0 and zlib.crc32(data) != chunk.uncompressed_crc:
        raise _CRC()
    return data


def _split_chunk(data: bytes) -> list[Any]:
    """The Schema, Channel and Message records of a decompressed chunk. Messages are parsed
    with one ``struct`` call each (mcap's ``breakup_chunk`` reads them field by field, which
    dominated reading time); anything malformed raises _Corrupt."""
    out: list[Any] = []
    pos, end = 0, len(data)
    while pos < end:
        if end - pos < 9:
            raise _Corrupt(f"{end - pos} stray bytes at the end")
        op, length = _RECORD_HEAD.unpack_from(data, pos)
        pos += 9
        stop = pos + length
        if stop > end:
            raise _Corrupt(f"a record of {length} bytes runs past the end")
        if op == Opcode.MESSAGE:
            if length < 22:
                raise _Corrupt(f"a message record of {length} bytes")
            cid, seq, log_time, pub_time = _MESSAGE_FIELDS.unpack_from(data, pos)
            out.append(Message(cid, log_time, data[pos + 22 : stop], pub_time, seq))
        elif op in (Opcode.CHANNEL, Opcode.SCHEMA):
            stream = ReadDataStream(io.BytesIO(data[pos:stop]))
            out.append((Channel if op == Opcode.CHANNEL else Schema).read(stream))
        else:
            raise _Corrupt(f"a record of type {op:#04x} inside a chunk")
        pos = stop
    return out


_DATA_ONLY = (Chunk, Message, MessageIndex, Attachment, Metadata)
_SUMMARY_ONLY = (Statistics, ChunkIndex, AttachmentIndex, MetadataIndex, SummaryOffset, Footer)


class _Scan:
    """One pass over a file: yields ``(what, record)`` events for headers, channels,
    messages, metadata and attachments of intact parts, and leaves the verdict in its
    attributes (``complete``, ``problem``, ``stopped_at``...). Raises only LogError, and
    only for files with nothing to salvage."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.name = path.name
        self.size = 0
        self.complete = False
        self.problem: str | None = None
        self.stopped_at: int | None = None
        self.messages = 0
        self.chunks = 0
        self.unchecked_chunks = 0  # chunks written without a CRC
        self.data_crc_checked = False
        self.summary_crc_checked = False
        self.channels: dict[int, Channel] = {}

    # ------------------------------------------------------------------------------------
    def _stop(self, at: int, problem: str) -> None:
        self.stopped_at = at
        self.problem = problem

    def _fatal(self, what: str) -> LogError:
        return LogError(f"{self.name}: {what}")

    def events(self) -> Iterator[tuple[str, Any]]:
        try:
            self.size = os.path.getsize(self.path)
            f = open(self.path, "rb")  # noqa: SIM115 - closed in the finally below
        except OSError as e:
            raise LogError(f"{self.name}: cannot open: {e.strerror or e}") from None
        try:
            g = open(self.path, "rb")  # noqa: SIM115 - random access for CRC checks
        except OSError as e:
            f.close()
            raise LogError(f"{self.name}: cannot open: {e.strerror or e}") from None
        try:
            yield from self._events(f, g)
        finally:
            f.close()
            g.close()

    def _events(self, f: IO[bytes], g: IO[bytes]) -> Iterator[tuple[str, Any]]:
        if self.size == 0:
            raise self._fatal("empty file (0 bytes)")
        head = f.read(len(MAGIC))
        if head != MAGIC[: len(head)]:
            raise self._fatal("not an MCAP file (bad magic)")
        if len(head) < len(MAGIC):
            raise self._fatal(f"truncated at byte {len(head)}, inside the magic: nothing to read")
        f.seek(self.size - len(MAGIC))
        finished = self.size >= 2 * len(MAGIC) and f.read(len(MAGIC)) == MAGIC
        f.seek(0)
        reader = _StrictStreamReader(
            f, emit_chunks=True, validate_crcs=True, record_size_limit=self.size
        )
        records = iter(reader.records)
        pos = len(MAGIC)
        header = False
        footer: Footer | None = None
        data_end = False
        stats: Statistics | None = None
        last_chunk_channels: set[int] = set()
        while True:
            start = pos
            try:
                rec = next(records)
            except StopIteration:
                break
            except CRCValidationError as e:
                if isinstance(e.record, DataEnd):
                    self._stop(
                        start,
                        f"the data section fails its CRC check (DataEnd at byte {start}): "
                        "a record outside the chunks is corrupt",
                    )
                else:
                    self._stop(start, f"{type(e.record).__name__} at byte {start} fails its CRC")
                break
            except InvalidMagic:
                self._stop(start, f"bad closing magic at byte {start}")
                break
            except (EndOfFile, struct.error, RecordLengthLimitExceeded):
                # a record that runs past the end: cut short (an unfinished or truncated
                # file), or a damaged length in a file that was finished (it ends with the
                # closing magic)
                if start == self.size and footer is None:
                    self._stop(start, "no footer: the recording was not finished")
                elif footer is not None:
                    self._stop(start, f"truncated at byte {start}, inside the closing magic")
                elif finished:
                    self._stop(
                        start,
                        f"the record at byte {start} runs past the end of the file: "
                        "a corrupt length (the file has its closing magic)",
                    )
                else:
                    self._stop(
                        start,
                        f"truncated: the record at byte {start} is incomplete "
                        f"(the file ends at byte {self.size})",
                    )
                break
            except _UnknownRecord as e:
                self._stop(start, f"{e} at byte {start} (corrupt)")
                break
            except Exception as e:  # garbage fields: bad UTF-8, odd lengths, ...
                self._stop(start, f"unreadable record at byte {start} ({type(e).__name__}: {e})")
                break
            pos = f.tell()
            if not header:
                if not isinstance(rec, Header):
                    raise self._fatal(f"no header record at byte {start}: not a valid MCAP file")
                header = True
                yield "header", rec
                continue
            # record order: data section, DataEnd, summary, footer; message indexes follow
            # their chunk and name its channels (a damaged opcode can mimic a record type)
            misplaced = isinstance(rec, _DATA_ONLY) if data_end else isinstance(rec, _SUMMARY_ONLY)
            if isinstance(rec, MessageIndex) and rec.channel_id not in last_chunk_channels:
                misplaced = True
            if misplaced:
                what = type(rec).__name__
                self._stop(start, f"unexpected {what} record at byte {start} (corrupt)")
                break
            if not isinstance(rec, MessageIndex):
                last_chunk_channels = set()
            if isinstance(rec, Chunk):
                problem = None
                try:
                    items = self._chunk_records(rec, start)
                except _Corrupt as e:
                    items, problem = [], str(e)
                if problem is not None:
                    self._stop(start, problem)
                    break
                self.chunks += 1
                for what, item in items:
                    if what == "message":
                        self.messages += 1
                        last_chunk_channels.add(item.channel_id)
                    yield what, item
            elif isinstance(rec, Channel):
                if rec.id not in self.channels:
                    self.channels[rec.id] = rec
                    yield "channel", rec
            elif isinstance(rec, Message):
                if rec.channel_id not in self.channels:
                    where = f"message at byte {start}"
                    self._stop(start, f"{where} on unknown channel {rec.channel_id}")
                    break
                self.messages += 1
                yield "message", rec
            elif isinstance(rec, Metadata):
                yield "metadata", rec
            elif isinstance(rec, Attachment):
                bad = self._attachment_crc_problem(rec, start, g)
                if bad:
                    self._stop(start, bad)
                    break
                yield "attachment", rec
            elif isinstance(rec, DataEnd):
                data_end = True
                self.data_crc_checked = rec.data_section_crc != 0
            elif isinstance(rec, Statistics):
                stats = rec
            elif isinstance(rec, Footer):
                footer = rec
                bad = self._summary_crc_problem(rec, start, g)
                if bad:
                    self._stop(start, bad)
                    break
        if not header:  # the stream ended (or broke) before the header was complete
            raise self._fatal(
                f"truncated or corrupt before the end of the header (byte {self.stopped_at}): "
                "nothing to read"
            )
        if self.problem is None:
            if footer is None or not data_end:
                self._stop(pos, "no DataEnd/footer record")
            elif f.tell() != self.size:
                self._stop(f.tell(), f"{self.size - f.tell()} bytes after the closing magic")
            elif stats is not None and stats.message_count != self.messages:
                self._stop(
                    pos,
                    f"the statistics record counts {stats.message_count} messages, "
                    f"{self.messages} were read",
                )
            else:
                self.complete = True

    def _chunk_records(self, chunk: Chunk, start: int) -> list[tuple[str, Any]]:
        if chunk.uncompressed_size > MAX_CHUNK_BYTES:
            raise _Corrupt(
                f"the chunk at byte {start} claims {chunk.uncompressed_size} bytes (corrupt)"
            )
        try:
            inner = _split_chunk(_decompress(chunk))
        except _CRC:
            raise _Corrupt(f"the chunk at byte {start} fails its CRC check (corrupt)") from None
        except Exception as e:
            raise _Corrupt(
                f"the chunk at byte {start} cannot be read ({type(e).__name__}: {e})"[:300]
            ) from None
        if chunk.uncompressed_crc == 0:
            self.unchecked_chunks += 1
        out: list[tuple[str, Any]] = []
        new: dict[int, Channel] = {}
        for r in inner:  # all or nothing: commit the chunk only once every record is sound
            if isinstance(r, Channel):
                if r.id not in self.channels and r.id not in new:
                    new[r.id] = r
                    out.append(("channel", r))
            elif isinstance(r, Message):
                if r.channel_id not in self.channels and r.channel_id not in new:
                    raise _Corrupt(
                        f"the chunk at byte {start} has a message on unknown channel "
                        f"{r.channel_id} (corrupt)"
                    )
                out.append(("message", r))
        self.channels.update(new)
        return out

    @staticmethod
    def _attachment_crc_problem(att: Attachment, start: int, g: IO[bytes]) -> str | None:
        # layout after opcode+length: log_time, create_time, name, media_type, data, crc
        n = 8 + 8 + 4 + len(att.name.encode()) + 4 + len(att.media_type.encode()) + 8
        n += len(att.data)
        g.seek(start + 9)
        body = g.read(n + 4)
        if len(body) != n + 4:
            return f"the attachment at byte {start} is truncated"
        (crc,) = struct.unpack_from("<I", body, n)
        if crc != 0 and zlib.crc32(body[:n]) != crc:
            return f"the attachment {att.name!r} at byte {start} fails its CRC check (corrupt)"
        return None

    def _summary_crc_problem(self, footer: Footer, start: int, g: IO[bytes]) -> str | None:
        if footer.summary_crc == 0:
            return None
        begin = footer.summary_start or start
        if not 0 < begin <= start:
            return f"the footer at byte {start} points outside the file (corrupt)"
        g.seek(begin)
        data = g.read(start + _FOOTER_CRC_SPAN - begin)
        if zlib.crc32(data) != footer.summary_crc:
            return f"the summary section fails its CRC check (footer at byte {start})"
        self.summary_crc_checked = True
        return None


class _Corrupt(Exception):
    """A chunk that cannot be used (internal to the scanner)."""


class _CRC(_Corrupt):
    """A chunk whose records do not match its CRC."""


class Log:
    """A recorded run, as found by one validating scan (see :func:`read_log`).

    ``complete`` is True for a finished file that passed every check; otherwise
    ``salvaged`` is True, ``stopped_at`` is the offset where the intact part ends,
    ``problem`` says why and ``note`` is the one-line report. ``metadata`` maps each
    metadata record's name to its map (the last one wins), ``channels`` maps channel ids to
    :class:`LogChannel`, ``counts`` maps topics to (messages, payload bytes).
    :meth:`records` iterates the messages again, in file order, decoded.
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        self.size = 0
        self.library = ""
        self.profile = ""
        self.metadata: dict[str, dict[str, str]] = {}
        self.attachments: list[LogAttachment] = []
        self.channels: dict[int, LogChannel] = {}
        self.counts: dict[str, tuple[int, int]] = {}
        self.message_count = 0
        self.bytes = 0
        self.start_time: int | None = None
        self.end_time: int | None = None
        self.chunks = 0
        self.complete = False
        self.problem: str | None = None
        self.stopped_at: int | None = None
        self.crc_checks: dict[str, bool] = {}

    @property
    def salvaged(self) -> bool:
        """True when the file was not read completely (unfinished, truncated or damaged)."""
        return not self.complete

    @property
    def note(self) -> str | None:
        """The one-line report for an incomplete read, e.g. ``bus.mcap: truncated: the
        record at byte 81234 is incomplete (the file ends at byte 90000); kept 5123 messages
        (40 chunks), up to byte 81234 (salvaged)``; None for a complete file."""
        if self.complete:
            return None
        return (
            f"{self.path.name}: {self.problem}; kept {self.message_count} messages "
            f"({self.chunks} chunks), up to byte {self.stopped_at} (salvaged)"
        )

    @property
    def run(self) -> str | None:
        """The run name: from the ``archipel`` metadata, else from the topics."""
        for name in ("archipel", "archipel.config"):
            run = self.metadata.get(name, {}).get("run")
            if run:
                return run
        for ch in self.channels.values():
            parts = ch.topic.split("/")
            if len(parts) > 2 and parts[0] == bus_keys.ROOT:
                return parts[1]
        return None

    @property
    def config(self) -> dict[str, Any] | None:
        """The run configuration recorded as metadata (``archipel.config`` wins over the
        start record), or None."""
        for name in ("archipel.config", "archipel"):
            text = self.metadata.get(name, {}).get("config")
            if text:
                try:
                    value = json.loads(text)
                except ValueError:
                    continue
                if isinstance(value, dict):
                    return value
        return None

    @property
    def scenario(self) -> LogAttachment | None:
        """The scenario attachment (the last ``.toml`` one), if any."""
        found = [a for a in self.attachments if a.name.endswith(".toml")]
        return found[-1] if found else (self.attachments[-1] if self.attachments else None)

    def _check_unchanged(self) -> None:
        try:
            size = os.path.getsize(self.path)
        except OSError as e:
            raise LogError(f"{self.path.name}: cannot open: {e.strerror or e}") from None
        if size != self.size:
            raise LogError(f"{self.path.name}: changed since it was read ({self.size} -> {size})")

    def records(
        self,
        *,
        decode: bool = True,
        topics: Iterable[str] | None = None,
        limits: Limits | None = None,
    ) -> Iterator[Record]:
        """The messages of the intact part, in file order (receive order, give or take the
        interleaving of zenoh's callback threads), each decoded when ``decode``."""
        self._check_unchanged()
        wanted = None if topics is None else set(topics)
        scan = _Scan(self.path)
        channels = self.channels
        for what, rec in scan.events():
            if what != "message":
                continue
            ch = channels.get(rec.channel_id)
            if ch is None:  # the file changed under us
                ch = LogChannel(rec.channel_id, "?", "", {}, "other")
            if wanted is not None and ch.topic not in wanted:
                continue
            data = bytes(rec.data)
            base = (ch.topic, ch.kind, rec.channel_id, rec.sequence, rec.log_time)
            if not decode:
                yield Record(*base, rec.publish_time, data)
            elif ch.kind == _LIVELINESS:
                yield _liveliness_record(base, rec.publish_time, data)
            elif ch.message_encoding != MessageEncoding.MessagePack:
                err = f"message encoding {ch.message_encoding!r} is not decoded"
                yield Record(*base, rec.publish_time, data, None, err, "encoding")
            else:
                try:
                    msg = codec.decode(data, limits=limits)
                except DecodeError as e:
                    yield Record(*base, rec.publish_time, data, None, str(e), e.reason)
                else:
                    yield Record(*base, rec.publish_time, data, msg)


def _liveliness_record(base: tuple, publish_time: int, data: bytes) -> Record:
    try:
        value = msgpack.unpackb(data, raw=False)
        if not isinstance(value, dict) or not isinstance(value.get("key"), str):
            raise ValueError("not a {key, alive} map")
        live = {"key": value["key"], "alive": bool(value.get("alive"))}
    except Exception as e:
        return Record(*base, publish_time, data, None, f"bad liveliness record: {e}", "liveliness")
    return Record(*base, publish_time, data, liveliness=live)


def read_log(path: str | os.PathLike[str], *, strict: bool = False) -> Log:
    """Scan ``path`` once, validating every CRC, and describe it (see :class:`Log`).

    An unfinished, truncated or damaged file is salvaged (``log.salvaged``, ``log.note``)
    unless ``strict``, where the note is raised as :class:`LogError`. A file with nothing
    to salvage (not MCAP, cut inside its header) always raises LogError."""
    p = Path(path)
    lg = Log(p)
    scan = _Scan(p)
    counts: dict[int, list[int]] = defaultdict(lambda: [0, 0])
    start = end = None
    for what, rec in scan.events():
        if what == "message":
            c = counts[rec.channel_id]
            c[0] += 1
            c[1] += len(rec.data)
            t = rec.log_time
            start = t if start is None or t < start else start
            end = t if end is None or t > end else end
        elif what == "channel":
            meta = dict(rec.metadata)
            lg.channels[rec.id] = LogChannel(
                rec.id, rec.topic, rec.message_encoding, meta, _channel_kind(rec.topic, meta)
            )
        elif what == "metadata":
            lg.metadata[rec.name] = dict(rec.metadata)
        elif what == "attachment":
            lg.attachments.append(
                LogAttachment(
                    rec.name, rec.media_type, rec.create_time, rec.log_time, bytes(rec.data)
                )
            )
        elif what == "header":
            lg.library, lg.profile = rec.library, rec.profile
    lg.size = scan.size
    lg.complete, lg.problem, lg.stopped_at = scan.complete, scan.problem, scan.stopped_at
    lg.chunks = scan.chunks
    lg.message_count = scan.messages
    lg.counts = {lg.channels[cid].topic: (n, b) for cid, (n, b) in counts.items()}
    lg.bytes = sum(b for _, b in lg.counts.values())
    lg.start_time, lg.end_time = start, end
    lg.crc_checks = {
        "chunks": scan.chunks > 0 and scan.unchecked_chunks == 0,
        "data_section": scan.data_crc_checked,
        "summary": scan.summary_crc_checked,
    }
    if strict and not lg.complete:
        raise LogError(lg.note)
    return lg


# -- JSON mirror -----------------------------------------------------------------------------
def _float(x: float) -> float | str:
    if math.isfinite(x):
        return x
    return "NaN" if math.isnan(x) else ("Infinity" if x > 0 else "-Infinity")


def jsonable(obj: Any) -> Any:
    """Plain JSON data: arrays to (nested) lists, bytes to base64 text, and the non-finite
    floats JSON cannot spell to the strings ``"NaN"``, ``"Infinity"``, ``"-Infinity"``."""
    if isinstance(obj, np.ndarray):
        if obj.dtype.kind == "f" and not np.isfinite(obj).all():
            return jsonable(obj.astype(object))
        return obj.tolist() if obj.dtype != object else [jsonable(v) for v in obj]
    if isinstance(obj, float):
        return _float(obj)
    if isinstance(obj, np.generic):
        return jsonable(obj.item())
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [jsonable(v) for v in obj]
    if isinstance(obj, bytes | bytearray | memoryview):
        return base64.b64encode(bytes(obj)).decode("ascii")
    return obj


def _json_payload(r: Record) -> bytes:
    if r.liveliness is not None:
        value: Any = r.liveliness
    elif r.message is not None:
        m = r.message
        value = {
            "v": m.v,
            "kind": m.kind,
            "sender": m.sender,
            "seq": m.seq,
            "t": m.t,
            "body": jsonable(m.body),
        }
    else:
        value = {
            "undecodable": r.reason,
            "error": r.error,
            "payload_base64": base64.b64encode(r.data).decode("ascii"),
        }
    return json.dumps(value, separators=(",", ":"), allow_nan=False).encode("utf-8")


def export_json(
    path: str | os.PathLike[str], out: str | os.PathLike[str], *, overwrite: bool = False
) -> dict[str, Any]:
    """Write ``out``: an MCAP mirror of ``path`` with ``message_encoding="json"`` and no
    schema (schema id 0, which the MCAP spec allows for self-describing JSON), same topics,
    times and sequence numbers, same metadata and attachments. Protocol messages become
    their envelope with arrays as (nested) lists; undecodable ones
    ``{"undecodable", "error", "payload_base64"}``; liveliness ``{"key", "alive"}``.
    A salvaged source is mirrored as far as it was read. Returns counts."""
    src, dst = Path(path), Path(out)
    if src.resolve() == dst.resolve():
        raise LogError(f"{dst.name}: the JSON mirror cannot overwrite its source")
    lg = read_log(src)
    try:
        fh = open(dst, "wb" if overwrite else "xb")  # noqa: SIM115 - closed below
    except FileExistsError:
        raise LogError(f"{dst}: exists (give --force to overwrite it)") from None
    except OSError as e:
        raise LogError(f"{dst}: cannot create: {e.strerror or e}") from None
    n = 0
    with fh:
        w = Writer(fh, chunk_size=1 << 20, compression=CompressionType.ZSTD)
        w.start(profile="", library=f"archipel-json-mirror ({lg.library})")
        for name, data in lg.metadata.items():
            w.add_metadata(name, data)
        w.add_metadata(
            "archipel.json_mirror",
            {
                "source": src.name,
                "source_complete": str(lg.complete).lower(),
                "note": lg.note or "",
                "non_finite": "NaN/Infinity/-Infinity are written as strings",
            },
        )
        for a in lg.attachments:
            w.add_attachment(a.create_time, a.log_time, a.name, a.media_type, a.data)
        ids: dict[int, int] = {}
        for r in lg.records():
            cid = ids.get(r.channel_id)
            if cid is None:
                ch = lg.channels[r.channel_id]
                meta = {**ch.metadata, "source_message_encoding": ch.message_encoding}
                cid = ids[r.channel_id] = w.register_channel(
                    topic=ch.topic,
                    message_encoding=MessageEncoding.JSON,
                    schema_id=0,
                    metadata=meta,
                )
            w.add_message(
                channel_id=cid,
                log_time=r.log_time,
                data=_json_payload(r),
                publish_time=r.publish_time,
                sequence=r.sequence,
            )
            n += 1
        w.finish()
    return {"messages": n, "channels": len(ids), "source_complete": lg.complete}
