"""The recorder on a real bus: a recorder process and a publisher process over loopback.

Every zenoh session lives in a child process (``spawn``, or a ``python -m archipel``
subprocess); fixtures terminate, kill and join every child even when a test fails. Covered:
SIGTERM finishes a file that passes a full CRC-validated read with exactly the messages sent;
SIGKILL mid-run leaves a file whose complete chunks are salvaged; ``archipel record`` records
from a coordinator-like listener (and stores its configuration), and fails fast on a dead
endpoint; ``archipel replay`` summarises, draws and exports a real recording.
"""

from __future__ import annotations

import json
import logging
import os
import queue
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from click.testing import CliRunner
from mcap.reader import make_reader
from support.stats import stats_body

from archipel.coordinator.summary import summarise
from archipel.shared.bus import keys
from archipel.shared.bus.session import (
    BusWriter,
    close_session,
    free_tcp_port,
    local_endpoint,
    make_config,
    mp_context,
    open_session,
)
from archipel.shared.log.reader import LogError, read_log
from archipel.shared.log.recorder import liveliness_topic

ROOT = Path(__file__).resolve().parents[1]
RUN = "rec-test"
N_VAR, N_OBJ = 4, 3
WAIT = 30.0  # seconds any one step may take before the test gives up
CONFIG = {"problem": {"kind": "builtin", "name": "dtlz2", "n_obj": N_OBJ, "n_var": N_VAR}}


# -- children --------------------------------------------------------------------------------
def _stats(island: str, gen: int) -> dict[str, Any]:
    return stats_body(island, gen, N_OBJ, front_size=3, hv=gen / 100, population=8)


def _rows(k: int, seed: int) -> dict[str, np.ndarray]:
    r = np.random.default_rng(seed)
    return {
        "X": r.random((k, N_VAR)),
        "F": r.random((k, N_OBJ)),
        "V": np.zeros((k, 0)),
        "CV": np.zeros(k),
    }


def _plan(run: str) -> list[tuple[str, str, str, Any]]:
    """(sender, key, kind, body or raw bytes) of every message the publisher sends."""
    out: list[tuple[str, str, str, Any]] = []
    for gen in range(20):
        out.append(("7", keys.stats(run, "7"), "stats", _stats("7", gen)))
        if gen % 2:
            out.append(("8", keys.stats(run, "8"), "stats", _stats("8", gen)))
    for b in range(5):
        body = {"src": "7", "dst": "8", "batch": b, "gen": 2 * b, **_rows(3, b)}
        out.append(("7", keys.migrants(run, "7", "8"), "migrants", body))
    for b in range(3):
        body = {"src": "8", "dst": "7", "batch": b, "gen": 2 * b, **_rows(2, 10 + b)}
        out.append(("8", keys.migrants(run, "8", "7"), "migrants", body))
    for v in range(2):
        body = {"version": v, **_rows(4, 20 + v), "contributors": ["7", "8"]}
        out.append(("coordinator", keys.coordinator_front(run), "coordinator_front", body))
    out.append(("7", keys.front(run, "7"), "raw", b"\xc1 garbage"))
    ev = {"event": "terminated", "reason": "test over", "details": {"n": 1}}
    out.append(("coordinator", keys.events(run), "events", ev))
    return out


def _sent_counts(run: str) -> dict[str, int]:
    counts: dict[str, int] = {}
    for _, key, _, _ in _plan(run):
        counts[key] = counts.get(key, 0) + 1
    return counts


def _publish(session: Any, run: str, out: Any) -> Any:
    """Publish the plan once every key has a matching subscriber; report the counts."""
    token = session.liveliness().declare_token(keys.alive_island(run, "7"))
    writers = {s: BusWriter(session, s) for s in ("7", "8", "coordinator")}
    plan = _plan(run)
    matched = all(writers[s].wait_matching(key, WAIT) for s, key, _, _ in plan)
    for sender, key, kind, body in plan:
        if kind == "raw":
            writers[sender].publisher(key).put(body)  # recorded as-is, counted as undecodable
        else:
            writers[sender].put(key, kind, body)
    out.put(("sent", {"matched": matched, "counts": _sent_counts(run)}))
    return token


