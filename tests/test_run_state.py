"""The coordinator's run state driven by crafted message sequences, with no bus: joins and
the start barrier, a death, late fronts, a stop, the final history row, and the one status
reduction shared by the live coordinator, the log replay and the log summary."""

from __future__ import annotations

from typing import Any

import numpy as np

from archipel.coordinator.options import CoordinatorOptions
from archipel.coordinator.replay import LogReplay, ReplayStatus, rebuild
from archipel.coordinator.state import Arrivals, RunState
from archipel.coordinator.summary import run_status
from archipel.coordinator.termination import TerminationRules
from archipel.shared.bus import codec
from archipel.shared.bus import keys as bus_keys
from archipel.shared.bus.fronts import full_front
from archipel.shared.bus.stats import StatsRows
from archipel.shared.log.reader import Record, jsonable
from archipel.shared.problems.dtlz import make_dtlz
from archipel.shared.runconfig import RunConfig

DTLZ2 = {"kind": "builtin", "name": "dtlz2", "n_obj": 3}  # 12 variables, no constraints


class Timer:
    """A cost timer that stands still (merges and hypervolumes cost nothing) until the test
    moves it on (then every merge and hypervolume is due)."""

    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def step(s: RunState, now: float, arrivals: Arrivals, **kw: Any) -> list[Any]:
    """One step of ``s`` at ``now``, its cost timer moved on first."""
    s.timer.t = 1000.0 * (now + 1)
    return s.step(now, arrivals, **kw)


def merge(s: RunState, now: float) -> None:
    """A merge of ``s`` at ``now``, its cost timer moved on first."""
    s.timer.t += 1000.0
    s.merge(now)


def make_state(**opts: Any) -> RunState:
    """A run state of a 3-objective DTLZ2 run, merging and measuring without throttle."""
    mode, respawn = opts.pop("mode", "async"), opts.pop("respawn", None)
    cfg = RunConfig(problem=DTLZ2, population=8, generations=50, migration={"mode": mode})
    options = CoordinatorOptions("t", cfg, front_throttle=0.0, **opts)
    return RunState(options, 0.0, timer=Timer(), respawn=respawn)


def stats(island: str, gen: int, *, paused: bool = False) -> dict[str, Any]:
    """A one-row stats body of ``island`` at ``gen``."""
    rows = StatsRows()
    rows.add(
        {
            "gen": gen,
            "evaluations": 8 * (gen + 1),
            "means": np.full(3, 0.5 + gen / 100),
            "pc1": 0.9,
            "pc2": 0.8,
            "feasible_share": 1.0,
            "front_size": 4,
            "hv": 0.1 + gen / 100,
            "population": 8,
            "immigrants": 0,
        },
        [],
    )
    return rows.body(island, paused)


def sphere(rng: np.random.Generator, rows: int, n_obj: int = 3) -> dict[str, np.ndarray]:
    """X, F, V, CV of ``rows`` random Pareto-optimal DTLZ2 solutions (F on the unit sphere,
    evaluated: the archive re-evaluates what it keeps)."""
    X = rng.random((rows, n_obj + 9))
    X[:, n_obj - 1 :] = 0.5
    ev = make_dtlz("dtlz2", n_obj).evaluate(X)
    return {"X": X, "F": ev.F, "V": ev.V, "CV": ev.CV}


def front_body(island: str, gen: int, seed: int) -> dict[str, Any]:
    """A front body of ``island`` at ``gen``: four points on the unit sphere."""
    return full_front(island, gen, sphere(np.random.default_rng(seed), 4))


def final_checkpoint(island: str, gen: int) -> dict[str, Any]:
    """A final checkpoint body of ``island`` at ``gen`` (the state is opaque here)."""
    return {"island": island, "gen": gen, "reason": "final", "state": {}}


def kinds(outputs: list[tuple[str, dict[str, Any]]]) -> list[str]:
    """The output kinds, in order."""
    return [k for k, _ in outputs]


