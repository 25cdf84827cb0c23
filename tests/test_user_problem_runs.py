"""A user's problem module, in a folder on PYTHONPATH, through every command: `solve`,
`run` with migration and a log, `replay --verify`, `coordinator --resume`, and islands whose
host cannot rebuild the problem. Real processes, real zenoh sessions on loopback; the
``procs`` fixture kills and reaps every process group at teardown."""

from __future__ import annotations

import csv
import json
import os
import re
import signal
import time

import pytest
from support.processes import Watch, archipel, finish
from support.runs import events, gens, logged, until_logged
from support.user_problem import MODULE, SOURCE, write_module

from archipel.shared.bus import keys
from archipel.shared.bus.session import free_tcp_port, local_endpoint
from archipel.shared.log.reader import read_log

pytestmark = pytest.mark.slow
REF = f"{MODULE}:Mine"


@pytest.fixture
def on_path(tmp_path, monkeypatch):
    """The user module in tmp/mods, on the PYTHONPATH every process started inherits."""
    folder = tmp_path / "mods"
    write_module(folder)
    monkeypatch.setenv("PYTHONPATH", str(folder))
    return folder


def header(path) -> list[str]:
    with path.open() as fh:
        return next(csv.reader(fh))


def test_the_options_of_a_user_problem_are_checked(on_path):
    r = archipel("solve", "paper", "--problem", REF)
    assert r.returncode == 2 and r.stderr.strip() == (
        f"error: give either a SCENARIO or --problem {REF} (a problem of your own), not both"
    )
    r = archipel("solve", "--problem", REF, "--algorithm", "dsnsga3")
    assert r.returncode == 2 and "--algorithm dsnsga3 needs a problem with variable blocks" in (
        r.stderr
    )
    assert len(r.stderr.strip().splitlines()) == 1
    r = archipel("solve", "--problem", REF, "--problem-arg", "colour")
    assert r.returncode == 2 and "'colour' is not KEY=VALUE" in r.stderr
    r = archipel("solve", "--problem", "dtlz2", "--problem-arg", "n=3")
    assert r.returncode == 2 and "--problem-arg applies to --problem MODULE:ATTR only" in r.stderr