def _publisher_main(port: int, run: str, out: Any, done: Any) -> None:
    """Connects to the recorder's listener, publishes the plan, holds its token until done."""
    logging.basicConfig(level=logging.WARNING)
    s = open_session(make_config("peer", connect=[local_endpoint(port)]))
    try:
        token = _publish(s, run, out)
        done.wait(WAIT)
        token.undeclare()
    finally:
        close_session(s)


def _streamer_main(port: int, run: str, out: Any, done: Any) -> None:
    """Streams stats until done (for the SIGKILL test): bursts of 10 every millisecond."""
    logging.basicConfig(level=logging.WARNING)
    s = open_session(make_config("peer", connect=[local_endpoint(port)]))
    try:
        w = BusWriter(s, "7")
        key = keys.stats(run, "7")
        out.put(("matched", w.wait_matching(key, WAIT)))
        gen = 0
        while not done.is_set() and gen < 100_000:
            w.put(key, "stats", _stats("7", gen))
            gen += 1
            if gen % 10 == 0:
                time.sleep(0.001)
    finally:
        close_session(s)


def _coordinator_like_main(port: int, run: str, out: Any, go: Any, done: Any) -> None:
    """Listens like `archipel run`'s coordinator and serves `config`; sends probes (stats of
    island 9) until ``go``, then the plan. Why probes: in zenoh 1.10.2, samples from a
    listening peer to a peer that has just connected are lost for a few hundred ms even
    after ``matching_status`` turns True (measured here: 250-900 of 1000 samples at 1 kHz),
    so the test waits until the recorder's file shows a probe before sending what it
    counts."""
    logging.basicConfig(level=logging.WARNING)
    s = open_session(make_config("peer", listen=[local_endpoint(port)]))
    try:
        cw = BusWriter(s, "coordinator")
        cw.serve(keys.config(run), lambda req: ("config", {"run": run, "config": CONFIG,
                                                           "scenario": "# toml\n"}))  # fmt: skip
        out.put(("listening", None))
        probe, probe_key = BusWriter(s, "9"), keys.stats(run, "9")
        probe.wait_matching(probe_key, WAIT)
        n = 0
        while not go.is_set() and n < 10_000:
            probe.put(probe_key, "stats", _stats("9", n))
            n += 1
            time.sleep(0.02)
        token = _publish(s, run, out)
        done.wait(WAIT)
        token.undeclare()
    finally:
        close_session(s)


def _recorder_main(
    port: int, path: str, run: str, out: Any, flush_interval: float, chunk_size: int
) -> None:
    """The recorder process: listens, records until SIGTERM, reports progress and counts."""
    from archipel.shared.log.recorder import Recorder, stop_on_signals

    logging.basicConfig(level=logging.WARNING)
    s = open_session(make_config("peer", listen=[local_endpoint(port)]))
    try:
        with stop_on_signals() as stop:
            rec = Recorder(
                s,
                run,
                path,
                config=CONFIG,
                scenario_text="# scenario\n",
                scenario_name="test.toml",
                flush_interval=flush_interval,
                chunk_size=chunk_size,
            )
            out.put(("ready", None))

            def progress(st: Any) -> None:
                out.put(("progress", (st.messages, st.durable)))

            final = rec.run_until(stop, None, progress, progress_every=0.05)
        out.put(("closed", final.as_dict()))
    finally:
        close_session(s)


