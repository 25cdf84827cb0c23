"""The archipelago end to end: real processes, real zenoh sessions on loopback, no mocks.

Every command runs as ``python -m archipel ...`` in its own session (process group),
and the ``procs`` fixture kills each group and reaps each child at teardown, also when a test
fails; the tests themselves check that a run leaves no process behind when it ends. The
pytest process never opens a zenoh session. Status comes from ``archipel ctl watch --json``
(a background reader), so every test also exercises the CLI a person would use.
"""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest
from support.processes import CLI, ROOT, WAIT, Watch, ctl, finish
from support.runs import DTLZ, events, gens, load_front, run_args

from archipel.coordinator.archive import dominated_or_equal
from archipel.shared.bus.session import free_tcp_port, local_endpoint
from archipel.shared.moea.population import Population

pytestmark = pytest.mark.slow


# -- the tests ---------------------------------------------------------------------------------
@pytest.mark.timeout(120)
def test_three_islands_merge_into_a_front_that_covers_each_island(procs, tmp_path):
    e, out = local_endpoint(free_tcp_port()), tmp_path / "out"
    args = run_args(e, "t1", out, *DTLZ, "--islands", "3", "--population", "20")
    p = procs.start([*args, "--generations", "60", "--archive-size", "100000"], "run")
    assert finish(procs, p) == 0, procs.output(p)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["termination"].startswith("generations")
    merged = load_front(out / "front.json")
    assert len(merged) > 0
    for i in ("0", "1", "2"):
        assert summary["islands"][i]["generations"] == 60
        assert summary["islands"][i]["state"] == "finished"
        own = load_front(out / "islands" / i / "front.json")
        assert len(own) > 0
        assert dominated_or_equal(own, merged), f"island {i}'s final front is not covered"
    kinds = [ev["event"] for ev in events(out)]
    assert kinds.count("joined") == 3 and kinds.count("left") == 3
    assert "failed" not in kinds


@pytest.mark.timeout(150)
def test_a_killed_island_fails_and_the_run_goes_on_without_losing_solutions(procs, tmp_path):
    e, out = local_endpoint(free_tcp_port()), tmp_path / "out"
    args = run_args(e, "t2", out, *DTLZ, "--islands", "3", "--population", "40")
    more = ["--generations", "2000", "--archive-size", "1000000", "--front-every", "20"]
    p = procs.start([*args, *more], "run")
    w = Watch(procs, e, "t2")
    w.until(lambda s: gens(s).get("1", 0) >= 200, "island 1 at generation 200")
    victim = w.islands()["1"]["pid"]
    assert victim and victim != p.pid
    os.kill(victim, signal.SIGKILL)
    w.until(lambda s: "1" not in s["topology"]["members"], "a topology without island 1")
    w.until(
        lambda s: any(ev["event"] == "failed" and ev["island"] == "1" for ev in s["events"]),
        "a failed event for island 1",
    )
    assert finish(procs, p) == 0, procs.output(p)
    failed = [ev for ev in events(out) if ev["event"] == "failed"]
    assert [ev["island"] for ev in failed] == ["1"]
    assert "liveliness" in failed[0]["reason"]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["termination"].startswith("generations")
    assert summary["islands"]["1"]["state"] == "failed"
    assert summary["islands"]["0"]["generations"] == 2000
    hv = [float(r["hv"]) for r in csv.DictReader((out / "archive.csv").open())]
    assert all(b >= a - 1e-12 for a, b in zip(hv, hv[1:], strict=False)), "archive hv decreased"
    merged = load_front(out / "front.json")
    killed = load_front(out / "islands" / "1" / "front.json")
    assert len(killed) > 0 and dominated_or_equal(killed, merged)


