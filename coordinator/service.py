"""The coordinator: membership, topology, the merged archive, termination and commands.

One :class:`Coordinator` per run. It opens a zenoh session (the embedded default: peer mode,
listening on ``tcp/127.0.0.1:<port>``, multicast off), serves ``config`` (with a checkpoint to
resume from when the query names an island that has one), ``coordinator/join``,
``coordinator/status`` and ``coordinator/command``, watches ``alive/island/*``, publishes the
topology on every membership change, merges island fronts into the :class:`Archive`, publishes
``coordinator/front`` (throttled) and ``events``, and decides when to stop.

A coordinator can also be rebuilt from the run's bus log before it opens
(:meth:`Coordinator.replay`, used by ``archipel coordinator --resume``): the recorded island
messages go through the same handlers as live ones.

Threading: zenoh callbacks only enqueue (inboxes) or answer from a snapshot (queryables); all
state changes happen in :meth:`Coordinator.tick`, on the caller's thread. The caller drives
it (``archipel run`` / ``archipel coordinator``) with :meth:`serve` or its own loop.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import math
import threading
import time
from collections import Counter, deque
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import zenoh

from archipel.coordinator.archive import Archive
from archipel.coordinator.history import History
from archipel.coordinator.termination import Termination, TerminationRules
from archipel.coordinator.topology import KINDS, Topology, build_topology, natural_key
from archipel.shared.bus import codec
from archipel.shared.bus import keys as bus_keys
from archipel.shared.bus.schema import Limits
from archipel.shared.bus.session import (
    MSGPACK,
    AliveWatch,
    BusWriter,
    Inbox,
    close_session,
    make_config,
    open_session,
)
from archipel.shared.log.recorder import Recorder, RecorderStats
from archipel.shared.moea.indicators import normalised_hypervolume
from archipel.shared.moea.population import Population
from archipel.shared.runconfig import RunConfig

__all__ = ["Coordinator", "CoordinatorOptions", "IslandRecord", "parse_set"]

log = logging.getLogger("archipel.coordinator")

TICK_S = 0.02
HV_MIN_S = 0.1  # recompute the merged hypervolume at most this often
MERGE_MIN_S = 0.05  # merge island fronts into the archive at most this often
RECONCILE_S = 2.0  # re-send pause/resume to an island whose stats disagree, at most this often
RATE_WINDOW_S = 3.0  # evaluations per second over this window
MAX_RESPAWNS = 3
DRAIN_MAX = 2000  # messages decoded per inbox and tick: a flood delays, never starves, the rest
REJOIN_GRACE_S = 2.0  # extra time for tokens to come back after the coordinator's link did
RESPAWN_JOIN_S = 30.0  # a respawned island that has not joined by then has failed
REJOIN_WAIT_S = 10.0  # a resumed coordinator waits this long for the islands to come back
STARTED_NOTE = "started with"  # the note event that marks the start (resume looks for it)
REPLAY_MAX_PENDING = 256  # replayed fronts held before an intermediate merge
REPLAY_HV_SAMPLES = 200  # archive snapshots whose hypervolume a replay computes, at most
REPLAYED = {  # message kind -> the inbox (and so the handler) that takes it, live and replayed
    "stats": "stats",
    "front": "fronts",
    "checkpoint": "checkpoints",
    "migrants": "migrants",
}

# `set KEY=VALUE`: canonical name, (minimum or allowed values); aliases map to the canonical
SET_KEYS: dict[str, tuple[str, Any]] = {
    "migration_interval": ("migration_interval", 1),
    "interval": ("migration_interval", 1),
    "migration.interval": ("migration_interval", 1),
    "migration_size": ("migration_size", 0),
    "size": ("migration_size", 0),
    "migration.size": ("migration_size", 0),
    "topology": ("topology", KINDS),
    "migration.topology": ("topology", KINDS),
    "k": ("k", 1),
    "migration.k": ("k", 1),
    "checkpoint_every": ("checkpoint_every", 0),
    "front_every": ("front_every", 1),
}


def parse_set(args: Mapping[str, Any]) -> dict[str, Any]:
    """Validate ``set`` arguments into canonical names; ValueError names the bad one."""
    if not args:
        raise ValueError("set needs at least one KEY=VALUE")
    out: dict[str, Any] = {}
    for k, v in args.items():
        if k not in SET_KEYS:
            known = sorted({c for c, _ in SET_KEYS.values()})
            raise ValueError(f"set: unknown key {k!r}; settable: {', '.join(known)}")
        name, rule = SET_KEYS[k]
        if isinstance(rule, tuple):
            if v not in rule:
                raise ValueError(f"set {k}: must be one of {', '.join(rule)}, got {v!r}")
        else:
            if isinstance(v, str) and v.strip().lstrip("-").isdigit():
                v = int(v)
            if isinstance(v, bool) or not isinstance(v, int) or v < rule:
                raise ValueError(f"set {k}: must be an integer >= {rule}, got {v!r}")
        out[name] = v
    return out


@dataclass
class CoordinatorOptions:
    """How a coordinator runs (the run configuration itself is a :class:`RunConfig`)."""

    run: str
    config: RunConfig
    listen: list[str] = field(default_factory=list)
    connect: list[str] = field(default_factory=list)
    mode: str = "peer"
    scenario_text: str | None = None
    expected: int | None = None  # wait for this many islands before starting the clock
    reserved_ids: tuple[str, ...] = ()  # ids the local launcher hands out itself
    archive_capacity: int = 1000
    rules: TerminationRules = field(default_factory=TerminationRules)
    front_throttle: float = 1.0  # seconds between coordinator/front publications
    final_wait: float = 15.0  # seconds to wait for final fronts after stop
    fail_grace: float = 1.0  # seconds a vanished island has to show its final checkpoint
    stop_when_empty: bool = True  # stop once every island that joined has gone
    record: Path | None = None  # record the whole bus into this MCAP file (None: no log)
    scenario_name: str | None = None  # the scenario attachment's name in the log
    resumed_from: tuple[str, ...] = ()  # the logs this run was rebuilt from, oldest first
    rejoin_wait: float = REJOIN_WAIT_S  # after a resume: seconds for the islands to come back


@dataclass
class IslandRecord:
    """What the coordinator knows about one island."""

    id: str
    host: str = ""
    pid: int | None = None
    alive: bool = False
    state: str = "expected"  # expected, running, finished, left, failed, respawning, away, lost
    joined_at: float | None = None
    gone_at: float | None = None  # liveliness DELETE time, awaiting the verdict
    history: History = field(default_factory=History)
    last: dict[str, Any] | None = None  # latest stats body
    rates: deque = field(default_factory=lambda: deque(maxlen=256))
    last_consumed: dict[str, Any] | None = None
    batches_in: int = 0
    batches_out: int = 0
    last_sent: dict[str, Any] | None = None
    max_batch: int = -1
    final: bool = False
    last_front: Population | None = None
    front_gen: int = -1
    checkpoint: dict[str, Any] | None = None  # latest checkpoint body
    respawns: int = 0
    paused_sent_at: float = 0.0
    want_paused: bool | None = None  # a targeted pause/resume; None: follow the run
    respawned_at: float = 0.0

    @property
    def gen(self) -> int:
        return int(self.last["gen"]) if self.last else 0

    @property
    def evaluations(self) -> int:
        return int(self.last["evaluations"]) if self.last else 0

    def rate(self) -> float:
        """Evaluations per second over the last few seconds of statistics."""
        if len(self.rates) < 2:
            return 0.0
        t1, e1 = self.rates[-1]
        t0, e0 = next((t, e) for t, e in self.rates if t1 - t <= RATE_WINDOW_S)
        return (e1 - e0) / (t1 - t0) if t1 > t0 else 0.0

    def status_row(self) -> dict[str, Any]:
        """This island's row of the coordinator's status (plain data for the reply)."""
        last = self.last or {}
        return {
            "id": self.id,
            "alive": self.alive,
            "state": self.state,
            "host": self.host,
            "pid": self.pid,
            "gen": self.gen,
            "evaluations": self.evaluations,
            "evals_per_s": round(self.rate(), 1),
            "front_size": last.get("front_size"),
            "hv": last.get("hv"),
            "pc1": last.get("pc1"),
            "pc2": last.get("pc2"),
            "feasible_share": last.get("feasible_share"),
            "paused": last.get("paused"),
            "last_migration": self.last_consumed,
            "last_sent": self.last_sent,
            "batches_in": self.batches_in,
            "batches_out": self.batches_out,
            "respawns": self.respawns,
            "final": self.final,
            "dropped": dict(last.get("dropped") or {}),
        }


class _ReplayInbox:
    """Stands in for an :class:`Inbox` while a log is replayed: the live handlers drain it
    as they drain a subscription's (the messages come decoded from the log)."""

    def __init__(self) -> None:
        self.messages: list[codec.Message] = []
        self.dropped: Counter[str] = Counter()

    def put(self, msg: codec.Message) -> None:
        """Queue one recorded message for the next drain."""
        self.messages.append(msg)

    def drain(self, max_items: int | None = None) -> list[codec.Message]:
        """The queued messages, in order (at most ``max_items``)."""
        n = len(self.messages) if max_items is None else max_items
        out, self.messages = self.messages[:n], self.messages[n:]
        return out

    def drop(self, reason: str, detail: str = "") -> None:
        """Count one message a handler rejected."""
        self.dropped[reason] += 1
        log.debug("replay: dropped (%s) %s", reason, detail)

    def close(self) -> None:
        """Nothing to undeclare."""