# -- fixtures --------------------------------------------------------------------------------
class Children:
    """Spawned processes and subprocesses that are always reaped."""

    def __init__(self) -> None:
        self.ctx = mp_context()
        self.procs: list[Any] = []
        self.popens: list[subprocess.Popen] = []

    def start(self, target: Callable[..., None], *args: Any) -> Any:
        p = self.ctx.Process(target=target, args=args, daemon=True)
        p.start()
        self.procs.append(p)
        return p

    def popen(self, *args: str) -> subprocess.Popen:
        env = {**os.environ, "PYTHONPATH": str(ROOT)}
        p = subprocess.Popen(
            [sys.executable, "-m", "archipel", *args],
            cwd=ROOT,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        self.popens.append(p)
        return p

    def reap(self) -> None:
        for p in self.procs:
            p.join(timeout=5)
            if p.is_alive():
                p.terminate()
                p.join(timeout=5)
            if p.is_alive():
                p.kill()
                p.join(timeout=5)
        for sp in self.popens:
            if sp.poll() is None:
                sp.kill()
            sp.communicate(timeout=10)


@pytest.fixture
def children() -> Iterator[Children]:
    c = Children()
    try:
        yield c
    finally:
        c.reap()


def _expect(q: Any, tag: str, timeout: float = WAIT) -> Any:
    deadline = time.monotonic() + timeout
    while True:
        try:
            got, value = q.get(timeout=max(0.01, deadline - time.monotonic()))
        except queue.Empty:
            pytest.fail(f"no {tag!r} report within {timeout} s")
        if got == tag:
            return value


def _wait_progress(q: Any, want: Callable[[int, int], bool]) -> tuple[int, int]:
    deadline = time.monotonic() + WAIT
    while time.monotonic() < deadline:
        n, durable = _expect(q, "progress", deadline - time.monotonic())
        if want(n, durable):
            return n, durable
    pytest.fail("the recorder did not get there in time")


def _record(children: Children, path: Path, flush_interval: float = 1.0) -> dict[str, Any]:
    """Recorder + publisher; SIGTERM once everything arrived; returns what was sent."""
    port = free_tcp_port()
    out, pub_out, done = children.ctx.Queue(), children.ctx.Queue(), children.ctx.Event()
    rec = children.start(_recorder_main, port, str(path), RUN, out, flush_interval, 16 * 1024)
    _expect(out, "ready")
    children.start(_publisher_main, port, RUN, pub_out, done)
    sent = _expect(pub_out, "sent")
    assert sent["matched"]
    total = sum(sent["counts"].values()) + 1  # + the publisher's liveliness PUT
    _wait_progress(out, lambda n, _: n >= total)
    done.set()  # the publisher leaves: its token's DELETE is recorded too
    _wait_progress(out, lambda n, _: n >= total + 1)
    os.kill(rec.pid, signal.SIGTERM)
    closed = _expect(out, "closed")
    rec.join(WAIT)
    assert rec.exitcode == 0
    return {"counts": sent["counts"], "closed": closed}


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Path, dict[str, Any]]]:
    """One real recording shared by the tests that only read it."""
    c = Children()
    path = tmp_path_factory.mktemp("rec") / "bus.mcap"
    try:
        info = _record(c, path)
    finally:
        c.reap()
    yield path, info


# -- tests -------------------------------------------------------------------------------------
@pytest.mark.timeout(90)
def test_sigterm_finishes_a_file_that_passes_a_full_crc_read(recorded):
    path, info = recorded
    counts, closed = info["counts"], info["closed"]
    assert closed["error"] is None and closed["dropped"] == 0
    lg = read_log(path, strict=True)  # every CRC, the footer, the statistics
    assert lg.complete and all(lg.crc_checks.values())
    alive = liveliness_topic(RUN)
    assert {t: n for t, (n, _) in lg.counts.items()} == {**counts, alive: 2}
    assert len(lg.channels) == len(counts) + 1
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        assert sum(1 for _ in reader.iter_messages()) == lg.message_count
        assert {c.message_encoding for c in reader.get_summary().channels.values()} == {"msgpack"}
    recs = list(lg.records())
    stamped = [r for r in recs if r.message is not None]
    assert stamped and all(r.publish_time != r.log_time for r in stamped)  # source timestamps
    assert all(0 <= r.log_time - r.publish_time < 10e9 for r in stamped)  # same clock here
    assert [r.liveliness["alive"] for r in recs if r.liveliness] == [True, False]
    bad = [r for r in recs if r.topic == keys.front(RUN, "7")]
    assert [r.data for r in bad] == [b"\xc1 garbage"] and bad[0].reason == "not_msgpack"


