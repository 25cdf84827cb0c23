"""`archipel experiment paper`: the run matrix, a tiny experiment producing every table and
picture, resuming, Ctrl-C, and the statistics on known cases."""

import dataclasses
import json
import math
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from archipel.cli.main import main
from archipel.experiment.analysis import comparisons, converged_at, paired_by_seed
from archipel.experiment.protocol import ABLATION, PARTS, Job, build_plan, paper_contender
from archipel.experiment.runner import fingerprint, load_run, run_job, run_path
from archipel.experiment.stats import (
    Summary,
    a12,
    a12_magnitude,
    average_ranks,
    cliffs_delta,
    holm,
    rank_sum,
)
from archipel.shared.moea.registry import make_algorithm
from archipel.shared.problems.uav import UAVProblem
from archipel.shared.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "scenarios" / "paper.toml"
FIGURES = {
    "fig5_distance.png",
    "fig5_time.png",
    "fig5_threat.png",
    "fig5_coordination.png",
    "indicators.png",
    "fig3_generations.png",
    "fig4_population.png",
    "ablation_hv.png",
    "pc_motion.png",
    "fig6_trajectories_3d.png",
    "fig7_top_view.png",
    "gap.png",
}
TABLES = {
    "runs.csv",
    "summary.csv",
    "comparisons.csv",
    "table1_threat.csv",
    "table2_best.csv",
    "fig3_generations.csv",
    "fig4_population.csv",
    "claims.csv",
    "reference_front.csv",
    "gap.csv",
}
TINY = ["--runs", "2", "--generations", "11", "--population", "16", "--jobs", "2", "--quiet"]


# -- the run matrix ------------------------------------------------------------------------
def test_paper_plan_has_the_papers_budgets_and_shares_runs():
    plan = build_plan(100, 1100, 20, PARTS)
    assert plan.fig3_generations == tuple(range(100, 1201, 100))
    assert plan.fig4_populations == (50, 75, 100, 125, 150)
    assert [c.label for c in plan.protocol] == ["dsnsga3", "nsga3", "rvea", "grea"]
    counts = {p: len(plan.jobs(p)) for p in PARTS}
    assert counts == {
        "protocol": 80,
        "ablation": 200,
        "variation": 60,
        "fig4": 100,
        "fig3": 20,
        "islands": 60,
    }
    jobs = plan.all_jobs()
    assert len({j.key for _, j in jobs}) == len(jobs) == 80 + 180 + 40 + 80 + 20 + 40
    isl = [j for _, j in jobs if j.contender.islands > 1]
    assert {(j.contender.islands, j.population) for j in isl} == {(2, 50), (4, 25)}
    assert all(j.evaluations == 100 * 1101 for j in isl)  # equal evaluations
    with pytest.raises(ValueError, match="multiple of 4"):
        build_plan(18, 10, 2, ("islands",))
    with pytest.raises(ValueError, match="unknown part"):
        build_plan(100, 10, 2, ("fig9",))


def test_preset_reaches_every_contender_and_refuses_island_runs():
    plan = build_plan(16, 10, 2, ("protocol", "ablation", "fig3"), "paper-literal")
    for c in (*plan.contenders("protocol"), *plan.contenders("ablation"), plan.proposed):
        s = c.settings(load_scenario(PAPER).algorithm, 16, 10)
        assert s.mutation_scope == "variable" and s.segment_sbx == "variable"
    # a contender's own change wins over the preset's
    grid = {c.label: c for c in plan.contenders("ablation")}
    assert grid["dsnsga3-raw"].settings(load_scenario(PAPER).algorithm, 16, 10).pc_means == "raw"
    with pytest.raises(ValueError, match="islands part"):
        build_plan(16, 10, 2, ("islands",), "paper-literal")
    with pytest.raises(ValueError, match="unknown preset"):
        build_plan(16, 10, 2, ("protocol",), "other")


def test_baselines_take_dsnsga3s_variation_and_nsga3_with_it_is_dsnsga3():
    sc = load_scenario(PAPER)
    problem = UAVProblem(sc)
    ds_settings = dataclasses.replace(sc.algorithm, variation="dsnsga3")

    def final(name, settings):
        algo = make_algorithm(name, problem, settings, 12)
        state = algo.init(np.random.default_rng(2))
        for _ in range(4):
            state = algo.step(state)
        return algo, state.pop.X

    _, ds = final("dsnsga3", sc.algorithm)
    _, nsga3_ds = final("nsga3", ds_settings)
    assert np.array_equal(ds, nsga3_ds)
    _, nsga3 = final("nsga3", sc.algorithm)
    assert not np.array_equal(ds, nsga3)
    rvea_ds, x = final("rvea", ds_settings)
    assert rvea_ds.repairs and not np.array_equal(x, final("rvea", sc.algorithm)[1])
    no_seg = dataclasses.replace(sc.algorithm, segments=False)
    assert not np.array_equal(ds, final("dsnsga3", no_seg)[1])


