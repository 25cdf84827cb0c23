"""Exact re-execution of a recorded run: ``archipel replay FILE --verify``.

An island's evolution is a pure function of the run configuration, its seed and the
immigrant batches it consumed at each generation (its statistics name them, and with
``pc_scope = global`` they carry the pc means used). So the log alone re-runs every island:
for each recorded generation this module takes the island's own step
(:func:`archipel.island.step.step`) with the recorded batches and checks that the recomputed
statistics, fronts, checkpoints and emigrant batches equal the recorded ones bit for bit,
stopping an island at its first difference. A restarted island (respawned, or resumed by a
new coordinator) is followed from the checkpoint it restarted from; who emigrates is re-drawn
from its own stream, reset at each restart as the island does.
"""

from __future__ import annotations

import struct
import time
from collections import defaultdict
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from archipel.island.checkpoint import state_from_body, state_to_body
from archipel.island.identity import EMIGRATION, island_index, island_rng
from archipel.island.step import BLOCK, STATS_FIELDS, emigrants, first_front, state_stats, step
from archipel.shared.bus import keys as bus_keys
from archipel.shared.bus.fronts import FrontReducer
from archipel.shared.bus.stats import rows_of
from archipel.shared.log.reader import Log
from archipel.shared.moea.base import State
from archipel.shared.runconfig import RunConfig

__all__ = ["Difference", "IslandVerdict", "VerifyReport", "verify_log"]

RECENT = 4  # recomputed states kept for messages recorded slightly out of order


@dataclass(frozen=True)
class Difference:
    """The first place where a recomputed value differs from the recorded one."""

    island: str
    gen: int
    what: str  # e.g. "stats.hv", "checkpoint state.pop.X[3, 17]", "emigrants to 2 X"
    recorded: str
    recomputed: str
    at: int = -1  # position of the differing message in the log (file order)

    def __str__(self) -> str:
        return (
            f"island {self.island}, generation {self.gen}: {self.what} differs: "
            f"recorded {self.recorded}, recomputed {self.recomputed}"
        )


@dataclass
class IslandVerdict:
    """What re-executing one island found."""

    island: str
    generations: int = 0  # generations re-executed
    last_gen: int = -1
    stats: int = 0  # messages compared, by kind
    checkpoints: int = 0
    fronts: int = 0
    emigrations: int = 0
    lives: int = 0  # process lives followed (1 + restarts)
    first_gen: int = -1  # where re-execution began (0, or a checkpoint's generation)
    skipped: int = 0  # statistics before the first usable start (no checkpoint yet)
    difference: Difference | None = None
    problem: str | None = None  # why it could not be verified (to the end)
    seconds: float = 0.0

    @property
    def ok(self) -> bool:
        return self.difference is None and self.problem is None

    def as_dict(self) -> dict[str, Any]:
        d = {k: v for k, v in self.__dict__.items() if k != "difference"}
        d["ok"] = self.ok
        d["difference"] = (
            None
            if self.difference is None
            else {
                **self.difference.__dict__,
                "text": str(self.difference),
            }
        )
        return d


@dataclass
class VerifyReport:
    """Every island's verdict; ``ok`` when all of them re-executed identically."""

    file: str
    islands: list[IslandVerdict] = field(default_factory=list)
    note: str | None = None  # the salvage note of an unfinished log

    @property
    def ok(self) -> bool:
        return bool(self.islands) and all(v.ok for v in self.islands)

    @property
    def first_difference(self) -> Difference | None:
        """The difference recorded earliest in the log (e.g. an altered migrant shows at
        its sender's emigration before the receiver's generation that consumed it)."""
        found = [v.difference for v in self.islands if v.difference is not None]
        return min(found, key=lambda d: d.at) if found else None

    def as_dict(self) -> dict[str, Any]:
        return {
            "file": self.file,
            "ok": self.ok,
            "note": self.note,
            "islands": [v.as_dict() for v in self.islands],
        }


class _Mismatch(Exception):
    def __init__(self, what: str, recorded: str, recomputed: str) -> None:
        super().__init__(what)
        self.what, self.recorded, self.recomputed = what, recorded, recomputed


def _short(v: Any) -> str:
    text = repr(v.tolist() if isinstance(v, np.ndarray | np.generic) else v)
    return text if len(text) <= 120 else text[:117] + "..."


