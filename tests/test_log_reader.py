"""The MCAP recorder's file format and the log reader, without a network.

A :class:`~shared.log.recorder.Recorder` is fed fake zenoh samples (its callbacks are plain
functions), so the file's content is known exactly: the tests check what the recorder writes
(channels, times, sequences, metadata, attachment, drops), the reader's summary of it
(islands, migrations, termination, hypervolume, final front, undecodable messages), the JSON
mirror, and that damaged files -- cut anywhere, a byte flipped anywhere, a recorder that
never finished -- give a salvage report or a LogError and never another exception. mcap's own
readers serve as the independent oracle.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap.data_stream import ReadDataStream
from mcap.reader import NonSeekingReader, make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import CRCValidationError, breakup_chunk
from support.fake_zenoh import FakeSample, FakeSession
from support.recorded_log import CONFIG, N_OBJ, RUN, SCENARIO, T_SRC, build_log, stats_body

from archipel.coordinator.summary import summarise
from archipel.shared.bus import keys
from archipel.shared.bus.codec import encode
from archipel.shared.bus.schema import Limits
from archipel.shared.log.reader import LogError, export_json, read_log
from archipel.shared.log.recorder import Recorder, liveliness_topic, stop_on_signals
from archipel.shared.moea.indicators import normalised_hypervolume


@pytest.fixture(scope="module")
def logfile(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Any, dict[str, Any]]:
    path = tmp_path_factory.mktemp("log") / "bus.mcap"
    stats, expect = build_log(path, chunk_size=2048)
    return path, stats, expect


def chunk_table(path: Path) -> list[tuple[int, int, int]]:
    """(start, end, messages) of every chunk, from mcap's own summary (the oracle)."""
    out = []
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
        assert summary is not None
        for ci in summary.chunk_indexes:
            f.seek(ci.chunk_start_offset + 1 + 8)
            chunk = Chunk.read(ReadDataStream(f))
            n = sum(isinstance(r, Message) for r in breakup_chunk(chunk))
            out.append((ci.chunk_start_offset, ci.chunk_start_offset + ci.chunk_length, n))
    return out


# -- what the recorder writes ------------------------------------------------------------------
def test_recorder_writes_every_message_with_times_and_sequences(logfile):
    path, stats, expect = logfile
    sent = expect["sent"]
    alive_topic = liveliness_topic(RUN)
    assert expect["session"].history is True  # tokens alive before the start are recorded
    assert stats.error is None and stats.closed
    assert stats.messages == sum(sent.values()) + 2  # + the liveliness PUT and DELETE
    assert stats.deletes == 1 and stats.dropped == 1  # the DELETE; the callback error
    assert stats.dropped_by_key == {"<callback error>": 1}
    assert {k: v[0] for k, v in stats.channels.items()} == {**sent, alive_topic: 2}

    lg = read_log(path, strict=True)
    assert lg.complete and not lg.salvaged and lg.note is None
    assert lg.crc_checks == {"chunks": True, "data_section": True, "summary": True}
    assert {t: n for t, (n, _) in lg.counts.items()} == {**sent, alive_topic: 2}
    assert lg.run == RUN and lg.config == CONFIG
    assert lg.metadata["archipel"]["recorder_version"] == "1"
    assert lg.metadata["archipel.recorder"]["dropped"] == "1"
    assert lg.scenario is not None and lg.scenario.name == "tiny.toml"
    assert lg.scenario.text == SCENARIO and lg.scenario.media_type == "application/toml"
    assert lg.library.startswith("archipel-recorder/")

    by_topic: dict[str, list] = {}
    for r in lg.records():
        by_topic.setdefault(r.topic, []).append(r)
    for topic, recs in by_topic.items():
        assert [r.sequence for r in recs] == list(range(len(recs))), topic
    ts = [r.publish_time for r in by_topic[keys.stats(RUN, "0")]]
    assert ts == sorted(ts) and all(t > T_SRC for t in ts)  # the source timestamps
    (no_ts,) = [r for r in by_topic[keys.events(RUN)] if r.reason == "not_map"]
    assert no_ts.publish_time == no_ts.log_time  # no zenoh timestamp: receive time
    assert [r.liveliness for r in by_topic[alive_topic]] == [
        {"key": keys.alive_island(RUN, "2"), "alive": True},
        {"key": keys.alive_island(RUN, "2"), "alive": False},
    ]
    (garbage,) = by_topic[keys.front(RUN, "1")][-1:]
    assert garbage.data == b"\xc1 not msgpack" and garbage.message is None
    assert garbage.reason == "not_msgpack" and "not_msgpack" in garbage.error

    # mcap's own readers agree, with their CRC checks on
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        channels = reader.get_summary().channels
        assert {c.message_encoding for c in channels.values()} == {"msgpack"}
        assert {c.schema_id for c in channels.values()} == {0}
        assert sum(1 for _ in reader.iter_messages()) == lg.message_count
    with open(path, "rb") as f:
        assert sum(1 for _ in NonSeekingReader(f, validate_crcs=True).iter_messages()) == (
            lg.message_count
        )


