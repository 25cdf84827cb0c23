"""Put a recorded run back on a bus: ``archipel replay FILE --republish ENDPOINT``.

Every recorded message goes out again on its recorded key (under ``--run NAME``, the
``archipel/<run>/`` prefix is rewritten) with its recorded payload bytes and zenoh encoding,
at ``speed`` times the recorded pace (the receive-time deltas divided by ``speed``; 0: as
fast as possible). Every key is published with congestion control BLOCK and one priority,
so a fast replay loses nothing and keeps the recorded order (the live run used DROP for
stats and a higher priority for control and topology). The recorder's liveliness channel
becomes liveliness tokens again: declared on "alive", undeclared on "not alive".

``archipel ctl watch`` asks the coordinator's ``coordinator/status`` queryable, which a
recording cannot answer, so the republisher serves it: :class:`ReplayStatus` feeds the
messages republished so far into the coordinator's own run state and serves its status map
(its times are recorded times; it adds a ``replay`` entry). It also
serves ``config`` (the recorded configuration and scenario, so ``archipel record`` on the
new bus stores them) and refuses every ``coordinator/command``. When the recording ends the
state turns ``finished`` and the status stays up ``linger`` seconds, so watchers see it.

A bus that already carries the target run (any liveliness token under
``archipel/<run>/alive/**``) is refused: a replay must not feed a live run's islands.
"""

from __future__ import annotations

import contextlib
import math
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import zenoh

from archipel.coordinator.replay import ReplayStatus
from archipel.shared.bus import keys as bus_keys
from archipel.shared.bus.auth import run_auth
from archipel.shared.bus.session import (
    MSGPACK,
    BusWriter,
    close_session,
    make_config,
    open_session,
    wait_connected,
)
from archipel.shared.errors import ArchipelError, InputError, Unreachable
from archipel.shared.log.reader import Log, LogError, Record, read_log

__all__ = ["RepublishOptions", "RepublishResult", "republish", "run_republish"]

SENDER = "replay"  # the sender of the status, config and command replies
CONNECT_TIMEOUT_S = 5.0  # for the endpoint to answer
SUBSCRIBER_WAIT_S = 2.0  # for a subscriber to match before the first message
SETTLE_S = 0.3  # after the first match (routes to a just-connected peer need a moment)
LIVE_CHECK_S = 1.0  # liveliness query for a live run of the target name
STATUS_EVERY_S = 0.1  # status snapshot refresh
HV_EVERY_S = 0.5  # merged hypervolume recomputation, at most
PROGRESS_EVERY_S = 2.0  # progress lines on stderr
_SET_NAMES = {"migration_interval": "interval", "migration_size": "size"}


@dataclass(frozen=True)
class RepublishOptions:
    """Where and how to republish: ``connect`` and/or ``listen`` endpoints, zenoh ``mode``,
    ``speed`` (0: no sleeping), ``run`` (the new run name; None keeps the recorded one),
    ``linger`` (seconds the status stays up after the end), ``progress_every`` and
    ``secret``, which signs the status, config and command replies (the recorded messages
    go out as recorded, without tags)."""

    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    mode: str = "peer"
    speed: float = 1.0
    run: str | None = None
    linger: float = 3.0
    progress_every: float = PROGRESS_EVERY_S
    secret: bytes | None = field(default=None, repr=False)


@dataclass(frozen=True)
class RepublishResult:
    """What a republish did: records processed of ``total`` (messages ``sent`` plus
    liveliness changes), at ``position_s`` of ``duration_s`` recorded seconds."""

    run: str
    records: int
    total: int
    sent: int
    liveliness: int
    keys: int
    position_s: float
    duration_s: float
    elapsed_s: float
    interrupted: bool


def rename(topic: str, old: str | None, new: str) -> str:
    """``topic`` with its ``archipel/<old>/`` prefix replaced by ``archipel/<new>/``."""
    head = f"{bus_keys.ROOT}/{old}/"
    if not old or not topic.startswith(head):
        return topic
    return f"{bus_keys.ROOT}/{new}/{topic[len(head) :]}"


