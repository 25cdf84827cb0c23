"""The coordinator's bus node: the zenoh session around a :class:`RunState`.

One :class:`Coordinator` per run. It opens a zenoh session (the embedded default: peer mode,
listening on ``tcp/127.0.0.1:<port>``, multicast off) and the recorder, serves ``config``
(with a checkpoint to resume from when the query names an island that has one),
``coordinator/join``, ``coordinator/status`` and ``coordinator/command``, watches
``alive/island/*`` and subscribes to the islands' messages. Each :meth:`Coordinator.tick`
hands what arrived to the run state, which decides (membership, topology, merge, verdicts,
commands, termination), and publishes what it returns; the run's state lives in
:attr:`Coordinator.state`, the node only moves messages.

A coordinator can also be rebuilt from the run's bus log before it opens
(:meth:`Coordinator.replay`, used by ``archipel coordinator --resume``).

Threading: zenoh callbacks only enqueue (inboxes) or answer from the state under a lock
(queryables) or from a snapshot (status); every state change happens in :meth:`tick`, on
the caller's thread. The caller drives it (``archipel run`` / ``archipel coordinator``) with
:meth:`serve` or its own loop.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterable
from typing import Any

import zenoh

from archipel.coordinator.archive import Archive
from archipel.coordinator.options import CoordinatorOptions
from archipel.coordinator.records import IslandRecord
from archipel.coordinator.replay import rebuild
from archipel.coordinator.state import Arrivals, Output, RunState
from archipel.coordinator.topology import Topology
from archipel.shared.bus import codec
from archipel.shared.bus import keys as bus_keys
from archipel.shared.bus.auth import AuthError, run_auth
from archipel.shared.bus.bounds import receiver_limits
from archipel.shared.bus.schema import Limits
from archipel.shared.bus.session import (
    AliveWatch,
    BusWriter,
    Inbox,
    close_session,
    make_config,
    open_session,
)
from archipel.shared.log.recorder import Recorder, RecorderStats
from archipel.shared.runconfig import RunConfig

__all__ = ["Coordinator"]

log = logging.getLogger("archipel.coordinator")

TICK_S = 0.02
DRAIN_MAX = 2000  # messages decoded per inbox and tick: a flood delays, never starves, the rest
NOTICES_MAX = 10_000  # migrant notices per tick: cheap (four fields), and 16 fully connected
# islands send 240 per island generation, more than a tick of 2000 took (50,000 queued)
_INBOXES = {  # inbox name -> (key of every island's messages, message kind, fields kept)
    "stats": (bus_keys.all_stats, "stats", None),
    "fronts": (bus_keys.all_fronts, "front", None),
    "checkpoints": (bus_keys.all_checkpoints, "checkpoint", None),
    # a batch is a notice here (the status, the next batch id): its rows are not used, so
    # not built nor checked (the receiving island checks them); a full check cost 20 times
    # as much and dropped tens of thousands of notices under 16 fully connected islands
    "migrants": (bus_keys.all_migrants, "migrants", ("src", "dst", "batch", "gen")),
}
_KEYS: dict[str, Callable[[str], str]] = {  # output kind -> its key
    "events": bus_keys.events,
    "control": bus_keys.control,
    "topology": bus_keys.topology,
    "coordinator_front": bus_keys.coordinator_front,
}


class Coordinator:
    """The coordinator of one run; see the module docstring. ``on_failed`` (the local
    launcher's) restarts a failed island and says whether it did."""

    def __init__(
        self,
        options: CoordinatorOptions,
        *,
        on_failed: Callable[[str], bool] | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.opt = options
        self.run = bus_keys.check_name(options.run, "run name")
        self.clock = clock
        self.state = RunState(options, clock(), respawn=on_failed)
        p = self.state.problem
        self.limits = Limits(n_var=p.n_var, n_obj=p.n_obj, n_con=self.state.n_con)
        # what the inboxes and the log accept from the islands: a run-sized message at most
        self.inbox_limits = receiver_limits(
            p.n_var, p.n_obj, self.state.n_con, self.state.config.population
        )
        self.auth = run_auth(self.run, options.secret)
        self._lock = threading.RLock()  # guards the state against the queryables (reentrant:
        # the respawn callback, run within a step, may read the state through the node)
        self._status: dict[str, Any] = {}
        self.session: zenoh.Session | None = None
        self.writer: BusWriter | None = None
        self._entities: list[Any] = []
        self.inboxes: dict[str, Inbox] = {}
        self.alive_watch: AliveWatch | None = None
        self.recorder: Recorder | None = None
        self._had_router = False  # seen a router once: losing all of them is our outage
        self.recorder_stats: RecorderStats | None = None

    # -- the run state's figures, as callers read them --------------------------------------
    @property
    def config(self) -> RunConfig:
        """The run configuration."""
        return self.state.config

    @property
    def problem(self) -> Any:
        """The run's problem."""
        return self.state.problem

    @property
    def scenario(self) -> Any:
        """The run's scenario (None for a problem without one)."""
        return self.state.scenario

    @property
    def algorithm(self) -> Any:
        """The run's algorithm (its reference directions size the archive)."""
        return self.state.algorithm

    @property
    def islands(self) -> dict[str, IslandRecord]:
        """What the coordinator knows about each island, by id."""
        return self.state.islands

    @property
    def archive(self) -> Archive:
        """The merged archive."""
        return self.state.archive

    @property
    def topology(self) -> Topology:
        """The current topology."""
        return self.state.topology

    @property
    def events(self) -> list[dict[str, Any]]:
        """Every run event so far (events.json)."""
        return self.state.events

    @property
    def archive_history(self) -> list[dict[str, Any]]:
        """The archive's samples over time (archive.csv)."""
        return self.state.archive_history

    @property
    def stop_reason(self) -> str | None:
        """Why the run stops, once it does."""
        return self.state.stop_reason

    @property
    def done(self) -> bool:
        """True once the run has terminated and its final fronts are in."""
        return self.state.done

    @property
    def started(self) -> bool:
        """True once the start barrier has lifted (or a resume started the run)."""
        return self.state.started

    def stop(self, reason: str) -> None:
        """Stop the run (see :meth:`RunState.stop`) and publish the stop and its event."""
        with self._lock:
            self.state.stop(self.clock(), reason)
            out = self.state.take()
        self._publish(out)

    def record(self, island: str) -> IslandRecord:
        """The record of ``island``, created on first mention."""
        with self._lock:
            return self.state.record(island)

    def hv(self, force: bool = False) -> float:
        """The merged archive's normalised hypervolume (see :meth:`RunState.hv`)."""
        return self.state.hv(force)

    def now_s(self) -> float:
        """Seconds since the coordinator started."""
        return self.clock() - self.state.t0

    # -- lifecycle -----------------------------------------------------------------------
    def open(self, before_start: Callable[[zenoh.Session], None] | None = None) -> None:
        """Open the session, subscribe, declare the queryables and the coordinator token.
        ``before_start`` runs on the open session before anything is recorded or declared
        (the check that no other coordinator serves the run); what it raises propagates."""
        o = self.opt
        cfg = make_config(o.mode, listen=o.listen, connect=o.connect)
        self.session = s = open_session(cfg)
        if before_start is not None:
            before_start(s)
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
                limits=receiver_limits(
                    self.limits.n_var,
                    self.limits.n_obj,
                    self.limits.n_con,
                    self.config.population,
                    self.archive.capacity,
                ),
                auth=self.auth,
            )
        self.writer = BusWriter(s, "coordinator", limits=self.limits, auth=self.auth)
        for name, (key, kind, fields) in _INBOXES.items():
            box = Inbox(
                f"coordinator {name}",
                expect=kind,
                limits=self.inbox_limits,
                maxsize=50_000,
                fields=fields,
                auth=self.auth,
            )
            self.inboxes[name] = box.subscribe(s, key(run))
        self.alive_watch = AliveWatch(s, run)
        self._refresh_status(self.clock())  # never answer a status query with nothing
        self._entities.append(s.declare_queryable(bus_keys.config(run), self._on_config))
        self.writer.serve(bus_keys.coordinator_join(run), self._on_join, expect="join")
        self.writer.serve(
            bus_keys.coordinator_status(run), self._on_status, expect=(), signed=False
        )
        self.writer.serve(bus_keys.coordinator_command(run), self._on_command, expect="command")
        self._entities.append(s.liveliness().declare_token(bus_keys.alive_coordinator(run)))
        if self.state.away_until is not None:  # resumed: the islands' wait starts now
            self.state.away_until = self.clock() + self.opt.rejoin_wait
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

    # -- queryables (zenoh threads: quick, under the lock or from a snapshot) -------------
    def _on_config(self, q: zenoh.Query) -> None:
        try:
            assert self.writer is not None
            try:  # anyone may read the configuration; a signed query also admits its island
                signed = self.writer.check_query(q, None, required=False)
            except AuthError as e:
                log.warning("config: refused a query (%s)", e)
                q.reply_err(f"refused: {e}".encode())
                return
            island = q.parameters.get("island")
            with self._lock:
                if island is not None and (signed is not None or self.auth is None):
                    self.state.admit(island)
                cfg, ckpt = self.state.config_reply(island)
            body: dict[str, Any] = {"run": self.run, "config": cfg}
            if self.opt.scenario_text is not None:
                body["scenario"] = self.opt.scenario_text
            key = bus_keys.config(self.run)
            self.writer.reply(q, key, "config", body)
            if ckpt is not None:
                self.writer.reply(q, key, "checkpoint", ckpt)
        except Exception as e:  # never raise into zenoh
            log.exception("config query failed")
            with contextlib.suppress(Exception):
                q.reply_err(f"{type(e).__name__}: {e}".encode())

    def _on_join(self, req: codec.Message | None) -> tuple[str, dict[str, Any]]:
        if req is None:
            raise ValueError("join needs a join request (host, pid, count)")
        b = req.body
        with self._lock:
            ids = self.state.assign_ids(b["count"], b["host"], b["pid"])
        return "join_reply", {"run": self.run, "ids": ids}

    def _on_status(self, req: codec.Message | None) -> tuple[str, dict[str, Any]]:
        return "status", {"run": self.run, "status": self._status}

    def _on_command(self, req: codec.Message | None) -> tuple[str, dict[str, Any]]:
        if req is None:
            raise ValueError("command needs a command request")
        b = req.body
        with self._lock:
            reply = self.state.command(b["command"], b["args"], b.get("target"), req.sender)
        return "command_reply", reply

    # -- publishing ----------------------------------------------------------------------
    def _publish(self, outputs: Iterable[Output]) -> None:
        """Put the run state's outputs on the bus, in order; a failed put is logged."""
        assert self.writer is not None
        for kind, body in outputs:
            try:
                self.writer.put(_KEYS[kind](self.run), kind, body)
            except Exception as e:
                log.warning("coordinator: could not publish %s: %s", kind, e)

    def event(self, event: str, island: str | None, reason: str, **details: Any) -> None:
        """Record and publish a run event."""
        with self._lock:
            self.state.event(self.clock(), event, island, reason, **details)
            out = self.state.take()
        self._publish(out)

    # -- the tick ------------------------------------------------------------------------
    def tick(self) -> None:
        """Hand everything that arrived to the run state, publish what it decided and
        refresh the status snapshot."""
        assert self.alive_watch is not None
        now = self.clock()
        box = self.inboxes
        with self._lock:
            member = self.state.member
            tokens = [
                (ch.fields["island"], ch.alive)
                for ch in self.alive_watch.drain()
                if ch.kind == "alive_island" and member(ch.fields["island"], "token")
            ]
            arrivals = Arrivals(
                tokens,
                [b for b in _bodies(box["checkpoints"]) if member(b["island"], "checkpoint")],
                [b for b in _bodies(box["stats"]) if member(b["island"], "stats")],
                [b for b in _bodies(box["fronts"]) if member(b["island"], "front")],
                [
                    b
                    for b in _bodies(box["migrants"], NOTICES_MAX)
                    if member(b["src"], "migrants") and member(b["dst"], "migrants")
                ],
            )
            out = self.state.step(now, arrivals, self._isolated)
        self._publish(out)
        self._refresh_status(now)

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

    # -- status --------------------------------------------------------------------------
    def coordinator_drops(self) -> dict[str, int]:
        """Messages the coordinator dropped, by reason."""
        total: Counter[str] = Counter(self.state.drops)
        for box in self.inboxes.values():
            total.update(box.dropped)
        return {k: int(v) for k, v in sorted(total.items())}

    def _refresh_status(self, now: float) -> None:
        self._status = self.state.status_view(now, self.coordinator_drops())

    @property
    def status(self) -> dict[str, Any]:
        """The latest status snapshot (what ``coordinator/status`` answers)."""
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
        self.state.finalise(self.clock())

    def merged_history(self) -> list[dict[str, Any]]:
        """One row per generation over the islands that reported it (see
        :meth:`RunState.merged_history`)."""
        return self.state.merged_history()

    # -- replay (resume) -------------------------------------------------------------------
    def replay(
        self, messages: Iterable[tuple[float, codec.Message]], elapsed: float, snapshots: int = 0
    ) -> None:
        """Rebuild the run's state from its recorded messages, before :meth:`open` (see
        :func:`coordinator.replay.rebuild`): ``messages`` are (seconds since the run's
        first start, message), ``elapsed`` the time since that start now, ``snapshots``
        how many coordinator/front messages they hold."""
        if self.session is not None:
            raise RuntimeError("replay() rebuilds a coordinator before open()")
        rebuild(self.state, messages, self.clock(), elapsed, snapshots)
        self.state.admitted.update(self.state.islands)  # the log's islands are the run's
        self._refresh_status(self.clock())


def _bodies(box: Inbox, most: int = DRAIN_MAX) -> list[dict[str, Any]]:
    """The bodies of the messages an inbox holds (at most ``most``)."""
    return [m.body for m in box.drain(most)]