def test_joins_and_the_start_barrier():
    s = make_state(expected=2)
    out = step(s, 1.0, Arrivals(tokens=[("0", True)]))
    assert kinds(out) == ["events", "topology", "coordinator_front"]
    assert out[0][1]["event"] == "joined" and out[1][1]["members"] == ["0"]
    assert out[2][1]["version"] == 0  # the empty archive, once
    assert s.state_name() == "waiting" and not s.started
    cfg, ckpt = s.config_reply("0")
    assert cfg["start_paused"] and ckpt is None
    out = step(s, 2.0, Arrivals(tokens=[("1", True)]))
    assert kinds(out) == ["events", "topology", "events", "control"]
    assert out[2][1]["reason"] == "started with 2 islands"
    assert out[3][1] == {"seq": 0, "command": "resume", "args": {}}
    assert s.started and s.started_at == 2.0 and s.termination.start == 2.0
    assert s.state_name() == "running" and not s.config_reply("1")[0]["start_paused"]
    assert s.assign_ids(2, "h", 7) == ["2", "3"]  # the lowest free ids
    step(s, 2.5, Arrivals())
    assert (s.islands["2"].host, s.islands["2"].pid) == ("h", 7)


def test_a_death_is_a_failed_event_and_a_topology_without_it():
    asked: list[str] = []
    s = make_state(fail_grace=1.0, respawn=lambda i: asked.append(i) or True)
    step(s, 0.0, Arrivals(tokens=[("0", True), ("1", True)]))
    step(s, 0.5, Arrivals(stats=[stats("0", 3), stats("1", 3)]))
    out = step(s, 1.0, Arrivals(tokens=[("1", False)]))
    assert kinds(out) == ["topology"] and out[0][1]["members"] == ["0"]
    assert s.islands["1"].gone_at == 1.0 and s.islands["1"].state == "running"
    assert not step(s, 1.5, Arrivals())  # within fail_grace: no verdict yet
    out = step(s, 2.0, Arrivals())
    events = [b for k, b in out if k == "events"]
    assert [(e["event"], e["island"]) for e in events] == [("failed", "1"), ("respawned", "1")]
    assert events[0]["details"] == {"generation": 3, "checkpoint_generation": None}
    assert asked == ["1"] and s.islands["1"].state == "respawning"
    assert s.islands["1"].respawns == 1 and s.stop_reason is None


def test_verdicts_wait_while_the_coordinator_is_isolated():
    s = make_state(fail_grace=1.0)
    step(s, 0.0, Arrivals(tokens=[("0", True), ("1", True)]))
    step(s, 1.0, Arrivals(tokens=[("1", False)]))
    out = step(s, 5.0, Arrivals(), isolated=lambda: True)
    assert [b["reason"] for k, b in out if k == "events"] == [
        "no router reachable: failure verdicts deferred"
    ]
    assert s.islands["1"].gone_at == 7.0  # REJOIN_GRACE_S more
    out = step(s, 6.0, Arrivals(tokens=[("1", True)]))
    assert [b["reason"] for k, b in out if k == "events"] == ["rejoined"]


def test_an_island_with_a_final_checkpoint_leaves():
    s = make_state()
    step(s, 0.0, Arrivals(tokens=[("0", True), ("1", True)]))
    step(s, 1.0, Arrivals(checkpoints=[final_checkpoint("1", 9)], stats=[stats("1", 9)]))
    assert s.islands["1"].final and s.islands["1"].state == "finished"
    out = step(s, 1.1, Arrivals(tokens=[("1", False)]))
    assert [(b["event"], b["reason"]) for k, b in out if k == "events"] == [
        ("left", "finished at generation 9")
    ]