# -- the republisher -------------------------------------------------------------------------
class _Bus:
    """The republisher's session: publishers per recorded channel, liveliness tokens and
    the status, config and command queryables."""

    def __init__(
        self, session: zenoh.Session, lg: Log, old: str | None, run: str, secret: bytes | None
    ) -> None:
        self.session, self.run = session, run
        self.writer = BusWriter(session, SENDER, auth=run_auth(run, secret))
        self.publishers: dict[int, zenoh.Publisher] = {}
        self.tokens: dict[str, Any] = {}
        for cid, ch in lg.channels.items():
            if ch.kind == "liveliness":
                continue
            enc = ch.metadata.get("zenoh_encoding")
            self.publishers[cid] = session.declare_publisher(
                rename(ch.topic, old, run),
                encoding=zenoh.Encoding(enc) if enc else MSGPACK,
                congestion_control=zenoh.CongestionControl.BLOCK,
                priority=zenoh.Priority.DATA,
            )
        self.status: dict[str, Any] = {}
        self.writer.serve(
            bus_keys.coordinator_status(run), lambda _: ("status", self._status()), expect=()
        )
        refusal = f"this is a replay of {lg.path.name}: it takes no commands"
        self.writer.serve(
            bus_keys.coordinator_command(run),
            lambda _: ("command_reply", {"ok": False, "message": refusal, "seq": None}),
            expect="command",
        )
        if lg.config is not None:
            body: dict[str, Any] = {"run": run, "config": lg.config}
            if lg.scenario is not None:
                body["scenario"] = lg.scenario.text
            self.writer.serve(bus_keys.config(run), lambda _: ("config", body), expect=())

    def _status(self) -> dict[str, Any]:
        return {"run": self.run, "status": self.status}

    def wait_subscribers(self, timeout: float, stop: threading.Event) -> bool:
        """Until some publisher has a matching subscriber (then SETTLE_S more), at most
        ``timeout`` seconds; True if one matched."""
        deadline = time.monotonic() + timeout
        while not stop.is_set() and time.monotonic() < deadline:
            if any(p.matching_status for p in self.publishers.values()):
                stop.wait(SETTLE_S)
                return True
            stop.wait(0.02)
        return False

    def send(self, r: Record, old: str | None) -> bool:
        """Republish one record (a message, or a liveliness change); False if skipped."""
        if r.kind == "liveliness":
            if r.liveliness is None:
                return False
            key = rename(r.liveliness["key"], old, self.run)
            if r.liveliness["alive"] and key not in self.tokens:
                self.tokens[key] = self.session.liveliness().declare_token(key)
            elif not r.liveliness["alive"] and key in self.tokens:
                self.tokens.pop(key).undeclare()
            return True
        pub = self.publishers.get(r.channel_id)
        if pub is None:
            return False
        pub.put(r.data, timestamp=self.session.new_timestamp())
        return True

    def close(self) -> None:
        """Withdraw the tokens, undeclare publishers and queryables (the session stays)."""
        for t in [*self.tokens.values(), *self.publishers.values()]:
            with contextlib.suppress(Exception):
                t.undeclare()
        self.tokens.clear()
        self.publishers.clear()
        self.writer.close()


def _live_tokens(session: zenoh.Session, run: str) -> list[str]:
    """Liveliness tokens of ``run`` already on the bus (a live run, or another replay)."""
    replies = session.liveliness().get(bus_keys.alive(run), timeout=LIVE_CHECK_S)
    return sorted(str(r.ok.key_expr) for r in replies if r.ok is not None)


def republish(
    lg: Log,
    session: zenoh.Session,
    opts: RepublishOptions,
    stop: threading.Event,
    progress: Callable[[str], None] = lambda _: None,
) -> RepublishResult:
    """Republish the intact part of ``lg`` on ``session`` (see the module docstring) until
    the end, or until ``stop`` is set; serve the status meanwhile and ``opts.linger``
    seconds after the end. Raises InputError when the target run is live on the bus."""
    old = lg.run
    run = bus_keys.check_name(opts.run or old or "replay", "run name")
    live = _live_tokens(session, run)
    if live:
        raise InputError(
            f"run {run!r} is live on this bus ({', '.join(live[:3])}): republishing would feed "
            "it recorded messages; choose another name with --run"
        )
    t0 = lg.start_time or 0
    duration = ((lg.end_time or t0) - t0) / 1e9
    total = lg.message_count
    status = ReplayStatus(lg.config)
    bus = _Bus(session, lg, old, run, opts.secret)
    n_keys = len(bus.publishers)
    counts = {"records": 0, "sent": 0, "liveliness": 0}
    pos = 0.0
    started = time.monotonic()
    last_status = last_progress = -math.inf

    def replay_info(done: bool) -> dict[str, Any]:
        return {
            "file": lg.path.name,
            "complete": lg.complete,
            "speed": opts.speed,
            "position_s": round(pos, 3),
            "duration_s": round(duration, 3),
            "messages": counts["records"],
            "total": total,
            "done": done,
        }

    def tick(force: bool = False, done: bool = False) -> None:
        nonlocal last_status, last_progress
        now = time.monotonic()
        if force or now - last_status >= STATUS_EVERY_S:
            bus.status = status.snapshot(pos, finished=done, replay=replay_info(done))
            last_status = now
        if force or now - last_progress >= opts.progress_every:
            share = 100.0 * counts["records"] / total if total else 100.0
            progress(
                f"republishing run {run}: {counts['records']}/{total} messages ({share:.0f}%), "
                f"at {pos:.1f} of {duration:.1f} s recorded, {now - started:.1f} s elapsed"
            )
            last_progress = now

    try:
        tick(force=True)
        if not bus.wait_subscribers(SUBSCRIBER_WAIT_S, stop):
            progress("no subscriber matched yet; republishing anyway")
        started = time.monotonic()
        for r in lg.records(limits=status.limits):
            if stop.is_set():
                break
            at = (r.log_time - t0) / 1e9
            if opts.speed > 0:
                due = started + at / opts.speed
                while (left := due - time.monotonic()) > 0 and not stop.wait(min(left, 0.05)):
                    tick()
                if stop.is_set():
                    break
            if bus.send(r, old):
                counts["liveliness" if r.kind == "liveliness" else "sent"] += 1
            counts["records"] += 1
            pos = max(pos, at)
            status.add(r, pos)
            tick()
        interrupted = stop.is_set()
        elapsed = time.monotonic() - started
        tick(force=True, done=not interrupted)
        if not interrupted and opts.linger > 0:
            progress(f"end of the recording; serving the status {opts.linger:g} s more")
            stop.wait(opts.linger)  # watchers see "finished"
    finally:
        bus.close()
    return RepublishResult(
        run=run,
        records=counts["records"],
        total=total,
        sent=counts["sent"],
        liveliness=counts["liveliness"],
        keys=n_keys,
        position_s=pos,
        duration_s=duration,
        elapsed_s=elapsed,
        interrupted=interrupted,
    )