def _bits(x: float) -> bytes:
    return struct.pack("<d", float(x))


def _compare(recorded: Any, recomputed: Any, path: str) -> None:
    """Raise _Mismatch at the first difference (floats and arrays bit for bit)."""
    if isinstance(recorded, np.ndarray) or isinstance(recomputed, np.ndarray):
        a, b = np.asarray(recorded), np.asarray(recomputed)
        if a.shape != b.shape:
            raise _Mismatch(f"{path} shape", str(a.shape), str(b.shape))
        a64, b64 = np.ascontiguousarray(a, np.float64), np.ascontiguousarray(b, np.float64)
        if a64.tobytes() != b64.tobytes():
            diff = a64.view(np.uint64) != b64.view(np.uint64)
            at = np.unravel_index(int(np.flatnonzero(diff)[0]), a.shape)
            where = f"{path}[{', '.join(str(int(i)) for i in at)}]"
            raise _Mismatch(where, _short(a64[at]), _short(b64[at]))
        return
    if isinstance(recorded, Mapping) and isinstance(recomputed, Mapping):
        for k in sorted(set(recorded) | set(recomputed), key=str):
            if k not in recorded or k not in recomputed:
                raise _Mismatch(f"{path}.{k}", _short(recorded.get(k)), _short(recomputed.get(k)))
            _compare(recorded[k], recomputed[k], f"{path}.{k}")
        return
    if isinstance(recorded, list | tuple) and isinstance(recomputed, list | tuple):
        if len(recorded) != len(recomputed):
            raise _Mismatch(f"{path} length", str(len(recorded)), str(len(recomputed)))
        for i, (x, y) in enumerate(zip(recorded, recomputed, strict=True)):
            _compare(x, y, f"{path}[{i}]")
        return
    if isinstance(recorded, float) or isinstance(recomputed, float):
        same = isinstance(recorded, int | float) and isinstance(recomputed, int | float)
        if same and _bits(recorded) == _bits(recomputed):
            return
        raise _Mismatch(path, _short(recorded), _short(recomputed))
    if recorded != recomputed:
        raise _Mismatch(path, _short(recorded), _short(recomputed))


@dataclass
class _Recorded:
    """What the log holds, sorted out per island, in file order."""

    events: dict[str, list[tuple[str, Any]]] = field(default_factory=lambda: defaultdict(list))
    batches: dict[tuple[str, str, int], Mapping[str, Any]] = field(default_factory=dict)
    emigrations: dict[str, list[list[Mapping[str, Any]]]] = field(
        default_factory=lambda: defaultdict(list)
    )
    islands: set[str] = field(default_factory=set)  # every island with statistics
    position: dict[int, int] = field(default_factory=dict)  # id(body) -> index in the log


def _collect(log: Log, islands: Iterable[str] | None) -> _Recorded:
    """One pass over the log: per island its stats, checkpoints, fronts and liveliness in
    order; every migrant batch by (dst, src, batch); emigrations grouped per sender."""
    wanted = None if islands is None else set(islands)
    rec = _Recorded()
    sent: dict[str, list[Mapping[str, Any]]] = defaultdict(list)
    for pos, r in enumerate(log.records()):
        if r.liveliness is not None:
            parsed = bus_keys.parse(r.liveliness["key"])
            if parsed is not None and parsed.kind == "alive_island":
                rec.events[parsed.fields["island"]].append(("alive", r.liveliness["alive"]))
            continue
        m = r.message
        if m is None:
            continue
        b = m.body
        rec.position[id(b)] = pos
        if m.kind == "stats":  # one event per generation of the message
            for row in rows_of(b):
                rec.position[id(row)] = pos
                rec.events[b["island"]].append(("stats", row))
        elif m.kind in ("checkpoint", "front"):
            rec.events[b["island"]].append((m.kind, b))
        elif m.kind == "migrants":
            rec.batches[(b["dst"], b["src"], b["batch"])] = b
            if wanted is None or b["src"] in wanted:
                sent[b["src"]].append(b)
    # one emigration = the run of consecutive batch ids sent at one generation, one per
    # out-neighbour (batch ids only grow, also across restarts, so this is the order the
    # island emigrated in; a restarted island's first batch may follow its last life's
    # batch of the same generation, which the repeated destination tells apart)
    for src, bodies in sent.items():
        groups = rec.emigrations[src]
        for b in sorted(bodies, key=lambda b: b["batch"]):
            group = groups[-1] if groups else []
            last = group[-1] if group else None
            if (
                last is not None
                and last["gen"] == b["gen"]
                and last["batch"] == b["batch"] - 1
                and all(x["dst"] != b["dst"] for x in group)
            ):
                group.append(b)
            else:
                groups.append([b])
    rec.islands = {i for i, ev in rec.events.items() if any(k == "stats" for k, _ in ev)}
    if wanted is not None:
        rec.events = defaultdict(list, {k: v for k, v in rec.events.items() if k in wanted})
    return rec


