"""Resuming a run from its bus log: `archipel coordinator --resume FILE`, `island --resume`.

Real runs (real island processes, real zenoh sessions on loopback) write bus.mcap; the
rebuild itself runs in the pytest process (it opens no session), the rest as commands in
their own process groups, killed and reaped at teardown by the ``procs`` fixture of
tests/conftest.py, also when a test fails.
"""

from __future__ import annotations

import csv
import json
import os
import signal
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from support.processes import ROOT, WAIT, Procs, Watch, archipel, finish
from support.runs import events, gens, load_front, logged, until_logged

from archipel.coordinator.archive import dominated_or_equal
from archipel.coordinator.node import Coordinator
from archipel.coordinator.options import CoordinatorOptions
from archipel.coordinator.resume import next_log_path, read_chain
from archipel.shared import results
from archipel.shared.bus import keys
from archipel.shared.bus.session import free_tcp_port, local_endpoint
from archipel.shared.log.reader import read_log
from archipel.shared.moea.population import Population

PAPER = str(ROOT / "scenarios" / "paper.toml")

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def finished(tmp_path_factory) -> Path:
    """A short finished 2-island paper-scenario run (archive truncated at 200); its folder."""
    tmp = tmp_path_factory.mktemp("finished")
    args = ["run", PAPER, "--islands", "2", "--generations", "150", "--seed", "3"]
    args += ["--front-every", "5", "--checkpoint-every", "25", "--out", str(tmp / "out")]
    with Procs(tmp) as pr:
        p = pr.start([*args, "--quiet"], "run")
        assert finish(pr, p, timeout=WAIT) == 0, pr.output(p)
    return tmp / "out"


def rebuild(log: Path, **opts: Any) -> Coordinator:
    """A coordinator rebuilt from ``log`` in this process (never opened)."""
    chain = read_chain(log)
    cap = chain.settings["archive_capacity"]
    coord = Coordinator(
        CoordinatorOptions(run=chain.run, config=chain.config, archive_capacity=cap, **opts)
    )
    coord.replay(chain.messages(coord.limits), 100.0, chain.snapshots)
    return coord


def recorded(log: Path, kind: str) -> list[dict[str, Any]]:
    """The bodies of every recorded message of one kind, in log order."""
    return [r.message.body for r in read_log(log).records() if r.message and r.message.kind == kind]


def rows(path: Path) -> list[dict[str, str]]:
    with path.open() as fh:
        return list(csv.DictReader(fh))


def same_set(a: Population, b: Population, signs: np.ndarray) -> bool:
    """The same solutions, whatever their order: X, F (``a`` minimised, ``b`` as reported:
    times ``signs``) and CV rows."""
    if len(a) != len(b):
        return False
    ka, kb = np.lexsort(np.asarray(a.X).T), np.lexsort(np.asarray(b.X).T)
    return (
        np.array_equal(np.asarray(a.X)[ka], np.asarray(b.X)[kb])
        and np.array_equal(np.asarray(a.F)[ka] * signs, np.asarray(b.F)[kb])
        and np.array_equal(np.asarray(a.CV)[ka], np.asarray(b.CV)[kb])
    )


def snapshot(body: dict[str, Any]) -> Population:
    return Population(body["X"], body["F"], body["V"], body["CV"])


def final_front(out: Path) -> Population:
    """A result folder's front.json with minimised objectives (as the archive holds them)."""
    signs = read_chain(out / "bus.mcap").config.build().problem.signs
    p = load_front(out / "front.json")
    return Population(p.X, np.asarray(p.F) * signs, p.V, p.CV)