@pytest.mark.parametrize("name", ["rvea", "grea"])
def test_baselines_with_dsnsga3s_variation_repair_and_differ_from_it_only_in_survival(name):
    sc = load_scenario(PAPER)
    plan = build_plan(12, 3, 1, ("variation",))
    contender = next(c for c in plan.contenders("variation") if c.algorithm == name)
    ds = dataclasses.asdict(paper_contender("dsnsga3").settings(sc.algorithm, 12, 3))
    own = dataclasses.asdict(contender.settings(sc.algorithm, 12, 3))
    # segments, dynamic pc, block SBX, per-child mutation and repair are DSNSGA-III's
    assert {k for k in ds if ds[k] != own[k]} == {"variation"} and own["repair"] is True

    def repair_calls(settings):
        problem = UAVProblem(sc)
        calls, repair = [], problem.repair
        problem.repair = lambda X, rng: calls.append(len(X)) or repair(X, rng)
        algo = make_algorithm(name, problem, settings, 12)
        state = algo.init(np.random.default_rng(3))
        for _ in range(3):
            state = algo.step(state)
        return calls, state.pop.X

    calls, x_on = repair_calls(contender.settings(sc.algorithm, 12, 3))
    assert len(calls) == 4 and calls[0] == 12  # the initial sample, then each generation
    off = dataclasses.replace(contender.settings(sc.algorithm, 12, 3), repair=False)
    calls_off, x_off = repair_calls(off)
    assert calls_off == [] and not np.array_equal(x_on, x_off)
    assert repair_calls(sc.algorithm)[0] == []  # the baseline's own variation never repairs


def test_comparisons_pair_runs_by_seed():
    seeds = {"a": np.array([3, 1, 2]), "b": np.array([1, 2, 4, 3])}
    ia, ib = paired_by_seed(seeds, "a", "b")
    assert seeds["a"][ia].tolist() == seeds["b"][ib].tolist() == [1, 2, 3]
    base = np.arange(1.0, 11.0)
    values = {"a": {"hv": base + 0.01}, "b": {"hv": base}}  # a better in every pair by a hair
    both = {"a": np.arange(10), "b": np.arange(10)}
    paired = comparisons(values, "a", ["b"], ["hv"], both)[0]
    unpaired = comparisons(values, "a", ["b"], ["hv"])[0]
    assert paired["test"] == "signed-rank" and paired["better"] == "a"
    assert unpaired["test"] == "rank-sum" and unpaired["better"] == "-"


def test_rvea_gets_the_runs_budget():
    sc = load_scenario(PAPER)
    settings = paper_contender("rvea").settings(sc.algorithm, 16, 37)
    assert make_algorithm("rvea", UAVProblem(sc), settings, 16).max_gen == 37


def test_runs_do_not_depend_on_the_budget_and_fixed_pc_is_fixed(tmp_path):
    """DSNSGA-III at generation g of a longer run is the g-generation run (so Fig. 3 reads
    its points off one 12G/11 run); the fixed contender breeds with 0.8 throughout."""
    sc = load_scenario(PAPER)
    recs = []
    for job in (
        Job(paper_contender("dsnsga3"), 12, 4, 7),
        Job(paper_contender("dsnsga3"), 12, 9, 7),
    ):
        digest = fingerprint(sc, job)
        assert run_job(job, str(PAPER), str(run_path(tmp_path, job)), digest) is not None
        recs.append(load_run(run_path(tmp_path, job), digest))
    short, long = recs
    assert np.array_equal(short.history, long.history[:5], equal_nan=True)
    assert load_run(run_path(tmp_path, job), "another digest") is None
    fixed = Job({c.label: c for c in ABLATION}["dsnsga3-fixed"], 12, 6, 7)
    digest = fingerprint(sc, fixed)
    run_job(fixed, str(PAPER), str(run_path(tmp_path, fixed)), digest)
    rec = load_run(run_path(tmp_path, fixed), digest)
    assert np.all(rec.column("pc1") == 0.8) and np.all(rec.column("pc2") == 0.8)
    formula = long.column("pc1")
    assert np.any(formula[2:] != 0.8)  # the dynamic rule does move pc