@pytest.mark.timeout(150)
def test_respawn_restarts_a_killed_island_from_its_checkpoint(procs, tmp_path):
    e, out = local_endpoint(free_tcp_port()), tmp_path / "out"
    args = run_args(e, "t2b", out, *DTLZ, "--islands", "2", "--population", "40", "--respawn")
    p = procs.start([*args, "--generations", "1500", "--checkpoint-every", "20"], "run")
    w = Watch(procs, e, "t2b")
    w.until(lambda s: gens(s).get("1", 0) >= 200, "island 1 at generation 200")
    old = w.islands()["1"]["pid"]
    os.kill(old, signal.SIGKILL)
    w.until(lambda s: any(ev["event"] == "respawned" for ev in s["events"]), "a respawned event")
    w.until(lambda s: w.islands()["1"]["alive"], "island 1 back")
    assert w.islands()["1"]["pid"] != old
    assert finish(procs, p) == 0, procs.output(p)
    ev = [(x["event"], x["island"]) for x in events(out)]
    assert ("failed", "1") in ev and ("respawned", "1") in ev
    respawned = next(x for x in events(out) if x["event"] == "respawned")
    resumed_from = int(respawned["reason"].rsplit(" ", 1)[1])
    assert resumed_from >= 180 and resumed_from % 20 == 0
    rows = list(csv.DictReader((out / "islands" / "1" / "history.csv").open()))
    g = [int(r["gen"]) for r in rows]  # the history goes back with the island, then on
    assert g[0] == 0 and g[-1] == 1500 and resumed_from in g and g == sorted(set(g))
    summary = json.loads((out / "summary.json").read_text())
    assert summary["islands"]["1"]["respawns"] == 1
    assert summary["islands"]["1"]["generations"] == 1500
    # the log re-executes both lives of island 1, the second from the checkpoint it resumed
    from archipel.island.verify import verify_log
    from archipel.shared.log.reader import read_log

    report = verify_log(read_log(out / "bus.mcap"), ["1"])
    (v,) = report.islands
    assert report.ok, v.as_dict()
    assert v.lives == 2 and v.last_gen == 1500 and v.generations >= 1500


@pytest.mark.timeout(150)
def test_ctl_pause_resume_and_stop(procs, tmp_path):
    e, out = local_endpoint(free_tcp_port()), tmp_path / "out"
    args = run_args(e, "t3", out, *DTLZ, "--islands", "2", "--population", "40")
    p = procs.start([*args, "--generations", "1000000"], "run")
    w = Watch(procs, e, "t3")
    w.until(lambda s: min(gens(s).values(), default=0) >= 20, "both islands past generation 20")
    r = ctl(e, "t3", "pause")
    assert r.returncode == 0, r.stderr
    st = w.until(
        lambda s: s["state"] == "paused" and all(i["paused"] for i in s["islands"]),
        "every island paused",
    )
    time.sleep(0.5)
    g1 = gens(w.until(lambda s: True, "a fresh status"))
    time.sleep(1.5)
    g2 = gens(w.until(lambda s: True, "a fresh status"))
    assert g1 == g2, "generations advanced while paused"
    table = ctl(e, "t3", "status")
    assert table.returncode == 0 and "paused" in table.stdout and "island" in table.stdout
    r = ctl(e, "t3", "resume")
    assert r.returncode == 0, r.stderr
    st = w.until(lambda s: all(gens(s)[i] >= g1[i] + 20 for i in g1), "generations advancing again")
    r = ctl(e, "t3", "set", "migration_interval=3", "topology=full")
    assert r.returncode == 0, r.stderr
    st = w.until(lambda s: s["migration"]["interval"] == 3, "the new migration interval")
    assert st["topology"]["kind"] == "full" and len(st["topology"]["edges"]) == 2
    bad = ctl(e, "t3", "set", "topology=star")
    assert bad.returncode == 2 and "error:" in bad.stderr
    r = ctl(e, "t3", "stop")
    assert r.returncode == 0, r.stderr
    assert finish(procs, p) == 0, procs.output(p)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["termination"] == "stop: requested by ctl"
    assert max(i["generations"] for i in summary["islands"].values()) < 1_000_000
    term = [x for x in events(out) if x["event"] == "terminated"]
    assert len(term) == 1 and term[0]["details"]["rule"] == "stop"


@pytest.mark.timeout(150)
def test_an_island_from_another_process_joins_late_and_receives_migrants(procs, tmp_path):
    e, out = local_endpoint(free_tcp_port()), tmp_path / "out"
    args = run_args(e, "t4", out, *DTLZ, "--islands", "2", "--population", "40")
    p = procs.start([*args, "--generations", "1000000", "--migration-interval", "5"], "run")
    w = Watch(procs, e, "t4")
    w.until(lambda s: min(gens(s).values(), default=0) >= 20, "the first islands running")
    late = procs.start(["island", "--connect", e, "--run", "t4"], "island")
    st = w.until(
        lambda s: "2" in gens(s) and w.islands()["2"]["batches_in"] > 0,
        "island 2 joined and consuming migrants",
    )
    assert st["topology"]["members"] == ["0", "1", "2"]
    assert any(src == "2" for src, _ in st["topology"]["edges"])
    r = ctl(e, "t4", "stop")
    assert r.returncode == 0, r.stderr
    assert finish(procs, p) == 0, procs.output(p)
    assert finish(procs, late) == 0, procs.output(late)
    rows = list(csv.DictReader((out / "islands" / "2" / "history.csv").open()))
    consumed = [r["consumed"] for r in rows if r["consumed"]]
    assert consumed and all(":" in c for c in consumed)
    joined = [x for x in events(out) if x["event"] == "joined" and x["island"] == "2"]
    assert joined and joined[0]["time_s"] > events(out)[0]["time_s"]