def test_a_late_front_of_the_same_generation_is_not_merged_again():
    s = make_state()
    step(s, 0.0, Arrivals(tokens=[("0", True)]))
    out = step(s, 1.0, Arrivals(fronts=[front_body("0", 5, 1)]))
    assert "coordinator_front" in kinds(out) and s.archive.version == 1
    assert s.islands["0"].front_gen == 5
    step(s, 2.0, Arrivals(fronts=[front_body("0", 5, 1)]))  # the final repeat
    assert s.archive.version == 1 and not s.pending_fronts
    step(s, 3.0, Arrivals(fronts=[front_body("0", 6, 3)]))  # a later one is merged
    assert s.archive.version == 2 and s.archive_history[-1]["version"] == 2
    # another front that claims a generation already seen does not shadow the island's own
    step(s, 4.0, Arrivals(fronts=[front_body("0", 6, 4)]))
    assert s.archive.version == 3


def test_sync_mode_holds_fronts_until_every_running_island_sent_that_far():
    s = make_state(mode="sync")
    step(s, 0.0, Arrivals(tokens=[("0", True), ("1", True)]))
    step(s, 1.0, Arrivals(fronts=[front_body("0", 5, 1)]))
    assert len(s.archive) == 0 and s.pending_fronts.keys() == {"0"}
    step(s, 2.0, Arrivals(fronts=[front_body("1", 5, 2)]))
    assert not s.pending_fronts and s.archive.version == 2  # one merge per front, in order


def test_a_stop_command_stops_and_waits_for_the_final_fronts():
    s = make_state()
    step(s, 0.0, Arrivals(tokens=[("0", True)]))
    reply = s.command("stop", {"reason": "stop: enough"}, None)
    assert reply == {"ok": True, "message": "stop", "seq": 0}
    assert s.command("set", {"nope": 1}, None)["ok"] is False
    out = step(s, 1.0, Arrivals())
    assert out[0] == ("control", {"seq": 0, "command": "stop", "args": {"reason": "stop: enough"}})
    assert out[1][1]["event"] == "terminated" and out[1][1]["details"] == {"rule": "stop"}
    assert s.stop_reason == "stop: enough" and s.state_name() == "stopping"
    assert s.stop_deadline == 1.0 + s.opt.final_wait
    refused = s.command("pause", {}, None)
    assert not refused["ok"] and "stopping" in refused["message"]
    out = step(
        s,
        2.0,
        Arrivals(checkpoints=[final_checkpoint("0", 7)], fronts=[front_body("0", 7, 4)]),
    )
    assert s.done and s.state_name() == "finished" and "coordinator_front" in kinds(out)
    assert len(s.archive) == 4


def test_the_last_history_row_shows_the_final_archive():
    s = make_state()
    step(s, 0.0, Arrivals(tokens=[("0", True), ("1", True)]))
    for g in range(3):
        step(s, 1.0 + g, Arrivals(stats=[stats("0", g), stats("1", g)]))
    s.on_front(front_body("0", 2, 5))  # a final front, after the last stats
    s.finalise(9.0)
    rows = s.merged_history()
    assert [r["gen"] for r in rows] == [0, 1, 2] and rows[0]["islands"] == 2
    assert rows[0]["front_size"] == 0 and rows[-1]["front_size"] == len(s.archive) == 4
    assert rows[-1]["hv"] == s.hv(force=True) > 0
    assert rows[1]["evaluations"] == 2 * 16
    # when the last island reported each generation, as in the island histories
    assert [r["time_s"] for r in rows] == [s.islands["0"].history[g]["time_s"] for g in range(3)]
    assert rows[0]["time_s"] < rows[1]["time_s"] < rows[2]["time_s"]


