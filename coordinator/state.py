"""The coordinator's run state: membership, topology, the merged archive, verdicts,
commands, termination and the status view, with no bus in it.

:class:`RunState` takes one input at a time (a decoded island message body, a liveliness
change, a join, a command, or a :meth:`RunState.step` over everything that arrived) and
queues what the coordinator must publish as plain ``(kind, body)`` outputs (``events``,
``control``, ``topology``, ``coordinator_front``), which :meth:`RunState.take` hands over.
Time comes in as an argument (``now``, seconds on the caller's clock). The only clock it
reads itself is the injected ``timer``, which measures the cost of its own merges and
hypervolume computations to throttle them. The live coordinator (``coordinator/node.py``),
the rebuild of a run from its log (``coordinator/replay.py``), the republisher's status and
the log summary all drive this one class.
"""

from __future__ import annotations

import logging
import time
from collections import Counter, deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from archipel.coordinator.archive import Archive
from archipel.coordinator.commands import apply_set, parse_set
from archipel.coordinator.options import CoordinatorOptions
from archipel.coordinator.records import IslandRecord
from archipel.coordinator.termination import Termination
from archipel.coordinator.topology import Topology, build_topology, natural_key
from archipel.shared.bus import keys as bus_keys
from archipel.shared.bus.fronts import FrontReducer
from archipel.shared.moea.population import Population
from archipel.shared.ratelog import RefusalLog

__all__ = ["STARTED_NOTE", "Arrivals", "Output", "RunState"]

log = logging.getLogger("archipel.coordinator")

SAMPLES_MAX = 4096  # archive samples and per-generation archive sizes kept (then thinned)
HV_MIN_S = 0.1  # recompute the merged hypervolume at most this often
MERGE_MIN_S = 0.05  # merge island fronts into the archive at most this often
RESYNC_S = 1.0  # ask an island whose front delta was missed for a full front this often
RECONCILE_S = 2.0  # re-send pause/resume to an island whose stats disagree, at most this often
MAX_RESPAWNS = 3
REJOIN_GRACE_S = 2.0  # extra time for tokens to come back after the coordinator's link did
RESPAWN_JOIN_S = 30.0  # a respawned island that has not joined by then has failed
STARTED_NOTE = "started with"  # the note event that marks the start (resume looks for it)

Output = tuple[str, dict[str, Any]]  # (message kind, body) for the coordinator to publish
# the history columns after gen, evaluations and the means, in order (then consumed, time_s)
_COLS = ("pc1", "pc2", "feasible_share", "front_size", "hv", "immigrants", "population")
_LAST = ("gen", "evaluations", *_COLS)  # what the latest statistics keep, as numbers


@dataclass
class Arrivals:
    """What reached the coordinator since the last step, in arrival order per kind:
    liveliness changes ``(island, alive)`` and decoded island message bodies."""

    tokens: list[tuple[str, bool]] = field(default_factory=list)
    checkpoints: list[dict[str, Any]] = field(default_factory=list)
    stats: list[dict[str, Any]] = field(default_factory=list)
    fronts: list[dict[str, Any]] = field(default_factory=list)
    migrants: list[dict[str, Any]] = field(default_factory=list)


