"""The island process: one DSNSGA-III (or NSGA-III) population on the bus.

An island joins a run (asks the coordinator for an id unless given one), fetches the run
configuration, rebuilds problem and algorithm from it, and evolves. Between generations it
drains its inboxes -- control first, then topology, then migrant batches -- and never waits
for anything: migrants that have arrived from an in-neighbour of the topology join the next
survival pool, in (src, batch) order, once the island has re-evaluated them; the batches
consumed are reported in the generation's statistics, so an island's evolution is a pure
function of its configuration, its seed and those batches (with
``pc_scope = global`` also of the other islands' statistics): one generation is
:func:`archipel.island.step.step`, which ``replay --verify`` re-executes. Everything it receives is
validated; a bad message is dropped and counted (reported in ``stats.dropped``), never raised.

Entry points: :func:`run_island` (in-process, e.g. from ``archipel island``) and
:func:`island_main` (the target of a ``spawn`` process started by the launcher).
"""

from __future__ import annotations

import logging
import os
import signal
import socket
import sys
import threading
import time
from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import zenoh

from archipel.island.checkpoint import state_from_body, state_to_body
from archipel.island.identity import EMIGRATION, island_index, island_rng
from archipel.island.migration import NeighbourFilter
from archipel.island.step import PcMeans, emigrants, first_front, state_stats, step
from archipel.shared.bus import codec
from archipel.shared.bus import keys as bus_keys
from archipel.shared.bus.auth import Signer, run_auth
from archipel.shared.bus.bounds import receiver_limits
from archipel.shared.bus.fronts import FrontSender
from archipel.shared.bus.schema import DecodeError, Limits
from archipel.shared.bus.session import (
    BusWriter,
    Inbox,
    TokenPresence,
    close_session,
    make_config,
    open_session,
    query,
)
from archipel.shared.bus.stats import StatsRows
from archipel.shared.moea.base import State
from archipel.shared.moea.population import Population
from archipel.shared.problems.checked import ProblemError
from archipel.shared.ratelog import RefusalLog
from archipel.shared.runconfig import RunConfig

__all__ = [
    "EXIT_BAD_CONFIG",
    "EXIT_NO_CHECKPOINT",
    "EXIT_NO_COORDINATOR",
    "EXIT_ORPHANED",
    "ORPHAN_TIMEOUT_S",
    "IslandError",
    "IslandResult",
    "island_main",
    "run_island",
]

log = logging.getLogger("archipel.island")

EXIT_BAD_CONFIG = 2
EXIT_NO_COORDINATOR = 3
EXIT_NO_CHECKPOINT = 4  # resume asked for, but the coordinator holds no checkpoint for the id
EXIT_ORPHANED = 5  # the coordinator was gone for the orphan timeout: checkpoint, then exit
ORPHAN_TIMEOUT_S = 300.0  # how long an island evolves on without its coordinator
HEARTBEAT_S = 1.0  # stats heartbeat while paused
STATS_FLUSH_S = 0.25  # statistics rows are sent together at most this often (and before a
# front or checkpoint): a receiver decodes one message per island and quarter second
PAUSED_SLEEP_S = 0.02
MAX_PENDING = 256  # migrant batches held for the next generation (a paused island keeps some)
SYNC_WAIT_S = 0.001  # poll period while waiting at a sync epoch barrier
SYNC_TIMEOUT_S = 60.0  # go on without an in-neighbour's batch after this long (counted)
FINAL_WAIT_S = 10.0  # at the end: how long to wait for the coordinator to confirm the final
RESEND_S = 1.0  # ... sending the final messages again this often while it has not
SETTABLE = {  # control `set` keys an island applies (the coordinator handles topology and k)
    "migration_interval": ("interval", 1),
    "interval": ("interval", 1),
    "migration.interval": ("interval", 1),
    "migration_size": ("size", 0),
    "size": ("size", 0),
    "migration.size": ("size", 0),
    "checkpoint_every": ("checkpoint_every", 0),
    "front_every": ("front_every", 1),
}
COORDINATOR_KEYS = {"topology", "migration_topology", "migration.topology", "k", "migration.k"}


class IslandError(RuntimeError):
    """The island cannot start (no coordinator answered, the configuration is bad) or gave
    up (its coordinator stayed away). ``exit_code`` is what the process should exit with."""

    def __init__(self, message: str, exit_code: int) -> None:
        super().__init__(message)
        self.exit_code = exit_code