def test_summary_of_a_known_run(logfile):
    path, _, expect = logfile
    s = summarise(path)
    assert s["run"] == RUN and s["complete"] and not s["salvaged"]
    assert s["islands"] == ["0", "1", "2"]
    assert s["messages"] == sum(expect["sent"].values()) + 2
    assert s["kinds"]["stats"]["messages"] == 60 and s["kinds"]["liveliness"]["messages"] == 2
    assert s["keys"][keys.migrants(RUN, "1", "0")]["messages"] == 2
    assert s["undecodable"] == {
        "total": 2,
        "reasons": {"not_map": 1, "not_msgpack": 1},
        "keys": {keys.events(RUN): 1, keys.front(RUN, "1"): 1},
    }
    assert s["migrations"] == [
        {"src": "0", "dst": "1", "batches": 4, "rows": 12},
        {"src": "1", "dst": "0", "batches": 2, "rows": 4},
        {"src": "1", "dst": "2", "batches": 4, "rows": 12},
        {"src": "2", "dst": "0", "batches": 4, "rows": 12},
    ]
    assert s["termination"]["reason"] == "all islands reached 19 generations"
    assert s["events"] == {"terminated": 1}
    assert s["liveliness"] == {"joined": 1, "left": 1}
    hv = s["hypervolume"]
    assert hv["islands"]["1"]["hv"] == pytest.approx([g / 100 + 0.1 for g in range(20)])
    assert hv["islands"]["2"]["gen"] == list(range(20))
    assert hv["box"] == {"source": "config", "ideal": [0.0] * 3, "reference": [1.1] * 3}
    assert hv["merged"]["source"] == "coordinator/front"
    want = [
        normalised_hypervolume(f["F"][f["CV"] <= 0], np.zeros(3), np.full(3, 1.1))
        for f in expect["fronts"]
    ]
    assert hv["merged"]["hv"] == pytest.approx(want)
    ts = hv["merged"]["t"]
    assert ts == sorted(ts) and 0 <= ts[0] <= s["duration_s"]
    final = s["final_front"]
    last = expect["fronts"][-1]
    assert final["source"] == "coordinator/front" and final["version"] == 19
    assert np.array_equal(np.array(final["F"]), last["F"]) and final["CV"] == last["CV"].tolist()
    assert final["size"] == 4 and final["feasible"] == 3 and final["hv"] == pytest.approx(want[-1])
    assert s["objectives"]["names"] == ["f1", "f2", "f3"]
    json.dumps(s)  # JSON-able throughout


def test_summary_without_config_or_coordinator_falls_back(tmp_path):
    path = tmp_path / "bare.mcap"
    build_log(path, with_config=False, with_coordinator=False)
    s = summarise(path)
    hv = s["hypervolume"]
    assert hv["box"]["source"] == "log"  # derived from the fronts in the log
    assert hv["merged"]["source"] == "stats (best island)"
    assert hv["merged"]["hv"][-1] == pytest.approx(0.19 + 0.2)  # island 2 leads
    assert s["final_front"]["source"].startswith("island fronts")
    assert s["final_front"]["size"] == 10  # the last fronts of islands 0 and 1
    assert s["scenario"] is None