class RunState:
    """The state of one run as the coordinator sees it; see the module docstring.

    ``respawn`` (the local launcher's) is asked to restart an island that failed and
    answers whether it did; ``now`` is the run's start on the caller's clock."""

    def __init__(
        self,
        options: CoordinatorOptions,
        now: float,
        *,
        respawn: Callable[[str], bool] | None = None,
        timer: Callable[[], float] = time.perf_counter,
    ) -> None:
        self.opt = options
        self.config = options.config
        self.respawn = respawn
        self.timer = timer
        built = options.config.build()
        self.problem, self.scenario, self.algorithm = built.problem, built.scenario, built.algorithm
        p = self.problem
        self.n_con = len(p.constraint_names)
        self.archive = Archive(
            options.archive_capacity,
            self.algorithm.ref_dirs,
            p.n_var,
            p.n_obj,
            self.n_con,
            problem=p,
        )
        self.refusals = RefusalLog(log, clock=timer)
        self.hv_ideal, self.hv_reference = p.hv_box()
        self._hv_version, self._hv, self._hv_at, self._hv_cost = -1, 0.0, -1e9, 0.0
        self.pending_fronts: dict[str, list[dict[str, Any]]] = {}
        self.fronts = FrontReducer()  # every island's last front, to rebuild its deltas
        self._resync_at: dict[str, float] = {}  # when each island was last asked for a full one
        self._merged_at, self._merge_cost = -1e9, 0.0
        self.termination = Termination(options.rules)
        self.islands: dict[str, IslandRecord] = {}
        for i in options.reserved_ids:
            self.islands[i] = IslandRecord(bus_keys.check_name(i, "island id"))
        # the ids this run admits: handed out by the launcher, expected, assigned, or named
        # by an authenticated config query; the rest is ignored and counted
        self.admitted: set[str] = set(options.reserved_ids)
        self.admitted.update(str(i) for i in range(options.expected or 0))
        self.migration = dict(options.config.migration)
        self.topology = Topology(0, (), ())
        self.events: list[dict[str, Any]] = []
        self.archive_history: list[dict[str, Any]] = []
        self.archive_at_gen: dict[int, tuple[int, float]] = {}
        names = tuple(f"mean_{n}" for n in p.objective_names)
        self._history_keys = ("gen", "evaluations", *names, *_COLS, "consumed", "time_s")
        self.t0 = now
        self.started = not options.expected
        self.started_at: float | None = self.t0 if self.started else None
        self.paused = False
        self.stop_reason: str | None = None
        self.stop_deadline: float | None = None
        self.done = False
        self.control_seq = 0
        self.drops: Counter[str] = Counter()  # fronts the archive refused or could not rebuild
        self.away_until: float | None = None  # after a resume: the islands' deadline to return
        self._commands: deque[tuple[int, str, dict[str, Any], list[str] | None, str | None]] = (
            deque()
        )
        self._front_published = (-1, 0.0)
        self._front_bytes = 0  # the array bytes of the last coordinator/front
        self._join_log: deque[tuple[str, str, int]] = deque()
        self._was_isolated = False
        self._out: list[Output] = []

    # -- outputs -------------------------------------------------------------------------
    def take(self) -> list[Output]:
        """The outputs queued since the last call, in order."""
        out, self._out = self._out, []
        return out

    def event(
        self, now: float, event: str, island: str | None, reason: str, **details: Any
    ) -> None:
        """Record a run event and queue it for publication."""
        e = {"time_s": round(now - self.t0, 3), "event": event, "island": island, "reason": reason}
        e["details"] = details
        self.events.append(e)
        log.info("event %s %s: %s", event, island or "", reason)
        body = {"event": event, "island": island, "reason": reason, "details": details}
        self._out.append(("events", body))

    def control(
        self, command: str, args: dict[str, Any] | None = None, target: list[str] | None = None
    ) -> int:
        """Queue a control command with the next command seq; returns the seq."""
        seq = self.control_seq
        self.control_seq += 1
        self._send_control(seq, command, args or {}, target)
        return seq

    def _send_control(
        self, seq: int, command: str, args: dict[str, Any], target: list[str] | None
    ) -> None:
        body: dict[str, Any] = {"seq": seq, "command": command, "args": args}
        if target is not None:
            body["target"] = list(target)
        self._out.append(("control", body))

    def members(self) -> list[str]:
        """Islands holding a liveliness token now, in natural id order."""
        return sorted((i for i, r in self.islands.items() if r.alive), key=natural_key)

    def publish_topology(self, rebuild: bool = True) -> None:
        """Recompute the topology over the current members (new version) and queue it."""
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
        self._out.append(("topology", body))

    def hv(self, force: bool = False) -> float:
        """The merged archive's normalised hypervolume. Cached per archive version, and
        recomputed at most every ten times its own cost (a large 4-objective archive takes
        tens of ms), so the coordinator spends at most ~10% of its time on it."""
        if self._hv_version != self.archive.version:
            t = self.timer()
            if force or t - self._hv_at >= max(HV_MIN_S, 10 * self._hv_cost):
                self._hv = float(self.archive.hv(self.hv_ideal, self.hv_reference))
                self._hv_version = self.archive.version
                self._hv_at = self.timer()
                self._hv_cost = self._hv_at - t
        return self._hv

    def forget_hv(self) -> None:
        """Drop the cached hypervolume (the archive was replaced)."""
        self._hv_version = -1

    def publish_front(self, now: float, force: bool = False) -> None:
        """coordinator/front when the archive changed, at most once per front_throttle and
        no more bytes than front_rate per second (a large archive is published less often)."""
        version, last = self._front_published
        if self.archive.version == version:
            return
        rate = self.opt.front_rate
        wait = max(self.opt.front_throttle, self._front_bytes / rate if rate > 0 else 0.0)
        if not force and now - last < wait:
            return
        if not force and self.pending_fronts and self.migration["mode"] != "sync":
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
        self._out.append(("coordinator_front", body))
        self._front_published = (self.archive.version, now)
        self._front_bytes = sum(body[k].nbytes for k in ("X", "F", "V", "CV"))

    # -- membership ----------------------------------------------------------------------
    def admit(self, island: str) -> None:
        """Make ``island`` a member id of the run (its messages and token count)."""
        if bus_keys.is_name(island):
            self.admitted.add(island)

    def member(self, island: str, what: str) -> bool:
        """True for an admitted id; a message or token of any other is counted as
        ``non_member`` (and ``non_member_<what>``) and ignored."""
        if island in self.admitted:
            return True
        self.drops["non_member"] += 1
        self.drops[f"non_member_{what}"] += 1
        return False

    # -- queries (answered for the bus's queryables) ---------------------------------------
    def config_reply(self, island: str | None) -> tuple[dict[str, Any], dict[str, Any] | None]:
        """The run configuration an island fetches, and the checkpoint it resumes from."""
        cfg = self.config.to_dict()
        cfg["start_paused"] = (not self.started) or self.paused
        rec = self.islands.get(island) if island else None
        if rec is not None:
            cfg["batch_start"] = rec.max_batch + 1
        return cfg, rec.checkpoint if rec is not None else None

    def assign_ids(self, count: int, host: str, pid: int) -> list[str]:
        """Island ids for a launcher that asks to join ``count`` islands (the lowest free
        ones); ValueError once the run is stopping."""
        if self.stop_reason is not None:
            raise ValueError(f"the run is stopping ({self.stop_reason})")
        ids = []
        taken = set(self.islands) | {j[0] for j in self._join_log}
        i = 0
        while len(ids) < count:
            if str(i) not in taken:
                ids.append(str(i))
                taken.add(str(i))
            i += 1
        for x in ids:
            self._join_log.append((x, host, pid))
            self.admitted.add(x)
        return ids

    def command(
        self,
        cmd: str,
        args: Mapping[str, Any],
        target: list[str] | None,
        sender: str | None = None,
    ) -> dict[str, Any]:
        """Accept (queue with a seq) or refuse a ``ctl`` command from ``sender`` (recorded in
        the command's event); the command reply body."""
        args = dict(args)
        try:
            if cmd == "set":
                args = parse_set(args)
            self._check_target(cmd, target)
        except ValueError as e:
            return {"ok": False, "message": str(e), "seq": None}
        if self.stop_reason is not None and cmd != "stop":
            return {
                "ok": False,
                "message": f"the run is stopping ({self.stop_reason})",
                "seq": None,
            }
        seq = self.control_seq
        self.control_seq += 1
        self._commands.append((seq, cmd, args, target, sender))
        shown = " ".join(f"{k}={v}" for k, v in args.items()) if cmd == "set" else ""
        return {"ok": True, "message": f"{cmd} {shown}".strip(), "seq": seq}

    def _check_target(self, cmd: str, target: list[str] | None) -> None:
        """ValueError naming the ids of ``target`` that are no island of this run."""
        known = set(self.islands) | {j[0] for j in self._join_log}
        unknown = [i for i in target or () if i not in known]
        if unknown:
            ids = ", ".join(sorted(known, key=natural_key)) or "none yet"
            raise ValueError(
                f"{cmd} --island: no island {', '.join(map(repr, unknown[:5]))} in this run "
                f"(islands: {ids[:200]})"
            )

    # -- the step ------------------------------------------------------------------------
    def record(self, island: str) -> IslandRecord:
        """The record of ``island``, created on first mention."""
        rec = self.islands.get(island)
        if rec is None:
            rec = self.islands[island] = IslandRecord(island)
        return rec

    def step(
        self, now: float, arrivals: Arrivals, isolated: Callable[[], bool] = lambda: False
    ) -> list[Output]:
        """Take everything that arrived, then decide: topology, start, failures, commands,
        termination and publications. ``isolated`` says whether the coordinator is cut off
        from its routers (asked only when a verdict is due). Returns the outputs."""
        changed = False
        for island, alive in arrivals.tokens:
            changed |= self.token(now, island, alive)
        self._away(now)
        for b in arrivals.checkpoints:
            self.on_checkpoint(b)
        for b in arrivals.stats:
            self.on_stats(now, b)
        for b in arrivals.fronts:
            self.on_front(b)
        self._resync(now)
        self.merge(now)
        for b in arrivals.migrants:
            self.on_migrants(b)
        changed |= self._verdicts(now, isolated)
        if changed:
            self.publish_topology()
        self._joins()
        self._start_barrier(now)
        self._run_commands(now)
        self._reconcile(now)
        self.publish_front(now)
        self._terminate(now)
        return self.take()

    def _joins(self) -> None:
        joins = list(self._join_log)
        self._join_log.clear()
        for island, host, pid in joins:
            rec = self.record(island)
            rec.host, rec.pid = host, pid

    def token(self, now: float, island: str, alive: bool) -> bool:
        """An island's liveliness token appeared or went; True if membership changed."""
        rec = self.record(island)
        if alive and not rec.alive:
            rec.alive, rec.gone_at, rec.final = True, None, False
            again = rec.joined_at is not None
            rec.joined_at = now
            rec.state = "running"
            self.event(
                now,
                "joined",
                island,
                "rejoined" if again else "joined",
                host=rec.host,
                pid=rec.pid,
                generation=rec.gen,
            )
            return True
        if not alive and rec.alive:
            rec.alive, rec.gone_at = False, now
            return True
        return False

    def _verdicts(self, now: float, isolated: Callable[[], bool]) -> bool:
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
        if waiting and isolated():
            if not self._was_isolated:
                self.event(now, "note", None, "no router reachable: failure verdicts deferred")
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
                self.event(
                    now, "left", rec.id, f"finished at generation {rec.gen}", generation=rec.gen
                )
            elif now - rec.gone_at >= self.opt.fail_grace:
                rec.state, rec.gone_at = "failed", None
                self.event(
                    now,
                    "failed",
                    rec.id,
                    f"liveliness lost without a final checkpoint at generation {rec.gen}",
                    generation=rec.gen,
                    checkpoint_generation=rec.checkpoint["gen"] if rec.checkpoint else None,
                )
                if (
                    self.respawn is not None
                    and self.stop_reason is None
                    and rec.respawns < MAX_RESPAWNS
                ):
                    try:
                        ok = self.respawn(rec.id)
                    except Exception as e:
                        log.warning("respawn of island %s failed: %s", rec.id, e)
                        ok = False
                    if ok:
                        rec.respawns += 1
                        rec.state, rec.respawned_at = "respawning", now
                        gen = rec.checkpoint["gen"] if rec.checkpoint else 0
                        self.event(now, "respawned", rec.id, f"restarted from generation {gen}")
        for rec in self.islands.values():
            if (
                rec.state == "respawning"
                and not rec.alive
                and now - rec.respawned_at > RESPAWN_JOIN_S
            ):
                rec.state = "failed"
                self.event(
                    now,
                    "failed",
                    rec.id,
                    f"the respawned island did not join in {RESPAWN_JOIN_S:g} s",
                )
        return changed

    def _away(self, now: float) -> None:
        """After a resume: islands the log shows running that have not come back by the
        deadline finished or died while the coordinator was down; stop waiting for them."""
        if self.away_until is None or now < self.away_until:
            return
        self.away_until = None
        for rec in self.islands.values():
            if rec.state == "away" and not rec.alive:
                rec.state = "lost"
                self.event(
                    now,
                    "failed",
                    rec.id,
                    f"not back {self.opt.rejoin_wait:g} s after the coordinator restarted "
                    f"(last seen at generation {rec.gen})",
                    generation=rec.gen,
                    checkpoint_generation=rec.checkpoint["gen"] if rec.checkpoint else None,
                    lost=True,
                )

    # -- island messages -----------------------------------------------------------------
    def on_checkpoint(self, b: dict[str, Any]) -> None:
        """An island's checkpoint: the latest one is kept; a final one marks it finished."""
        rec = self.record(b["island"])
        rec.checkpoint = b
        if b["reason"] == "final":
            rec.final = True
            if rec.state == "running":
                rec.state = "finished"

    def on_stats(self, now: float, b: dict[str, Any]) -> bool:
        """An island's statistics (one or more generations, column-wise); True if they
        added rows to its history. Heartbeats and repeats of a generation add none."""
        rec = self.record(b["island"])
        gens = b["gen"]
        n = len(gens)
        last = {k: b[k][-1].item() for k in _LAST}
        last.update(paused=b["paused"], dropped=b.get("dropped") or {})
        prev_gen = rec.last["gen"] if rec.last else -1
        rec.last = last
        rec.rates.append((now, last["evaluations"]))
        first = int(gens[0])
        if first < prev_gen:  # restarted from a checkpoint: history goes back with it
            rec.history.drop_from(first)
            rec.rates.clear()
        new = np.flatnonzero(gens > rec.history.last_gen()) if len(rec.history) else np.arange(n)
        if not new.size:
            return False
        counts = b["consumed_n"]
        ends = np.cumsum(counts)
        consumed = b["consumed"]
        text = [""] * n
        for i in np.flatnonzero(counts).tolist():
            text[i] = " ".join(f"{s}:{k}" for s, k in consumed[ends[i] - counts[i] : ends[i]])
        used = new[counts[new] > 0]
        if used.size:
            i = int(used[-1])
            src, batch = consumed[ends[i] - 1]
            rec.batches_in += int(counts[new].sum())
            rec.last_consumed = {"src": src, "batch": batch, "gen": int(gens[i])}
        # when each row was made: the receive time less its age, never before the row before
        t = np.round(now - self.t0 - b["age"][new], 4)
        t = np.maximum.accumulate(np.maximum(t, rec.history[-1]["time_s"] if rec.history else t[0]))
        cols = [gens[new], b["evaluations"][new], b["means"][new], *(b[k][new] for k in _COLS), t]
        rec.history.extend(
            self._history_keys, np.column_stack(cols), [text[i] for i in new.tolist()]
        )
        self.archive_at_gen[int(gens[new[-1]])] = (len(self.archive), self.hv())
        _thin(self.archive_at_gen)
        return True

    def on_front(self, b: dict[str, Any]) -> dict[str, Any] | None:
        """An island's front message, rebuilt whole from the island's previous front (None
        when it cannot be: the island is asked for a full one), then held for the next
        merge, unless it repeats the last front (the final front repeats its generation's,
        and may be sent again: merging a population twice changes a truncated archive, by
        arrival order). A front is believed in nothing: the archive re-evaluates what it
        keeps. Returns the whole front."""
        gaps = self.fronts.gaps[b["island"]]
        whole = self.fronts.apply(b)
        if whole is None:
            if self.fronts.gaps[b["island"]] > gaps:
                self.drops["front_gap"] += 1  # a delta that does not follow the front held
            return None
        rec = self.record(b["island"])
        last = rec.last_front
        if b["gen"] == rec.front_gen and last is not None and np.array_equal(whole["X"], last.X):
            return whole
        rec.last_front = Population(whole["X"], whole["F"], whole["V"], whole["CV"])
        rec.front_gen = b["gen"]
        self.pending_fronts.setdefault(b["island"], []).append(whole)
        return whole

    def _resync(self, now: float) -> None:
        """Ask every running island whose front delta could not be rebuilt for a full front
        (again after RESYNC_S while none came)."""
        for island in sorted(self.fronts.behind, key=natural_key):
            rec = self.islands.get(island)
            if rec is None or not rec.alive or now - self._resync_at.get(island, -1e9) < RESYNC_S:
                continue
            self._resync_at[island] = now
            self.control("front", target=[island])

    def on_migrants(self, b: dict[str, Any]) -> None:
        """A migrant batch an island sent (seen for the status and the next batch id)."""
        rec = self.record(b["src"])
        rec.batches_out += 1
        rec.max_batch = max(rec.max_batch, b["batch"])
        rec.last_sent = {"dst": b["dst"], "batch": b["batch"], "gen": b["gen"]}

    # -- merging -------------------------------------------------------------------------
    def merge(self, now: float, force: bool = False) -> None:
        """Merge the held island fronts into the archive: one merge per island, at most
        every five times the last merge's cost (merging into a large archive is the
        coordinator's main work), always when ``force``."""
        t = self.timer()
        if not self.pending_fronts or (
            not force and t - self._merged_at < max(MERGE_MIN_S, 5 * self._merge_cost)
        ):
            return
        if self.migration["mode"] == "sync":
            changed = self._merge_in_order(force)
        else:
            pending, self.pending_fronts = self.pending_fronts, {}
            changed = self._add_fronts([(island, bodies) for island, bodies in pending.items()])
        self._merged_at = self.timer()
        self._merge_cost = self._merged_at - t
        if changed or force:
            self.sample_archive(now, force)

    def _add_fronts(self, fronts: list[tuple[str, list[dict[str, Any]]]]) -> bool:
        """Merge front bodies into the archive, one population per (island, bodies) in
        order, in one archive round (one re-evaluation); True if it changed."""
        items = [
            (Population.concat(*(Population(b["X"], b["F"], b["V"], b["CV"]) for b in bodies)), i)
            for i, bodies in fronts
        ]
        try:
            changed = self.archive.add_many(items)
        except ValueError as e:  # shapes were validated; be safe anyway
            self.drops["archive"] += len(fronts)
            log.debug("coordinator fronts: dropped (archive) %s", e)
            return False
        for island, refused in self.archive.last_refused.items():
            self.refusals.note(f"coordinator: front rows from island {island}", refused)
        return changed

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
            for island, bodies in self.pending_fronts.items()
            for i, b in enumerate(bodies)
            if b["gen"] <= ready
        ]
        if not due:
            return False
        for island in list(self.pending_fronts):
            left = [b for b in self.pending_fronts[island] if b["gen"] > ready]
            if left:
                self.pending_fronts[island] = left
            else:
                del self.pending_fronts[island]
        due.sort(key=lambda d: d[:3])
        return self._add_fronts([(island, [b]) for *_, island, b in due])

    def sample_archive(self, now: float, force: bool = False) -> None:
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
        if len(self.archive_history) > SAMPLES_MAX:  # every second sample, the last kept
            last = self.archive_history[-1]
            self.archive_history = self.archive_history[:-1:2] + [last]

    def finalise(self, now: float) -> None:
        """Merge every front still held and sample the final archive."""
        self.merge(now, force=True)
        self.sample_archive(now, force=True)

    # -- start, commands, termination ----------------------------------------------------
    def _start_barrier(self, now: float) -> None:
        if self.started or self.stop_reason is not None:
            return
        if len(self.members()) >= (self.opt.expected or 0):
            self.started, self.started_at = True, now
            self.termination.start = now
            self.event(now, "note", None, f"{STARTED_NOTE} {len(self.members())} islands")
            if not self.paused:
                self.control("resume")

    def _run_commands(self, now: float) -> None:
        commands = list(self._commands)
        self._commands.clear()
        for seq, cmd, args, target, sender in commands:
            by = {"sender": sender} if sender is not None else {}
            if cmd == "stop":
                reason = str(args.get("reason") or "stop: requested by a command")
                self.stop(now, reason, seq=seq, **by)
                continue
            if cmd in ("pause", "resume"):
                self.apply_pause(cmd == "pause", target, now)
            if cmd == "set":
                apply_set(self.migration, args)
                self._send_control(seq, "set", args, target)
                if args:
                    self.publish_topology()
                self.event(
                    now, "note", None, "set " + " ".join(f"{k}={v}" for k, v in args.items()), **by
                )
                continue
            self._send_control(seq, cmd, args, target)
            self.event(now, "note", None, f"command {cmd}", target=target, **by)

    def apply_pause(self, want: bool, target: list[str] | None, now: float) -> None:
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

    def stop(self, now: float, reason: str, seq: int | None = None, **details: Any) -> None:
        """Stop the run: control stop, a 'terminated' event (with ``details``, such as the
        command's sender), then wait for final fronts."""
        if self.stop_reason is not None:
            return
        self.stop_reason = reason
        self.stop_deadline = now + self.opt.final_wait
        if seq is None:
            self.control("stop", {"reason": reason})
        else:
            self._send_control(seq, "stop", {"reason": reason}, None)
        rule = reason.split(":", 1)[0]
        self.event(now, "terminated", None, reason, rule=rule, **details)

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
                self.stop(now, reason)
        if self.stop_reason is not None and not self.done:
            # wait for the final fronts, and for the verdict on islands that just vanished
            waiting = [r for r in self.islands.values() if (r.alive and not r.final) or r.gone_at]
            if not waiting or (self.stop_deadline is not None and now >= self.stop_deadline):
                if waiting:
                    log.warning("stopped waiting for final fronts of %s", [r.id for r in waiting])
                self.merge(now, force=True)
                self.publish_front(now, force=True)
                self.done = True

    # -- views ---------------------------------------------------------------------------
    def state_name(self) -> str:
        """waiting, running, paused, stopping or finished."""
        if self.done:
            return "finished"
        if self.stop_reason is not None:
            return "stopping"
        if not self.started:
            return "waiting"
        return "paused" if self.paused else "running"

    def status_view(
        self, now: float, dropped: Mapping[str, int], *, force_hv: bool = False
    ) -> dict[str, Any]:
        """The status map ``coordinator/status`` serves, at ``now``; ``dropped`` are the
        coordinator's dropped messages by reason."""
        islands = [
            r.status_row()
            for _, r in sorted(self.islands.items(), key=lambda kv: natural_key(kv[0]))
            if r.joined_at is not None or r.last is not None
        ]
        return {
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
                "hv": self.hv(force_hv),
                "contributors": self.archive.contributors,
                "rechecked": self.archive.rechecked,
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
                "coordinator": dict(dropped),
                "islands": {i["id"]: i["dropped"] for i in islands if i["dropped"]},
                "archive": self.archive_refused(),
            },
            "events": self.events[-10:],
        }

    def archive_refused(self) -> dict[str, dict[str, int]]:
        """Front rows the archive refused, by source island (natural order) and reason."""
        refused = self.archive.refused
        return {i: dict(sorted(refused[i].items())) for i in sorted(refused, key=natural_key)}

    def merged_history(self) -> list[dict[str, Any]]:
        """One row per generation over the islands that reported it: summed evaluations,
        population-weighted means and feasible share, mean pc, the merged archive's size
        and hypervolume when that generation was last reported, and ``time_s``, when the
        last island reported it (seconds since the coordinator started)."""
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
            if all("time_s" in r for r in rs):  # when the last island reported this generation
                row["time_s"] = float(max(r["time_s"] for r in rs))
            rows.append(row)
        if rows:  # the last row shows the final archive (final fronts arrive after stats)
            rows[-1].update(front_size=len(self.archive), hv=self.hv(force=True))
        return rows


def _thin(by_gen: dict[int, tuple[int, float]]) -> None:
    """Keep every second generation of ``by_gen`` (and its latest) once it holds more than
    SAMPLES_MAX: the merged history carries a value forward to generations without one."""
    if len(by_gen) <= SAMPLES_MAX:
        return
    gens = list(by_gen)
    for g in gens[1:-1:2]:
        del by_gen[g]
