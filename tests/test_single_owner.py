"""One coordinator, one id, one run per folder: a second coordinator of a live run (also
through --resume) and a second island of a live id are refused on the bus; a second run into
a folder in use, and any run into a finished run's folder without --force, are refused on
the disk. Real processes on a real router or listener."""

from __future__ import annotations

import json
import os
import signal
import time
from pathlib import Path

import pytest
from support.processes import Procs, Watch, archipel, finish
from support.runs import DTLZ, gens

from archipel.shared.bus.session import free_tcp_port, local_endpoint
from archipel.shared.log.reader import read_log
from archipel.shared.out_folder import LOCK_NAME

SMALL = [*DTLZ, "--population", "20", "--quiet"]


def _wait_for(path: Path, procs: Procs, p, timeout: float = 120) -> None:
    """Until ``path`` exists; fails if ``p`` ends first."""
    deadline = time.monotonic() + timeout
    while not path.exists():
        assert p.poll() is None and time.monotonic() < deadline, procs.output(p)
        time.sleep(0.05)


@pytest.mark.timeout(360)
def test_a_second_coordinator_of_a_live_run_is_refused_and_the_first_finishes(
    procs: Procs, tmp_path: Path
) -> None:
    router = local_endpoint(free_tcp_port())
    r = procs.start(["router", "--listen", router], "router")
    deadline = time.monotonic() + 60
    while "listening on" not in procs.output(r):
        assert r.poll() is None and time.monotonic() < deadline, procs.output(r)
        time.sleep(0.05)
    on_router = ["--mode", "client", "--connect", router]
    first = ["coordinator", *SMALL, "--run", "twin", *on_router, "--islands", "1"]
    c1 = procs.start([*first, "--generations", "200", "--out", str(tmp_path / "a")], "first")
    w = Watch(procs, router, "twin")
    w.until(lambda s: s.get("state") is not None, "the first coordinator's status")
    _wait_for(tmp_path / "a" / "bus.mcap", procs, c1)

    second = ["coordinator", *SMALL, "--run", "twin", *on_router, "--islands", "1"]
    r2 = archipel(*second, "--generations", "50", "--out", str(tmp_path / "b"))
    assert r2.returncode == 2, r2.stderr
    assert r2.stderr == (
        f"error: run 'twin' already has a live coordinator on {router} (its alive/coordinator "
        "token is on the bus); stop it first, or give this run another --run\n"
    )
    assert not (tmp_path / "b" / "bus.mcap").exists()  # refused before recording anything
    r3 = archipel("coordinator", "--resume", str(tmp_path / "a" / "bus.mcap"), *on_router,
                  "--out", str(tmp_path / "c"), "--quiet")  # fmt: skip
    assert r3.returncode == 2, r3.stderr
    assert "run 'twin' already has a live coordinator" in r3.stderr, r3.stderr
    assert "--resume continues a run whose coordinator is gone" in r3.stderr
    assert r3.stderr.count("\n") == 1 and "Traceback" not in r3.stderr

    isl = procs.start(["island", *on_router, "--run", "twin"], "island")
    assert finish(procs, isl, timeout=240) == 0, procs.output(isl)
    assert finish(procs, c1, timeout=120) == 0, procs.output(c1)
    summary = json.loads((tmp_path / "a" / "summary.json").read_text())
    assert summary["islands"]["0"]["state"] == "finished"
    assert summary["islands"]["0"]["generations"] == 200


@pytest.mark.timeout(360)
def test_a_second_island_of_a_live_id_is_refused_and_a_dead_ones_id_can_come_back(
    procs: Procs, tmp_path: Path
) -> None:
    e, run = local_endpoint(free_tcp_port()), "dup"
    args = ["coordinator", *SMALL, "--listen", e, "--run", run, "--islands", "2"]
    c = procs.start([*args, "--generations", "100", "--out", str(tmp_path / "out")], "coord")
    i0 = procs.start(["island", "--connect", e, "--run", run, "--id", "0"], "island0")
    w = Watch(procs, e, run)
    w.until(lambda s: w.islands().get("0", {}).get("alive"), "island 0 alive")  # held paused

    r = archipel("island", "--connect", e, "--run", run, "--id", "0")
    assert r.returncode == 2, r.stderr
    assert r.stderr == (
        f"error: island 0 of run 'dup' is already running on {e} (its liveliness token is on "
        "the bus); give another --id, or none for a new one\n"
    )
    assert w.islands()["0"]["alive"]

    os.killpg(i0.pid, signal.SIGKILL)
    w.until(lambda s: not w.islands().get("0", {}).get("alive"), "island 0 gone")
    again = procs.start(["island", "--connect", e, "--run", run, "--id", "0"], "island0b")
    i1 = procs.start(["island", "--connect", e, "--run", run, "--id", "1"], "island1")
    for p in (again, i1):
        assert finish(procs, p, timeout=240) == 0, procs.output(p)
    assert finish(procs, c, timeout=120) == 0, procs.output(c)
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert {i: summary["islands"][i]["generations"] for i in ("0", "1")} == {"0": 100, "1": 100}


@pytest.mark.timeout(360)
def test_one_run_per_folder_and_a_finished_folder_kept_without_force(
    procs: Procs, tmp_path: Path
) -> None:
    e, out = local_endpoint(free_tcp_port()), tmp_path / "out"
    run_a = ["run", *SMALL, "--islands", "1", "--listen", e, "--run", "a", "--out", str(out)]
    a = procs.start([*run_a, "--generations", "100000"], "a")
    w = Watch(procs, e, "a")
    w.until(lambda s: sum(gens(s).values()) > 20, "run a under way")
    assert (out / LOCK_NAME).read_text().strip() == str(a.pid)

    run_b = ["run", *SMALL, "--islands", "1", "--run", "b", "--out", str(out), "--generations"]
    r = archipel(*run_b, "10")
    assert r.returncode == 2, r.stderr
    assert r.stderr == (
        f"error: --out {out}: in use by another run (pid {a.pid} holds {LOCK_NAME}); wait for "
        "it to end or choose another folder\n"
    )
    r = archipel(*run_b, "10", "--force")  # --force does not take a folder in use
    assert r.returncode == 2 and "in use by another run" in r.stderr, r.stderr

    assert archipel("ctl", "--connect", e, "--run", "a", "stop").returncode == 0
    assert finish(procs, a, timeout=120) == 0, procs.output(a)
    assert not (out / LOCK_NAME).exists()
    assert read_log(out / "bus.mcap").complete  # run a's log, not mixed with another's
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
    assert json.loads(before["summary.json"])["run"] == "a"

    r = archipel(*run_b, "10")
    assert r.returncode == 2, r.stderr
    assert r.stderr == (
        f"error: --out {out}: holds a finished run (summary.json, summary.txt, bus.mcap); "
        "--force overwrites it, or choose another folder\n"
    )
    assert {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()} == before
    r = archipel("solve", *DTLZ, "--generations", "3", "--out", str(out), "--quiet")
    assert r.returncode == 2 and "holds a finished run" in r.stderr, r.stderr

    r = archipel(*run_b, "10", "--force")
    assert r.returncode == 0, r.stderr
    assert json.loads((out / "summary.json").read_text())["run"] == "b"
    assert read_log(out / "bus.mcap").complete