def _open(opts: RepublishOptions) -> zenoh.Session:
    """A session on the endpoints; InputError (2) for a bad or busy endpoint,
    Unreachable (3) when nothing answers on a connect endpoint."""
    where = ", ".join(opts.connect or opts.listen)
    if opts.mode == "client" and opts.listen:
        raise InputError("--republish-listen needs --mode peer (a client cannot listen)")
    try:
        cfg = make_config(opts.mode, listen=opts.listen, connect=opts.connect)
        if opts.connect and opts.mode == "client":
            cfg.insert_json5("connect/timeout_ms", str(int(CONNECT_TIMEOUT_S * 1000)))
        session = open_session(cfg)
    except ValueError as e:
        raise InputError(str(e)) from None
    except zenoh.ZError as e:
        why = str(e).split(" at /")[0].strip()  # drop zenoh's source location
        if opts.listen:
            raise InputError(f"cannot listen on {where}: {why}") from None
        raise Unreachable(f"cannot open a zenoh session on {where}: {why}") from None
    if opts.connect and not wait_connected(session, CONNECT_TIMEOUT_S):
        close_session(session)
        raise Unreachable(
            f"nothing answered on {where} within {CONNECT_TIMEOUT_S:g} s "
            "(a router or a listening peer must be there; or use --republish-listen)"
        )
    return session


def _stderr(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def run_republish(
    file: Path,
    opts: RepublishOptions,
    *,
    strict: bool = False,
    say: Callable[[str], None] = _stderr,
) -> RepublishResult:
    """The ``replay --republish`` command: read FILE (salvaging an unfinished one unless
    ``strict``), republish it until the end or SIGINT/SIGTERM, report through ``say``."""
    from archipel.shared.log.recorder import stop_on_signals

    if opts.run is not None:
        try:
            bus_keys.check_name(opts.run, "--run")
        except ValueError as e:
            raise InputError(str(e)) from None
    try:
        lg = read_log(file, strict=strict)
    except LogError as e:
        raise InputError(str(e)) from None
    if lg.salvaged:
        say(f"warning: {lg.note}")
    where = ", ".join(opts.connect or opts.listen)
    with stop_on_signals() as stop:
        session = _open(opts)
        try:
            say(f"republishing {file.name} on {where} at speed {opts.speed:g} (Ctrl-C stops)")
            res = republish(lg, session, opts, stop, say)
        except LogError as e:  # the file changed while it was being republished
            raise InputError(str(e)) from None
        except zenoh.ZError as e:
            raise ArchipelError(f"republishing on {where} failed: {e}") from None
        finally:
            close_session(session)
    say(
        f"{'interrupted: ' if res.interrupted else ''}republished {res.records} of {res.total} "
        f"messages ({res.sent} on {res.keys} keys, {res.liveliness} liveliness changes) as "
        f"run {res.run}, {res.position_s:.1f} of {res.duration_s:.1f} s recorded, in "
        f"{res.elapsed_s:.1f} s"
    )
    return res
