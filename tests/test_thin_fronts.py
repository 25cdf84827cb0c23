"""Island fronts as deltas: every front a receiver rebuilds equals the one the island sent, a
missed delta is noticed and a full front resynchronises, the coordinator asks for that full
front, and a real run's log carries deltas that replay --verify checks exactly."""

from __future__ import annotations

import json
import os
import signal
import time

import numpy as np
import pytest
from support.processes import Procs, Watch, archipel, ctl, finish
from support.runs import DTLZ, gens, logged, until_logged

from archipel.coordinator.options import CoordinatorOptions
from archipel.coordinator.state import RESYNC_S, Arrivals, RunState
from archipel.shared.bus import codec, keys
from archipel.shared.bus.fronts import BLOCK, FrontReducer, FrontSender
from archipel.shared.bus.session import free_tcp_port, local_endpoint
from archipel.shared.log.reader import read_log
from archipel.shared.moea.population import Population
from archipel.shared.problems.dtlz import make_dtlz
from archipel.shared.runconfig import RunConfig

N_VAR, N_OBJ = 12, 3


def fronts(seed: int, count: int, rows: int = 20, churn: float = 0.3) -> list[Population]:
    """``count`` fronts of about ``rows`` members, a share ``churn`` replaced (and the size
    varied) from one to the next, with a repeated member now and then."""
    rng = np.random.default_rng(seed)
    X = rng.random((rows, N_VAR))
    out = []
    for _ in range(count):
        keep = X[rng.random(len(X)) >= churn]
        new = rng.random((int(rng.integers(0, rows // 2 + 1)), N_VAR))
        X = rng.permutation(np.concatenate([keep, new, keep[:1]]))
        F = np.column_stack([X[:, :N_OBJ].sum(axis=1), X[:, 1], X[:, 2]])
        out.append(Population(X, F, np.zeros((len(X), 1)), np.zeros(len(X))))
    return out


def wire(body: dict) -> dict:
    """``body`` through the codec, as a receiver decodes it."""
    return dict(codec.decode(codec.encode("front", "0", 0, body)).body)


def same(whole: dict, p: Population) -> bool:
    return all(np.array_equal(whole[k], getattr(p, k)) for k in BLOCK)


def test_every_rebuilt_front_is_the_front_sent_and_deltas_carry_only_new_members():
    sender, reducer = FrontSender(stream=7), FrontReducer()
    sent = fresh = 0
    for gen, p in enumerate(fronts(1, 40)):
        body = wire(sender.body("0", gen, p))
        whole = reducer.apply(body)
        assert whole is not None and same(whole, p) and whole["gen"] == gen
        sent, fresh = sent + len(p), fresh + len(body["X"])
        assert body["full"] == (gen == 0)
    assert fresh < 0.6 * sent  # the kept members were not sent again
    assert not reducer.gaps and not reducer.behind


def test_a_missed_delta_is_noticed_and_a_full_front_resynchronises():
    sender, reducer = FrontSender(stream=1), FrontReducer()
    ps = fronts(2, 12)
    bodies = [wire(sender.body("0", g, p, full=g == 8)) for g, p in enumerate(ps)]
    for g in (0, 1, 2):
        assert same(reducer.apply(bodies[g]), ps[g])
    # front 3 is lost: the deltas after it cannot be rebuilt, nothing wrong is made of them
    for g in (4, 5, 6, 7):
        assert reducer.apply(bodies[g]) is None
    assert reducer.behind == {"0"} and reducer.gaps["0"] == 4
    for g in (8, 9, 10, 11):  # the full front (asked for) and the deltas after it
        assert same(reducer.apply(bodies[g]), ps[g])
    assert not reducer.behind
    assert reducer.apply(bodies[11]) is None  # a repeated delta is no second front


def test_a_new_stream_restarts_with_a_full_front_and_an_old_streams_delta_is_refused():
    reducer, ps = FrontReducer(), fronts(3, 4)
    old = FrontSender(stream=1)
    bodies = [wire(old.body("0", g, p)) for g, p in enumerate(ps[:2])]
    reducer.apply(bodies[0])
    new = FrontSender(stream=2)  # the island restarted (a respawn, a resume)
    assert same(reducer.apply(wire(new.body("0", 5, ps[2]))), ps[2])
    assert reducer.apply(bodies[1]) is None and reducer.behind == {"0"}
    assert same(reducer.apply(wire(new.body("0", 6, ps[3], full=True))), ps[3])


def test_the_wire_refuses_a_front_whose_rows_do_not_match_its_fresh_members():
    body = FrontSender(stream=1).body("0", 0, fronts(4, 1)[0])
    body["fresh"] = body["fresh"].copy()
    body["fresh"][0] = False
    with pytest.raises(codec.DecodeError, match="one per fresh member"):
        codec.decode(codec.encode("front", "0", 0, body, validate=False))


def recorded(path, kind: str) -> list[dict]:
    """The bodies of the ``kind`` messages of the log at ``path``, in log order."""
    return [
        r.message.body
        for r in read_log(path).records()
        if r.message is not None and r.message.kind == kind
    ]


def test_the_coordinator_asks_an_island_whose_delta_it_missed_for_a_full_front():
    cfg = RunConfig(problem={"kind": "builtin", "name": "dtlz2", "n_obj": N_OBJ}, population=8)
    s = RunState(CoordinatorOptions("t", cfg, front_throttle=0.0), 0.0)
    s.token(0.0, "0", True)
    sender, ps = FrontSender(stream=1), fronts(5, 4)
    bodies = [wire(sender.body("0", g, p)) for g, p in enumerate(ps)]

    def controls(now: float, *got: dict) -> list[dict]:
        out = s.step(now, Arrivals(fronts=list(got)))
        return [b for kind, b in out if kind == "control"]

    assert controls(0.0, bodies[0]) == []
    asked = controls(0.1, bodies[2])  # front 1 is missed
    assert [(b["command"], b["target"]) for b in asked] == [("front", ["0"])]
    assert s.drops["front_gap"] == 1
    assert controls(0.2 + RESYNC_S / 2) == []  # not again at once
    assert [b["command"] for b in controls(0.2 + RESYNC_S)] == ["front"]
    full = wire(sender.body("0", 3, ps[3], full=True))
    assert controls(0.3 + 2 * RESYNC_S, full) == [] and not s.fronts.behind
    assert np.array_equal(s.islands["0"].last_front.X, ps[3].X)


def test_the_merged_front_is_published_within_its_byte_rate():
    """coordinator/front waits as long as its last publication's bytes take at front_rate."""
    cfg = RunConfig(problem={"kind": "builtin", "name": "dtlz2", "n_obj": N_OBJ}, population=8)
    opts = CoordinatorOptions("t", cfg, front_throttle=0.0, front_rate=1000.0)
    s = RunState(opts, 0.0)
    s.token(0.0, "0", True)
    sender, rng, published = FrontSender(stream=1), np.random.default_rng(6), []
    problem = make_dtlz("dtlz2", N_OBJ)
    for i in range(40):
        X = rng.random((4, N_OBJ + 9))
        X[:, N_OBJ - 1 :] = 0.5  # on the Pareto front: every row enters the archive
        ev = problem.evaluate(X)
        body = wire(sender.body("0", i, Population(X, ev.F, ev.V, ev.CV)))
        s.on_front(body)
        s.merge(i * 0.1, force=True)
        out = s.step(i * 0.1, Arrivals())
        published += [(i * 0.1, b) for kind, b in out if kind == "coordinator_front"]
    assert len(published) >= 2
    for (t0, b0), (t1, _) in zip(published, published[1:], strict=False):
        assert t1 - t0 >= sum(b0[k].nbytes for k in BLOCK) / 1000.0 - 1e-9
    assert len(published) < 20  # the archive changed at every step


@pytest.mark.timeout(240)
def test_a_runs_log_holds_deltas_that_replay_verify_checks(procs: Procs, tmp_path):
    out = tmp_path / "run"
    args = ["run", *DTLZ, "--islands", "2", "--generations", "60", "--population", "16"]
    p = procs.start([*args, "--front-every", "2", "--out", str(out), "--quiet"])
    assert finish(procs, p, timeout=180) == 0, procs.output(p)
    bodies = recorded(out / "bus.mcap", "front")
    deltas = [b for b in bodies if not b["full"]]
    assert len(deltas) > 20 and sum(len(b["X"]) for b in deltas) < sum(
        len(b["ids"]) for b in deltas
    )
    for isl in ("0", "1"):  # one stream per island, numbered without a gap
        seqs = [b["seq"] for b in bodies if b["island"] == isl]
        assert seqs == list(range(len(seqs))), seqs
    r = archipel("replay", str(out / "bus.mcap"), "--verify", "--json")
    assert r.returncode == 0, r.stderr
    report = json.loads(r.stdout)
    assert report["ok"]
    checked = sum(i["fronts"] for i in report["islands"])
    assert checked == len(bodies), (checked, len(bodies))


@pytest.mark.timeout(300)
def test_a_resumed_coordinator_resynchronises_the_fronts_it_missed(procs: Procs, tmp_path):
    """The coordinator is killed; its island evolves on and sends deltas nobody hears; the
    resumed coordinator (its fronts rebuilt from the log) notices the gap, asks for a full
    front, and rebuilds every front after it."""
    e, run, out = local_endpoint(free_tcp_port()), "rz", tmp_path / "out"
    args = ["coordinator", *DTLZ, "--listen", e, "--run", run, "--islands", "1"]
    args += ["--generations", "1000000", "--population", "16", "--front-every", "2"]
    c1 = procs.start([*args, "--out", str(out), "--quiet"], "coordinator")
    isl = procs.start(["island", "--connect", e, "--run", run, "--id", "0"], "island")
    w = Watch(procs, e, run)
    w.until(lambda st: gens(st).get("0", 0) >= 50, "island 0 at generation 50")
    fronts = logged(keys.front(run, 0), keys.stats(run, 0))
    until_logged(out / "bus.mcap", fronts, "island 0's fronts in a flushed chunk")
    os.killpg(c1.pid, signal.SIGKILL)
    c1.wait(timeout=10)
    time.sleep(1.0)  # the island evolves on: fronts nobody records
    resume = ["coordinator", "--resume", str(out / "bus.mcap"), "--listen", e, "--quiet"]
    c2 = procs.start([*resume, "--rejoin-wait", "60"], "resumed")
    w2 = Watch(procs, e, run)
    back = w2.until(lambda st: w2.islands().get("0", {}).get("alive"), "island 0 back")
    g = gens(back).get("0", 0)
    w2.until(lambda st: gens(st).get("0", 0) >= g + 40, "40 generations more")
    assert ctl(e, run, "stop").returncode == 0
    assert finish(procs, c2, timeout=60) == 0, procs.output(c2)
    assert finish(procs, isl, timeout=60) == 0, procs.output(isl)

    first, second = out / "bus.mcap", out / "bus.1.mcap"
    asked = [b for b in recorded(second, "control") if b["command"] == "front"]
    assert asked and asked[0]["target"] == ["0"], asked
    reducer = FrontReducer()
    for b in recorded(first, "front"):
        assert reducer.apply(b) is not None  # the first log's deltas follow each other
    later = recorded(second, "front")
    rebuilt = [reducer.apply(b) is not None for b in later]
    full = next(i for i, b in enumerate(later) if b["full"])
    assert later[full]["seq"] > 0 and not rebuilt[0]  # a gap, then the full front asked for
    assert all(rebuilt[full:]) and len(rebuilt) - full > 10
