"""Nothing computed is lost to the disk: a real tmpfs that fills up during a run, one too
small for the run, a read-only one, an output path under a file. Results are written whole
or not at all, to a named fallback folder when --out fails; a recorder that runs out of
space stops at its last whole chunk and the exit code says the log is incomplete."""

from __future__ import annotations

import json
import os
import re
import signal
import time
from pathlib import Path

import numpy as np
import pytest
from support.processes import Procs, archipel, finish
from support.runs import DTLZ, load_front
from support.tmpfs import fill, tmpfs

from archipel.coordinator.archive import dominated_or_equal
from archipel.shared import results
from archipel.shared.bus.session import free_tcp_port, local_endpoint
from archipel.shared.log.reader import read_log
from archipel.shared.moea.population import Population
from archipel.shared.problems.dtlz import DTLZ2

EXIT_RESULTS_ELSEWHERE = 5  # docs/commands.md
EXIT_LOG_INCOMPLETE = 6


def _leftovers(folder: Path) -> list[Path]:
    """Temporary files an atomic write would have left behind."""
    return [p for p in folder.rglob(".*") if ".tmp" in p.name]


@pytest.mark.timeout(420)
def test_a_disk_that_fills_up_during_a_run_leaves_the_merged_front_in_a_named_fallback_folder(
    procs: Procs, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    e, run = local_endpoint(free_tcp_port()), "full"
    system_tmp = tmp_path / "system-tmp"  # the processes' temporary folder: pytest's to clean
    system_tmp.mkdir()
    monkeypatch.setenv("TMPDIR", str(system_tmp))
    with tmpfs(tmp_path / "disk", "10m") as disk:  # room for the expected 7.5 MB, then filled
        out = disk / "out"
        args = ["coordinator", *DTLZ, "--listen", e, "--run", run, "--islands", "1"]
        args += ["--generations", "300", "--population", "20", "--archive-size", "100000"]
        args += ["--out", str(out), "--quiet"]  # an archive that never truncates
        c = procs.start(args, "coordinator")
        deadline = time.monotonic() + 120
        while not (out / "bus.mcap").exists():  # the coordinator is up, recording
            assert c.poll() is None and time.monotonic() < deadline, procs.output(c)
            time.sleep(0.05)
        assert fill(disk) > 0
        isl = procs.start(["island", "--connect", e, "--run", run], "island")
        assert finish(procs, isl, timeout=300) == 0, procs.output(isl)
        code = finish(procs, c, timeout=120)
        said = procs.output(c)
        assert code == EXIT_RESULTS_ELSEWHERE, said
        assert "Traceback" not in said
        moved = [ln for ln in said.splitlines() if "the results are in" in ln]
        assert len(moved) == 1 and f"writing the results to {out}/ failed" in moved[0], said
        assert "No space left on device" in moved[0]
        m = re.search(r"the results are in (\S+)/ instead", moved[0])
        assert m is not None
        fallback = Path(m.group(1))
        assert fallback.parent == system_tmp and fallback.is_dir()
        assert any("the log" in ln and "is incomplete" in ln for ln in said.splitlines()), said

        summary = json.loads((fallback / "summary.json").read_text())
        assert summary["termination"].startswith("generations"), summary["termination"]
        merged = load_front(fallback / "front.json")
        with (fallback / "front.csv").open() as fh:
            assert sum(1 for _ in fh) - 1 == len(merged) == summary["front_size"] > 0
        # the merged front holds (or dominates) the island's last front
        island = load_front(fallback / "islands" / "0" / "front.json")
        assert len(island) > 0 and dominated_or_equal(island, merged)
        assert summary["islands"]["0"]["generations"] == 300

        # the log on the full disk is readable up to where it stopped; nothing half-written
        log = read_log(out / "bus.mcap")
        assert log.salvaged and not log.complete
        assert not _leftovers(out)
        front_csv = out / "front.csv"
        if front_csv.exists():  # written whole before the disk was found full, or not at all
            assert front_csv.read_text() == (fallback / "front.csv").read_text()


@pytest.mark.timeout(120)
def test_a_run_too_big_for_the_free_space_is_refused_before_it_starts(tmp_path: Path) -> None:
    with tmpfs(tmp_path / "disk", "8m") as disk:  # the results' summary.html takes 5 MB
        out = disk / "out"
        r = archipel("run", *DTLZ, "--islands", "2", "--generations", "5000", "--out", str(out))
        assert r.returncode == 2, r.stderr
        assert r.stderr.count("\n") == 1 and r.stderr.startswith(f"error: --out {out}: "), r.stderr
        assert "free, the run is expected to write about" in r.stderr
        assert "2 islands x 5000 generations" in r.stderr and "--no-record" in r.stderr
        assert not (out / "bus.mcap").exists() and r.stdout == ""
        # without the log it fits
        r = archipel("run", *DTLZ, "--islands", "1", "--generations", "20", "--no-record",
                     "--out", str(out), "--quiet")  # fmt: skip
        assert r.returncode == 0, r.stderr
        assert (out / "front.csv").exists() and not (out / "bus.mcap").exists()


def test_the_log_rate_is_warned_of_when_it_would_fill_the_disk_within_the_wall_time():
    from archipel.shared.disk_need import log_rate_warning

    paper = {"dims": (294, 4, 5), "front_every": 10, "checkpoint_every": 50, "migration": {}}
    kw = {"islands": 2, "population": 100, "cores": 2, **paper}
    said = log_rate_warning(**kw, wall_time=3600, free=10**10)
    assert said is not None and "fill the 10.0 GB free in 10" in said
    assert "within the --wall-time of 3600 s" in said and "--no-record skips it" in said
    assert log_rate_warning(**kw, wall_time=60, free=10**10) is None  # it fits
    assert "if it runs that long" in (log_rate_warning(**kw, wall_time=None, free=10**10) or "")
    one_core = log_rate_warning(**{**kw, "cores": 1}, wall_time=3600, free=10**10) or ""
    assert "150 generations/s over 2 islands" in one_core  # the islands share one core


@pytest.mark.timeout(180)
def test_a_wall_time_run_whose_log_would_fill_the_disk_is_warned_at_start(
    procs: Procs, tmp_path: Path
) -> None:
    with tmpfs(tmp_path / "disk", "16m") as disk:  # room for the results (10.2 MB), not the log
        args = ["run", "paper", "--islands", "1", "--wall-time", "600", "-o", str(disk / "out")]
        p = procs.start([*args, "-q"], "run")
        deadline = time.monotonic() + 120
        while "warning" not in procs.err(p) and p.poll() is None and time.monotonic() < deadline:
            time.sleep(0.1)
        if p.poll() is None:  # a refused run has ended already; its stderr says why
            os.kill(p.pid, signal.SIGINT)
        finish(procs, p)
        first = procs.err(p).splitlines()[0]
        assert first.startswith("warning: the bus log may grow at up to"), procs.err(p)
        assert "within the --wall-time of 600 s" in first


@pytest.mark.timeout(120)
def test_a_read_only_out_with_no_record_is_refused_before_the_run_starts(tmp_path: Path) -> None:
    with tmpfs(tmp_path / "ro", "1m", read_only=True) as ro:
        t0 = time.monotonic()
        r = archipel("run", *DTLZ, "--islands", "1", "--generations", "100000", "--no-record",
                     "--out", str(ro))  # fmt: skip
        assert r.returncode == 2, r.stderr
        assert r.stderr == f"error: --out {ro}: not writable (Read-only file system)\n"
        assert r.stdout == "" and time.monotonic() - t0 < 60
        r = archipel("solve", *DTLZ, "--generations", "5", "--out", str(ro / "sub"))
        assert r.returncode == 2 and "--out" in r.stderr and "Read-only" in r.stderr, r.stderr


def test_an_out_under_a_file_is_blamed_on_the_out_path(tmp_path: Path) -> None:
    (tmp_path / "file").write_text("x")
    out = tmp_path / "file" / "sub"
    for command in (["run", "--islands", "1"], ["coordinator", "--run", "r", "--listen",
                    local_endpoint(free_tcp_port())], ["solve"]):  # fmt: skip
        r = archipel(*command, *DTLZ, "--generations", "5", "--out", str(out))
        assert r.returncode == 2, r.stderr
        assert r.stderr.startswith(f"error: --out {out}: cannot create the folder"), r.stderr
        assert "Not a directory" in r.stderr and "--listen" not in r.stderr
        assert "Traceback" not in r.stderr


def test_result_files_are_written_whole_or_not_at_all_on_a_full_disk(tmp_path: Path) -> None:
    problem = DTLZ2(n_obj=4)
    rng = np.random.default_rng(1)
    X = rng.random((500, problem.n_var))
    F = rng.random((500, 4))
    pop = Population(X, F, np.zeros((500, 0)), np.zeros(500))
    with tmpfs(tmp_path / "disk", "1m") as disk:
        results.write_front(disk, problem, pop.take(np.arange(5)))
        small = (disk / "front.csv").read_text()
        fill(disk)
        with pytest.raises(OSError, match="No space left"):
            results.write_front(disk, problem, pop)  # about 200 KB: does not fit
        assert (disk / "front.csv").read_text() == small  # the earlier file, whole
        assert not _leftovers(disk)


@pytest.mark.timeout(420)
def test_a_recorder_that_runs_out_of_space_stops_cleanly_and_exits_with_log_incomplete(
    procs: Procs, tmp_path: Path
) -> None:
    e, run = local_endpoint(free_tcp_port()), "rec"
    args = ["coordinator", *DTLZ, "--listen", e, "--run", run, "--islands", "1", "--no-record"]
    c = procs.start([*args, "--generations", "200", "--out", str(tmp_path / "out"), "--quiet"])
    with tmpfs(tmp_path / "disk", "1m") as disk:
        log = disk / "rec.mcap"
        rec = procs.start(["record", "--connect", e, "--run", run, "-o", str(log), "--quiet",
                           "--timeout", "120"])  # fmt: skip
        deadline = time.monotonic() + 120
        while not log.exists() or log.stat().st_size == 0:  # the header is written
            assert rec.poll() is None and time.monotonic() < deadline, procs.output(rec)
            time.sleep(0.05)
        fill(disk)
        isl = procs.start(["island", "--connect", e, "--run", run], "island")
        assert finish(procs, isl, timeout=300) == 0, procs.output(isl)
        assert finish(procs, c, timeout=120) == 0, procs.output(c)
        os.killpg(rec.pid, signal.SIGINT)
        assert finish(procs, rec, timeout=60) == EXIT_LOG_INCOMPLETE, procs.output(rec)
        said = procs.err(rec)
        assert "Traceback" not in said
        assert f"error: the log {log} is incomplete: recording stopped after" in said, said
        assert "No space left on device" in said and "readable up to there" in said
        got = read_log(log)  # cut back to its last whole chunk: read without a complaint
        assert got.salvaged and not got.complete
        assert "truncated" not in (got.note or "") and "corrupt" not in (got.note or "")