# -- (a) a finished run's log rebuilds its coordinator -----------------------------------------
@pytest.mark.timeout(300)
def test_a_finished_runs_log_rebuilds_its_archive_histories_and_checkpoints(finished, tmp_path):
    log = finished / "bus.mcap"
    t = time.perf_counter()
    coord = rebuild(log)
    took = time.perf_counter() - t
    # the archive: the run's final front, and exactly the last coordinator/front recorded
    signs = np.asarray(coord.problem.signs, dtype=float)
    assert same_set(coord.archive.population, load_front(finished / "front.json"), signs)
    last = recorded(log, "coordinator_front")[-1]
    assert coord.archive.version == last["version"]
    for k in ("X", "F", "V", "CV"):
        assert np.array_equal(getattr(coord.archive.population, k), last[k]), k
    assert set(coord.archive.contributors) == set(last["contributors"])
    # each island: history rows (all columns but the receive time), checkpoint, batches
    ckpts = {b["island"]: b for b in recorded(log, "checkpoint")}
    sent = recorded(log, "migrants")
    for i in ("0", "1"):
        rec = coord.islands[i]
        results.write_history(tmp_path, rec.history, name=f"h{i}")
        got, want = rows(tmp_path / f"h{i}.csv"), rows(finished / "islands" / i / "history.csv")
        assert len(got) == len(want) == 151
        # time_s is when a row was received: the log's receive time here, the live
        # coordinator's own (later, by however far it lagged under load) there
        times = [float(g.pop("time_s")) for g in got]
        assert times == sorted(times) and times[0] >= 0
        for g, w in zip(got, want, strict=True):
            w.pop("time_s")
            assert g == w
        assert rec.checkpoint is not None and rec.checkpoint["reason"] == "final"
        assert rec.checkpoint["gen"] == 150
        for k, v in ckpts[i]["state"].items():
            if isinstance(v, np.ndarray):
                assert np.array_equal(rec.checkpoint["state"][k], v), k
        assert rec.max_batch == max(b["batch"] for b in sent if b["src"] == i)
        assert rec.state == "finished"
    # the run had terminated: its events and reason come back
    want_events = json.loads((finished / "events.json").read_text())
    assert [(e["event"], e["island"], e["reason"]) for e in coord.events] == [
        (e["event"], e["island"], e["reason"]) for e in want_events
    ]
    assert coord.done and coord.stop_reason.startswith("generations")
    assert took < 10, f"rebuilding took {took:.1f} s"

    # through the command: no SCENARIO, no session; it says so and writes the same results
    out2 = tmp_path / "again"
    e = local_endpoint(free_tcp_port())
    r = archipel("coordinator", "--resume", str(log), "--listen", e, "--out", str(out2))
    assert r.returncode == 0, r.stderr
    assert "had already terminated" in r.stderr
    assert (out2 / "front.csv").read_text() == (finished / "front.csv").read_text()
    assert not (out2 / "bus.mcap").exists()
    assert json.loads((out2 / "summary.json").read_text())["resumed_from"] == [str(log.resolve())]
    stamp = (finished / "front.csv").stat().st_mtime_ns
    r = archipel("coordinator", "--resume", str(log), "--listen", e)  # --out: the log's folder
    assert r.returncode == 0 and "its results are in" in r.stdout, r.stderr
    assert (finished / "front.csv").stat().st_mtime_ns == stamp  # not written again


@pytest.mark.timeout(300)
def test_options_that_contradict_the_log_are_refused(finished, tmp_path):
    log, e = finished / "bus.mcap", local_endpoint(free_tcp_port())
    base = ["coordinator", "--resume", str(log), "--listen", e, "--out", str(tmp_path)]
    r = archipel(*base, "--seed", "9")
    assert r.returncode == 2 and "--seed 9 contradicts its 3" in r.stderr, r.stderr
    r = archipel(*base, "--problem", "dtlz2")
    assert r.returncode == 2 and "--problem" in r.stderr, r.stderr
    r = archipel(*base, "--record", str(log))
    assert r.returncode == 2 and "a log this run resumes from" in r.stderr, r.stderr
    assert next_log_path(finished).name == "bus.1.mcap"  # never the log resumed from