def test_recorder_counts_queue_overflow_and_late_messages(tmp_path):
    s = FakeSession()
    rec = Recorder(s, RUN, tmp_path / "full.mcap", max_queue_bytes=10, liveliness=False)
    cb = s.callbacks[keys.all(RUN)]
    for _ in range(3):
        cb(FakeSample(keys.stats(RUN, "0"), b"x" * 100))  # bigger than the whole queue
    cb(FakeSample(keys.stats(RUN, "1"), b"ok"))
    st = rec.close()
    cb(FakeSample(keys.stats(RUN, "1"), b"late"))  # after close: counted as late, not written
    assert st.messages == 1 and st.dropped == 3 and st.late == 0
    assert (rec.stats().dropped, rec.stats().late) == (3, 1)
    assert rec.stats().dropped_by_key == {keys.stats(RUN, "0"): 3}
    assert read_log(tmp_path / "full.mcap", strict=True).message_count == 1
    assert rec.close().messages == 1  # idempotent
    with pytest.raises(FileExistsError):
        Recorder(FakeSession(), RUN, tmp_path / "full.mcap")


def test_recorder_writes_invalid_payloads_at_its_rate_and_counts_the_rest(tmp_path):
    """Over-limit payloads are never copied; invalid ones are written up to invalid_rate
    bytes a second, and what is left out is counted with its bytes, also in the log."""
    s = FakeSession()
    path = tmp_path / "invalid.mcap"
    rec = Recorder(
        s, RUN, path, liveliness=False, limits=Limits(max_payload=5000), invalid_rate=1000
    )
    cb = s.callbacks[keys.all(RUN)]
    big = FakeSample(keys.stats(RUN, "0"), b"\xc1" * 6000)
    cb(big)
    for _ in range(5):
        cb(FakeSample(keys.stats(RUN, "0"), b"\xc1" * 490))  # a third needs 0.47 s more
    good = encode("stats", "0", 0, stats_body("0", 0, 0.1))
    cb(FakeSample(keys.stats(RUN, "0"), good))
    st = rec.close()
    assert big.payload.copies == 0
    assert (st.messages, st.invalid) == (3, 2)  # the valid one and 980 bytes of invalid
    assert (st.invalid_dropped, st.invalid_dropped_bytes) == (4, 6000 + 3 * 490)
    meta = read_log(path, strict=True).metadata["archipel.recorder"]
    assert (meta["invalid"], meta["invalid_dropped"], meta["invalid_dropped_bytes"]) == (
        "2",
        "4",
        "7470",
    )


def test_stop_on_signals_sets_the_event_and_restores_handlers():
    before = signal.getsignal(signal.SIGTERM)
    with stop_on_signals() as stop:
        assert not stop.is_set()
        os.kill(os.getpid(), signal.SIGTERM)
        assert stop.wait(5)
    assert signal.getsignal(signal.SIGTERM) is before


def test_run_until_stops_on_the_event_and_finishes(tmp_path):
    s = FakeSession()
    rec = Recorder(s, RUN, tmp_path / "r.mcap", liveliness=False)
    stop = threading.Event()
    threading.Timer(0.2, stop.set).start()
    seen = []
    st = rec.run_until(stop, duration=30, progress=seen.append, progress_every=0.05)
    assert st.closed and seen and read_log(tmp_path / "r.mcap", strict=True).complete