GARBAGE = textwrap.dedent(
    """
    import os, sys, time
    import msgpack, numpy as np
    from archipel.shared.bus import codec, keys
    from archipel.shared.bus.auth import BusAuth
    from archipel.shared.bus.fronts import full_front
    from archipel.shared.bus.session import close_session, make_config, open_session
    from archipel.shared.bus.stats import StatsRows
    endpoint, run = sys.argv[1], sys.argv[2]
    auth = BusAuth(run, bytes.fromhex(os.environ["ARCHIPEL_SECRET"]))  # a member with bugs
    s = open_session(make_config("peer", connect=[endpoint]))
    time.sleep(1.0)  # let the routes form
    n_var, n_obj = 13, 4  # DTLZ2 with 4 objectives
    def block(k, n_var=n_var, nan=False):
        F = np.random.rand(k, n_obj)
        if nan:
            F[0, 0] = np.nan
        return {"X": np.random.rand(k, n_var), "F": F, "V": np.zeros((k, 0)), "CV": np.zeros(k)}
    def enc(kind, body):
        return codec.encode(kind, "intruder", 0, body, validate=False)
    def stats(means):  # one valid row (archipel.shared.bus.stats), then the bad means
        rows = StatsRows()
        row = {"gen": 1, "evaluations": 40, "means": np.zeros(n_obj), "pc1": 0.8, "pc2": 0.8,
               "feasible_share": 1.0, "front_size": 1, "hv": 0.1, "population": 40,
               "immigrants": 0}
        rows.add(row, [])
        return {**rows.body("0", False), "means": means[None]}
    front = lambda **kw: full_front("0", 1, block(3, **kw))
    mig = lambda src, dst, **kw: {"src": src, "dst": dst, "batch": 0, "gen": 1, **block(3, **kw)}
    wrong_version = msgpack.packb({"v": 99, "kind": "front", "sender": "x", "seq": 0, "t": 0,
                                   "body": {}})
    targets = {
        keys.stats(run, "0"): [enc("stats", stats(np.zeros(n_obj + 1))),
                               enc("stats", stats(np.full(n_obj, np.nan)))],
        keys.front(run, "0"): [enc("front", front(n_var=n_var + 1)), enc("front", front(nan=True))],
        keys.migrants(run, "0", "1"): [enc("migrants", mig("0", "1", n_var=n_var + 2)),
                                       enc("migrants", mig("0", "1", nan=True))],
        keys.migrants(run, "1", "0"): [enc("migrants", mig("1", "0", n_var=1)),
                                       enc("migrants", mig("1", "0", nan=True))],
        keys.checkpoint(run, "0"): [enc("front", front())],
        keys.control(run): [enc("front", front())],
        keys.topology(run): [enc("front", front(nan=True))],
        keys.events(run): [enc("front", front())],
        keys.coordinator_front(run): [enc("front", front())],
        keys.stats(run, "9"): [enc("front", front())],
    }
    for _ in range(3):
        for key, payloads in targets.items():
            for payload in [b"\\xc1garbage", wrong_version, *payloads]:
                s.put(key, payload, attachment=auth.sign("intruder", bytes(8), key, payload))
        for key in (keys.config(run), keys.coordinator_join(run), keys.coordinator_status(run),
                    keys.coordinator_command(run)):
            for r in s.get(key, payload=b"\\xc1garbage", timeout=2):
                pass
        time.sleep(0.3)
    close_session(s)
    print("sent")
    """
)


