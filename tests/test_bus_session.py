"""The zenoh session layer: config factory, Inbox, and two real sessions in two processes.

Every zenoh session in these tests lives in a child process started with ``spawn`` (the
pytest process never opens one, so nothing here can leave zenoh state behind for a later
fork), and a fixture terminates, kills and joins every child even when a test fails.
"""

from __future__ import annotations

import json
import logging
import queue
import subprocess
import sys
import textwrap
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import zenoh
from support.fake_zenoh import FakeSample
from support.stats import stats_body

from archipel.shared.bus import keys
from archipel.shared.bus.codec import encode
from archipel.shared.bus.schema import Limits
from archipel.shared.bus.session import (
    LOCAL_DEFAULTS,
    MSGPACK,
    AliveWatch,
    BusWriter,
    Inbox,
    close_session,
    free_tcp_port,
    local_endpoint,
    make_config,
    mp_context,
    open_session,
    opened,
    query,
)

ROOT = Path(__file__).resolve().parents[1]
RUN = "bus-test"
N_VAR, N_OBJ, N_CON = 5, 3, 1
LIMITS = Limits(n_var=N_VAR, n_obj=N_OBJ, n_con=N_CON)
WAIT = 30.0  # seconds any one step may take before the test gives up


def migrants_body(src: str = "a", dst: str = "b", k: int = 4) -> dict[str, Any]:
    r = np.random.default_rng(7)
    return {
        "src": src,
        "dst": dst,
        "batch": 1,
        "gen": 10,
        "X": r.random((k, N_VAR)),
        "F": r.random((k, N_OBJ)),
        "V": np.zeros((k, N_CON)),
        "CV": np.zeros(k),
    }


# -- config ----------------------------------------------------------------------------------
def _get(cfg: zenoh.Config, path: str) -> Any:
    return json.loads(cfg.get_json(path))


def test_make_config_sets_what_it_is_given():
    cfg = make_config(
        "client",
        connect=["tcp/127.0.0.1:7447"],
        listen=("tcp/127.0.0.1:0",),
        lease_ms=2000,
        extra={"queries_default_timeout": 1234},
    )
    assert _get(cfg, "mode") == "client"
    assert _get(cfg, "connect/endpoints") == ["tcp/127.0.0.1:7447"]
    assert _get(cfg, "listen/endpoints") == ["tcp/127.0.0.1:0"]
    assert _get(cfg, "scouting/multicast/enabled") is False
    assert _get(cfg, "transport/link/tx/lease") == 2000
    assert _get(cfg, "timestamping/enabled") is True
    assert _get(cfg, "queries_default_timeout") == 1234
    assert _get(make_config("router", multicast=True), "scouting/multicast/enabled") is True


def test_make_config_rejects_nonsense():
    with pytest.raises(ValueError, match="mode"):
        make_config("server")
    with pytest.raises(ValueError, match="endpoint"):
        make_config(connect=["127.0.0.1:7447"])
    with pytest.raises(ValueError, match="lease"):
        make_config(lease_ms=0)


def test_local_defaults_and_helpers():
    assert LOCAL_DEFAULTS["mode"] == "peer" and LOCAL_DEFAULTS["multicast"] is False
    assert local_endpoint(7447) == "tcp/127.0.0.1:7447"
    with pytest.raises(ValueError):
        local_endpoint(70000)
    port = free_tcp_port()
    assert 0 < port < 65536
    assert mp_context().get_start_method() == "spawn"


# -- Inbox without a network -----------------------------------------------------------------
def test_inbox_decodes_and_counts_drops(caplog):
    inbox = Inbox("test", expect="migrants", limits=LIMITS, maxsize=5, log_interval=60.0)
    key = keys.migrants(RUN, "a", "b")
    good = encode("migrants", "a", 0, migrants_body())
    with caplog.at_level(logging.WARNING, logger="archipel.shared.bus.session"):
        inbox.callback(FakeSample(key, RuntimeError("boom")))  # the callback must not raise
        inbox.callback(FakeSample(key, good))
        inbox.callback(FakeSample(key, b"\xc1 garbage"))
        inbox.callback(FakeSample(key, b"\xc1 more garbage"))
        inbox.callback(FakeSample(keys.migrants(RUN, "c", "b"), good))  # body says src a
        inbox.callback(FakeSample(key, encode("join", "a", 1, {"host": "h", "pid": 1, "count": 1})))
        inbox.callback(FakeSample(key, good, kind=zenoh.SampleKind.DELETE))
        assert len(inbox) == 5
        inbox.callback(FakeSample(key, good))  # the queue is full
        msgs = inbox.drain()
    assert [m.kind for m in msgs] == ["migrants"]
    assert msgs[0].body["X"].shape == (4, N_VAR)
    assert inbox.dropped == {
        "not_msgpack": 2,
        "key_mismatch": 1,
        "unexpected_kind": 1,
        "callback_error": 1,
        "delete": 1,
        "queue_full": 1,
    }
    warnings = [r for r in caplog.records if r.levelno == logging.WARNING]
    assert sum("not_msgpack" in r.getMessage() for r in warnings) == 1  # rate-limited
    assert len(warnings) == 6  # one per reason
    assert inbox.drain() == [] and inbox.received == 5