@dataclass(frozen=True)
class IslandResult:
    """How an island ended: its id, last generation, evaluations and why it stopped."""

    island: str
    gen: int
    evaluations: int
    reason: str


class Island:
    """One island on the bus; :meth:`run` does join, configure, evolve and leave."""

    def __init__(
        self,
        endpoint: str | list[str],
        run: str,
        island_id: str | None = None,
        mode: str = "peer",
        *,
        listen: list[str] | None = None,
        join_timeout: float = 10.0,
        parent_pid: int | None = None,
        stop_event: threading.Event | None = None,
        resume: bool = False,
        orphan_timeout: float = ORPHAN_TIMEOUT_S,
        secret: bytes | None = None,
    ) -> None:
        self.endpoints = [endpoint] if isinstance(endpoint, str) else list(endpoint)
        self.run_name = bus_keys.check_name(run, "run name")
        self.auth = run_auth(self.run_name, secret)  # None: no tags sent or checked
        self.signer = Signer(self.auth, "island") if self.auth is not None else None
        self.id = None if island_id is None else bus_keys.check_name(island_id, "island id")
        self.mode = mode
        self.listen = listen
        self.join_timeout = join_timeout
        self.parent_pid = parent_pid
        self.stop_event = stop_event or threading.Event()
        self.resume = resume  # must start from the coordinator's checkpoint for this id
        self.orphan_timeout = orphan_timeout
        self.coordinator_gone_at: float | None = None  # when its token went out of sight
        self.session: zenoh.Session | None = None
        self.writer: BusWriter | None = None
        self.token: Any = None
        self.coordinator: TokenPresence | None = None  # the coordinator's token, seen from here
        self.inboxes: list[Inbox] = []
        self.dropped: Counter[str] = Counter()  # island-level rejections (beyond the codec)
        self.refusals = RefusalLog(log)
        # run state
        self.paused = False
        self.stop_reason: str | None = None
        self.want_checkpoint = False
        self.want_full_front = False
        self.fronts = FrontSender(time.time_ns())  # a new front stream per process
        self.pending: list[dict[str, Any]] = []  # migrant batch bodies not yet consumed
        self.topology_version = -1
        self.out_neighbours: tuple[str, ...] = ()
        self.in_neighbours: tuple[str, ...] = ()
        self.neighbours = NeighbourFilter(limit=MAX_PENDING)  # whose batches are taken
        self.sync = False  # migration.mode = sync: wait for every in-neighbour at each epoch
        self.waiting_since: float | None = None  # when the current epoch wait began
        self.members: tuple[str, ...] = ()
        self.others: dict[str, tuple[int, int, np.ndarray, np.ndarray | None]] = {}
        self.batch = 0
        self.last_heartbeat = 0.0
        self.stats_rows = StatsRows()  # statistics rows not sent yet
        self.stats_sent_at = -1e9

    # -- bus plumbing --------------------------------------------------------------------
    def open(self) -> None:
        """Open the session and subscribe to control and topology (before joining, so no
        command published after our config query is missed)."""
        listen = self.listen
        if listen is None and self.mode == "peer":
            # peers find each other by gossip; on loopback, listen on loopback only
            loop = all("127.0.0.1" in e or "localhost" in e for e in self.endpoints)
            listen = ["tcp/127.0.0.1:0"] if loop else []
        cfg = make_config(self.mode, listen=listen or (), connect=self.endpoints)
        t0 = time.monotonic()
        self.session = open_session(cfg)
        log.debug("island %s: session open in %.2f s", self.id or "?", time.monotonic() - t0)
        run = self.run_name
        self.control = self._inbox("control", expect="control").subscribe(
            self.session, bus_keys.control(run)
        )
        self.topo = self._inbox("topology", expect="topology").subscribe(
            self.session, bus_keys.topology(run)
        )

    def _inbox(self, what: str, **kw: Any) -> Inbox:
        box = Inbox(f"island {self.id or '?'} {what}", auth=self.auth, **kw)
        self.inboxes.append(box)
        return box

    def join(self) -> None:
        """Ask the coordinator for an id (unless given one), retrying until join_timeout."""
        if self.id is not None:
            return
        assert self.session is not None
        body = {"host": socket.gethostname()[:255], "pid": os.getpid(), "count": 1}
        key = bus_keys.coordinator_join(self.run_name)
        deadline = time.monotonic() + self.join_timeout
        seq = 0
        while time.monotonic() < deadline and not self.stop_event.is_set():
            request = codec.encode("join", "island", seq, body)  # a new seq: not a replay
            seq += 1
            try:
                replies = query(
                    self.session,
                    key,
                    request=request,
                    expect="join_reply",
                    timeout=2,
                    signer=self.signer,
                )
            except DecodeError as e:
                raise IslandError(f"join: bad reply: {e}", EXIT_NO_COORDINATOR) from None
            except ValueError as e:  # an error reply; zenoh's "Timeout" means: try again
                if "Timeout" not in str(e):
                    raise IslandError(f"join refused: {e}", EXIT_NO_COORDINATOR) from None
                replies = []
            if replies:
                ids = replies[0].body["ids"]
                if len(ids) != 1:
                    raise IslandError(f"join: asked for 1 id, got {ids}", EXIT_NO_COORDINATOR)
                self.id = ids[0]
                return
            time.sleep(0.2)
        raise IslandError(
            f"no coordinator answered on {self.endpoints} for run {self.run_name!r} within "
            f"{self.join_timeout:g} s",
            EXIT_NO_COORDINATOR,
        )

    def fetch_config(self) -> tuple[RunConfig, dict[str, Any], codec.Message | None]:
        """The run configuration and, if the coordinator holds one for this id, the
        checkpoint to resume from (a second reply on the same query)."""
        assert self.session is not None and self.id is not None
        key = f"{bus_keys.config(self.run_name)}?island={self.id}"
        deadline = time.monotonic() + self.join_timeout
        while True:
            try:
                replies = query(
                    self.session,
                    key,
                    expect=("config", "checkpoint"),
                    timeout=2,
                    all_replies=True,
                    signer=self.signer,
                )
            except DecodeError as e:
                raise IslandError(f"config query: bad reply: {e}", EXIT_BAD_CONFIG) from None
            except ValueError as e:  # an error reply; zenoh's "Timeout" means: try again
                if "Timeout" not in str(e):
                    raise IslandError(f"config query failed: {e}", EXIT_BAD_CONFIG) from None
                replies = []
            configs = [r for r in replies if r.kind == "config"]
            if configs:
                break
            if time.monotonic() > deadline or self.stop_event.is_set():
                raise IslandError(
                    f"no coordinator answered the config query on {self.endpoints} for run "
                    f"{self.run_name!r} within {self.join_timeout:g} s",
                    EXIT_NO_COORDINATOR,
                )
            time.sleep(0.2)
        raw = configs[0].body["config"]
        try:
            rc = RunConfig.from_dict(raw)
        except ValueError as e:
            raise IslandError(f"bad run configuration: {e}", EXIT_BAD_CONFIG) from None
        ckpts = [r for r in replies if r.kind == "checkpoint" and r.body["island"] == self.id]
        return rc, dict(raw), (ckpts[0] if ckpts else None)

    # -- helpers -------------------------------------------------------------------------
    def drops(self) -> dict[str, int]:
        """All messages this island dropped, by reason."""
        total: Counter[str] = Counter(self.dropped)
        for box in self.inboxes:
            total.update(box.dropped)
        return {k: int(v) for k, v in sorted(total.items())}

    def _put(self, key: str, kind: str, body: Mapping[str, Any]) -> None:
        assert self.writer is not None
        try:
            self.writer.put(key, kind, body)
        except Exception as e:  # encoding or zenoh failure: log, never stop evolving
            self.dropped[f"send_{kind}"] += 1
            log.warning("island %s: could not publish %s: %s", self.id, kind, e)

    def publish_stats(
        self,
        stats: Mapping[str, Any],
        consumed: list[list[Any]],
        paused: bool,
        pc_means: PcMeans | None = None,
        state: State | None = None,
    ) -> None:
        """A state's statistics (:func:`~archipel.island.step.state_stats`), the batches
        consumed, the global pc means used (if any) and, given ``state`` and pc_scope =
        global, the population's formula (10) means for the other islands (``pc_basis``):
        what a re-execution from the log needs. Rows are gathered and sent together
        (:meth:`flush_stats`) once STATS_FLUSH_S has passed since the last send; a paused
        island's row (a heartbeat) goes at once."""
        if paused:
            self.flush_stats()
        basis = None
        if state is not None and self.stats_in is not None and self.algo is not None:
            basis = np.asarray(self.algo.pc_basis(state.pop.F), dtype=np.float64)
        self.stats_rows.add(stats, consumed, pc_means, basis)
        if paused or time.monotonic() - self.stats_sent_at >= STATS_FLUSH_S:
            self.flush_stats(paused)

    def flush_stats(self, paused: bool = False) -> None:
        """Send the statistics rows held, with the drop counters, as one stats message
        (before any front or checkpoint, so the log holds a generation's statistics
        before the messages of that generation)."""
        if not len(self.stats_rows):
            return
        body = self.stats_rows.body(self.id, paused, self.drops())
        self._put(bus_keys.stats(self.run_name, self.id), "stats", body)
        self.stats_sent_at = self.last_heartbeat = time.monotonic()

    def publish_front(self, state: State, full: bool = False) -> None:
        """The first constrained front of the population, for the coordinator's archive: the
        rows of its new members only, unless ``full`` or a receiver asked for a full one."""
        self.flush_stats()
        full, self.want_full_front = full or self.want_full_front, False
        body = self.fronts.body(self.id, state.gen, first_front(state), full)
        self._put(bus_keys.front(self.run_name, self.id), "front", body)

    def publish_checkpoint(self, state: State, reason: str) -> None:
        """The full algorithm state; the coordinator keeps the latest to resume from."""
        self.flush_stats()
        body = {
            "island": self.id,
            "gen": state.gen,
            "reason": reason,
            "state": state_to_body(state),
        }
        self._put(bus_keys.checkpoint(self.run_name, self.id), "checkpoint", body)

    def emigrate(self, state: State) -> None:
        """Send diverse first-front members to every out-neighbour, one batch id each."""
        size = self.settings["size"]
        if size <= 0 or not self.out_neighbours:
            return
        chosen = emigrants(self.algo, state, size, self.mig_rng)
        if len(chosen) == 0:
            return
        elites = _arrays(chosen)
        for dst in self.out_neighbours:
            body = {"src": self.id, "dst": dst, "batch": self.batch, "gen": state.gen, **elites}
            self._put(bus_keys.migrants(self.run_name, self.id, dst), "migrants", body)
            self.batch += 1

    # -- inbox handling ------------------------------------------------------------------
    def handle_control(self, msg: codec.Message) -> None:
        """Apply a control command addressed to this island (or to all)."""
        b = msg.body
        target = b.get("target")
        if target is not None and self.id not in target:
            return
        cmd = b["command"]
        if cmd == "pause":
            self.paused = True
        elif cmd == "resume":
            self.paused = False
        elif cmd == "stop":
            self.stop_reason = str(b["args"].get("reason") or "stop command")
        elif cmd == "checkpoint":
            self.want_checkpoint = True
        elif cmd == "front":
            self.want_full_front = True
        elif cmd == "set":
            for k, v in b["args"].items():
                if k in COORDINATOR_KEYS:
                    continue  # the coordinator republishes the topology
                if k not in SETTABLE:
                    self.dropped["bad_control"] += 1
                    log.warning("island %s: set %s: unknown setting", self.id, k)
                    continue
                name, low = SETTABLE[k]
                if isinstance(v, bool) or not isinstance(v, int) or v < low:
                    self.dropped["bad_control"] += 1
                    log.warning("island %s: set %s=%r: needs an integer >= %d", self.id, k, v, low)
                    continue
                self.settings[name] = v
        log.debug("island %s: control %s %s", self.id, cmd, b["args"])

    def handle_topology(self, msg: codec.Message) -> None:
        """Adopt a newer topology: out-neighbours and the migration interval and size."""
        b = msg.body
        if b["version"] <= self.topology_version:
            return
        members = tuple(b["members"])
        edges = [(s, d) for s, d in b["edges"]]
        if any(s not in members or d not in members or s == d for s, d in edges):
            self.dropped["bad_topology"] += 1
            return
        self.topology_version = b["version"]
        self.members = members
        self.out_neighbours = tuple(d for s, d in edges if s == self.id)
        self.in_neighbours = tuple(s for s, d in edges if d == self.id)
        self.neighbours.adopt(self.in_neighbours, time.monotonic())
        m = b["migration"]
        self.settings["interval"] = m["interval"]
        self.settings["size"] = m["size"]

    def handle_stats(self, msg: codec.Message) -> None:
        """Remember other islands' latest and previous formula (10) means (for pc_scope =
        global): their ``pc_basis``; statistics without one are not counted."""
        b = msg.body
        src = b["island"]
        if src == self.id or b.get("pc_basis") is None:
            return
        basis = np.asarray(b["pc_basis"], dtype=np.float64)
        rows = np.flatnonzero(~np.isnan(basis).any(axis=1))
        if not len(rows):
            return
        last = rows[-1]
        gen, pop, means = int(b["gen"][last]), int(b["population"][last]), basis[last]
        old = self.others.get(src)
        if old is None or gen < old[0]:  # new, or restarted from a checkpoint
            before = basis[rows[-2]] if len(rows) > 1 else None
            self.others[src] = (gen, pop, means, before)
        elif gen > old[0]:
            before = basis[rows[-2]] if len(rows) > 1 else old[2]
            self.others[src] = (gen, pop, means, before)

    def poll(self) -> None:
        """Drain every inbox: control first, then topology, migrants, other islands' stats."""
        for msg in self.control.drain():
            self.handle_control(msg)
        for msg in self.topo.drain():
            self.handle_topology(msg)
        arrived = [msg.body for msg in self.migrants.drain()]
        accepted, refused = self.neighbours.admit(arrived, time.monotonic())
        self.pending.extend(accepted)
        if refused:
            self.dropped["not_a_neighbour"] += refused
            self.refusals.note(f"island {self.id}: migrant batches", {"not_a_neighbour": refused})
        if len(self.pending) > MAX_PENDING:  # a long pause: keep the newest batches
            self.dropped["migrants_overflow"] += len(self.pending) - MAX_PENDING
            self.pending = self.pending[-MAX_PENDING:]
        if self.stats_in is not None:
            for msg in self.stats_in.drain():
                self.handle_stats(msg)

    def global_pc_means(self, state: State) -> PcMeans | None:
        """Population-weighted formula (10) means of every member island's latest and
        previous statistics (own included), each island normalising its own population; an
        island counts only once both its generations are known, so both means are taken
        over the same islands."""
        if state.prev_means is None:
            return None
        assert self.algo is not None
        w = float(len(state.pop))
        cur, prev, total = w * self.algo.pc_basis(state.pop.F), w * state.prev_means, w
        members = set(self.members)
        for src, (_, n, latest, before) in self.others.items():
            if (members and src not in members) or before is None:
                continue
            cur, prev, total = cur + n * latest, prev + n * before, total + n
        return cur / total, prev / total

    # -- the run -------------------------------------------------------------------------
    def setup(self) -> State:
        """Join, fetch the configuration, build problem and algorithm, subscribe to this
        island's migrants, declare the liveliness token and publish generation 0."""
        t0 = time.monotonic()
        self.join()
        log.debug("island %s: joined in %.2f s", self.id, time.monotonic() - t0)
        rc, raw, ckpt = self.fetch_config()
        if ckpt is None and self.resume:
            raise IslandError(
                f"cannot resume island {self.id}: the coordinator of run {self.run_name!r} "
                f"holds no checkpoint for island {self.id}",
                EXIT_NO_CHECKPOINT,
            )
        log.debug("island %s: configuration in %.2f s", self.id, time.monotonic() - t0)
        try:
            built = rc.build(island_index(self.id))
        except ProblemError as e:  # a user problem this host cannot rebuild, or a bad one
            raise IslandError(
                f"island {self.id} cannot join run {self.run_name!r}: {e}", EXIT_BAD_CONFIG
            ) from None
        except (ValueError, TypeError) as e:
            raise IslandError(f"bad problem in the run configuration: {e}", EXIT_BAD_CONFIG) from e
        self.config = rc
        self.problem = built.problem
        self.algo = built.algorithm
        self.index = island_index(self.id)
        self.settings = {
            "interval": rc.migration["interval"],
            "size": rc.migration["size"],
            "checkpoint_every": rc.checkpoint_every,
            "front_every": rc.front_every,
        }
        self.paused = bool(raw.get("start_paused", False))
        self.sync = rc.migration["mode"] == "sync"
        n_con = len(self.problem.constraint_names)
        limits = Limits(n_var=self.problem.n_var, n_obj=self.problem.n_obj, n_con=n_con)
        self.limits = limits
        inbound = receiver_limits(self.problem.n_var, self.problem.n_obj, n_con, rc.population)
        for box in self.inboxes:
            box.name = box.name.replace("island ?", f"island {self.id}")
        run, session = self.run_name, self.session
        assert session is not None
        self.migrants = self._inbox("migrants", expect="migrants", limits=inbound).subscribe(
            session, bus_keys.migrants_to(run, self.id)
        )
        self.stats_in = None
        if rc.pc_scope == "global":
            self.stats_in = self._inbox("stats", expect="stats", limits=inbound).subscribe(
                session, bus_keys.all_stats(run)
            )
        self.writer = BusWriter(session, self.id, limits=limits, auth=self.auth)
        self.mig_rng = island_rng(rc.seed, self.index, EMIGRATION)
        if ckpt is not None:
            try:
                state = state_from_body(ckpt, self.problem.signs)
                if state.pop.X.shape[1:] != (self.problem.n_var,) or len(state.pop) > self.algo.n:
                    raise ValueError("population shape differs from the configuration")
            except ValueError as e:
                raise IslandError(f"cannot resume from the checkpoint: {e}", EXIT_BAD_CONFIG) from e
            self.batch = int(raw.get("batch_start", 0) or 0)
            log.info("island %s: resuming from generation %d", self.id, state.gen)
        else:
            state = self.algo.init(island_rng(rc.seed, self.index))
        self.token = session.liveliness().declare_token(bus_keys.alive_island(run, self.id))
        self.coordinator = TokenPresence(session, bus_keys.alive_coordinator(run))
        self.publish_stats(state_stats(self.problem, state), [], self.paused, state=state)
        self.publish_front(state)
        log.debug("island %s: set up in %.2f s", self.id, time.monotonic() - t0)
        return state

    def evolve(self, state: State) -> State:
        """The loop: drain, step, publish; paused islands keep draining and heartbeat."""
        limit = self.config.generations
        while True:
            self.poll()
            if self.stop_event.is_set() and self.stop_reason is None:
                self.stop_reason = "signal"
            if self.launcher_gone():
                self.stop_reason = self.stop_reason or "parent process gone"
            if self.orphaned():
                self.publish_checkpoint(state, "orphaned")
                time.sleep(0.2)  # let the BLOCK publication drain before the session closes
                raise IslandError(
                    f"the coordinator of run {self.run_name!r} has been gone for "
                    f"{self.orphan_timeout:g} s (--orphan-timeout): island {self.id} published "
                    f"a checkpoint of generation {state.gen} and stopped",
                    EXIT_ORPHANED,
                )
            if self.want_checkpoint:
                self.want_checkpoint = False
                self.publish_checkpoint(state, "request")
            if self.want_full_front:
                self.publish_front(state)
            if self.stop_reason is not None:
                return state
            if self.paused:
                self.flush_stats()  # the rows of the generations before the pause
                if time.monotonic() - self.last_heartbeat >= HEARTBEAT_S:
                    self.publish_stats(state_stats(self.problem, state), [], True, state=state)
                self.stop_event.wait(PAUSED_SLEEP_S)
                continue
            if state.gen >= limit:
                self.stop_reason = f"generation limit {limit}"
                return state
            if self.sync and not self.epoch_ready(state):
                self.flush_stats()
                self.stop_event.wait(SYNC_WAIT_S)
                continue
            state = self.generation(state)

    def orphaned(self) -> bool:
        """True once the coordinator's liveliness token has been out of sight for
        ``orphan_timeout`` seconds (a coordinator resumed meanwhile ends the wait)."""
        c = self.coordinator
        if c is None or c.present:
            if self.coordinator_gone_at is not None:
                log.warning("island %s: the coordinator is back", self.id)
            self.coordinator_gone_at = None
            return False
        now = time.monotonic()
        if self.coordinator_gone_at is None:
            self.coordinator_gone_at = now
            log.warning(
                "island %s: the coordinator is gone; evolving on for up to %g s in case it "
                "is resumed, then stopping with a checkpoint",
                self.id,
                self.orphan_timeout,
            )
        return now - self.coordinator_gone_at >= self.orphan_timeout

    def epoch_ready(self, state: State) -> bool:
        """Sync mode: after an emigration generation, has every in-neighbour's batch of
        that generation arrived? After SYNC_TIMEOUT_S of waiting, go on without it."""
        g = state.gen
        if g == 0 or g % self.settings["interval"] or self.settings["size"] <= 0:
            return True
        have = {b["src"] for b in self.pending if b["gen"] == g}
        if all(src in have for src in self.in_neighbours):
            self.waiting_since = None
            return True
        now = time.monotonic()
        if self.waiting_since is None:
            self.waiting_since = now
        elif now - self.waiting_since > SYNC_TIMEOUT_S:
            missing = sorted(set(self.in_neighbours) - have)
            log.warning("island %s: generation %d: no batch from %s; going on", self.id, g, missing)
            self.dropped["sync_timeout"] += 1
            self.waiting_since = None
            return True
        return False

    def due_batches(self, state: State) -> list[dict[str, Any]]:
        """The pending batches this generation consumes, in (src, batch) order: all of them
        (async), or those sent at or before the current generation (sync: a neighbour
        ahead of us keeps its later batches for later)."""
        if self.sync:
            due = [b for b in self.pending if b["gen"] <= state.gen]
            self.pending = [b for b in self.pending if b["gen"] > state.gen]
        else:
            due, self.pending = self.pending, []
        return sorted(due, key=lambda b: (b["src"], b["batch"]))

    def generation(self, state: State) -> State:
        """One step with the batches that are due, then this generation's messages."""
        batches = self.due_batches(state)
        pc_means = self.global_pc_means(state) if self.stats_in is not None else None
        done = step(self.algo, state, batches, pc_means)
        if done.rejected:
            self.dropped.update({f"immigrant_{k}": v for k, v in done.rejected.items()})
            self.refusals.note(f"island {self.id}: immigrant rows", done.rejected)
        state, g = done.state, done.state.gen
        consumed = [[b["src"], b["batch"]] for b in batches]
        self.publish_stats(done.stats, consumed, False, pc_means, state)
        if g % self.settings["front_every"] == 0:
            self.publish_front(state)
        if g % self.settings["interval"] == 0:
            self.emigrate(state)
        every = self.settings["checkpoint_every"]
        if every and g % every == 0:
            self.publish_checkpoint(state, "periodic")
        return state

    def finish(self, state: State) -> None:
        """Final front, statistics and checkpoint (the 'final' checkpoint tells the
        coordinator this island left on purpose), sent again every RESEND_S until the
        coordinator's status shows them, for at most FINAL_WAIT_S: they can be lost on the
        way (a router held up by a host that stopped reading, or restarting) and the island
        must not withdraw its token before they are in. Not after a signal, nor when the
        launching process (the coordinator's) is gone."""
        self.publish_final(state)
        c = self.coordinator
        if c is None:
            return
        deadline = time.monotonic() + FINAL_WAIT_S
        sent, warned = time.monotonic(), False
        while not self.stop_event.is_set() and not self.launcher_gone():
            if c.present:
                if self.final_confirmed(state.gen):
                    return
                if time.monotonic() - sent >= RESEND_S:
                    self.publish_final(state, again=True)
                    sent = time.monotonic()
                    log.info("island %s: final messages sent again", self.id)
            elif not warned:
                warned = True
                log.warning(
                    "island %s: no coordinator in sight; waiting up to %.0f s to send the "
                    "final front, statistics and checkpoint again",
                    self.id,
                    FINAL_WAIT_S,
                )
            if time.monotonic() > deadline:
                log.warning(
                    "island %s: the coordinator did not confirm the final checkpoint within %.0f s",
                    self.id,
                    FINAL_WAIT_S,
                )
                return
            self.stop_event.wait(0.2)  # a signal ends the wait

    def launcher_gone(self) -> bool:
        """True when the process that launched this island (``parent_pid``) has exited."""
        return self.parent_pid is not None and os.getppid() != self.parent_pid

    def final_confirmed(self, gen: int) -> bool:
        """True once the coordinator's status shows this island's final checkpoint and its
        statistics up to ``gen``."""
        assert self.session is not None
        key = bus_keys.coordinator_status(self.run_name)
        try:
            replies = query(self.session, key, expect="status", timeout=1.0, signer=self.signer)
        except (ValueError, DecodeError):  # a timeout, an error reply, a bad reply
            return False
        for r in replies:
            rows = r.body["status"].get("islands")
            for row in rows if isinstance(rows, list) else ():
                if isinstance(row, dict) and row.get("id") == self.id:
                    got = row.get("gen")
                    return bool(row.get("final")) and isinstance(got, int) and got >= gen
        return False

    def publish_final(self, state: State, again: bool = False) -> None:
        """The final front (full when sent ``again``: the coordinator may have missed a
        delta), statistics and checkpoint, then a moment for them to drain."""
        self.publish_front(state, full=again)
        self.publish_stats(state_stats(self.problem, state), [], self.paused, state=state)
        self.flush_stats(self.paused)
        self.publish_checkpoint(state, "final")
        time.sleep(0.2)  # let the BLOCK publications drain before the token goes

    def close(self) -> None:
        """Undeclare everything and close the session; never raises."""
        for box in self.inboxes:
            box.close()
        if self.coordinator is not None:
            self.coordinator.close()
            self.coordinator = None
        if self.token is not None:
            try:
                self.token.undeclare()
            except Exception as e:
                log.debug("token undeclare failed: %s", e)
            self.token = None
        if self.writer is not None:
            self.writer.close()
        if self.session is not None:
            close_session(self.session)
            self.session = None

    def run(self) -> IslandResult:
        """Open, set up, evolve, finish; the session is closed whatever happens."""
        try:
            self.open()
            state = self.setup()
            state = self.evolve(state)
            self.finish(state)
            return IslandResult(self.id, state.gen, state.n_eval, self.stop_reason or "done")
        except ProblemError as e:  # a user problem's evaluate, sample or repair failed
            raise IslandError(f"island {self.id} stopped: {e}", EXIT_BAD_CONFIG) from None
        finally:
            self.close()


