"""A run's state rebuilt from its recorded messages: :class:`LogReplay` feeds a bus log,
one message at a time, into a :class:`RunState`.

Island messages go through the run state's own handlers, as live; the coordinator's own
messages restore what the coordinator decided: the events and the island states they
report, the topology, the control state and the archive. In async mode a recorded
coordinator/front is the archive's exact state at that point (it is published only when
every front received before it is merged), so the fronts after the latest one are merged
into it; in sync mode every front is merged in (generation, island) order, as live.
``archipel coordinator --resume`` (:func:`rebuild`), the republisher's status and the log
summary (:class:`ReplayStatus`) use it.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from archipel.coordinator.archive import Archive
from archipel.coordinator.commands import apply_set
from archipel.coordinator.options import CoordinatorOptions
from archipel.coordinator.state import STARTED_NOTE, RunState
from archipel.coordinator.topology import Topology, natural_key
from archipel.shared.bus import codec
from archipel.shared.bus import keys as bus_keys
from archipel.shared.bus.schema import Limits
from archipel.shared.log.reader import Record
from archipel.shared.moea.indicators import normalised_hypervolume
from archipel.shared.moea.population import Population
from archipel.shared.runconfig import RunConfig

__all__ = ["LogReplay", "ReplayStatus", "rebuild"]

REPLAY_MAX_PENDING = 256  # replayed fronts held before an intermediate merge
REPLAY_HV_SAMPLES = 200  # archive snapshots whose hypervolume a replay computes, at most


def _rows(X: Any) -> list[bytes]:
    """Each row of X as bytes: an exact, hashable key for a decision vector."""
    X = np.ascontiguousarray(X, dtype=np.float64)
    if X.ndim != 2 or X.shape[0] == 0:
        return []
    return X.view(np.dtype((np.void, X.shape[1] * 8))).ravel().tolist()


@dataclass
class _Snapshots:
    """The latest archive snapshot not yet installed, the island that sent each of its
    members, and the archive's size and hypervolume as last known."""

    total: int  # coordinator/front messages in the replayed logs
    stride: int  # the hypervolume of every stride-th snapshot (and the last) is computed
    seen: int = 0
    latest: Mapping[str, Any] | None = None
    keys: list[bytes] = field(default_factory=list)  # the latest snapshot's members (X rows)
    member_src: dict[bytes, str] = field(default_factory=dict)  # X row -> island (members)
    front_src: dict[bytes, str] = field(default_factory=dict)  # X row -> island (since then)
    prev_src: dict[bytes, str] = field(default_factory=dict)  # the same, the round before
    at: tuple[int, float] = (0, 0.0)  # (size, hv) of the archive as last known