def test_inbox_refuses_oversized_payloads_before_copying_and_bounds_its_bytes():
    """A payload over limits.max_payload is never copied; the queue holds max_bytes."""
    good = encode("migrants", "a", 0, migrants_body())
    inbox = Inbox("test", limits=Limits(max_payload=len(good)), max_bytes=2 * len(good))
    key = keys.migrants(RUN, "a", "b")
    big = FakeSample(key, good + b"\0")
    inbox.callback(big)
    assert big.payload.copies == 0 and len(inbox) == 0
    samples = [FakeSample(key, good) for _ in range(3)]
    for sample in samples:
        inbox.callback(sample)
    assert [s.payload.copies for s in samples] == [1, 1, 0]  # the third finds no room
    assert inbox.dropped == {"too_large": 1, "queue_full": 1}
    assert len(inbox.drain()) == 2
    inbox.callback(samples[2])  # drained bytes make room again
    assert len(inbox) == 1


def test_inbox_drain_respects_max_items():
    inbox = Inbox()
    key = keys.stats(RUN, "1")
    for i in range(3):
        body = stats_body("1", i, 2)
        inbox.callback(FakeSample(key, encode("stats", "1", i, body)))
    assert [m.seq for m in inbox.drain(max_items=2)] == [0, 1]
    assert [m.body["gen"].tolist() for m in inbox.drain()] == [[2]]


def test_writer_checks_keys_before_touching_zenoh():
    w = BusWriter(session=None, sender="a")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="not an archipel key"):
        w.put("other/x", "stats", {})
    with pytest.raises(ValueError, match="does not travel"):
        w.put(keys.stats(RUN, "a"), "migrants", migrants_body())
    with pytest.raises(ValueError, match="queryable"):
        w.publisher(keys.config(RUN))
    with pytest.raises(ValueError, match="not a queryable"):
        w.serve(keys.stats(RUN, "a"), lambda r: ("status", {}))
    with pytest.raises(ValueError, match="sender"):
        BusWriter(session=None, sender="a/b")  # type: ignore[arg-type]
    assert w.seq == 0


# -- two real sessions, two processes -----------------------------------------------------------
def _listener(port: int, out: Any) -> None:
    """Island ``b`` plus the coordinator's queryables: listens on loopback, reports back."""
    logging.basicConfig(level=logging.WARNING)
    with opened(make_config("peer", listen=[local_endpoint(port)], multicast=False)) as s:
        inbox = Inbox("b", expect="migrants", limits=LIMITS).subscribe(
            s, keys.migrants_to(RUN, "b")
        )
        alive = AliveWatch(s, RUN)
        writer = BusWriter(s, "coordinator")
        writer.serve(keys.config(RUN), lambda req: ("config", {"run": RUN, "config": {"n": 2**70}}))

        def command(req):
            assert req is not None and req.kind == "command"
            return "command_reply", {"ok": True, "message": f"did {req.body['command']}", "seq": 1}

        writer.serve(keys.coordinator_command(RUN), command)
        out.put(("ready", None))
        got, changes = [], []
        deadline = time.monotonic() + WAIT
        while time.monotonic() < deadline:
            got += inbox.drain()
            changes += [(c.fields.get("island"), c.alive) for c in alive.drain()]
            done = got and inbox.dropped["not_msgpack"] and inbox.dropped["key_mismatch"]
            if done and ("a", False) in changes:
                break
            time.sleep(0.01)
        out.put(("listener", {"got": got, "dropped": dict(inbox.dropped), "alive": changes}))