# -- a tiny experiment ---------------------------------------------------------------------
@pytest.mark.timeout(1200)  # 44 tiny runs, three times over; minutes on a loaded machine
def test_tiny_experiment_every_table_and_picture_then_resume(tmp_path):
    out = tmp_path / "exp"
    res = CliRunner().invoke(
        main, ["experiment", "paper", str(PAPER), *TINY, "--out", str(out)], catch_exceptions=False
    )
    assert res.exit_code == 0, res.output
    assert "44 runs, 0 stored, 44 to run" in res.output
    runs = sorted((out / "runs").rglob("*.npz"))
    assert len(runs) == 44
    for name in FIGURES:
        data = (out / "figures" / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000, name
    for name in TABLES:
        lines = (out / "tables" / name).read_text().splitlines()
        assert len(lines) >= 2, name
    results = json.loads((out / "results.json").read_text())
    assert [c["id"] for c in results["claims"]] == [f"C{i}" for i in range(1, 9)]
    assert {c["verdict"] for c in results["claims"]} <= {"held", "partly", "not held"}
    assert len(results["table2"]) == 4 and len(results["table1"]) == 4
    assert results["fig3"]["generations"] == list(range(1, 13))
    assert results["fig4"]["populations"] == [8, 12, 16, 20, 24]
    assert not results["missing_runs"]
    assert set(results["timings"]) == set(PARTS)
    # one run set per algorithm family in the reference; time is distance / 200 here
    assert results["reference_front_from"] == ["dsnsga3", "nsga3", "rvea", "grea"]
    assert results["time_counted_with_distance"] is True
    protocol = [r for r in results["comparisons"] if r["part"] == "protocol"]
    assert {r["test"] for r in protocol} == {"signed-rank"}
    assert "best_time" not in {r["measure"] for r in protocol}
    islands = [r for r in results["comparisons"] if r["part"] == "islands"]
    assert {r["test"] for r in islands} == {"rank-sum"}
    variation = {(r["a"], r["b"]) for r in results["comparisons"] if r["part"] == "variation"}
    assert ("rvea-dsvar", "rvea") in variation and ("dsnsga3", "grea-dsvar") in variation
    assert {"dsnsga3", "dsnsga3-raw", "dsnsga3-fixed"} <= set(results["pc_motion"])
    assert results["pc_motion"]["dsnsga3-fixed"]["pc1_moved"] == 0.0
    assert len(results["components"]) == 9 and results["advantage"]
    assert all(r["track_distance"] > 0 for r in results["table2"])
    report = (out / "report.md").read_text()
    for name in FIGURES:
        assert f"figures/{name}" in report
    for cid in range(1, 9):
        assert f"| C{cid} |" in report
    gap = {r["contender"]: r for r in results["gap"]}
    assert set(gap) == {r["contender"] for r in results["summary"]}
    for r in gap.values():  # 11 generations of 16 cannot come near the best known plan
        assert r["runs"] == 2 and (r["with_plan"] == 0 or r["best_ratio"] > 1.02)
    assert "## Gap to the best known plan" in report
    summary = {(r["contender"], r["measure"]): r for r in results["summary"]}
    for label in ("dsnsga3", "nsga3", "rvea", "grea", "dsnsga3-islands2", "dsnsga3-islands4"):
        s = summary[(label, "hv")]
        assert s["n"] == 2 and 0.0 < s["median"] < 1.0
        assert summary[(label, "igd_plus")]["min"] >= 0.0

    # rerun: everything is skipped, nothing is rewritten
    stamps = {p: p.stat().st_mtime_ns for p in runs}
    res = CliRunner().invoke(main, ["experiment", "paper", str(PAPER), *TINY, "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert "44 runs, 44 stored, 0 to run" in res.output
    assert {p: p.stat().st_mtime_ns for p in runs} == stamps

    # a missing and a damaged run are run again, only those
    runs[0].unlink()
    runs[1].write_bytes(b"not an npz")
    res = CliRunner().invoke(main, ["experiment", "paper", str(PAPER), *TINY, "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert "44 runs, 42 stored, 2 to run" in res.output
    assert {p for p in runs if p.stat().st_mtime_ns != stamps[p]} == {runs[0], runs[1]}


def test_bad_input_names_the_problem(tmp_path):
    res = CliRunner().invoke(
        main, ["experiment", "paper", str(PAPER), "--only", "islands", "--population", "18"]
    )
    assert res.exit_code == 2
    assert "multiple of 4" in res.output and "Traceback" not in res.output
    res = CliRunner().invoke(main, ["experiment", "paper", str(tmp_path / "none.toml")])
    assert res.exit_code == 2 and "Traceback" not in res.output


@pytest.mark.timeout(180)
def test_ctrl_c_keeps_the_finished_runs(tmp_path):
    out = tmp_path / "exp"
    cmd = [sys.executable, "-m", "archipel", "experiment", "paper", str(PAPER)]
    cmd += ["--only", "protocol", "--runs", "20", "--generations", "200", "--population", "16"]
    cmd += ["--jobs", "2", "--out", str(out)]
    proc = subprocess.Popen(
        cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    try:
        deadline = time.monotonic() + 120
        while not list((out / "runs").rglob("*.npz")) and time.monotonic() < deadline:
            time.sleep(0.2)
        proc.send_signal(signal.SIGINT)
        _, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, stderr
    assert "rerun" in stderr or "again" in stderr
    stored = list((out / "runs").rglob("*.npz"))
    assert 0 < len(stored) < 80
    assert not list((out / "runs").rglob("*.tmp"))
    sc = load_scenario(PAPER)
    plan = build_plan(16, 200, 20, ("protocol",))
    digests = {str(run_path(out, j)): fingerprint(sc, j) for j in plan.jobs("protocol")}
    for path in stored:
        assert load_run(path, digests[str(path)]) is not None


# -- statistics ----------------------------------------------------------------------------
def test_rank_sum_known_cases():
    # 3 vs 3, no overlap: U = 0, var = 9/12 * 7, z = (9 - 4.5 - 0.5)/sqrt(5.25)
    r = rank_sum([1.0, 2.0, 3.0], [4.0, 5.0, 6.0])
    assert r.u == 0.0 and r.z == pytest.approx(-4.0 / math.sqrt(5.25))
    assert r.p == pytest.approx(math.erfc(4.0 / math.sqrt(5.25) / math.sqrt(2.0)))
    assert r.p == pytest.approx(0.080856, abs=1e-6)
    # ties: ranks of [1, 2, 2, 3 | 2, 3, 4] -> the variance shrinks by the tie groups
    x, y = [1.0, 2.0, 2.0, 3.0], [2.0, 3.0, 4.0]
    ranks, ties = average_ranks(np.array(x + y))
    assert ranks.tolist() == [1.0, 3.0, 3.0, 5.5, 3.0, 5.5, 7.0] and sorted(ties) == [1, 1, 2, 3]
    r = rank_sum(x, y)
    var = 4 * 3 / 12 * (8 - (24 + 6) / 42)
    assert r.u == 12.5 - 10 and r.p == pytest.approx(
        math.erfc((9.5 - 6 - 0.5) / math.sqrt(var) / 2**0.5)
    )
    assert rank_sum([5.0, 5.0], [5.0, 5.0]).p == 1.0
    # +-inf (no feasible solution) ranks as the worst and ties with itself
    assert rank_sum([np.inf, 1.0], [np.inf, 0.0]).u == 2.5
    with pytest.raises(ValueError):
        rank_sum([np.nan], [1.0])


def test_rank_sum_matches_scipy():
    stats = pytest.importorskip("scipy.stats")
    rng = np.random.default_rng(3)
    for _ in range(50):
        x = rng.integers(0, 6, rng.integers(2, 25)).astype(float)
        y = rng.integers(1, 8, rng.integers(2, 25)).astype(float)
        if np.unique(np.concatenate([x, y])).size == 1:
            continue
        ref = stats.mannwhitneyu(x, y, use_continuity=True, method="asymptotic")
        r = rank_sum(x, y)
        assert r.u == ref.statistic and r.p == pytest.approx(ref.pvalue, rel=1e-12, abs=1e-15)


def test_effect_sizes_and_holm():
    x = np.array([1.0, 2.0, 3.0])
    assert a12(x, x) == 0.5 and cliffs_delta(x, x) == 0.0
    assert a12(x + 10, x) == 1.0 and a12(x, x + 10) == 0.0 and cliffs_delta(x, x + 10) == -1.0
    assert a12([1.0, 2.0], [1.0, 3.0]) == pytest.approx(0.375)  # (0.5 + 0 + 1 + 0) / 4
    assert [a12_magnitude(a) for a in (0.5, 0.44, 0.65, 0.72, 0.0)] == [
        "negligible",
        "small",
        "medium",
        "large",
        "large",
    ]
    assert holm(np.array([0.01, 0.04, 0.03, 0.005])).tolist() == pytest.approx(
        [0.03, 0.06, 0.06, 0.02]
    )
    assert holm(np.array([0.5, 0.9])).tolist() == [1.0, 1.0]  # monotone: never below 1.0


def test_summary_and_convergence_point():
    s = Summary.of(np.array([1.0, 2.0, 3.0, 4.0, np.nan, np.inf]))
    assert (s.median, s.q1, s.q3, s.min, s.max, s.n, s.n_finite) == (2.5, 1.75, 3.25, 1, 4, 6, 4)
    assert math.isnan(Summary.of(np.array([np.nan])).median)
    xs = [100, 200, 300, 400, 500]
    assert converged_at(xs, np.array([10.0, 5.0, 2.0, 1.1, 1.0])) == 400  # |1.1 - 1| <= 0.45
    assert converged_at(xs, np.array([10.0, 8.0, 6.0, 4.0, 2.0])) == 500
    assert converged_at(xs, np.zeros(5)) == 100
    assert converged_at(xs, np.array([1.0, np.nan, 1, 1, 1])) is None
