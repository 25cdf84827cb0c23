"""The bus log of real runs, end to end: ``archipel run`` records ``bus.mcap`` by default,
finishes it on SIGTERM, leaves a salvageable file when killed, and ``archipel replay
--republish`` puts a recording back on a bus that ``archipel record`` and ``archipel ctl``
see like the live run.

Every command runs as ``python -m archipel ...`` in its own session (process group);
the ``procs`` fixture kills each group and reaps each child at teardown, also when a test
fails, and the tests check that no process is left behind. The pytest process never opens
a zenoh session: it only reads files.
"""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import time
from collections import Counter, defaultdict
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from mcap.reader import make_reader
from support.processes import CLI, ROOT, WAIT, Procs, finish
from support.runs import logged, until_logged

from archipel.coordinator.options import CoordinatorOptions
from archipel.coordinator.records import IslandRecord
from archipel.coordinator.replay import ReplayStatus
from archipel.coordinator.republish import rename
from archipel.coordinator.state import RunState
from archipel.shared.bus import keys
from archipel.shared.bus.session import free_tcp_port, local_endpoint
from archipel.shared.bus.stats import rows_of
from archipel.shared.log.reader import Log, read_log
from archipel.shared.runconfig import RunConfig

SCENARIO = ROOT / "scenarios" / "paper.toml"
GENERATIONS = 30
SPEED = 0.25  # the watched replay's pace: slow enough for a loaded machine's ctl to see it

pytestmark = pytest.mark.slow


def cli(*args: str, timeout: float = WAIT) -> subprocess.CompletedProcess:
    """A short command, run to its end."""
    return subprocess.run([*CLI, *args], cwd=ROOT, capture_output=True, text=True, timeout=timeout)


def status(endpoint: str, run: str) -> dict[str, Any] | None:
    """`archipel ctl status --json`, or None when nothing answers."""
    r = cli("ctl", "--connect", endpoint, "--run", run, "--timeout", "3", "status", "--json")
    return json.loads(r.stdout) if r.returncode == 0 else None


def wait_generation(endpoint: str, run: str, gen: int, p: subprocess.Popen) -> None:
    """Until every island of the run is past ``gen`` (asked through ctl)."""
    deadline = time.monotonic() + WAIT
    while time.monotonic() < deadline:
        assert p.poll() is None, "the run ended early"
        st = status(endpoint, run)
        isl = (st or {}).get("islands", [])
        if len(isl) == 2 and all(i["alive"] and i["gen"] >= gen for i in isl):
            return
        time.sleep(0.3)
    pytest.fail(f"the islands did not reach generation {gen}")


def run_args(out: Path, run: str, *extra: str, endpoint: str | None = None) -> list[str]:
    e = endpoint or local_endpoint(free_tcp_port())
    return ["run", str(SCENARIO), "--islands", "2", "--out", str(out), "--run", run,
            "--listen", e, "--quiet", *extra]  # fmt: skip


def by_topic(lg: Log) -> dict[str, list[bytes]]:
    """Each topic's payloads, in file order."""
    out: dict[str, list[bytes]] = defaultdict(list)
    for r in lg.records(decode=False):
        out[r.topic].append(r.data)
    return out