@pytest.mark.timeout(150)
def test_malformed_messages_on_every_key_are_dropped_counted_and_harmless(procs, tmp_path):
    e, out = local_endpoint(free_tcp_port()), tmp_path / "out"
    args = run_args(e, "t5", out, *DTLZ, "--islands", "2", "--population", "40")
    p = procs.start([*args, "--generations", "1000000"], "run")
    w = Watch(procs, e, "t5")
    w.until(lambda s: min(gens(s).values(), default=0) >= 20, "the islands running")
    g = subprocess.run(
        [sys.executable, "-c", GARBAGE, e, "t5"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=WAIT,
        start_new_session=True,
    )
    assert g.returncode == 0 and "sent" in g.stdout, g.stderr
    want = {"not_msgpack", "version", "dimension", "not_finite", "unexpected_kind"}
    st = w.until(
        lambda s: (
            want <= set(s["dropped"]["coordinator"])
            and all(
                {"not_msgpack", "version", "unexpected_kind"} <= set(i["dropped"])
                for i in s["islands"]
            )
        ),
        "drop counters in the status",
    )
    assert {"dimension", "not_finite"} <= set(st["dropped"]["islands"]["1"])  # its migrants
    before = gens(st)
    st = w.until(
        lambda s: all(gens(s)[i] > before[i] + 20 for i in before), "the islands still evolving"
    )
    assert all(i["alive"] for i in st["islands"])
    table = ctl(e, "t5", "status")
    assert "not_msgpack=" in table.stdout
    assert ctl(e, "t5", "stop").returncode == 0
    assert finish(procs, p) == 0, procs.output(p)
    summary = json.loads((out / "summary.json").read_text())
    assert want <= set(summary["dropped_by_coordinator"])
    assert summary["termination"].startswith("stop")
    assert not [x for x in events(out) if x["event"] == "failed"]


@pytest.mark.timeout(150)
def test_paper_scenario_run_writes_the_solve_files_and_the_run_files(procs, tmp_path):
    from archipel.shared.out_folder import human_bytes
    from archipel.shared.problems.uav import UAVProblem
    from archipel.shared.results import write_front
    from archipel.shared.scenario import load_scenario

    out = tmp_path / "out"
    p = procs.start(
        ["run", "scenarios/paper.toml", "--islands", "2", "--generations", "30", "--out", str(out)],
        "run",
    )
    assert finish(procs, p) == 0, procs.output(p)
    ref = tmp_path / "ref"
    ref.mkdir()
    problem = UAVProblem(load_scenario(ROOT / "scenarios" / "paper.toml"))
    write_front(ref, problem, Population.empty(problem.n_var, problem.n_obj, 4))
    header = (ref / "front.csv").read_text().splitlines()[0]
    assert (out / "front.csv").read_text().splitlines()[0] == header
    assert len((out / "front.csv").read_text().splitlines()) > 1
    for f in (
        "best.json",
        "history.csv",
        "history.json",
        "summary.json",
        "summary.txt",
        "convergence.png",
        "front_parallel.png",
        "trajectories_3d.png",
        "top_view.png",
        "hypervolume.png",
        "events.json",
        "archive.csv",
        "islands/0/history.csv",
        "islands/1/history.csv",
        "islands/0/front.csv",
    ):
        assert (out / f).is_file() and (out / f).stat().st_size > 0, f
    assert (out / "hypervolume.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rows = list(csv.DictReader((out / "history.csv").open()))
    assert [int(r["gen"]) for r in rows] == list(range(31))
    times = [float(r["time_s"]) for r in rows]  # as the island histories have it
    assert times == sorted(times) and times[0] > 0
    island_rows = list(csv.DictReader((out / "islands" / "1" / "history.csv").open()))
    assert int(island_rows[-1]["gen"]) == 30
    assert "merged front" in (tmp_path / "run.err").read_text()  # the live progress
    said = (tmp_path / "run.out").read_text()
    assert "results in" in said
    assert "coordination maximised" in said and "time = distance / 200" in said
    assert "--migration-mode sync" in said  # an async run: the same seed, another front
    size = (out / "bus.mcap").stat().st_size
    assert f"bus log {out / 'bus.mcap'} holds {human_bytes(size)}" in said
    assert "--no-record skips it" in said


@pytest.mark.timeout(120)
def test_ctrl_c_stops_the_run_and_writes_what_it_has(procs, tmp_path):
    e, out = local_endpoint(free_tcp_port()), tmp_path / "out"
    args = run_args(e, "t7", out, *DTLZ, "--islands", "2", "--population", "40")
    p = procs.start([*args, "--generations", "1000000"], "run")
    w = Watch(procs, e, "t7")
    w.until(lambda s: min(gens(s).values(), default=0) >= 20, "the islands running")
    os.kill(p.pid, signal.SIGINT)
    assert finish(procs, p) == 130, procs.output(p)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["interrupted"] is True
    assert summary["termination"].startswith("interrupted")
    assert summary["front_size"] > 0 and (out / "front.csv").is_file()
    assert all(i["state"] == "finished" for i in summary["islands"].values())


@pytest.mark.timeout(60)
def test_island_and_ctl_fail_clearly_when_no_coordinator_answers(procs, tmp_path):
    e = local_endpoint(free_tcp_port())
    t0 = time.monotonic()
    p = procs.start(["island", "--connect", e, "--run", "nobody", "--timeout", "2"], "island")
    assert finish(procs, p, timeout=30) == 3
    assert "error: no coordinator answered" in procs.output(p)
    r = ctl(e, "nobody", "--timeout", "1", "status")
    assert r.returncode == 3 and r.stderr.startswith("error: no coordinator answered")
    r = ctl(e, "nobody", "--timeout", "1", "pause")
    assert r.returncode == 3
    assert time.monotonic() - t0 < 30
    r = subprocess.run(
        [*CLI, "run", "--problem", "dtlz2", "--islands", "0"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=WAIT,
    )
    assert r.returncode == 2 and "Traceback" not in r.stderr