@pytest.mark.timeout(300)
def test_solve_run_and_replay_verify_a_user_problem(procs, tmp_path, on_path, monkeypatch):
    solve_out = tmp_path / "solve"
    p = procs.start(
        ["solve", "--problem", REF, "--problem-arg", "n_var=5", "--problem-arg", "scale=2.5"]
        + ["--population", "24", "--generations", "20", "--out", str(solve_out), "--quiet"],
        "solve",
    )
    assert finish(procs, p) == 0, procs.output(p)
    assert header(solve_out / "front.csv") == [
        *("cost", "weight", "range", "cv", "feasible"),
        *(f"v{i}" for i in range(5)),
    ]
    summary = json.loads((solve_out / "summary.json").read_text())
    assert summary["algorithm"] == "nsga3" and summary["problem"] == "mine"
    assert summary["hypervolume_box"]["source"] == "generation 0"
    assert "hypervolume box taken from generation 0: ideal (" in procs.out(p)
    assert "range maximised" in (solve_out / "summary.txt").read_text()
    front = list(csv.DictReader((solve_out / "front.csv").open()))
    best = {b["best_for"]: b for b in json.loads((solve_out / "best.json").read_text())}
    # the maximised objective is reported with its sign: the best range is the largest
    assert best["range"]["objectives"]["range"] == max(float(r["range"]) for r in front)

    out, e = tmp_path / "run", local_endpoint(free_tcp_port())
    args = ["run", "--problem", REF, "--islands", "3", "--population", "20"]
    args += ["--generations", "40", "--migration-interval", "5", "--migration-size", "3"]
    p = procs.start([*args, "--listen", e, "--out", str(out), "--quiet"], "run")
    assert finish(procs, p) == 0, procs.output(p)
    summary = json.loads((out / "summary.json").read_text())
    assert {i: s["state"] for i, s in summary["islands"].items()} == dict.fromkeys(
        "012", "finished"
    )
    assert summary["hypervolume_box"]["source"] == "generation 0"
    log = read_log(out / "bus.mcap")
    assert log.config["problem"]["kind"] == "python"
    assert log.config["problem"]["hv_box"]["ideal"] == summary["hypervolume_box"]["ideal"]
    kinds = [r.message.kind for r in log.records() if r.message]
    assert kinds.count("migrants") >= 3 * 7  # every island emigrated at gens 5..35
    assert header(out / "front.csv")[:3] == ["cost", "weight", "range"]

    r = archipel("replay", "--verify", str(out / "bus.mcap"), timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "every island re-executed bit for bit" in r.stdout

    monkeypatch.delenv("PYTHONPATH")  # a host without the module says so in one line
    r = archipel("replay", "--verify", str(out / "bus.mcap"))
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert f"problem module '{MODULE}' is not importable here" in r.stderr
    r = archipel("replay", str(out / "bus.mcap"), "--out", str(tmp_path / "replayed"))
    assert r.returncode == 0, r.stderr  # reading needs no module: the box is in the log
    assert "(box from config)" in r.stdout, r.stdout


@pytest.mark.timeout(300)
def test_islands_that_cannot_rebuild_the_problem_are_refused(procs, tmp_path, monkeypatch):
    good = tmp_path / "mods"
    write_module(good)
    changed = write_module(tmp_path / "changed", SOURCE.replace("0.1 - X", "0.2 - X")).parent
    e, run, out = local_endpoint(free_tcp_port()), "ru", tmp_path / "out"
    monkeypatch.setenv("PYTHONPATH", str(good))
    coord = ["coordinator", "--problem", REF, "--listen", e, "--run", run, "--islands", "1"]
    c = procs.start([*coord, "--generations", "30", "--out", str(out), "--quiet"], "coordinator")
    Watch(procs, e, run).until(lambda s: s.get("state") is not None, "the coordinator's status")

    monkeypatch.delenv("PYTHONPATH")
    r = archipel("island", "--connect", e, "--run", run, timeout=180)
    assert r.returncode == 2, r.stderr
    assert r.stderr == (
        f"error: this island cannot join run '{run}': problem module '{MODULE}' is not "
        f"importable here (No module named '{MODULE}'); install it or put it on PYTHONPATH\n"
    )
    monkeypatch.setenv("PYTHONPATH", str(changed))
    r = archipel("island", "--connect", e, "--run", run, "--id", "7", timeout=180)
    assert r.returncode == 2, r.stderr
    assert re.fullmatch(
        rf"error: island 7 cannot join run '{run}': problem module '{MODULE}' differs from "
        r"the coordinator's \(fingerprint [0-9a-f]{12}\.\.\. here, [0-9a-f]{12}\.\.\. in the "
        r"run\)\n",
        r.stderr,
    ), r.stderr

    monkeypatch.setenv("PYTHONPATH", str(good))  # the run goes on with an island that can
    i = procs.start(["island", "--connect", e, "--run", run, "--quiet"], "island")
    assert finish(procs, i) == 0, procs.output(i)
    assert finish(procs, c) == 0, procs.output(c)
    summary = json.loads((out / "summary.json").read_text())
    assert list(summary["islands"]) == ["0"] and summary["islands"]["0"]["generations"] == 30
    assert [ev["event"] for ev in events(out)].count("joined") == 1


@pytest.mark.timeout(300)
def test_a_killed_coordinator_of_a_user_problem_resumes(procs, tmp_path, on_path):
    e, run, out, limit = local_endpoint(free_tcp_port()), "rr", tmp_path / "out", 4000
    coord = ["coordinator", "--problem", REF, "--listen", e, "--run", run, "--islands", "1"]
    coord += ["--population", "16", "--generations", str(limit), "--out", str(out)]
    c1 = procs.start([*coord, "--quiet"], "coordinator")
    isl = procs.start(["island", "--connect", e, "--run", run, "--id", "0", "--quiet"], "island")
    w = Watch(procs, e, run)
    w.until(lambda s: gens(s).get("0", 0) >= 100, "island 0 at generation 100")
    seen = logged(keys.front(run, 0), keys.stats(run, 0))
    until_logged(out / "bus.mcap", seen, "island 0's statistics in a flushed chunk")
    os.killpg(c1.pid, signal.SIGKILL)
    c1.wait(timeout=10)
    time.sleep(1.0)  # the island sees its coordinator gone and evolves on
    box = read_log(out / "bus.mcap").config["problem"]["hv_box"]

    resume = ["coordinator", "--resume", str(out / "bus.mcap"), "--listen", e]
    c2 = procs.start([*resume, "--rejoin-wait", "60", "--quiet"], "resumed")
    assert finish(procs, isl) == 0, procs.output(isl)
    assert finish(procs, c2) == 0, procs.output(c2)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["termination"].startswith("generations"), summary["termination"]
    assert summary["islands"]["0"]["generations"] == limit
    assert summary["hypervolume_box"]["ideal"] == box["ideal"]
    assert summary["hypervolume_box"]["source"] == "generation 0"
    assert ("joined", "0", "rejoined") in [
        (v["event"], v["island"], v["reason"]) for v in events(out)
    ]
    assert header(out / "front.csv")[:3] == ["cost", "weight", "range"]


@pytest.mark.timeout(300)
def test_experiment_compare_runs_each_algorithm_on_every_seed_reproducibly(tmp_path, on_path):
    args = ["experiment", "compare", "--problem", REF, "--problem-arg", "n_var=4"]
    args += ["--algorithms", "nsga3,rvea", "--runs", "3", "--generations", "8"]
    args += ["--population", "16", "--quiet"]
    r = archipel(*args, "--out", str(tmp_path / "a"), timeout=300)
    assert r.returncode == 0, r.stderr
    runs = list(csv.DictReader((tmp_path / "a" / "runs.csv").open()))
    assert [(x["algorithm"], x["seed"]) for x in runs] == [
        (a, s) for a in ("nsga3", "rvea") for s in ("1", "2", "3")
    ]
    assert all(0 < float(x["hv"]) <= 1 for x in runs)
    res = json.loads((tmp_path / "a" / "results.json").read_text())
    hv = [float(x["hv"]) for x in runs if x["algorithm"] == "nsga3"]
    assert res["hypervolume"]["nsga3"]["mean"] == pytest.approx(sum(hv) / 3)
    assert res["hypervolume_box"]["source"] == "generation 0"
    assert "hypervolume box taken from generation 0" in r.stdout
    r2 = archipel(*args, "--out", str(tmp_path / "b"), timeout=300)
    assert r2.returncode == 0, r2.stderr
    for f in ("runs.csv", "results.json", "report.md"):
        assert (tmp_path / "a" / f).read_bytes() == (tmp_path / "b" / f).read_bytes(), f
    r = archipel("experiment", "compare", "--problem", REF, "--algorithms", "nsga3,dsnsga3")
    assert r.returncode == 2 and "--algorithm dsnsga3 needs a problem" in r.stderr


CHILD_REFUSES = """
import multiprocessing
import numpy as np

if multiprocessing.parent_process() is not None:  # a spawned island cannot load it
    raise ImportError("not in a child process")


class P:
    n_var, n_obj, xl, xu = 4, 2, 0.0, 1.0

    def evaluate(self, X):
        return np.stack([X.sum(1), (1 - X).sum(1)], 1)
"""


@pytest.mark.timeout(300)
def test_spawned_islands_that_cannot_rebuild_the_problem_end_the_run_cleanly(
    procs, tmp_path, monkeypatch
):
    (tmp_path / "child_refuses.py").write_text(CHILD_REFUSES)
    monkeypatch.setenv("PYTHONPATH", str(tmp_path))
    out = tmp_path / "out"
    args = ["run", "--problem", "child_refuses:P", "--islands", "2", "--generations", "20"]
    p = procs.start([*args, "--out", str(out), "--quiet"], "run")
    assert finish(procs, p) == 1, procs.output(p)
    lines = procs.err(p).strip().splitlines()
    assert "Traceback" not in procs.output(p)
    refusals = sorted(ln for ln in lines if "cannot join" in ln)
    assert refusals == [
        f"error: island {i} cannot join run 'P-s1': problem module 'child_refuses' is not "
        "importable here (not in a child process); install it or put it on PYTHONPATH"
        for i in (0, 1)
    ], lines