# -- the recorded run (shared) ---------------------------------------------------------------
@pytest.fixture(scope="module")
def paper_run(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    """A 30-generation, 2-island paper run with the default recording: its results folder."""
    tmp = tmp_path_factory.mktemp("paper")
    with Procs(tmp) as pr:
        out = tmp / "out"
        p = pr.start(run_args(out, "rec-a", "--generations", str(GENERATIONS)), "run")
        assert finish(pr, p) == 0, pr.err(p)[-3000:]
        yield out


@pytest.mark.timeout(120)
def test_run_records_every_message_it_sent(paper_run):
    lg = read_log(paper_run / "bus.mcap", strict=True)
    assert lg.complete and all(lg.crc_checks.values()), lg.crc_checks
    summary = json.loads((paper_run / "summary.json").read_text())
    rec = summary["recorder"]
    assert rec["dropped"] == 0 and rec["error"] is None
    assert rec["messages"] == lg.message_count and rec["channels"] == len(lg.channels)

    stats: dict[str, list[dict[str, Any]]] = defaultdict(list)
    messages: Counter[str] = Counter()
    pairs: Counter[tuple[str, str]] = Counter()
    for r in lg.records():
        assert r.message is not None or r.liveliness is not None, r.error
        if r.kind == "stats":
            stats[r.message.body["island"]].extend(rows_of(r.message.body))
            messages[r.message.body["island"]] += 1
        elif r.kind == "migrants":
            pairs[r.message.body["src"], r.message.body["dst"]] += 1
    assert sorted(stats) == ["0", "1"]
    for island, bodies in stats.items():
        # setup (gen 0, paused) and its heartbeats, one per generation, the final repeat
        rows = list(csv.DictReader((paper_run / "islands" / island / "history.csv").open()))
        history = [int(row["gen"]) for row in rows]
        assert history == list(range(GENERATIONS + 1))
        got = Counter(b["gen"] for b in bodies)
        assert sorted(got) == history
        assert all(b["paused"] for b in bodies if b["gen"] == 0)
        assert all(got[g] == 1 for g in range(1, GENERATIONS)), got
        assert got[GENERATIONS] == 2  # the generation and the final statistics
        assert len(bodies) == len(history) + (got[0] - 1) + 1
        assert messages[island] <= len(bodies)  # a message holds one row or more
        assert [b["gen"] for b in bodies] == sorted(b["gen"] for b in bodies)
    interval = summary["migration"]["interval"]
    assert pairs == {("0", "1"): GENERATIONS // interval, ("1", "0"): GENERATIONS // interval}
    for (src, _), n in pairs.items():
        assert summary["islands"][src]["batches_sent"] == n

    cfg = lg.config
    assert cfg is not None
    fields = json.loads(json.dumps(RunConfig.from_dict(cfg).to_dict()))
    assert fields == {k: cfg[k] for k in fields}  # every RunConfig field, as the run had it
    assert cfg["generations"] == GENERATIONS and cfg["seed"] == summary["seed"]
    assert cfg["algorithm"] == summary["algorithm"] and cfg["settings"] == summary["settings"]
    assert cfg["migration"] == summary["migration"] and cfg["front_every"] == summary["front_every"]
    assert RunConfig.from_dict(cfg).build().problem.name == summary["problem"]
    assert lg.scenario is not None and lg.scenario.text == SCENARIO.read_text()
    assert lg.run == "rec-a"


@pytest.mark.timeout(60)
def test_no_record_writes_no_log(procs, tmp_path):  # noqa: F811
    out = tmp_path / "out"
    p = procs.start(run_args(out, "rec-b", "--generations", "3", "--no-record"), "run")
    assert finish(procs, p) == 0, procs.err(p)[-3000:]
    assert (out / "summary.json").exists() and not list(out.rglob("*.mcap"))
    assert json.loads((out / "summary.json").read_text())["recorder"] is None


@pytest.mark.timeout(120)
def test_sigterm_mid_run_finishes_the_log_and_the_results(procs, tmp_path):  # noqa: F811
    out, e = tmp_path / "out", local_endpoint(free_tcp_port())
    p = procs.start(run_args(out, "rec-c", "--generations", "100000", endpoint=e), "run")
    wait_generation(e, "rec-c", 40, p)
    p.send_signal(signal.SIGTERM)  # to the run only, as `kill PID` would
    assert finish(procs, p) == 130, procs.err(p)[-3000:]
    lg = read_log(out / "bus.mcap", strict=True)
    assert lg.complete and all(lg.crc_checks.values())
    summary = json.loads((out / "summary.json").read_text())
    assert summary["interrupted"] and summary["termination"] == "interrupted: SIGTERM"
    assert summary["recorder"]["messages"] == lg.message_count
    for f in ("front.json", "history.csv", "islands/0/history.csv", "islands/1/front.json"):
        assert (out / f).exists(), f
    ends = [r.message.body for r in lg.records() if r.kind == "events"]
    assert ["terminated", "interrupted: SIGTERM"] in [[b["event"], b["reason"]] for b in ends]
    finals = [r for r in lg.records() if r.kind == "checkpoint"]
    final = [r.message.body["island"] for r in finals if r.message.body["reason"] == "final"]
    assert sorted(final) == ["0", "1"]
    assert summary["generations_done"] >= 40


@pytest.mark.timeout(120)
def test_sigkill_of_the_run_leaves_a_log_that_replay_salvages(procs, tmp_path):  # noqa: F811
    out, e = tmp_path / "out", local_endpoint(free_tcp_port())
    p = procs.start(run_args(out, "rec-d", "--generations", "100000", endpoint=e), "run")
    wait_generation(e, "rec-d", 100, p)
    until_logged(out / "bus.mcap", logged(keys.stats("rec-d", 0)), "statistics in a flushed chunk")
    os.kill(p.pid, signal.SIGKILL)  # the coordinator only: its islands stop by themselves
    assert finish(procs, p) == -signal.SIGKILL  # ... and none is left behind
    path = out / "bus.mcap"
    r = cli("replay", str(path), "--no-plots")
    assert r.returncode == 0, r.stderr
    assert "Traceback" not in r.stderr + r.stdout
    warning = r.stderr.strip().splitlines()
    assert len(warning) == 1 and warning[0].startswith("warning: bus.mcap: ")
    assert "salvaged" in warning[0] and "up to byte" in warning[0]
    assert "INCOMPLETE (salvaged)" in r.stdout
    lg = read_log(path)
    assert lg.salvaged and f"kept {lg.message_count} messages" in warning[0]
    gens = [int(r.message.body["gen"][-1]) for r in lg.records() if r.kind == "stats"]
    assert max(gens) >= 10  # the flushed chunks hold the run's first generations
    strict = cli("replay", str(path), "--strict", "--no-plots")
    assert strict.returncode == 2 and strict.stderr.startswith("error: bus.mcap: ")
    assert len(strict.stderr.strip().splitlines()) == 1


@pytest.mark.timeout(120)
def test_republish_puts_the_same_bytes_on_a_fresh_bus(paper_run, procs, tmp_path):  # noqa: F811
    src = paper_run / "bus.mcap"
    e, copy = local_endpoint(free_tcp_port()), tmp_path / "copy.mcap"
    args = ["record", "--listen", e, "--run", "again", "-o", str(copy), "--no-config"]
    rec = procs.start(args, "record")
    deadline = time.monotonic() + WAIT
    while "recording run again" not in procs.err(rec):  # subscribed
        assert rec.poll() is None and time.monotonic() < deadline, procs.err(rec)
        time.sleep(0.05)
    rep = procs.start(
        ["replay", str(src), "--republish", e, "--run", "again", "--speed", "0",
         "--linger", "20"],
        "republish",
    )  # fmt: skip
    deadline = time.monotonic() + WAIT
    while "end of the recording" not in procs.err(rep):  # the last message went out
        assert rep.poll() is None and time.monotonic() < deadline, procs.err(rep)
        time.sleep(0.05)
    st = status(e, "again")  # the republisher's status, through the recorder's peer
    rep.send_signal(signal.SIGINT)  # ends the linger early, a normal end
    assert finish(procs, rep) == 0, procs.err(rep)
    rec.send_signal(signal.SIGINT)
    assert finish(procs, rec) == 0, procs.err(rec)

    original, again = read_log(src, strict=True), read_log(copy, strict=True)
    want = {rename(t, "rec-a", "again"): v for t, v in by_topic(original).items()}
    got = by_topic(again)
    alive = "archipel/again/alive"
    assert sorted(got) == sorted(want)
    for topic in want:
        if topic != alive:
            assert got[topic] == want[topic], topic  # same messages, same bytes, same order
    changes = [
        (rename(r.liveliness["key"], "rec-a", "again"), r.liveliness["alive"])
        for r in original.records()
        if r.liveliness is not None
    ]
    got_changes = [(r.liveliness["key"], r.liveliness["alive"]) for r in again.records()
                   if r.liveliness is not None]  # fmt: skip
    assert Counter(got_changes) - Counter(changes) == Counter(
        {(k, False): 1 for k in {k for k, a in changes if a} - {k for k, a in changes if not a}}
    )  # ... plus the undeclares of the tokens the recording left alive
    assert not Counter(changes) - Counter(got_changes)

    summary = json.loads((paper_run / "summary.json").read_text())
    assert st is not None and st["state"] == "finished"
    assert {i["id"]: i["gen"] for i in st["islands"]} == {"0": GENERATIONS, "1": GENERATIONS}
    assert st["archive"]["size"] == summary["archive"]["size"]
    assert st["archive"]["hv"] == pytest.approx(summary["archive"]["hv"], abs=1e-12)
    assert st["termination"]["reason"] == summary["termination"]
    assert st["replay"]["messages"] == st["replay"]["total"] == original.message_count


@pytest.mark.timeout(120)
def test_ctl_watch_follows_a_republished_run_at_a_quarter_of_its_pace(paper_run, procs):  # noqa: F811
    src, e = paper_run / "bus.mcap", local_endpoint(free_tcp_port())
    rep = procs.start(
        ["replay", str(src), "--republish-listen", e, "--speed", str(SPEED), "--linger", "30"],
        "republish",
    )
    watch = procs.start(
        ["ctl", "--connect", e, "--run", "rec-a", "--timeout", "30", "watch", "--json",
         "--interval", "0.2"],
        "watch",
    )  # fmt: skip
    assert finish(procs, watch) == 0, procs.err(watch)  # watch ends on "finished"
    seen = [json.loads(line) for line in procs.out(watch).splitlines()]
    states = [s["state"] for s in seen]
    assert states[-1] == "finished" and states[0] != "finished", states  # seen before the end
    last = seen[-1]
    assert last["problem"] == "uav:paper" and last["generations"] == GENERATIONS
    assert all(i["gen"] == GENERATIONS and i["state"] == "finished" for i in last["islands"])
    assert [s["elapsed_s"] for s in seen] == sorted(s["elapsed_s"] for s in seen)
    second = cli("replay", str(src), "--republish", e)  # the same run again: refused
    assert second.returncode == 2 and "is live on this bus" in second.stderr
    assert "Traceback" not in second.stderr
    stop = cli("ctl", "--connect", e, "--run", "rec-a", "stop")
    assert stop.returncode == 2 and "replay" in stop.stderr
    rep.send_signal(signal.SIGINT)  # ends the linger early, a normal end
    assert finish(procs, rep) == 0, procs.err(rep)
    duration = read_log(src).end_time - read_log(src).start_time
    took = float(procs.err(rep).rsplit(" in ", 1)[1].split()[0])
    assert took >= 0.9 * duration / 1e9 / SPEED  # paced, not as fast as possible


def test_replay_status_has_the_coordinators_shape_and_figures(paper_run):
    lg = read_log(paper_run / "bus.mcap", strict=True)
    rs = ReplayStatus(lg.config)
    t0 = lg.start_time
    for r in lg.records():
        rs.add(r, (r.log_time - t0) / 1e9)
    st = rs.snapshot(1.0, finished=True)
    state = RunState(CoordinatorOptions("shape", RunConfig.from_dict(lg.config)), 0.0)
    state.islands["0"] = IslandRecord("0", joined_at=0.0)
    live = state.status_view(0.0, {})
    assert set(live) <= set(st) and set(st) - set(live) == {"replay"}
    assert set(live["islands"][0]) == set(st["islands"][0])
    for k in ("archive", "topology", "termination", "dropped"):
        assert set(live[k]) == set(st[k]), k
    summary = json.loads((paper_run / "summary.json").read_text())
    contrib = st["archive"]["contributors"]  # every member traced to an island's front
    assert set(contrib) <= {"0", "1"} and sum(contrib.values()) == summary["archive"]["size"]
    for i in st["islands"]:
        want = summary["islands"][i["id"]]
        assert (i["batches_out"], i["batches_in"]) == (want["batches_sent"],
                                                       want["batches_consumed"])  # fmt: skip
        assert not i["alive"] and i["state"] == want["state"] == "finished"
    assert st["topology"]["kind"] == summary["migration"]["topology"]


@pytest.mark.timeout(60)
def test_replay_of_a_truncated_or_corrupted_file_says_so_in_one_line(paper_run, tmp_path):
    src = paper_run / "bus.mcap"
    data = src.read_bytes()
    with src.open("rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    assert len(chunks) >= 3
    c = chunks[len(chunks) // 2]
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: c.chunk_start_offset + c.chunk_length // 2])
    bad = bytearray(data)
    bad[c.chunk_start_offset + c.chunk_length - 100] ^= 0xFF  # inside the compressed records
    flipped = tmp_path / "flipped.mcap"
    flipped.write_bytes(bytes(bad))
    for path, why in ((cut, "truncated"), (flipped, f"chunk at byte {c.chunk_start_offset}")):
        r = cli("replay", str(path), "--no-plots")
        assert r.returncode == 0, r.stderr
        assert "Traceback" not in r.stdout + r.stderr
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith(f"warning: {path.name}: "), lines
        assert why in lines[0] and "salvaged" in lines[0]
        assert "INCOMPLETE (salvaged)" in r.stdout
        strict = cli("replay", str(path), "--strict", "--republish", "tcp/127.0.0.1:1")
        assert strict.returncode == 2 and "Traceback" not in strict.stderr
        assert strict.stderr.startswith(f"error: {path.name}: ")
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file")
    r = cli("replay", str(junk), "--republish", "tcp/127.0.0.1:1")
    assert r.returncode == 2 and r.stderr == "error: junk.mcap: not an MCAP file (bad magic)\n"