class _Replayer:
    """Re-executes one island over its recorded events."""

    def __init__(self, island: str, config: RunConfig, rec: _Recorded) -> None:
        built = config.build(island_index(island))
        self.id, self.config = island, config
        self.problem, self.algo = built.problem, built.algorithm
        self.index = island_index(island)
        self.rec = rec
        self.verdict = IslandVerdict(island)
        self.state: State | None = None
        self.stats: dict[str, Any] = {}  # the statistics of self.state
        self.recent: dict[int, State] = {}
        self.waiting: dict[str, dict[int, list[Mapping[str, Any]]]] = {
            "checkpoint": defaultdict(list),
            "front": defaultdict(list),
        }
        self.checkpoints: dict[int, Mapping[str, Any]] = {}  # latest recorded, by generation
        self.fronts = FrontReducer()  # the recorded fronts, rebuilt whole
        self.groups = rec.emigrations.get(island, [])
        self.next_group = 0
        self.new_life = True
        self.mig_rng = island_rng(config.seed, self.index, EMIGRATION)
        self.compared: Mapping[str, Any] | None = None  # the message being compared

    # -- state ---------------------------------------------------------------------------
    def _adopt(self, state: State, stats: dict[str, Any]) -> None:
        self.state, self.stats = state, stats
        self.recent[state.gen] = state
        for g in [g for g in self.recent if g < state.gen - RECENT or g > state.gen]:
            del self.recent[g]
        for kind, pending in self.waiting.items():
            for body in pending.pop(state.gen, []):
                self._check(kind, body)

    def _start_life(self, gen: int) -> bool:
        """A (re)start at ``gen``: from the seed at 0, else from the recorded checkpoint
        it restarted from. False (and nothing to compare until a checkpoint comes) when
        that checkpoint is not in the log, e.g. the log of a resumed coordinator."""
        if gen == 0:
            state = self.algo.init(island_rng(self.config.seed, self.index))
        elif gen in self.checkpoints:
            state = state_from_body(self.checkpoints[gen], self.problem.signs)
        else:
            self.state = None
            self.recent.clear()
            return False
        if self.verdict.lives == 0:
            self.verdict.first_gen = gen
        self.verdict.lives += 1
        self.mig_rng = island_rng(self.config.seed, self.index, EMIGRATION)
        self.recent.clear()
        self._adopt(state, state_stats(self.problem, state))
        self.new_life = False
        return True

    def _step(self, body: Mapping[str, Any]) -> None:
        assert self.state is not None
        batches = []
        for src, batch in body["consumed"]:
            b = self.rec.batches.get((self.id, src, batch))
            if b is None:
                raise LookupError(
                    f"generation {body['gen']} consumed batch {batch} from island {src}, "
                    "which is not in the log"
                )
            batches.append(b)
        pc = body.get("pc_means")
        pc_means = None if pc is None else (np.asarray(pc[0]), np.asarray(pc[1]))
        done = step(self.algo, self.state, batches, pc_means)
        self._adopt(done.state, done.stats)
        self.verdict.generations += 1

    # -- checks --------------------------------------------------------------------------
    def _check(self, kind: str, body: Mapping[str, Any]) -> None:
        gen = body["gen"]
        state = self.recent.get(gen)
        if state is None:
            if self.state is None or gen > self.state.gen:
                self.waiting[kind][gen].append(body)  # recorded before its stats
            return
        self.compared = body
        if kind == "checkpoint":
            _compare(body["state"], state_to_body(state), "checkpoint state")
            self.verdict.checkpoints += 1
        else:
            front = first_front(state)
            for k in BLOCK:
                _compare(body[k], getattr(front, k), f"front {k}")
            self.verdict.fronts += 1

    def _check_stats(self, body: Mapping[str, Any]) -> None:
        self.compared = body
        for k in STATS_FIELDS:
            _compare(body[k], self.stats[k], f"stats.{k}")
        self.verdict.stats += 1

    def _check_emigrations(self) -> None:
        """The emigrant batches sent at the current generation, re-drawn from the stream."""
        assert self.state is not None
        # at most one emigration per generation and life
        if self.next_group < len(self.groups) and self.groups[self.next_group][0]["gen"] == (
            self.state.gen
        ):
            group = self.groups[self.next_group]
            self.next_group += 1
            n = len(group[0]["X"])
            elites = emigrants(self.algo, self.state, n, self.mig_rng)
            for b in group:
                self.compared = b
                for k in BLOCK:
                    _compare(b[k], getattr(elites, k), f"emigrants to {b['dst']} {k}")
            self.verdict.emigrations += 1

    # -- the walk ------------------------------------------------------------------------
    def run(self, events: list[tuple[str, Any]], progress: Callable[[str, int], None]) -> None:
        v = self.verdict
        t0 = time.perf_counter()
        gen = -1
        try:
            for kind, body in events:
                if kind == "alive":
                    # a token lost or declared: the next generation that does not follow on
                    # starts a new life (a respawned island's first statistics can be logged
                    # before its new token, but never before the old one's loss)
                    if v.lives:
                        self.new_life = True
                    continue
                gen = body["gen"]
                if kind == "checkpoint":
                    self.checkpoints[gen] = body["state"]
                    if self.state is None and v.skipped:  # the first base we can use
                        self._start_life(gen)
                    elif self.state is not None:
                        self._check(kind, body)
                    continue
                if kind == "front":
                    whole = self.fronts.apply(body)
                    if whole is not None and self.state is not None:
                        self.rec.position[id(whole)] = self.rec.position.get(id(body), -1)
                        self._check(kind, whole)
                    continue
                st = self.state
                if st is not None and gen == st.gen == 0:
                    # a paused island's generation-0 heartbeat logged after its token: a
                    # restart from the seed would be this very state, so it is the same life
                    self.new_life = False
                if st is not None and gen == st.gen + 1:
                    self.new_life = False  # a reconnection, not a restart
                    self._step(body)
                elif (st is None or self.new_life or gen != st.gen) and not self._start_life(gen):
                    v.skipped += 1
                    continue
                self._check_stats(body)
                v.last_gen = gen
                self._check_emigrations()
                if v.generations % 50 == 0:
                    progress(self.id, gen)
        except _Mismatch as e:
            at = self.rec.position.get(id(self.compared), -1)
            v.difference = Difference(self.id, gen, e.what, e.recorded, e.recomputed, at)
        except LookupError as e:
            v.problem = str(e)
        except ValueError as e:  # a recorded checkpoint that does not fit the problem
            v.problem = f"generation {gen}: {e}"
        finally:
            v.seconds = time.perf_counter() - t0
        if v.problem is None and v.difference is None and v.lives == 0:
            v.problem = (
                "no statistics recorded"
                if not v.skipped
                else f"starts at generation {gen} from a checkpoint that is not in the log"
            )


def _natural(s: str) -> tuple[int, str]:
    return (len(s), s)


def verify_log(
    log: Log,
    islands: Iterable[str] | None = None,
    progress: Callable[[str, int], None] | None = None,
) -> VerifyReport:
    """Re-execute every island of ``log`` (or those named) and compare; ValueError when the
    log has no usable run configuration or names an island it does not hold."""
    raw = log.config
    if raw is None:
        raise ValueError("the log holds no run configuration (archipel metadata)")
    try:
        config = RunConfig.from_dict(raw)
    except ValueError as e:
        raise ValueError(f"the recorded run configuration is not valid: {e}") from None
    rec = _collect(log, islands)
    found = sorted(rec.islands if islands is None else set(islands), key=_natural)
    missing = [i for i in found if i not in rec.islands]
    if missing:
        have = ", ".join(sorted(rec.islands, key=_natural)) or "none"
        raise ValueError(f"island {', '.join(missing)} is not in the log (it has {have})")
    report = VerifyReport(str(log.path), note=log.note)
    for island in found:
        replayer = _Replayer(island, config, rec)
        replayer.run(rec.events[island], progress or (lambda i, g: None))
        report.islands.append(replayer.verdict)
    return report