# -- (b) an unfinished log: salvaged, and islands that never come back are not waited for -------
@pytest.mark.timeout(300)
def test_a_truncated_log_resumes_with_a_note_and_ends_when_no_island_returns(
    procs,  # noqa: F811
    finished,
    tmp_path,
):
    src = finished / "bus.mcap"
    cut = tmp_path / "run" / "bus.mcap"
    cut.parent.mkdir()
    data = src.read_bytes()
    cut.write_bytes(data[: len(data) * 6 // 10])  # as a coordinator killed mid-run leaves it
    chain = read_chain(cut)
    assert chain.notes and "salvaged" in chain.notes[0]
    coord = rebuild(cut, rejoin_wait=1.0)
    assert not coord.done
    assert {r.state for r in coord.islands.values()} == {"away"}
    snaps = recorded(cut, "coordinator_front")
    assert coord.archive.version >= snaps[-1]["version"]

    e = local_endpoint(free_tcp_port())
    args = ["coordinator", "--resume", str(cut), "--listen", e, "--rejoin-wait", "1", "--quiet"]
    p = procs.start(args, "resumed")
    assert finish(procs, p) == 0, procs.output(p)
    text = procs.output(p)
    assert "salvaged" in text and "resumed run" in text
    out = cut.parent
    new = read_log(out / "bus.1.mcap")  # the new log, next to the one resumed from
    assert new.complete and new.config["coordinator"]["resumed_from"] == [str(cut.resolve())]
    assert cut.read_bytes() == data[: len(data) * 6 // 10]  # untouched
    summary = json.loads((out / "summary.json").read_text())
    assert summary["termination"] == "islands: no island left running"
    assert {s["state"] for s in summary["islands"].values()} == {"lost"}
    kinds = [(ev["event"], ev["island"]) for ev in json.loads((out / "events.json").read_text())]
    assert kinds.count(("failed", "0")) == 1 and kinds.count(("failed", "1")) == 1
    for i in ("0", "1"):  # histories from before the cut
        assert len(rows(out / "islands" / i / "history.csv")) == len(coord.islands[i].history)
    # the same archive as the rebuild here (a deterministic function of the log)
    signs = np.asarray(coord.problem.signs, dtype=float)
    assert same_set(coord.archive.population, load_front(out / "front.json"), signs)
    # the new log continues the old one: rebuilt from both, the run is over, nothing missing
    again = rebuild(out / "bus.1.mcap")
    assert again.done and again.stop_reason == "islands: no island left running"
    assert [len(again.islands[i].history) for i in "01"] == [
        len(coord.islands[i].history) for i in "01"
    ]
    assert ("note", "resumed from bus.mcap") in [(ev["event"], ev["reason"]) for ev in again.events]
    assert same_set(again.archive.population, load_front(out / "front.json"), signs)


def first_chunk(data: bytes) -> tuple[int, int]:
    """Where the first MCAP chunk record of ``data`` starts and ends (opcode 0x06)."""
    at = 8  # the magic
    while at < len(data):
        opcode, length = data[at], int.from_bytes(data[at + 1 : at + 9], "little")
        if opcode == 0x06:
            return at, at + 9 + length
        at += 9 + length
    raise AssertionError("no chunk")


@pytest.mark.timeout(300)
def test_a_log_whose_first_chunk_is_unreadable_is_refused(procs, finished, tmp_path):  # noqa: F811
    data = bytearray((finished / "bus.mcap").read_bytes())
    start, end = first_chunk(bytes(data))
    for i in range(start + (end - start) // 2, min(end, start + (end - start) // 2 + 64)):
        data[i] ^= 0xFF  # inside the compressed records: the metadata before it is intact
    bad = tmp_path / "run" / "bus.mcap"
    bad.parent.mkdir()
    bad.write_bytes(bytes(data))
    e = local_endpoint(free_tcp_port())
    p = procs.start(["coordinator", "--resume", str(bad), "--listen", e, "--quiet"], "resumed")
    assert finish(procs, p, timeout=60) == 2, procs.output(p)
    lines = procs.err(p).strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: --resume: bus.mcap"), lines
    assert "nothing to resume from" in lines[0] and f"byte {start}" in lines[0], lines[0]
    assert not (bad.parent / "bus.1.mcap").exists()  # no new log was started


# -- (c) the real thing: kill the coordinator mid-run, resume it, the run completes -------------
@pytest.mark.timeout(900)
def test_a_killed_coordinator_resumes_and_the_run_completes(procs, tmp_path):  # noqa: F811
    e, run, out = local_endpoint(free_tcp_port()), "rs", tmp_path / "out"
    limit = (
        3000  # island 0 must still be running when the resume check comes (a quiet machine is fast)
    )
    coord_args = ["coordinator", PAPER, "--listen", e, "--run", run, "--islands", "2"]
    coord_args += ["--generations", str(limit), "--archive-size", "100000", "--out", str(out)]
    c1 = procs.start([*coord_args, "--quiet"], "coordinator")
    isl = {
        i: procs.start(["island", "--connect", e, "--run", run, "--id", i], f"island{i}")
        for i in ("0", "1")
    }
    w = Watch(procs, e, run)
    w.until(lambda s: min(gens(s).values() or [0]) >= 300 and len(gens(s)) == 2, "gen 300")
    os.killpg(c1.pid, signal.SIGKILL)  # the coordinator dies, and so does island 1
    os.killpg(isl["1"].pid, signal.SIGKILL)
    c1.wait(timeout=10)
    isl["1"].wait(timeout=10)
    time.sleep(1.5)  # the recorder's last chunk is lost with the coordinator: let it be so
    log = out / "bus.mcap"
    before = log.read_bytes()
    assert read_log(log).salvaged
    merged_before = snapshot(recorded(log, "coordinator_front")[-1])

    resume = ["coordinator", "--resume", str(log), "--listen", e, "--rejoin-wait", "60"]
    c2 = procs.start([*resume, "--quiet"], "resumed")
    w2 = Watch(procs, e, run)
    w2.until(lambda s: w2.islands().get("0", {}).get("alive"), "island 0 back")
    # island 0 is running: --resume refuses it; island 1 continues from its checkpoint
    r = archipel("island", "--connect", e, "--run", run, "--resume", "--id", "0")
    assert r.returncode == 4 and "island 0" in r.stderr and "running" in r.stderr, r.stderr
    i1 = procs.start(["island", "--connect", e, "--run", run, "--resume", "--id", "1"], "island1b")
    assert finish(procs, i1, timeout=WAIT) == 0, procs.output(i1)
    assert f"generation {limit}" in procs.output(i1)
    assert finish(procs, isl["0"], timeout=WAIT) == 0, procs.output(isl["0"])
    assert finish(procs, c2, timeout=WAIT) == 0, procs.output(c2)

    assert log.read_bytes() == before  # the log resumed from is untouched
    new = read_log(out / "bus.1.mcap")
    assert new.complete and new.config["coordinator"]["resumed_from"] == [str(log.resolve())]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["termination"].startswith("generations"), summary["termination"]
    for i in ("0", "1"):
        assert summary["islands"][i]["generations"] == limit
        assert summary["islands"][i]["state"] == "finished"
        h = [int(r["gen"]) for r in rows(out / "islands" / i / "history.csv")]
        assert h[0] == 0 and h[-1] == limit and h == sorted(h)  # before and after the restart
    evs = [(ev["event"], ev["island"], ev["reason"]) for ev in events(out)]
    assert ("note", None, "resumed from bus.mcap") in evs
    assert ("joined", "0", "rejoined") in evs and ("joined", "1", "rejoined") in evs
    # nothing merged before the kill is lost: kept, or dominated by the final front
    assert dominated_or_equal(merged_before, final_front(out))


# -- (e) islands whose coordinator is gone for good ---------------------------------------------
@pytest.mark.timeout(360)
def test_an_island_whose_coordinator_stays_away_checkpoints_and_exits(procs, tmp_path):  # noqa: F811
    e, run, log = local_endpoint(free_tcp_port()), "orph", tmp_path / "outsider.mcap"
    args = ["coordinator", "--problem", "dtlz2", "--listen", e, "--run", run, "--islands", "1"]
    args += ["--generations", "1000000", "--population", "20", "--no-record", "--quiet"]
    c = procs.start([*args, "--out", str(tmp_path / "out")], "coord")
    island = ["island", "--connect", e, "--run", run, "--id", "0", "--orphan-timeout", "4"]
    i0 = procs.start(island, "island0")
    w = Watch(procs, e, run)
    w.until(lambda s: gens(s).get("0", 0) >= 20, "island 0 running")
    # an outsider that hears the island once the coordinator is gone
    rec = procs.start(["record", "--connect", e, "--run", run, "-o", str(log), "--no-config"])
    until_logged(log, logged(keys.stats(run, 0)), "island 0's statistics in the outsider's log")
    os.killpg(c.pid, signal.SIGKILL)
    killed = time.monotonic()
    code = finish(procs, i0, timeout=90)
    took = time.monotonic() - killed
    err = procs.err(i0)
    assert code == 5, err
    assert took >= 4.0, took  # it evolved on for the orphan timeout first
    (line,) = [x for x in err.splitlines() if x.startswith("error:")]
    assert "gone for 4 s (--orphan-timeout)" in line, line
    gen = int(line.split("checkpoint of generation ")[1].split()[0])
    rec.send_signal(signal.SIGINT)
    assert finish(procs, rec) == 0, procs.output(rec)
    ckpts = [r.message.body for r in read_log(log).records() if r.kind == "checkpoint"]
    assert [(b["island"], b["reason"], b["gen"]) for b in ckpts][-1:] == [("0", "orphaned", gen)]


# -- (d) island --resume without a checkpoint -------------------------------------------------
@pytest.mark.timeout(300)
def test_island_resume_without_a_checkpoint_fails_naming_the_island(procs, tmp_path):  # noqa: F811
    e, run = local_endpoint(free_tcp_port()), "nock"
    args = ["coordinator", "--problem", "dtlz2", "--listen", e, "--run", run, "--islands", "1"]
    c = procs.start([*args, "--no-record", "--quiet", "--out", str(tmp_path / "out")], "coord")
    r = archipel("island", "--connect", e, "--run", run, "--resume", "--id", "7", "--timeout", "30")
    assert r.returncode == 4, r.stderr
    assert "island 7" in r.stderr and "no checkpoint" in r.stderr, r.stderr
    r = archipel("island", "--connect", e, "--run", run, "--resume")
    assert r.returncode == 2 and "--resume needs --id" in r.stderr, r.stderr
    assert c.poll() is None  # the coordinator goes on waiting for its island