def _live_run() -> tuple[RunState, list[tuple[float, str, dict[str, Any] | None, Any]]]:
    """A short live run; returns the state and what a recorder would have seen: (time,
    kind, body, liveliness change) in arrival order."""
    s = make_state(expected=2)
    seen: list[tuple[float, str, dict[str, Any] | None, Any]] = []

    def feed(now: float, a: Arrivals) -> None:
        for island, alive in a.tokens:
            seen.append((now, "liveliness", None, (island, alive)))
        for kind, bodies in (
            ("checkpoint", a.checkpoints),
            ("stats", a.stats),
            ("front", a.fronts),
            ("migrants", a.migrants),
        ):
            seen.extend((now, kind, b, None) for b in bodies)
        seen.extend((now, kind, b, None) for kind, b in step(s, now, a))

    feed(0.0, Arrivals(tokens=[("0", True)]))
    feed(0.5, Arrivals(tokens=[("1", True)]))
    for g in range(4):
        migrant = {"src": "0", "dst": "1", "batch": g, "gen": g, "X": np.zeros((1, 12))}
        migrant |= {"F": np.zeros((1, 3)), "V": np.zeros((1, 0)), "CV": np.zeros(1)}
        feed(
            1.0 + g,
            Arrivals(
                stats=[stats("0", g), stats("1", g)],
                fronts=[front_body("0", g, 10 + g), front_body("1", g, 20 + g)],
                migrants=[migrant],
            ),
        )
    s.command("stop", {"reason": "stop: test"}, None)
    feed(6.0, Arrivals())
    feed(
        6.5,
        Arrivals(
            checkpoints=[final_checkpoint("0", 3), final_checkpoint("1", 3)],
            stats=[stats("0", 3), stats("1", 3)],
        ),
    )
    feed(7.0, Arrivals(tokens=[("0", False), ("1", False)]))
    assert s.done
    return s, seen


def _records(seen: list[tuple[float, str, dict[str, Any] | None, Any]]) -> list[Record]:
    """The log records of what a recorder saw (decoded messages, liveliness changes)."""
    out = []
    for n, (t, kind, body, change) in enumerate(seen):
        ns = int(t * 1e9)
        if change is not None:
            key = bus_keys.alive_island("t", change[0])
            live = {"key": key, "alive": change[1]}
            out.append(Record(key, "liveliness", 0, n, ns, ns, b"", liveliness=live))
        else:
            msg = codec.Message(1, kind, "x", n, ns, body)
            out.append(Record(kind, kind, 0, n, ns, ns, b"", message=msg))
    return out


class _Log:
    """The parts of a :class:`~shared.log.reader.Log` the summary's status reads."""

    def __init__(self, config: dict[str, Any], records: list[Record]) -> None:
        self.config, self._records = config, records
        self.start_time, self.complete = 0, True

    def records(self, **_: Any) -> list[Record]:
        return self._records


def test_live_replay_and_summary_give_one_status():
    live, seen = _live_run()
    want = live.status_view(7.0, {})
    config = {**live.config.to_dict(), "coordinator": {"expected": 2, "archive_capacity": 1000}}
    rs = ReplayStatus(config)
    for r in _records(seen):
        rs.add(r, r.log_time / 1e9)
    replayed = rs.snapshot(7.0, finished=True)
    assert replayed.pop("replay") == {}
    for k in ("islands", "topology", "migration", "termination", "state", "expected"):
        assert replayed[k] == want[k], k
    assert replayed["events"] == want["events"]
    assert replayed["archive"] == want["archive"]
    summary = run_status(_Log(config, _records(seen)))
    assert summary == jsonable(replayed)  # the same map, as JSON-able data
    # the resume path (no liveliness in its messages) rebuilds the same archive and events
    again = make_state(expected=2)
    msgs = [(t, codec.Message(1, k, "x", 0, 0, b)) for t, k, b, ch in seen if ch is None]
    rebuild(again, msgs, 100.0, 100.0)
    assert again.events == live.events and again.done
    assert again.archive.version == live.archive.version
    assert np.array_equal(again.archive.population.F, live.archive.population.F)
    assert again.archive.contributors == live.archive.contributors
    assert {i: r.history.appended for i, r in again.islands.items()} == {
        i: r.history.appended for i, r in live.islands.items()
    }


def test_a_replayed_front_after_the_last_snapshot_is_merged_into_it():
    live, seen = _live_run()
    cut = max(i for i, (_, k, _, _) in enumerate(seen) if k == "coordinator_front")
    late = front_body("1", 9, 99)
    msgs = [(t, codec.Message(1, k, "x", 0, 0, b)) for t, k, b, ch in seen[: cut + 1] if ch is None]
    msgs.append((6.9, codec.Message(1, "front", "1", 0, 0, late)))
    s = make_state(expected=2)
    replay = LogReplay(s)
    for t, m in msgs:
        replay.apply(t, m)
    replay.merge(7.0)
    assert s.archive.version == live.archive.version + 1  # the snapshot, then the late front
    assert s.islands["1"].front_gen == 9