@dataclass
class _Replay:
    """A replay's bookkeeping: the latest archive snapshot not yet installed, the island
    that sent each of its members, and the archive's size and hypervolume as last known."""

    total: int  # coordinator/front messages in the replayed logs
    stride: int  # the hypervolume of every stride-th snapshot (and the last) is computed
    boxes: dict[str, _ReplayInbox] = field(default_factory=dict)  # as Coordinator.inboxes
    seen: int = 0
    snapshot: Mapping[str, Any] | None = None
    sources: list[str] = field(default_factory=list)  # the snapshot members' islands
    member_src: dict[bytes, str] = field(default_factory=dict)  # X row -> island (members)
    front_src: dict[bytes, str] = field(default_factory=dict)  # X row -> island (since then)
    at: tuple[int, float] = (0, 0.0)  # (size, hv) of the archive as last known


def _rows(X: Any) -> list[bytes]:
    """Each row of X as bytes: an exact, hashable key for a decision vector."""
    X = np.ascontiguousarray(X, dtype=np.float64)
    if X.ndim != 2 or X.shape[0] == 0:
        return []
    return X.view(np.dtype((np.void, X.shape[1] * 8))).ravel().tolist()


class Coordinator:
    """The coordinator of one run; see the module docstring."""

    def __init__(
        self,
        options: CoordinatorOptions,
        *,
        on_failed: Callable[[str], bool] | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.opt = options
        self.run = bus_keys.check_name(options.run, "run name")
        self.config = options.config
        self.clock = clock
        self.on_failed = on_failed
        built = options.config.build()
        self.problem, self.scenario, self.algorithm = built.problem, built.scenario, built.algorithm
        p = self.problem
        self.n_con = len(p.constraint_names)
        self.limits = Limits(n_var=p.n_var, n_obj=p.n_obj, n_con=self.n_con)
        self.archive = Archive(
            options.archive_capacity, self.algorithm.ref_dirs, p.n_var, p.n_obj, self.n_con
        )
        self.hv_ideal, self.hv_reference = p.hv_box()
        self._hv_version, self._hv, self._hv_at, self._hv_cost = -1, 0.0, -1e9, 0.0
        self._pending_fronts: dict[str, list[dict[str, Any]]] = {}
        self._merged_at, self._merge_cost = -1e9, 0.0
        self.termination = Termination(options.rules)
        self.islands: dict[str, IslandRecord] = {}
        for i in options.reserved_ids:
            self.islands[i] = IslandRecord(bus_keys.check_name(i, "island id"))
        self.migration = dict(options.config.migration)
        self.topology = Topology(0, (), ())
        self.events: list[dict[str, Any]] = []
        self.archive_history: list[dict[str, Any]] = []
        self.archive_at_gen: dict[int, tuple[int, float]] = {}
        self.t0 = clock()
        self.started = not options.expected
        self.started_at: float | None = self.t0 if self.started else None
        self.paused = False
        self.stop_reason: str | None = None
        self.stop_deadline: float | None = None
        self.done = False
        self._lock = threading.Lock()  # guards the fields queryables read or write
        self._commands: deque[tuple[int, str, dict[str, Any], list[str] | None]] = deque()
        self._control_seq = 0
        self._status: dict[str, Any] = {}
        self._front_published = (-1, 0.0)
        self._join_log: deque[tuple[str, str, int]] = deque()
        self.session: zenoh.Session | None = None
        self.writer: BusWriter | None = None
        self._entities: list[Any] = []
        self.inboxes: dict[str, Inbox | _ReplayInbox] = {}
        self.alive_watch: AliveWatch | None = None
        self.recorder: Recorder | None = None
        self._had_router = False  # seen a router once: losing all of them is our outage
        self._was_isolated = False
        self.recorder_stats: RecorderStats | None = None
        self._away_until: float | None = None  # after a resume: the islands' deadline to return

    # -- lifecycle -----------------------------------------------------------------------
    def open(self) -> None:
        """Open the session, subscribe, declare the queryables and the coordinator token."""
        o = self.opt
        cfg = make_config(o.mode, listen=o.listen, connect=o.connect)
        self.session = s = open_session(cfg)
        run = self.run
        if o.record is not None:  # first, so the log holds everything from the start
            o.record.parent.mkdir(parents=True, exist_ok=True)
            self.recorder = Recorder(
                s,
                run,
                o.record,
                config={**self.config.to_dict(), "coordinator": self.log_settings()},
                scenario_text=o.scenario_text,
                scenario_name=o.scenario_name,
                overwrite=True,
            )
        self.writer = BusWriter(s, "coordinator", limits=self.limits)
        subs = {
            "stats": (bus_keys.all_stats(run), "stats"),
            "fronts": (bus_keys.all_fronts(run), "front"),
            "checkpoints": (bus_keys.all_checkpoints(run), "checkpoint"),
            "migrants": (bus_keys.all_migrants(run), "migrants"),
        }
        for name, (key, kind) in subs.items():
            box = Inbox(f"coordinator {name}", expect=kind, limits=self.limits, maxsize=50_000)
            self.inboxes[name] = box.subscribe(s, key)
        self.alive_watch = AliveWatch(s, run)
        self._refresh_status(self.clock())  # never answer a status query with nothing
        self._entities.append(s.declare_queryable(bus_keys.config(run), self._on_config))
        self.writer.serve(bus_keys.coordinator_join(run), self._on_join, expect="join")
        self.writer.serve(bus_keys.coordinator_status(run), self._on_status, expect=())
        self.writer.serve(bus_keys.coordinator_command(run), self._on_command, expect="command")
        self._entities.append(s.liveliness().declare_token(bus_keys.alive_coordinator(run)))
        if self._away_until is not None:  # resumed: the islands' wait starts now
            self._away_until = self.clock() + self.opt.rejoin_wait
        self._refresh_status(self.clock())

    def log_settings(self) -> dict[str, Any]:
        """This coordinator's own settings, recorded next to the run configuration (key
        ``coordinator``, which RunConfig.from_dict ignores) so a resume continues with them."""
        return {
            "rules": dataclasses.asdict(self.opt.rules),
            "archive_capacity": self.archive.capacity,
            "expected": self.opt.expected,
            "resumed_from": list(self.opt.resumed_from),
        }

    def close_recorder(self) -> RecorderStats | None:
        """Finish the log (idempotent); its final counts, or None when not recording."""
        if self.recorder is not None:
            self.recorder_stats = self.recorder.close()
            self.recorder = None
        return self.recorder_stats

    def close(self) -> None:
        """Finish the log, undeclare everything and close the session; never raises."""
        try:
            self.close_recorder()
        except Exception as e:  # the recorder logs its own failures; never raise here
            log.warning("closing the log failed: %s", e)
        for box in self.inboxes.values():
            box.close()
        if self.alive_watch is not None:
            self.alive_watch.close()
        for e in self._entities:
            try:
                e.undeclare()
            except Exception as exc:
                log.debug("undeclare failed: %s", exc)
        self._entities.clear()
        if self.writer is not None:
            self.writer.close()
        if self.session is not None:
            close_session(self.session)
            self.session = None

    def __enter__(self) -> Coordinator:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- queryables (zenoh threads: quick, snapshot-based) -------------------------------
    def _on_config(self, q: zenoh.Query) -> None:
        try:
            assert self.writer is not None
            island = q.parameters.get("island")
            with self._lock:
                cfg = self.config.to_dict()
                cfg["start_paused"] = (not self.started) or self.paused
                rec = self.islands.get(island) if island else None
                ckpt = rec.checkpoint if rec is not None else None
                if rec is not None:
                    cfg["batch_start"] = rec.max_batch + 1
            body: dict[str, Any] = {"run": self.run, "config": cfg}
            if self.opt.scenario_text is not None:
                body["scenario"] = self.opt.scenario_text
            key = bus_keys.config(self.run)
            q.reply(key, self.writer.encode("config", body), encoding=MSGPACK)
            if ckpt is not None:
                q.reply(key, self.writer.encode("checkpoint", ckpt), encoding=MSGPACK)
        except Exception as e:  # never raise into zenoh
            log.exception("config query failed")
            with contextlib.suppress(Exception):
                q.reply_err(f"{type(e).__name__}: {e}".encode())

    def _on_join(self, req: codec.Message | None) -> tuple[str, dict[str, Any]]:
        if req is None:
            raise ValueError("join needs a join request (host, pid, count)")
        b = req.body
        with self._lock:
            if self.stop_reason is not None:
                raise ValueError(f"the run is stopping ({self.stop_reason})")
            ids = []
            taken = set(self.islands) | {j[0] for j in self._join_log}
            i = 0
            while len(ids) < b["count"]:
                if str(i) not in taken:
                    ids.append(str(i))
                    taken.add(str(i))
                i += 1
            for x in ids:
                self._join_log.append((x, b["host"], b["pid"]))
        return "join_reply", {"run": self.run, "ids": ids}

    def _on_status(self, req: codec.Message | None) -> tuple[str, dict[str, Any]]:
        with self._lock:
            status = self._status
        return "status", {"run": self.run, "status": status}

    def _on_command(self, req: codec.Message | None) -> tuple[str, dict[str, Any]]:
        if req is None:
            raise ValueError("command needs a command request")
        b = req.body
        cmd, args, target = b["command"], dict(b["args"]), b.get("target")
        try:
            if cmd == "set":
                args = parse_set(args)
        except ValueError as e:
            return "command_reply", {"ok": False, "message": str(e), "seq": None}
        with self._lock:
            if self.stop_reason is not None and cmd != "stop":
                return "command_reply", {
                    "ok": False,
                    "message": f"the run is stopping ({self.stop_reason})",
                    "seq": None,
                }
            seq = self._control_seq
            self._control_seq += 1
            self._commands.append((seq, cmd, args, target))
        shown = " ".join(f"{k}={v}" for k, v in args.items()) if cmd == "set" else ""
        return "command_reply", {"ok": True, "message": f"{cmd} {shown}".strip(), "seq": seq}

    # -- publishing ----------------------------------------------------------------------
    def _put(self, key: str, kind: str, body: Mapping[str, Any]) -> None:
        assert self.writer is not None
        try:
            self.writer.put(key, kind, body)
        except Exception as e:
            log.warning("coordinator: could not publish %s: %s", kind, e)

    def now_s(self) -> float:
        """Seconds since the coordinator started."""
        return self.clock() - self.t0

    def event(self, event: str, island: str | None, reason: str, **details: Any) -> None:
        """Record and publish a run event."""
        e = {"time_s": round(self.now_s(), 3), "event": event, "island": island, "reason": reason}
        e["details"] = details
        self.events.append(e)
        log.info("event %s %s: %s", event, island or "", reason)
        self._put(
            bus_keys.events(self.run),
            "events",
            {"event": event, "island": island, "reason": reason, "details": details},
        )

    def control(
        self, command: str, args: dict[str, Any] | None = None, target: list[str] | None = None
    ) -> int:
        """Publish a control command with the next command seq; returns the seq."""
        with self._lock:
            seq = self._control_seq
            self._control_seq += 1
        self._send_control(seq, command, args or {}, target)
        return seq

    def _send_control(
        self, seq: int, command: str, args: dict[str, Any], target: list[str] | None
    ) -> None:
        body: dict[str, Any] = {"seq": seq, "command": command, "args": args}
        if target is not None:
            body["target"] = list(target)
        self._put(bus_keys.control(self.run), "control", body)

    def members(self) -> list[str]:
        """Islands holding a liveliness token now, in natural id order."""
        return sorted((i for i, r in self.islands.items() if r.alive), key=natural_key)

    def publish_topology(self, rebuild: bool = True) -> None:
        """Recompute the topology over the current members (new version) and publish it."""
        if rebuild:
            m = self.migration
            self.topology = build_topology(
                m["topology"], self.members(), self.topology.version + 1, m["k"], self.config.seed
            )
        body = self.topology.to_body()
        body["migration"] = {
            "interval": self.migration["interval"],
            "size": self.migration["size"],
            "mode": self.migration["mode"],
            "policy": "niche-elites",
        }
        self._put(bus_keys.topology(self.run), "topology", body)

    def hv(self, force: bool = False) -> float:
        """The merged archive's normalised hypervolume. Cached per archive version, and
        recomputed at most every ten times its own cost (a large 4-objective archive takes
        tens of ms), so the coordinator spends at most ~10% of its time on it."""
        if self._hv_version != self.archive.version:
            now = time.perf_counter()
            if force or now - self._hv_at >= max(HV_MIN_S, 10 * self._hv_cost):
                self._hv = float(self.archive.hv(self.hv_ideal, self.hv_reference))
                self._hv_version = self.archive.version
                self._hv_at = time.perf_counter()
                self._hv_cost = self._hv_at - now
        return self._hv

    def publish_front(self, now: float, force: bool = False) -> None:
        """coordinator/front when the archive changed, at most once per front_throttle."""
        version, last = self._front_published
        if self.archive.version == version:
            return
        if not force and now - last < self.opt.front_throttle:
            return
        if not force and self._pending_fronts and self.migration["mode"] != "sync":
            return  # publish merged states only: a resume takes every earlier front as merged
        a = self.archive.population
        body = {
            "version": self.archive.version,
            "X": np.asarray(a.X),
            "F": np.asarray(a.F),
            "V": np.asarray(a.V),
            "CV": np.asarray(a.CV),
            "contributors": sorted(self.archive.contributors, key=natural_key),
        }
        self._put(bus_keys.coordinator_front(self.run), "coordinator_front", body)
        self._front_published = (self.archive.version, now)

    # -- the tick ------------------------------------------------------------------------
    def record(self, island: str) -> IslandRecord:
        """The record of ``island``, created on first mention."""
        rec = self.islands.get(island)
        if rec is None:
            rec = self.islands[island] = IslandRecord(island)
        return rec

    def tick(self) -> None:
        """Process everything that arrived, then decide: topology, start, failures,
        commands, termination, publications and the status snapshot."""
        now = self.clock()
        changed = self._liveliness(now)
        self._away(now)
        self._checkpoints()
        self._stats(now)
        self._fronts(now)
        self._migrants()
        changed |= self._verdicts(now)
        if changed:
            self.publish_topology()
        self._joins()
        self._start_barrier(now)
        self._run_commands(now)
        self._reconcile(now)
        self.publish_front(now)
        self._terminate(now)
        self._refresh_status(now)

    def _joins(self) -> None:
        with self._lock:
            joins = list(self._join_log)
            self._join_log.clear()
            for island, host, pid in joins:
                rec = self.record(island)
                rec.host, rec.pid = host, pid

    def _liveliness(self, now: float) -> bool:
        assert self.alive_watch is not None
        changed = False
        for ch in self.alive_watch.drain():
            if ch.kind != "alive_island":
                continue
            island = ch.fields["island"]
            with self._lock:
                rec = self.record(island)
            if ch.alive and not rec.alive:
                rec.alive, rec.gone_at, rec.final = True, None, False
                again = rec.joined_at is not None
                rec.joined_at = now
                rec.state = "running"
                changed = True
                self.event(
                    "joined",
                    island,
                    "rejoined" if again else "joined",
                    host=rec.host,
                    pid=rec.pid,
                    generation=rec.gen,
                )
            elif not ch.alive and rec.alive:
                rec.alive, rec.gone_at = False, now
                changed = True
        return changed

    def _isolated(self) -> bool:
        """True while this coordinator, which reaches the islands through routers, has
        none: the tokens it lost then say nothing about the islands."""
        try:
            routers = list(self.session.info.routers_zid()) if self.session else []
        except Exception:  # a closing session
            return False
        if routers:
            self._had_router = True
            return False
        return self.opt.mode == "client" or self._had_router

    def _verdicts(self, now: float) -> bool:
        """Decide about islands whose token went away: left (final checkpoint seen) or
        failed (none within fail_grace); a failed island may be respawned. While the
        coordinator itself is cut off from its routers no island is declared failed, and
        each gets REJOIN_GRACE_S more once the link is back."""
        changed = False
        waiting = [
            r
            for r in self.islands.values()
            if not r.alive and r.gone_at is not None and not r.final
        ]
        if waiting and self._isolated():
            if not self._was_isolated:
                self.event("note", None, "no router reachable: failure verdicts deferred")
            self._was_isolated = True
            for rec in waiting:
                rec.gone_at = now + REJOIN_GRACE_S
        elif self._was_isolated and not waiting:
            self._was_isolated = False
        for rec in list(self.islands.values()):
            if rec.alive or rec.gone_at is None:
                continue
            if rec.final:
                rec.state, rec.gone_at = "finished", None
                self.event("left", rec.id, f"finished at generation {rec.gen}", generation=rec.gen)
            elif now - rec.gone_at >= self.opt.fail_grace:
                rec.state, rec.gone_at = "failed", None
                self.event(
                    "failed",
                    rec.id,
                    f"liveliness lost without a final checkpoint at generation {rec.gen}",
                    generation=rec.gen,
                    checkpoint_generation=rec.checkpoint["gen"] if rec.checkpoint else None,
                )
                if (
                    self.on_failed is not None
                    and self.stop_reason is None
                    and rec.respawns < MAX_RESPAWNS
                ):
                    try:
                        ok = self.on_failed(rec.id)
                    except Exception as e:
                        log.warning("respawn of island %s failed: %s", rec.id, e)
                        ok = False
                    if ok:
                        rec.respawns += 1
                        rec.state, rec.respawned_at = "respawning", now
                        gen = rec.checkpoint["gen"] if rec.checkpoint else 0
                        self.event("respawned", rec.id, f"restarted from generation {gen}")
        for rec in self.islands.values():
            if (
                rec.state == "respawning"
                and not rec.alive
                and now - rec.respawned_at > RESPAWN_JOIN_S
            ):
                rec.state = "failed"
                self.event(
                    "failed", rec.id, f"the respawned island did not join in {RESPAWN_JOIN_S:g} s"
                )
        return changed

    def _away(self, now: float) -> None:
        """After a resume: islands the log shows running that have not come back by the
        deadline finished or died while the coordinator was down; stop waiting for them."""
        if self._away_until is None or now < self._away_until:
            return
        self._away_until = None
        for rec in self.islands.values():
            if rec.state == "away" and not rec.alive:
                rec.state = "lost"
                self.event(
                    "failed",
                    rec.id,
                    f"not back {self.opt.rejoin_wait:g} s after the coordinator restarted "
                    f"(last seen at generation {rec.gen})",
                    generation=rec.gen,
                    checkpoint_generation=rec.checkpoint["gen"] if rec.checkpoint else None,
                    lost=True,
                )

    def _checkpoints(self) -> None:
        for msg in self.inboxes["checkpoints"].drain(DRAIN_MAX):
            b = msg.body
            rec = self.record(b["island"])
            with self._lock:
                rec.checkpoint = b
            if b["reason"] == "final":
                rec.final = True
                if rec.state == "running":
                    rec.state = "finished"

    def _stats(self, now: float) -> None:
        names = self.problem.objective_names
        for msg in self.inboxes["stats"].drain(DRAIN_MAX):
            b = msg.body
            rec = self.record(b["island"])
            gen = b["gen"]
            prev_gen = rec.last["gen"] if rec.last else -1
            rec.last = b
            rec.rates.append((now, b["evaluations"]))
            if gen < prev_gen:  # restarted from a checkpoint: history goes back with it
                rec.history.drop_from(gen)
                rec.rates.clear()
            if gen == prev_gen and rec.history:
                continue  # a heartbeat or the final repeat
            consumed = b["consumed"]
            if consumed:
                src, batch = consumed[-1]
                rec.batches_in += len(consumed)
                rec.last_consumed = {"src": src, "batch": batch, "gen": gen}
            row: dict[str, Any] = {"gen": gen, "evaluations": b["evaluations"]}
            row.update({f"mean_{n}": float(m) for n, m in zip(names, b["means"], strict=True)})
            row.update(
                pc1=b["pc1"],
                pc2=b["pc2"],
                feasible_share=b["feasible_share"],
                front_size=b["front_size"],
                hv=b["hv"],
                immigrants=b["immigrants"],
                population=b["population"],
                consumed=" ".join(f"{s}:{k}" for s, k in consumed),
                time_s=round(now - self.t0, 4),
            )
            rec.history.append(row)
            self.archive_at_gen[gen] = (len(self.archive), self.hv())

    def _fronts(self, now: float, force: bool = False) -> None:
        """Merge the island fronts that arrived into the archive: one merge per island,
        at most every five times the last merge's cost (merging into a large archive is
        the coordinator's main work), always when ``force``."""
        for msg in self.inboxes["fronts"].drain(DRAIN_MAX):
            b = msg.body
            rec = self.record(b["island"])
            if b["gen"] == rec.front_gen:
                # the final front repeats the one of its generation (and may be sent again):
                # merging a population twice changes a truncated archive, by arrival order
                continue
            rec.last_front = Population(b["X"], b["F"], b["V"], b["CV"])  # the latest sent
            rec.front_gen = b["gen"]
            self._pending_fronts.setdefault(b["island"], []).append(b)
        t = time.perf_counter()
        if not self._pending_fronts or (
            not force and t - self._merged_at < max(MERGE_MIN_S, 5 * self._merge_cost)
        ):
            return
        if self.migration["mode"] == "sync":
            changed = self._merge_in_order(force)
        else:
            pending, self._pending_fronts = self._pending_fronts, {}
            changed = any([self._add_front(island, bodies) for island, bodies in pending.items()])
        self._merged_at = time.perf_counter()
        self._merge_cost = self._merged_at - t
        if changed or force:
            self._sample_archive(now, force)

    def _add_front(self, island: str, bodies: list[dict[str, Any]]) -> bool:
        """Merge front bodies of one island into the archive; True if it changed."""
        pop = Population.concat(*(Population(b["X"], b["F"], b["V"], b["CV"]) for b in bodies))
        try:
            return self.archive.add(pop, source=island)
        except ValueError as e:  # shapes were validated; be safe anyway
            self.inboxes["fronts"].drop("archive", str(e))
            return False

    def _merge_in_order(self, force: bool) -> bool:
        """Sync mode: merge fronts one by one in (generation, island) order, each generation
        once every running island has sent a front that far, so the archive depends on the
        seed alone and not on arrival times or merge batching. Nothing is merged before the
        start barrier lifts: until every expected island has joined, the set of islands whose
        generation-0 fronts come first is not known."""
        if not (force or self.started):
            return False
        running = [r.front_gen for r in self.islands.values() if r.alive and not r.final]
        ready = float("inf") if force or not running else min(running)
        due = [
            (b["gen"], natural_key(island), i, island, b)
            for island, bodies in self._pending_fronts.items()
            for i, b in enumerate(bodies)
            if b["gen"] <= ready
        ]
        if not due:
            return False
        for island in list(self._pending_fronts):
            left = [b for b in self._pending_fronts[island] if b["gen"] > ready]
            if left:
                self._pending_fronts[island] = left
            else:
                del self._pending_fronts[island]
        due.sort(key=lambda d: d[:3])
        return any([self._add_front(island, [b]) for *_, island, b in due])

    def _sample_archive(self, now: float, force: bool = False) -> None:
        """A row of archive.csv: time, version, size and hypervolume (when computed)."""
        hv = self.hv(force)
        if self._hv_version != self.archive.version:
            return  # hypervolume not recomputed yet: sample at a later merge
        if self.archive_history and self.archive_history[-1]["version"] == self.archive.version:
            return
        self.archive_history.append(
            {
                "time_s": round(now - self.t0, 4),
                "version": self.archive.version,
                "size": len(self.archive),
                "hv": hv,
                "contributors": " ".join(
                    f"{k}:{v}" for k, v in sorted(self.archive.contributors.items())
                ),
            }
        )

    def _migrants(self) -> None:
        for msg in self.inboxes["migrants"].drain(DRAIN_MAX):
            b = msg.body
            rec = self.record(b["src"])
            rec.batches_out += 1
            rec.max_batch = max(rec.max_batch, b["batch"])
            rec.last_sent = {"dst": b["dst"], "batch": b["batch"], "gen": b["gen"]}

    def _start_barrier(self, now: float) -> None:
        if self.started or self.stop_reason is not None:
            return
        if len(self.members()) >= (self.opt.expected or 0):
            self.started, self.started_at = True, now
            self.termination.start = now
            self.event("note", None, f"{STARTED_NOTE} {len(self.members())} islands")
            if not self.paused:
                self.control("resume")

    def _run_commands(self, now: float) -> None:
        with self._lock:
            commands = list(self._commands)
            self._commands.clear()
        for seq, cmd, args, target in commands:
            if cmd == "stop":
                self.stop(str(args.get("reason") or "stop: requested by a command"), seq=seq)
                continue
            if cmd in ("pause", "resume"):
                self._apply_pause(cmd == "pause", target, now)
            if cmd == "set":
                self._apply_set(args)
                self._send_control(seq, "set", args, target)
                if args:
                    self.publish_topology()
                self.event("note", None, "set " + " ".join(f"{k}={v}" for k, v in args.items()))
                continue
            self._send_control(seq, cmd, args, target)
            self.event("note", None, f"command {cmd}", target=target)

    def _apply_pause(self, want: bool, target: list[str] | None, now: float) -> None:
        """The wanted paused state after a pause (``want``) or resume command; an explicit
        resume of the whole run also starts it."""
        if target is None:
            self.paused = want
            for rec in self.islands.values():
                rec.want_paused = None
        else:
            for i in target:
                self.record(i).want_paused = want
        if not want and target is None and not self.started:
            self.started, self.started_at = True, now
            self.termination.start = now

    def _apply_set(self, args: Mapping[str, Any]) -> None:
        """The coordinator's copy of the migration settings a ``set`` command changes."""
        for k, v in args.items():
            if k == "migration_interval":
                self.migration["interval"] = v
            elif k == "migration_size":
                self.migration["size"] = v
            elif k in ("topology", "k"):
                self.migration[k] = v

    def _reconcile(self, now: float) -> None:
        """Islands that joined around a pause/resume may have missed it: re-send."""
        if not self.started or self.stop_reason is not None:
            return
        for rec in self.islands.values():
            if not rec.alive or rec.last is None or rec.final:
                continue
            want = self.paused if rec.want_paused is None else rec.want_paused
            if bool(rec.last["paused"]) != want and now - rec.paused_sent_at > RECONCILE_S:
                rec.paused_sent_at = now
                self.control("pause" if want else "resume", target=[rec.id])

    def stop(self, reason: str, seq: int | None = None) -> None:
        """Stop the run: control stop, a 'terminated' event, then wait for final fronts."""
        if self.stop_reason is not None:
            return
        self.stop_reason = reason
        self.stop_deadline = self.clock() + self.opt.final_wait
        if seq is None:
            self.control("stop", {"reason": reason})
        else:
            self._send_control(seq, "stop", {"reason": reason}, None)
        rule = reason.split(":", 1)[0]
        self.event("terminated", None, reason, rule=rule)

    def _terminate(self, now: float) -> None:
        if self.stop_reason is None and self.started:
            # islands being respawned count with the generation they resume from, an island
            # that just vanished counts until the verdict on it, and (after a resume) one
            # not back yet with the generation it was last seen at
            gens = {
                i: (r.checkpoint["gen"] if r.state == "respawning" and r.checkpoint else r.gen)
                for i, r in self.islands.items()
                if r.alive or r.final or r.state in ("respawning", "away") or r.gone_at is not None
            }
            evals = sum(r.evaluations for r in self.islands.values())
            reason = self.termination.update(now, gens, evals, self.hv())
            if reason is None and self.opt.stop_when_empty:
                ever = [r for r in self.islands.values() if r.joined_at is not None]
                pending = any(
                    r.gone_at is not None or r.state in ("respawning", "away")
                    for r in self.islands.values()
                )
                if ever and not self.members() and not pending:
                    reason = "islands: no island left running"
            if reason is not None:
                self.stop(reason)
        if self.stop_reason is not None and not self.done:
            # wait for the final fronts, and for the verdict on islands that just vanished
            waiting = [r for r in self.islands.values() if (r.alive and not r.final) or r.gone_at]
            if not waiting or (self.stop_deadline is not None and now >= self.stop_deadline):
                if waiting:
                    log.warning("stopped waiting for final fronts of %s", [r.id for r in waiting])
                self._fronts(now, force=True)
                self.publish_front(now, force=True)
                self.done = True

    # -- status --------------------------------------------------------------------------
    def state_name(self) -> str:
        """waiting, running, paused, stopping or finished."""
        if self.done:
            return "finished"
        if self.stop_reason is not None:
            return "stopping"
        if not self.started:
            return "waiting"
        return "paused" if self.paused else "running"

    def coordinator_drops(self) -> dict[str, int]:
        """Messages the coordinator dropped, by reason."""
        total: Counter[str] = Counter()
        for box in self.inboxes.values():
            total.update(box.dropped)
        return {k: int(v) for k, v in sorted(total.items())}

    def _refresh_status(self, now: float) -> None:
        islands = [
            r.status_row()
            for _, r in sorted(self.islands.items(), key=lambda kv: natural_key(kv[0]))
            if r.joined_at is not None or r.last is not None
        ]
        status = {
            "state": self.state_name(),
            "elapsed_s": round(now - self.t0, 2),
            "expected": self.opt.expected,
            "problem": self.problem.name,
            "algorithm": self.config.algorithm,
            "generations": self.config.generations,
            "islands": islands,
            "archive": {
                "size": len(self.archive),
                "version": self.archive.version,
                "hv": self.hv(),
                "contributors": self.archive.contributors,
            },
            "topology": {
                "version": self.topology.version,
                "kind": self.migration["topology"],
                "members": list(self.topology.members),
                "edges": [list(e) for e in self.topology.edges],
            },
            "migration": dict(self.migration),
            "termination": {"reason": self.stop_reason},
            "dropped": {
                "coordinator": self.coordinator_drops(),
                "islands": {i["id"]: i["dropped"] for i in islands if i["dropped"]},
            },
            "events": self.events[-10:],
        }
        with self._lock:
            self._status = status

    @property
    def status(self) -> dict[str, Any]:
        """The latest status snapshot (what ``coordinator/status`` answers)."""
        with self._lock:
            return self._status

    # -- driving ---------------------------------------------------------------------------
    def serve(
        self,
        on_tick: Callable[[Coordinator], None] | None = None,
        tick_s: float = TICK_S,
    ) -> None:
        """Tick until the run is done; ``on_tick`` runs after each tick (progress, the
        launcher's bookkeeping). KeyboardInterrupt propagates to the caller."""
        while not self.done:
            self.tick()
            if on_tick is not None:
                on_tick(self)
            time.sleep(tick_s)

    def linger(self, timeout: float = 2.0, tick_s: float = TICK_S) -> None:
        """After the run is done, keep ticking (at most ``timeout`` s) until the islands that
        sent their final checkpoint have withdrawn their tokens, so 'left' is recorded."""
        deadline = self.clock() + timeout
        while self.clock() < deadline:
            self.tick()
            if not any(r.alive or r.gone_at is not None for r in self.islands.values()):
                return
            time.sleep(tick_s)

    # -- results ---------------------------------------------------------------------------
    def finalise(self) -> None:
        """Merge every front still pending and sample the final archive (before results
        are written, also after an interrupt)."""
        now = self.clock()
        self._fronts(now, force=True)
        self._sample_archive(now, force=True)

    def merged_history(self) -> list[dict[str, Any]]:
        """One row per generation over the islands that reported it: summed evaluations,
        population-weighted means and feasible share, mean pc, and the merged archive's
        size and hypervolume when that generation was last reported."""
        names = self.problem.objective_names
        by_gen: dict[int, list[dict[str, Any]]] = {}
        for rec in self.islands.values():
            for row in rec.history:
                by_gen.setdefault(row["gen"], []).append(row)
        rows = []
        hv_so_far, size_so_far = 0.0, 0
        for g in sorted(by_gen):
            rs = by_gen[g]
            w = np.array([r["population"] for r in rs], dtype=float)
            w = w / w.sum() if w.sum() > 0 else np.full(len(rs), 1 / len(rs))
            size, hv = self.archive_at_gen.get(g, (size_so_far, hv_so_far))
            size_so_far, hv_so_far = size, hv
            row: dict[str, Any] = {
                "gen": g,
                "islands": len(rs),
                "evaluations": int(sum(r["evaluations"] for r in rs)),
            }
            for n in names:
                row[f"mean_{n}"] = float(np.dot(w, [r[f"mean_{n}"] for r in rs]))
            row.update(
                pc1=float(np.mean([r["pc1"] for r in rs])),
                pc2=float(np.mean([r["pc2"] for r in rs])),
                feasible_share=float(np.dot(w, [r["feasible_share"] for r in rs])),
                front_size=int(size),
                hv=float(hv),
                immigrants=int(sum(r["immigrants"] for r in rs)),
            )
            rows.append(row)
        if rows:  # the last row shows the final archive (final fronts arrive after stats)
            rows[-1].update(front_size=len(self.archive), hv=self.hv(force=True))
        return rows

    # -- replay (resume) -------------------------------------------------------------------
    def replay(
        self, messages: Iterable[tuple[float, codec.Message]], elapsed: float, snapshots: int = 0
    ) -> None:
        """Rebuild the run's state from its recorded messages, before :meth:`open`.

        ``messages`` are (seconds since the run's first start, message), in log order;
        ``elapsed`` is the time since that start now, so times go on (the wall-time rule
        counts from the original start); ``snapshots`` is how many coordinator/front messages
        they hold. Island messages go through the live handlers (``_checkpoints``,
        ``_stats``, ``_fronts``, ``_migrants``); the coordinator's own messages restore the
        events and island states, the topology, the control state and the archive. In async
        mode a coordinator/front is the archive's exact state at that point (it is published
        only when every front received before it is merged), so the fronts after the last
        one are merged into it; in sync mode every front is merged in (generation, island)
        order, as live. Islands the log shows running are ``away`` until they come back or
        ``rejoin_wait`` passes; a run the log shows terminated is ``done``.
        """
        if self.session is not None:
            raise RuntimeError("replay() rebuilds a coordinator before open()")
        self.t0 = self.clock() - elapsed
        if self.started:  # no start barrier: the run started with the first coordinator
            self.started_at = self.termination.start = self.t0
        boxes = {name: _ReplayInbox() for name in REPLAYED.values()}
        r = _Replay(snapshots, max(1, snapshots // REPLAY_HV_SAMPLES), boxes)
        self.inboxes = dict(boxes)
        self._merged_at = math.inf  # hold the merges (the _fronts throttle) for _replay_merge
        now = self.t0
        for t, msg in messages:
            now = self.t0 + t
            self._replay_one(r, now, msg)
        self._replay_merge(r, now)
        self._merged_at = -1e9
        for rec in self.islands.values():
            rec.alive, rec.gone_at = False, None
            if rec.last is not None and rec.joined_at is None:  # its join event was lost
                rec.joined_at = now
                rec.state = "running" if rec.state == "expected" else rec.state
            if rec.final and rec.state in ("running", "respawning"):
                rec.state = "finished"
            if rec.state in ("running", "respawning"):
                rec.state = "away"
        self._away_until = self.clock() + self.opt.rejoin_wait
        self.done = self.stop_reason is not None
        self._refresh_status(self.clock())

    def _replay_one(self, r: _Replay, now: float, msg: codec.Message) -> None:
        """Apply one recorded message (see :meth:`replay`)."""
        b = msg.body
        box = REPLAYED.get(msg.kind)
        if box is not None:
            r.boxes[box].put(msg)
        if msg.kind == "stats":
            rec = self.record(b["island"])
            before = rec.history.appended
            self._stats(now)
            if rec.history.appended != before:
                self.archive_at_gen[b["gen"]] = r.at
        elif msg.kind == "front":
            self._fronts(now)
            for k in _rows(b["X"]):
                r.front_src.setdefault(k, b["island"])
            if sum(len(v) for v in self._pending_fronts.values()) > REPLAY_MAX_PENDING:
                self._replay_merge(r, now)
        elif msg.kind == "checkpoint":
            self._checkpoints()
        elif msg.kind == "migrants":
            self._migrants()
        elif msg.kind == "coordinator_front":
            self._replay_snapshot(r, now, b)
        elif msg.kind == "events":
            self._replay_event(now, b)
        elif msg.kind == "topology":
            edges = tuple((s, d) for s, d in b["edges"])
            self.topology = Topology(b["version"], tuple(b["members"]), edges)
            self.migration.update(interval=b["migration"]["interval"], size=b["migration"]["size"])
        elif msg.kind == "control":
            self._control_seq = max(self._control_seq, b["seq"] + 1)
            if b["command"] == "set":
                self._apply_set(b["args"])

    def _replay_snapshot(self, r: _Replay, now: float, b: Mapping[str, Any]) -> None:
        """A recorded coordinator/front: the archive as it was; who sent each member, and
        (for at most REPLAY_HV_SAMPLES snapshots) its hypervolume for archive.csv."""
        r.seen += 1
        keys = _rows(b["X"])
        r.sources = [r.member_src.get(k) or r.front_src.get(k, "") for k in keys]
        r.member_src, r.front_src = dict(zip(keys, r.sources, strict=True)), {}
        if self.migration["mode"] != "sync":
            r.snapshot = b
            self._pending_fronts = {}  # every front received so far is in it
        F, CV = np.asarray(b["F"]), np.asarray(b["CV"])
        if (r.seen - 1) % r.stride and r.seen != r.total:
            r.at = (len(F), r.at[1])
            return
        feasible = CV <= 0.0
        hv = 0.0
        if feasible.any():
            hv = float(normalised_hypervolume(F[feasible], self.hv_ideal, self.hv_reference))
        r.at = (len(F), hv)
        if int(b["version"]) == 0:
            return  # the empty archive a coordinator publishes at its start
        counts = Counter(s for s in r.sources if s)
        self.archive_history.append(
            {
                "time_s": round(now - self.t0, 4),
                "version": int(b["version"]),
                "size": len(F),
                "hv": hv,
                "contributors": " ".join(
                    f"{k}:{v}" for k, v in sorted(counts.items(), key=lambda kv: natural_key(kv[0]))
                ),
            }
        )

    def _replay_install(self, r: _Replay) -> None:
        """Make the latest replayed snapshot the archive: its members in order, each with the
        island that sent it, and its version (so versions keep increasing)."""
        b, r.snapshot = r.snapshot, None
        if b is None:
            return
        p = self.problem
        a = Archive(self.archive.capacity, self.algorithm.ref_dirs, p.n_var, p.n_obj, self.n_con)
        X, F, V, CV = (np.asarray(b[k]) for k in ("X", "F", "V", "CV"))
        src = np.asarray(r.sources, dtype=np.str_)
        cuts = [0, *(np.flatnonzero(src[1:] != src[:-1]) + 1).tolist(), len(src)]
        for i, j in zip(cuts[:-1], cuts[1:], strict=True):  # runs of one source, in order
            if j > i:
                a.add(Population(X[i:j], F[i:j], V[i:j], CV[i:j]), source=str(src[i]))
        a.version = int(b["version"])
        self.archive = a
        self._hv_version = -1

    def _replay_merge(self, r: _Replay, now: float) -> None:
        """Merge the replayed fronts held so far into the latest snapshot."""
        self._replay_install(r)
        if self._pending_fronts:
            self._fronts(now, force=True)
        self._merged_at = math.inf

    def _replay_event(self, now: float, b: Mapping[str, Any]) -> None:
        """A recorded event: into the events list, with the island states it reports, the
        start of the run, commands that paused or resumed it, and its termination."""
        ev, island, reason, details = b["event"], b["island"], b["reason"], dict(b["details"])
        self.events.append(
            {
                "time_s": round(now - self.t0, 3),
                "event": ev,
                "island": island,
                "reason": reason,
                "details": details,
            }
        )
        rec = self.record(island) if island is not None else None
        if rec is not None and ev == "joined":
            rec.joined_at, rec.state, rec.final = now, "running", False
            rec.host = str(details.get("host") or rec.host)
            rec.pid = details.get("pid", rec.pid)
        elif rec is not None and ev == "left":
            rec.state = "finished"
        elif rec is not None and ev == "failed":
            rec.state = "lost" if details.get("lost") else "failed"
        elif rec is not None and ev == "respawned":
            rec.respawns += 1
            rec.state, rec.respawned_at = "respawning", now
        elif ev == "terminated":
            self.stop_reason = reason
        elif ev == "note" and reason.startswith(STARTED_NOTE) and not self.started:
            self.started, self.started_at = True, now
            self.termination.start = now
        elif ev == "note" and reason in ("command pause", "command resume"):
            self._apply_pause(reason == "command pause", details.get("target"), now)