@pytest.mark.timeout(90)
def test_sigkill_mid_run_leaves_a_salvageable_file(children, tmp_path):
    port = free_tcp_port()
    path = tmp_path / "killed.mcap"
    out, pub_out, done = children.ctx.Queue(), children.ctx.Queue(), children.ctx.Event()
    rec = children.start(_recorder_main, port, str(path), RUN, out, 0.2, 4096)
    _expect(out, "ready")
    children.start(_streamer_main, port, RUN, pub_out, done)
    assert _expect(pub_out, "matched")
    _, durable = _wait_progress(out, lambda n, d: d >= 300)  # flushed chunks hold >= 300
    os.kill(rec.pid, signal.SIGKILL)  # mid-stream: no footer, maybe half a chunk
    rec.join(WAIT)
    done.set()
    assert rec.exitcode == -signal.SIGKILL
    lg = read_log(path)
    assert lg.salvaged and not lg.complete
    assert lg.message_count >= durable
    assert lg.note.startswith("killed.mcap: ") and f"kept {lg.message_count} messages" in lg.note
    assert lg.stopped_at is not None and lg.stopped_at <= path.stat().st_size
    stats = [r for r in lg.records() if r.kind == "stats"]
    assert all(r.message is not None for r in stats)  # what is kept decodes
    gens = [int(g) for r in stats for g in r.message.body["gen"]]
    assert gens == list(range(len(gens)))  # a gap-free prefix of the stream
    with pytest.raises(LogError, match=r"^killed\.mcap: "):
        read_log(path, strict=True)


@pytest.mark.timeout(90)
def test_record_command_records_a_run_and_its_configuration(children, tmp_path):
    port = free_tcp_port()
    path = tmp_path / "cli.mcap"
    out, go, done = children.ctx.Queue(), children.ctx.Event(), children.ctx.Event()
    children.start(_coordinator_like_main, port, RUN, out, go, done)
    _expect(out, "listening")
    proc = children.popen(
        "record", "--connect", local_endpoint(port), "--run", RUN, "-o", str(path),
        "--flush-interval", "0.1",
    )  # fmt: skip
    probe_key = keys.stats(RUN, "9")

    def file_has(want: Callable[[dict[str, tuple[int, int]]], bool]) -> None:
        deadline = time.monotonic() + WAIT
        while time.monotonic() < deadline:  # watch the growing file with the salvaging reader
            try:
                if want(read_log(path).counts):
                    return
            except LogError:
                pass  # not even a header yet
            time.sleep(0.05)
        pytest.fail("the recording did not show it in time")

    file_has(lambda c: probe_key in c)  # the route from the listener is really up
    go.set()
    sent = _expect(out, "sent")
    assert sent["matched"]
    file_has(lambda c: all(c.get(k, (0, 0))[0] >= n for k, n in sent["counts"].items()))
    proc.send_signal(signal.SIGTERM)
    stdout, stderr = proc.communicate(timeout=WAIT)
    done.set()
    assert proc.returncode == 0, stderr
    assert "run configuration stored" in stderr
    lg = read_log(path, strict=True)
    counts = {t: n for t, (n, _) in lg.counts.items()}
    probes = counts.pop(probe_key)
    assert counts == {**sent["counts"], liveliness_topic(RUN): 1}
    assert f"{path}: {lg.message_count} messages" in stdout and "dropped 0" in stdout
    assert probes >= 1
    assert lg.config is not None and lg.config["problem"] == CONFIG["problem"]
    assert lg.scenario is not None and lg.scenario.text == "# toml\n"
    assert summarise(path)["hypervolume"]["box"]["source"] == "config"