# -- damaged files -----------------------------------------------------------------------------
def test_unfinished_file_is_salvaged(tmp_path):
    """A copy taken while the recorder runs is what a SIGKILL leaves: no footer."""
    s = FakeSession()
    path = tmp_path / "live.mcap"
    rec = Recorder(s, RUN, path, flush_interval=0.05, chunk_size=1024, liveliness=False)
    cb = s.callbacks[keys.all(RUN)]
    for gen in range(200):
        cb(FakeSample(keys.stats(RUN, "0"), encode("stats", "0", gen, stats_body("0", gen, 0.1))))
    deadline = time.monotonic() + 10
    while rec.stats().durable < 200 and time.monotonic() < deadline:
        time.sleep(0.01)
    assert rec.stats().durable == 200
    killed = tmp_path / "killed.mcap"
    shutil.copyfile(path, killed)
    rec.close()
    lg = read_log(killed)
    assert lg.salvaged and not lg.complete and lg.message_count == 200
    assert lg.problem == "no footer: the recording was not finished"
    assert lg.stopped_at == killed.stat().st_size
    assert lg.note == (
        f"killed.mcap: no footer: the recording was not finished; kept 200 messages "
        f"({lg.chunks} chunks), up to byte {lg.stopped_at} (salvaged)"
    )
    assert len([r for r in lg.records() if r.message is not None]) == 200
    with pytest.raises(LogError, match=r"^killed\.mcap: no footer"):
        read_log(killed, strict=True)
    assert summarise(killed)["salvaged"] is True


@pytest.mark.parametrize("compression", ["none", "zstd"])
def test_flipped_byte_inside_a_chunk_is_caught(tmp_path, compression):
    path = tmp_path / f"{compression}.mcap"
    build_log(path, chunk_size=2048, compression=compression)
    table = chunk_table(path)
    start, end, _ = table[2]
    data = bytearray(path.read_bytes())
    data[(start + end) // 2] ^= 0x01
    bad = tmp_path / "flipped.mcap"
    bad.write_bytes(bytes(data))
    lg = read_log(bad)
    assert lg.salvaged and lg.stopped_at == start
    assert lg.message_count == table[0][2] + table[1][2]
    if compression == "none":  # the records are intact: only the CRC can tell
        assert lg.problem == f"the chunk at byte {start} fails its CRC check (corrupt)"
        with open(bad, "rb") as f, pytest.raises(CRCValidationError):
            list(make_reader(f, validate_crcs=True).iter_messages())  # mcap, when asked
        with open(bad, "rb") as f:  # ... and silently wrong otherwise
            n = sum(1 for _ in make_reader(f, validate_crcs=False).iter_messages())
            assert n == read_log(path).message_count
    else:  # zstd may notice first
        assert lg.problem.startswith(f"the chunk at byte {start} ")
        assert "CRC" in lg.problem or "cannot be read" in lg.problem
    with pytest.raises(LogError, match=f"^flipped.mcap: the chunk at byte {start} "):
        read_log(bad, strict=True)


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (b"", "empty file (0 bytes)"),
        (b"not an mcap file at all", "not an MCAP file (bad magic)"),
        (b"\x89MCA", "truncated at byte 4, inside the magic: nothing to read"),
    ],
)
def test_hopeless_files_raise_log_error(tmp_path, content, message):
    p = tmp_path / "bus.mcap"
    p.write_bytes(content)
    with pytest.raises(LogError) as e:
        read_log(p)
    assert str(e.value) == f"bus.mcap: {message}"
    with pytest.raises(LogError, match="no such file|cannot open"):
        read_log(tmp_path / "missing.mcap")


def _original(path: Path) -> list[tuple[str, int, bytes]]:
    return [(r.topic, r.log_time, r.data) for r in read_log(path).records(decode=False)]


@pytest.mark.timeout(120)
@settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(cut=st.data())
def test_truncated_file_keeps_exactly_the_complete_chunks(logfile, tmp_path_factory, cut):
    path, _, _ = logfile
    data = path.read_bytes()
    at = cut.draw(st.integers(0, len(data)), label="cut")
    p = tmp_path_factory.getbasetemp() / "cut.mcap"
    p.write_bytes(data[:at])
    try:
        lg = read_log(p)
    except LogError as e:  # only before the header is complete
        assert at < 60 and str(e).startswith("cut.mcap: "), (at, e)
        return
    if at == len(data):
        assert lg.complete
        return
    assert lg.salvaged and lg.stopped_at is not None and lg.stopped_at <= at
    expected = sum(n for _, end, n in chunk_table(path) if end <= at)
    assert lg.message_count == expected, (at, lg.note)
    assert [(r.topic, r.log_time, r.data) for r in lg.records(decode=False)] == (
        _original(path)[:expected]
    )
    assert lg.note.startswith("cut.mcap: ") and lg.note.endswith("(salvaged)")
    s = summarise(p)  # the summary works on a salvaged file too
    assert s["salvaged"] and s["messages"] == expected