def _connector(port: int, out: Any) -> None:
    """Island ``a``: connects, sends garbage, a mismatched and a valid batch, and queries."""
    logging.basicConfig(level=logging.WARNING)
    s = open_session(make_config("peer", connect=[local_endpoint(port)], multicast=False))
    try:
        token = s.liveliness().declare_token(keys.alive_island(RUN, "a"))
        writer = BusWriter(s, "a", limits=LIMITS)
        key, wrong = keys.migrants(RUN, "a", "b"), keys.migrants(RUN, "c", "b")
        report: dict[str, Any] = {"matched": writer.wait_matching(key, WAIT)}
        writer.wait_matching(wrong, WAIT)
        s.put(key, b"\xc1 not msgpack", encoding=MSGPACK)
        writer.put(wrong, "migrants", migrants_body())
        report["seq"] = writer.put(key, "migrants", migrants_body())
        replies: list = []
        deadline = time.monotonic() + WAIT
        while not replies and time.monotonic() < deadline:  # routes to the queryable settle
            replies = query(s, keys.config(RUN), expect="config", timeout=2.0)
        report["config"] = [(m.kind, m.sender, m.body) for m in replies]
        cmd = writer.encode("command", {"command": "pause", "args": {}})
        report["command"] = [
            m.body for m in query(s, keys.coordinator_command(RUN), request=cmd, expect=None)
        ]
        try:
            query(s, keys.coordinator_command(RUN), request=b"junk")
            report["bad_request"] = None
        except ValueError as e:
            report["bad_request"] = str(e)
        out.put(("connector", report))
        token.undeclare()
    finally:
        close_session(s)


@pytest.fixture
def spawn() -> Iterator[tuple[Any, Callable[..., Any]]]:
    """Start children with spawn; on teardown join, terminate, kill -- none survives."""
    ctx = mp_context()
    procs = []

    def start(target: Callable[..., None], *args: Any) -> Any:
        p = ctx.Process(target=target, args=args, daemon=True)
        p.start()
        procs.append(p)
        return p

    yield ctx, start
    for p in procs:
        p.join(timeout=5)
        if p.is_alive():
            p.terminate()
            p.join(timeout=5)
        if p.is_alive():
            p.kill()
            p.join(timeout=5)
        assert not p.is_alive()


def _expect(q: Any, tag: str) -> Any:
    try:
        got_tag, value = q.get(timeout=WAIT)
    except queue.Empty:
        pytest.fail(f"no {tag!r} report within {WAIT} s")
    assert got_tag == tag
    return value


@pytest.mark.timeout(90)
def test_two_processes_exchange_migrants_and_queries(spawn):
    ctx, start = spawn
    port = free_tcp_port()
    out = ctx.Queue()
    listener = start(_listener, port, out)
    _expect(out, "ready")
    connector = start(_connector, port, out)
    c = _expect(out, "connector")
    result = _expect(out, "listener")
    listener.join(WAIT)
    connector.join(WAIT)
    assert listener.exitcode == 0 and connector.exitcode == 0

    assert c["matched"] is True and c["seq"] == 1  # seq 0 went to the mismatched key
    assert c["config"] == [("config", "coordinator", {"run": RUN, "config": {"n": 2**70}})]
    assert c["command"] == [{"ok": True, "message": "did pause", "seq": 1}]
    assert c["bad_request"] is not None and "not_msgpack" in c["bad_request"]

    (msg,) = result["got"]
    assert (msg.kind, msg.sender, msg.seq) == ("migrants", "a", 1)
    want = migrants_body()
    for name in ("X", "F", "V", "CV"):
        assert msg.body[name].tobytes() == want[name].tobytes()
    assert result["dropped"] == {"not_msgpack": 1, "key_mismatch": 1}
    assert ("a", True) in result["alive"] and ("a", False) in result["alive"]


# -- the exit-hang workaround ------------------------------------------------------------------
@pytest.mark.timeout(60)
def test_forgotten_session_with_callback_subscriber_does_not_hang_exit():
    code = textwrap.dedent(
        """
        from archipel.shared.bus.session import open_session
        s = open_session()
        s.declare_subscriber("archipel/x/**", lambda sample: None)
        print("open", flush=True)
        """
    )
    p = subprocess.Popen(
        [sys.executable, "-c", code], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )
    try:
        out, err = p.communicate(timeout=20)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert p.returncode == 0, err.decode()
    assert out.strip() == b"open"


def test_drop_log_reports_what_it_suppressed(caplog):
    inbox = Inbox("rl", log_interval=0.05)
    key = keys.migrants(RUN, "a", "b")
    with caplog.at_level(logging.WARNING, logger="archipel.shared.bus.session"):
        for _ in range(3):
            inbox.callback(FakeSample(key, b"\xc1"))
            inbox.drain()
        time.sleep(0.06)
        inbox.callback(FakeSample(key, b"\xc1"))
        inbox.drain()
    messages = [r.getMessage() for r in caplog.records]
    assert len(messages) == 2 and "(2 more since the last report)" in messages[1]
    assert inbox.dropped["not_msgpack"] == 4