class LogReplay:
    """Feeds recorded messages into ``state`` (see the module docstring); ``snapshots`` is
    how many coordinator/front messages the log holds (0: unknown, every one's
    hypervolume is computed)."""

    def __init__(self, state: RunState, snapshots: int = 0) -> None:
        self.state = state
        self.snap = _Snapshots(snapshots, max(1, snapshots // REPLAY_HV_SAMPLES))

    def apply(self, now: float, msg: codec.Message) -> None:
        """Apply one recorded message received at ``now`` (on the state's clock)."""
        s, b = self.state, msg.body
        if msg.kind == "stats":
            if s.on_stats(now, b):
                s.archive_at_gen[int(b["gen"][-1])] = self.snap.at
        elif msg.kind == "front":
            whole = s.on_front(b)
            if whole is None:
                return
            r = self.snap
            for k in _rows(whole["X"]):
                r.front_src.setdefault(k, b["island"])
                if r.member_src.get(k) == "":  # a member recorded before the front it came in
                    r.member_src[k] = b["island"]
            if sum(len(v) for v in s.pending_fronts.values()) > REPLAY_MAX_PENDING:
                self.merge(now)
        elif msg.kind == "checkpoint":
            s.on_checkpoint(b)
        elif msg.kind == "migrants":
            s.on_migrants(b)
        elif msg.kind == "coordinator_front":
            self._snapshot(now, b)
        elif msg.kind == "events":
            self._event(now, b)
        elif msg.kind == "topology":
            edges = tuple((src, dst) for src, dst in b["edges"])
            s.topology = Topology(b["version"], tuple(b["members"]), edges)
            s.migration.update(interval=b["migration"]["interval"], size=b["migration"]["size"])
        elif msg.kind == "control":
            s.control_seq = max(s.control_seq, b["seq"] + 1)
            if b["command"] == "set":
                apply_set(s.migration, b["args"])

    def token(self, now: float, island: str, alive: bool) -> None:
        """A recorded liveliness change: the island's presence only (its 'joined' and
        verdict events are recorded messages of their own)."""
        rec = self.state.record(island)
        if alive and not rec.alive:
            rec.alive, rec.state, rec.joined_at, rec.final = True, "running", now, False
        elif not alive:
            rec.alive, rec.gone_at = False, now

    def merge(self, now: float, force: bool = True) -> None:
        """Merge the replayed fronts held so far into the latest snapshot; unless ``force``,
        as the live coordinator would (throttled; in sync mode only generations every
        running island has reached)."""
        self._install()
        if self.state.pending_fronts:
            self.state.merge(now, force=force)

    def _snapshot(self, now: float, b: Mapping[str, Any]) -> None:
        """A recorded coordinator/front: the archive as it was; who sent each member, and
        (for at most REPLAY_HV_SAMPLES snapshots) its hypervolume for archive.csv.

        The recorder hears islands and coordinator on separate streams, so a front may be
        recorded just after the snapshot that holds it, or just before the one before it:
        fronts of the last two rounds are looked up, and a later front names a member
        still unknown."""
        s, r = self.state, self.snap
        r.seen += 1
        keys = _rows(b["X"])
        sources = [r.member_src.get(k) or r.front_src.get(k) or r.prev_src.get(k, "") for k in keys]
        r.keys, r.member_src = keys, dict(zip(keys, sources, strict=True))
        r.prev_src, r.front_src = r.front_src, {}
        if s.migration["mode"] != "sync":
            r.latest = b
            s.pending_fronts = {}  # every front received so far is in it
        F, CV = np.asarray(b["F"]), np.asarray(b["CV"])
        if (r.seen - 1) % r.stride and r.seen != r.total:
            r.at = (len(F), r.at[1])
            return
        feasible = CV <= 0.0
        hv = 0.0
        if feasible.any():
            hv = float(normalised_hypervolume(F[feasible], s.hv_ideal, s.hv_reference))
        r.at = (len(F), hv)
        if int(b["version"]) == 0:
            return  # the empty archive a coordinator publishes at its start
        counts = Counter(src for src in sources if src)
        s.archive_history.append(
            {
                "time_s": round(now - s.t0, 4),
                "version": int(b["version"]),
                "size": len(F),
                "hv": hv,
                "contributors": " ".join(
                    f"{k}:{v}" for k, v in sorted(counts.items(), key=lambda kv: natural_key(kv[0]))
                ),
            }
        )

    def _install(self) -> None:
        """Make the latest replayed snapshot the archive: its members in order, each with the
        island that sent it, and its version (so versions keep increasing)."""
        s, r = self.state, self.snap
        b, r.latest = r.latest, None
        if b is None:
            return
        p, old = s.problem, s.archive
        a = Archive(old.capacity, s.algorithm.ref_dirs, p.n_var, p.n_obj, s.n_con, problem=p)
        a.refused, a.rechecked = old.refused, old.rechecked
        X, F, V, CV = (np.asarray(b[k]) for k in ("X", "F", "V", "CV"))
        src = np.asarray([r.member_src.get(k, "") for k in r.keys], dtype=np.str_)
        cuts = [0, *(np.flatnonzero(src[1:] != src[:-1]) + 1).tolist(), len(src)]
        runs = [  # runs of one source, in order; the recorded members are re-evaluated too
            (Population(X[i:j], F[i:j], V[i:j], CV[i:j]), str(src[i]))
            for i, j in zip(cuts[:-1], cuts[1:], strict=True)
            if j > i
        ]
        a.add_many(runs)
        a.version = int(b["version"])
        s.archive = a
        s.forget_hv()

    def _event(self, now: float, b: Mapping[str, Any]) -> None:
        """A recorded event: into the events list, with the island states it reports, the
        start of the run, commands that paused or resumed it, and its termination."""
        s = self.state
        ev, island, reason = b["event"], b.get("island"), b["reason"]
        details = dict(b.get("details") or {})
        s.events.append(
            {
                "time_s": round(now - s.t0, 3),
                "event": ev,
                "island": island,
                "reason": reason,
                "details": details,
            }
        )
        rec = s.record(island) if island is not None else None
        if rec is not None and ev == "joined":
            rec.joined_at, rec.state, rec.final = now, "running", False
            rec.host = str(details.get("host") or rec.host)
            rec.pid = details.get("pid", rec.pid)
        elif rec is not None and ev == "left":
            rec.state, rec.gone_at = "finished", None
        elif rec is not None and ev == "failed":
            rec.state, rec.gone_at = ("lost" if details.get("lost") else "failed"), None
        elif rec is not None and ev == "respawned":
            rec.respawns += 1
            rec.state, rec.respawned_at = "respawning", now
        elif ev == "terminated":
            s.stop_reason = reason
        elif ev == "note" and reason.startswith(STARTED_NOTE) and not s.started:
            s.started, s.started_at = True, now
            s.termination.start = now
        elif ev == "note" and reason in ("command pause", "command resume"):
            s.apply_pause(reason == "command pause", details.get("target"), now)


class ReplayStatus:
    """The coordinator's status map, rebuilt from recorded messages fed in file order with
    :meth:`add` through the coordinator's own run state (:class:`LogReplay`);
    :meth:`snapshot` returns it in the shape ``coordinator/status`` serves. A recording whose
    configuration does not rebuild its problem gets the state name and times only."""

    def __init__(self, config: Mapping[str, Any] | None) -> None:
        self.replay = self._replay(config)
        self.stop_reason: str | None = None

    @staticmethod
    def _replay(config: Mapping[str, Any] | None) -> LogReplay | None:
        """A replay into a run state built from the recorded configuration, if it builds."""
        if not config:
            return None
        settings = config.get("coordinator") or {}
        try:
            opts = CoordinatorOptions(
                "replay",
                RunConfig.from_dict(dict(config)),
                expected=settings.get("expected"),
                archive_capacity=int(settings.get("archive_capacity", 1000)),
            )
            return LogReplay(RunState(opts, 0.0))
        except Exception:
            return None

    @property
    def limits(self) -> Limits | None:
        """The recorded problem's dimensions, to decode the log's messages against (so a
        message that does not fit the run is left out, as the live inboxes do)."""
        if self.replay is None:
            return None
        s = self.replay.state
        return Limits(n_var=s.problem.n_var, n_obj=s.problem.n_obj, n_con=s.n_con)

    def add(self, r: Record, t: float) -> None:
        """Take one record received ``t`` recorded seconds after the first message."""
        if self.replay is None:
            m = r.message
            if m is not None and m.kind == "events" and m.body["event"] == "terminated":
                self.stop_reason = m.body["reason"]
            return
        if r.liveliness is not None:
            m = bus_keys.parse(r.liveliness["key"])
            if m is not None and m.kind == "alive_island":
                self.replay.token(t, m.fields["island"], bool(r.liveliness["alive"]))
        elif r.message is not None:
            self.replay.apply(t, r.message)

    def snapshot(
        self, t: float, *, finished: bool = False, replay: Mapping[str, Any] | None = None
    ) -> dict[str, Any]:
        """The status map at recorded time ``t`` (``replay``: the extra ``replay`` entry)."""
        if self.replay is None:
            state = "finished" if finished else ("stopping" if self.stop_reason else "running")
            return {"state": state, "elapsed_s": round(t, 2), "replay": dict(replay or {})}
        self.replay.merge(t, force=finished)
        status = self.replay.state.status_view(t, {}, force_hv=finished)
        if finished:
            status["state"] = "finished"
        status["replay"] = dict(replay or {})
        return status


def rebuild(
    state: RunState,
    messages: Iterable[tuple[float, codec.Message]],
    now: float,
    elapsed: float,
    snapshots: int = 0,
) -> None:
    """Rebuild a run's state from its recorded messages (``archipel coordinator --resume``).

    ``messages`` are (seconds since the run's first start, message), in log order; ``now``
    is the caller's clock and ``elapsed`` the time since that start, so times go on (the
    wall-time rule counts from the original start); ``snapshots`` is how many
    coordinator/front messages they hold. Islands the log shows running are ``away`` until
    they come back or ``rejoin_wait`` passes; a run the log shows terminated is ``done``.
    """
    s = state
    s.t0 = now - elapsed
    if s.started:  # no start barrier: the run started with the first coordinator
        s.started_at = s.termination.start = s.t0
    replay = LogReplay(s, snapshots)
    at = s.t0
    for t, msg in messages:
        at = s.t0 + t
        replay.apply(at, msg)
    replay.merge(at)
    for rec in s.islands.values():
        rec.alive, rec.gone_at = False, None
        if rec.last is not None and rec.joined_at is None:  # its join event was lost
            rec.joined_at = at
            rec.state = "running" if rec.state == "expected" else rec.state
        if rec.final and rec.state in ("running", "respawning"):
            rec.state = "finished"
        if rec.state in ("running", "respawning"):
            rec.state = "away"
    s.away_until = now + s.opt.rejoin_wait
    s.done = s.stop_reason is not None