def _arrays(p: Population) -> dict[str, np.ndarray]:
    """X, F, V, CV as contiguous float64 arrays for the codec."""
    return {
        "X": np.ascontiguousarray(p.X, dtype=np.float64),
        "F": np.ascontiguousarray(p.F, dtype=np.float64),
        "V": np.ascontiguousarray(p.V, dtype=np.float64),
        "CV": np.ascontiguousarray(p.CV, dtype=np.float64),
    }


def run_island(
    endpoint: str | list[str],
    run: str,
    island_id: str | None = None,
    mode: str = "peer",
    *,
    listen: list[str] | None = None,
    join_timeout: float = 10.0,
    parent_pid: int | None = None,
    stop_event: threading.Event | None = None,
    resume: bool = False,
    orphan_timeout: float = ORPHAN_TIMEOUT_S,
    secret: bytes | None = None,
) -> IslandResult:
    """Run one island until its generation limit, a stop command, ``stop_event`` or the
    death of ``parent_pid``; raises :class:`IslandError` when it cannot start (with
    ``resume``, also when the coordinator holds no checkpoint for ``island_id``) and when
    its coordinator stayed away for ``orphan_timeout`` seconds. With ``secret`` every
    message is signed and only authenticated ones are taken."""
    island = Island(
        endpoint,
        run,
        island_id,
        mode,
        listen=listen,
        join_timeout=join_timeout,
        parent_pid=parent_pid,
        stop_event=stop_event,
        resume=resume,
        orphan_timeout=orphan_timeout,
        secret=secret,
    )
    return island.run()