@pytest.mark.timeout(120)
@settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(where=st.data())
def test_flipped_byte_anywhere_is_detected(logfile, tmp_path_factory, where):
    path, _, _ = logfile
    data = bytearray(path.read_bytes())
    at = where.draw(st.integers(0, len(data) - 1), label="offset")
    data[at] ^= where.draw(st.integers(1, 255), label="xor")
    p = tmp_path_factory.getbasetemp() / "flip.mcap"
    p.write_bytes(bytes(data))
    try:
        lg = read_log(p)
    except LogError as e:
        assert str(e).startswith("flip.mcap: ")
        return
    assert not lg.complete and lg.salvaged and lg.problem, at  # every byte is covered by a CRC
    got = [(r.topic, r.log_time, r.data) for r in lg.records(decode=False)]
    assert got == _original(path)[: len(got)]  # what is kept is intact, in order


# -- the JSON mirror ---------------------------------------------------------------------------
def test_json_mirror_reads_back_as_json(logfile, tmp_path):
    path, _, expect = logfile
    out = tmp_path / "mirror.mcap"
    counts = export_json(path, out)
    lg = read_log(path)
    assert counts == {"messages": lg.message_count, "channels": len(lg.channels),
                      "source_complete": True}  # fmt: skip
    with pytest.raises(LogError, match="exists"):
        export_json(path, out)
    with open(out, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        assert {c.message_encoding for c in summary.channels.values()} == {"json"}
        assert {c.schema_id for c in summary.channels.values()} == {0}
        assert {c.topic for c in summary.channels.values()} == set(lg.counts)
        seen: dict[str, list[Any]] = {}
        for _, channel, m in reader.iter_messages(log_time_order=False):
            seen.setdefault(channel.topic, []).append((m, json.loads(m.data)))
        assert {k: len(v) for k, v in seen.items()} == {t: n for t, (n, _) in lg.counts.items()}
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        assert meta["archipel"]["run"] == RUN and "archipel.json_mirror" in meta
        (att,) = list(reader.iter_attachments())
        assert att.data.decode() == SCENARIO
    stats0 = seen[keys.stats(RUN, "0")]
    m, first = stats0[0]
    assert first["kind"] == "stats" and first["body"]["means"] == [[0.5] * N_OBJ]
    assert m.sequence == 0 and m.publish_time > T_SRC
    _, front = seen[keys.coordinator_front(RUN)][-1]
    assert np.array_equal(np.array(front["body"]["F"]), expect["fronts"][-1]["F"])
    _, garbage = seen[keys.front(RUN, "1")][-1]
    assert garbage["undecodable"] == "not_msgpack"
    assert garbage["payload_base64"] == "wSBub3QgbXNncGFjaw=="
    assert [v for _, v in seen[liveliness_topic(RUN)]][0]["alive"] is True


def test_fast_message_path_writes_what_mcap_writes():
    """The recorder's quick add_message (it touches mcap's private Writer state) must write
    byte-for-byte what mcap's own add_message writes; this fails if an mcap upgrade moves
    the state it relies on without the fallback noticing."""
    import io

    from mcap.writer import Writer

    from archipel.shared.log.recorder import _FastWriter

    def build(fast: bool) -> bytes:
        buf = io.BytesIO()
        w = (_FastWriter if fast else Writer)(buf, chunk_size=1024, enable_data_crcs=True)
        w.start()
        ids = [w.register_channel(f"t{i}", "msgpack", 0) for i in range(3)]
        add = w.add_message_fast if fast else w.add_message
        for i in range(500):
            add(ids[i % 3], 10_000 + (i * 7919) % 3000, bytes([i % 256]) * (i % 90), 5 + i, i)
        w.finish()
        return buf.getvalue()

    assert _FastWriter(io.BytesIO())._fast  # the quick path is in use with this mcap
    assert build(True) == build(False)