def test_sync_merges_do_not_depend_on_which_island_joined_first():
    """Generation-0 fronts that arrive while islands are still joining are held until the
    start barrier lifts, then merged in island order: three join orders, one archive."""
    cfg = RunConfig(
        problem={"kind": "builtin", "name": "dtlz2", "n_obj": 4},
        population=8,
        migration={"mode": "sync"},
    )
    rng = np.random.default_rng(3)
    fronts = {i: sphere(rng, 8, 4) for i in ("0", "1", "2")}
    archives = []
    for order in (("1", "0", "2"), ("0", "1", "2"), ("2", "1", "0")):
        opts = CoordinatorOptions("s", cfg, expected=3, archive_capacity=10)
        s = RunState(opts, 0.0, timer=Timer())
        for island in order:
            s.record(island).alive = True
            s.on_front(full_front(island, 0, fronts[island]))
            merge(s, 0.0)
        assert len(s.archive) == 0  # held: the start barrier has not lifted yet
        s.started = True  # what the start barrier does once all three are members
        merge(s, 0.0)
        assert not (s.drops or s.archive.refused) and len(s.archive) == 10  # truncated
        archives.append((s.archive.version, s.archive.population.F.tobytes()))
    assert archives[0] == archives[1] == archives[2]


def test_sync_merges_do_not_depend_on_when_a_repeated_final_front_arrives():
    """An island's final front repeats its last periodic one (and is sent again until the
    coordinator confirms it): the repeat is not merged again, so two arrival orders of
    the same four messages give one truncated archive."""
    cfg = RunConfig(
        problem={"kind": "builtin", "name": "dtlz2", "n_obj": 4},
        population=8,
        migration={"mode": "sync"},
    )
    rng = np.random.default_rng(5)
    bodies = {}
    for island in ("0", "1"):  # on the sphere: all 16 mutually non-dominated
        bodies[island] = full_front(island, 150, sphere(rng, 8, 4))
    archives = []
    for batches in ((("0", "1"), ("0", "1")), (("0", "0", "1"), ("1",))):
        opts = CoordinatorOptions("s", cfg, expected=2, archive_capacity=10)
        s = RunState(opts, 0.0, timer=Timer())
        s.started = True
        for island in ("0", "1"):
            s.record(island).alive = True
        for batch in batches:
            for island in batch:
                s.on_front(bodies[island])
            merge(s, 0.0)
        assert not (s.drops or s.archive.refused) and len(s.archive) == 10  # truncated
        archives.append((s.archive.version, s.archive.population.F.tobytes()))
    assert archives[0] == archives[1]


def test_termination_rules_stop_the_run():
    s = make_state(rules=TerminationRules(generations=3))
    step(s, 0.0, Arrivals(tokens=[("0", True)]))
    out = step(s, 1.0, Arrivals(stats=[stats("0", 3)]))
    assert s.stop_reason is not None and s.stop_reason.startswith("generations")
    assert [k for k in kinds(out) if k != "coordinator_front"] == ["control", "events"]


def test_commands_to_islands_the_run_does_not_have_are_refused_and_make_no_record():
    s = make_state()
    step(s, 0.0, Arrivals(tokens=[("0", True)]))
    reply = s.command("pause", {}, ["0", "nope"])
    assert not reply["ok"] and "'nope'" in reply["message"] and "islands: 0" in reply["message"]
    assert set(s.islands) == {"0"}
    assert s.command("pause", {}, ["0"])["ok"]
    reply = s.command("set", {"migration_interval": 10**29}, None)
    assert not reply["ok"] and "[1, 1000000]" in reply["message"]
    assert s.command("set", {"migration_interval": "12"}, None)["ok"]