def island_main(
    endpoint: str | list[str],
    run: str,
    island_id: str | None = None,
    mode: str = "peer",
    parent_pid: int | None = None,
    join_timeout: float = 10.0,
    log_level: int = logging.WARNING,
    orphan_timeout: float = ORPHAN_TIMEOUT_S,
    secret: bytes | None = None,
) -> None:
    """The target of a spawned island process: SIGTERM stops it cleanly (final front and
    checkpoint), SIGINT is left to the parent (which stops the run through the coordinator),
    and it stops by itself if the parent dies. Exits with 0, 2 (bad configuration), 3 (no
    coordinator) or 5 (the coordinator gone for ``orphan_timeout`` seconds)."""
    logging.basicConfig(
        level=log_level, stream=sys.stderr, format="island %(process)d: %(levelname)s %(message)s"
    )
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        res = run_island(
            endpoint,
            run,
            island_id,
            mode,
            join_timeout=join_timeout,
            parent_pid=parent_pid,
            stop_event=stop,
            orphan_timeout=orphan_timeout,
            secret=secret,
        )
        log.info("island %s: %s at generation %d", res.island, res.reason, res.gen)
    except IslandError as e:
        who = f"island {island_id}: " if island_id else "island: "
        who = "" if str(e).startswith("island ") else who  # the message names it already
        print(f"error: {who}{e}", file=sys.stderr)
        sys.exit(e.exit_code)