@pytest.mark.timeout(60)
def test_record_command_fails_fast_on_a_dead_endpoint(children, tmp_path):
    path = tmp_path / "never.mcap"
    t0 = time.monotonic()
    proc = children.popen(
        "record", "--connect", local_endpoint(free_tcp_port()), "--run", RUN, "-o", str(path),
        "--timeout", "1",
    )  # fmt: skip
    _, stderr = proc.communicate(timeout=WAIT)
    assert proc.returncode == 3
    assert stderr.strip().startswith("error: nothing answered on tcp/127.0.0.1:")
    assert "Traceback" not in stderr
    assert time.monotonic() - t0 < 20
    assert not path.exists()


@pytest.mark.timeout(90)
def test_replay_prints_the_summary_and_draws_it(recorded, tmp_path):
    from archipel.cli.main import main

    path, info = recorded
    out = tmp_path / "pics"
    mirror = tmp_path / "mirror.mcap"
    res = CliRunner().invoke(
        main, ["replay", str(path), "--out", str(out), "--export-json", str(mirror)]
    )
    assert res.exit_code == 0, res.output
    text = res.output
    assert f"bus.mcap: run {RUN}, complete" in text
    assert "2 islands (7 8)" in text
    for key, n in info["counts"].items():
        assert any(key in line and f" {n} " in line for line in text.splitlines()), key
    assert "undecodable: 1 (not_msgpack 1)" in text
    assert any(line.split() == ["7", "8", "5", "15"] for line in text.splitlines())
    assert any(line.split() == ["8", "7", "3", "6"] for line in text.splitlines())
    assert "termination: test over" in text
    assert "final front: 4 solutions (4 feasible)" in text
    for name in ("migration_graph.png", "hypervolume.png", "front.png"):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
    with open(mirror, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        encodings = {c.message_encoding for c in reader.get_summary().channels.values()}
        assert encodings == {"json"}
        decoded = [json.loads(m.data) for _, _, m in reader.iter_messages()]
    assert len(decoded) == read_log(path).message_count
    assert any(d.get("kind") == "migrants" and len(d["body"]["X"]) == 3 for d in decoded)

    res = CliRunner().invoke(main, ["replay", str(path), "--json", "--no-plots"])
    assert res.exit_code == 0, res.output
    s = json.loads(res.output)
    assert s["migrations"] == [
        {"src": "7", "dst": "8", "batches": 5, "rows": 15},
        {"src": "8", "dst": "7", "batches": 3, "rows": 6},
    ]
    assert s["termination"]["reason"] == "test over" and s["pictures"] == []


@pytest.mark.timeout(90)
def test_replay_reports_salvage_and_bad_files(recorded, tmp_path):
    from archipel.cli.main import main

    path, _ = recorded
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    res = CliRunner().invoke(main, ["replay", str(cut), "--no-plots"])
    assert res.exit_code == 0, res.output
    assert "INCOMPLETE (salvaged)" in res.output and "up to byte" in res.output
    assert "cut.mcap: truncated: the record at byte" in res.output or (
        "cut.mcap: no footer" in res.output  # the cut fell on a record boundary
    )
    res = CliRunner().invoke(main, ["replay", str(cut), "--strict", "--no-plots"])
    assert res.exit_code == 2 and res.output.startswith("error: cut.mcap: ")
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"hello world, not mcap")
    res = CliRunner().invoke(main, ["replay", str(junk)])
    assert res.exit_code == 2
    assert res.output.strip() == "error: junk.mcap: not an MCAP file (bad magic)"
