"""The status line of a run explains itself: the share done and the time left, words for
islands that no longer run, an average rate at the end; `archipel island` says which run and
coordinator it reached, which ids its islands got, and shows the same line (-q: only its
last line)."""

from __future__ import annotations

import re
import time

import pytest
from support.processes import WAIT, Watch, ctl, finish
from support.runs import DTLZ

from archipel.cli.ctl import island_state
from archipel.coordinator.progress import RunLine, done_share
from archipel.coordinator.termination import TerminationRules
from archipel.shared.bus.session import free_tcp_port, local_endpoint


def _row(i: str, gen: int | None, alive: bool = True, state: str = "running", **kw) -> dict:
    row = {"id": i, "gen": gen, "alive": alive, "state": state, "evaluations": 100 * (gen or 0)}
    return {**row, "evals_per_s": 500.0, "paused": False, **kw}


def _status(state: str, *rows: dict, generations: int = 100) -> dict:
    return {"state": state, "islands": list(rows), "generations": generations, "expected": 2,
            "archive": {"size": 7, "hv": 0.25}}  # fmt: skip


def test_the_share_done_is_the_first_rule_to_fire():
    st = _status("running", _row("0", 40), _row("1", 30))
    assert done_share(st, None, 5.0) == pytest.approx(0.3)  # every island must reach 100
    rules = TerminationRules(generations=100, evaluations=14_000, wall_time=10.0)
    assert done_share(st, rules, 2.0) == pytest.approx(0.5)  # 7000 of 14000 evaluations
    assert done_share(st, rules, 9.0) == pytest.approx(0.9)  # the wall time fires first
    assert done_share(_status("running", generations=None), TerminationRules(), 1.0) is None


def test_the_line_gives_the_time_left_words_for_islands_done_and_the_average_rate():
    line = RunLine()
    assert line(_status("waiting"), 1.0) == "   1.0s waiting  for islands: 0 of 2 joined"
    first = line(_status("running", _row("0", 10), _row("1", 10)), 2.0)
    assert " 10%" in first and "eta" not in first and "(1.0k/s)" in first
    later = line(_status("running", _row("0", 30), _row("1", 30)), 6.0)
    assert " 30%" in later and later.endswith("eta 14s")  # 20% in 4 s: 70% in 14 s
    end = line(
        _status("finished", _row("0", 100, False, "finished"), _row("1", 80, False, "failed")),
        11.0,
    )
    assert "gen 0:100 finished 1:80 failed" in end and "+" not in end
    assert "(avg 2.0k/s)" in end and "0.0k/s" not in end  # 18000 evaluations in 9 s run
    assert "%" not in end and "eta" not in end


def test_a_paused_island_of_a_waiting_run_shows_the_runs_word():
    paused = _row("0", 0, paused=True)
    assert island_state(paused, "waiting") == "waiting"
    assert island_state(paused, "running") == "paused"
    assert island_state(_row("0", 3), "running") == "running"
    assert island_state(_row("0", 3, False, "finished", paused=True), "running") == "finished"


@pytest.mark.slow
@pytest.mark.timeout(600)
@pytest.mark.parametrize("quiet", [False, True])
def test_island_names_run_coordinator_ids_and_shows_progress(procs, tmp_path, quiet):
    e, run = local_endpoint(free_tcp_port()), "talk"
    args = ["coordinator", *DTLZ, "--listen", e, "--run", run, "--islands", "2"]
    args += ["--generations", "1000000", "--population", "20", "--no-record", "--quiet"]
    c = procs.start([*args, "--out", str(tmp_path / "out")], "coord")
    isl = ["island", "--connect", e, "--run", run, "--count", "2", "--timeout", "60"]
    i = procs.start(isl + (["-q"] if quiet else []), "island")
    progress = re.compile(r"running +\d+%  gen 0:")
    if quiet:  # both islands at work, seen from the coordinator
        w = Watch(procs, e, run)
        w.until(lambda s: len(s["islands"]) == 2 and all(x["gen"] for x in s["islands"]), "2")
    else:  # the event under test: a progress line (every 5 s off a terminal)
        deadline = time.monotonic() + WAIT
        while not progress.search(procs.err(i)):
            assert time.monotonic() < deadline and i.poll() is None, procs.err(i)
            time.sleep(0.2)
    assert ctl(e, run, "stop").returncode == 0
    assert finish(procs, c) == 0, procs.output(c)
    assert finish(procs, i) == 0, procs.output(i)
    err = procs.err(i)
    last = f"2 island processes of run '{run}' ended: 2 with exit 0"
    if quiet:
        assert err.strip() == last, err
        return
    assert re.search(rf"run '{run}': the coordinator answered on {e} \(", err), err
    assert sorted(re.findall(rf"island (\d) joined run '{run}' \(pid \d+\)", err)) == ["0", "1"]
    assert err.rstrip().endswith(last), err


def test_solve_names_each_objective_in_full(capsys):
    from types import SimpleNamespace

    from archipel.island.progress import Progress

    names = ("distance", "time", "threat", "coordination")
    s = SimpleNamespace(gen=5, feasible_share=0.5, hv=0.1, pc1=0.8, pc2=0.8, means=[1, 2, 3, 4])
    Progress(10, names, quiet=False)(s, 1.0)  # type: ignore[arg-type]
    line = capsys.readouterr().err
    assert "mean distance=1 time=2 threat=3 coordination=4" in line and "( 50%)" in line
