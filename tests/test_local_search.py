"""Path shortening (``local_search = "shorten"``): the moves keep plans flyable and shorter,
the step stays inside the N evaluations of a generation, a seed reproduces it, and a run
with it re-executes bit for bit from its log."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from support.processes import ROOT, Procs, finish

from archipel.experiment.best_known import (
    CONTESTED_DISTANCE,
    CONTESTED_LATTICE_PLAN,
    CONTESTED_PLAN,
    CONTESTED_THREAT,
    LATTICE_DISTANCE,
    LATTICE_PLAN,
    PLAN,
    best_known_distance,
    zero_threat_distance,
)
from archipel.island.identity import island_rng
from archipel.shared.log.reader import read_log
from archipel.shared.moea.local_search import pick_elites, shorten
from archipel.shared.moea.population import Population
from archipel.shared.moea.registry import make_algorithm
from archipel.shared.problems.dtlz import make_dtlz
from archipel.shared.problems.uav import UAVProblem
from archipel.shared.problems.uav_plans import evaluate_file
from archipel.shared.scenario import (
    ScenarioError,
    load_scenario,
    scenario_from_dict,
    scenario_to_dict,
)

PAPER = ROOT / "scenarios" / "paper.toml"


@pytest.fixture(scope="module")
def paper() -> UAVProblem:
    return UAVProblem(load_scenario(PAPER))


def settings(problem: UAVProblem, **kw):
    return dataclasses.replace(problem.scenario.algorithm, **kw)


def test_the_best_known_plans_are_what_the_constants_say():
    for plan, distance in ((PLAN, best_known_distance("paper")), (LATTICE_PLAN, LATTICE_DISTANCE)):
        r = evaluate_file(PAPER, plan)
        assert r["feasible"] and r["objectives"]["threat"] == 0.0
        assert abs(r["objectives"]["distance"] - distance) < 0.01
    assert best_known_distance("paper") < LATTICE_DISTANCE
    assert np.isnan(best_known_distance("paper-literal"))


def test_the_contested_best_known_plan_is_feasible_at_threat_zero_and_the_distance_it_claims():
    r = evaluate_file(ROOT / "scenarios" / "contested.toml", CONTESTED_LATTICE_PLAN)
    assert r["feasible"] and r["objectives"]["threat"] == 0.0
    assert abs(r["objectives"]["distance"] - best_known_distance("contested")) < 0.01
    assert best_known_distance("contested") < CONTESTED_DISTANCE


def test_the_contested_reference_plan_is_feasible_with_the_threat_and_distance_it_claims():
    r = evaluate_file(ROOT / "scenarios" / "contested.toml", CONTESTED_PLAN)
    assert r["feasible"] and len(json.loads(CONTESTED_PLAN.read_text())["trajectories"]) == 6
    assert abs(r["objectives"]["threat"] - CONTESTED_THREAT) < 0.01
    assert abs(r["objectives"]["distance"] - CONTESTED_DISTANCE) < 0.01


def test_zero_threat_distance_ignores_infeasible_and_threatened_plans():
    names = ("distance", "time", "threat", "coordination")
    F = np.array([[3000.0, 1, 5.0, 0], [3500.0, 1, 0.0, 0], [3100.0, 1, 0.0, 0]])
    assert zero_threat_distance(F, np.array([0.0, 0.0, 0.2]), names) == 3500.0
    assert np.isnan(zero_threat_distance(F[:1], np.zeros(1), names))


def test_hill_climbing_with_shorten_alone_pulls_a_plan_taut_and_keeps_it_flyable(paper):
    rng = np.random.default_rng(3)
    pop = make_algorithm("dsnsga3", paper, settings(paper), 100).init(rng).pop
    ok = np.flatnonzero(pop.feasible)
    best = pop.take(ok[np.argmin(pop.F[ok, 0])][None])
    start, threat = float(best.F[0, 0]), float(best.F[0, 2])
    for _ in range(60):
        cand = Population.evaluated(paper, shorten(paper, np.repeat(best.X, 8, axis=0), rng))
        good = cand.feasible & (cand.F[:, 2] <= threat) & (cand.F[:, 0] < best.F[0, 0])
        if good.any():
            best = cand.take(np.flatnonzero(good)[np.argmin(cand.F[good, 0])][None])
    assert best.F[0, 0] < start - 0.1 * (start - best_known_distance("paper"))
    assert best.F[0, 0] >= 3356.54  # the straight-line bound of the scenario box
    assert best.CV[0] == 0.0 and best.F[0, 2] <= threat
    assert np.all((paper.xl <= best.X) & (paper.xu >= best.X))


def test_shortened_copies_clear_the_terrain_and_keep_the_ends(paper):
    rng = np.random.default_rng(5)
    X = paper.sample(50, rng)
    Y = shorten(paper, X, rng)
    ev = paper.evaluate(Y)
    assert (ev.V[:, 0] == 0.0).mean() >= 0.9  # clearance, sampled inside the segments too
    pts = paper.points(Y)
    assert np.array_equal(pts[:, :, 0], paper.points(X)[:, :, 0])  # starts and x slices
    assert not np.array_equal(X, Y)


def test_elites_are_the_shortest_zero_threat_plans_then_random_feasible_ones(paper):
    pop = make_algorithm("dsnsga3", paper, settings(paper), 100).init(island_rng(2)).pop
    feasible = np.flatnonzero(pop.feasible)
    pop.F[feasible[::2], 2] = 0.0  # a zero-threat half, so both kinds of elite exist
    idx = pick_elites(pop, paper, 6, np.random.default_rng(1))
    zero = feasible[::2]
    shortest = zero[np.argsort(pop.F[zero, 0], kind="stable")][:3]
    assert idx[:3].tolist() == shortest.tolist()
    assert pop.feasible[idx].all()


def test_a_generation_with_local_search_costs_n_evaluations_and_is_reproducible(paper):
    algo = make_algorithm("dsnsga3", paper, settings(paper, local_search="shorten"), 20)
    runs = []
    for _ in range(2):
        st = algo.init(island_rng(4))
        for _ in range(5):
            n0 = st.n_eval
            st = algo.step(st)
            assert st.n_eval == n0 + 20
        runs.append(st.pop.X)
    assert np.array_equal(runs[0], runs[1])
    plain = make_algorithm("dsnsga3", paper, settings(paper), 20)
    st = plain.init(island_rng(4))
    for _ in range(5):
        st = plain.step(st)
    assert not np.array_equal(st.pop.X, runs[0])


def test_local_search_is_refused_on_a_problem_without_paths():
    from archipel.shared.scenario.model import AlgorithmSettings

    with pytest.raises(ValueError, match="UAV scenario"):
        make_algorithm("nsga3", make_dtlz("dtlz2", 3), AlgorithmSettings(local_search="shorten"))


def test_the_scenario_fields_are_checked():
    data = scenario_to_dict(load_scenario(PAPER))
    data["algorithm"]["local_search"] = "shorten"
    assert scenario_from_dict(data, "t").algorithm.local_search == "shorten"
    for key, bad in (("local_search", "tabu"), ("local_search_size", 100)):
        d = scenario_to_dict(load_scenario(PAPER))
        d["algorithm"][key] = bad
        with pytest.raises(ScenarioError, match=key):
            scenario_from_dict(d, "t")


@pytest.mark.slow
def test_a_run_with_local_search_re_executes_bit_for_bit(tmp_path):
    from archipel.island.verify import verify_log

    out = tmp_path / "ls"
    args = ["run", str(PAPER), "--islands", "2", "--generations", "30", "--migration-interval"]
    with Procs(tmp_path) as procs:
        p = procs.start([*args, "4", "--local-search", "shorten", "--out", str(out), "--quiet"])
        assert finish(procs, p, timeout=120) == 0, procs.output(p)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["settings"]["local_search"] == "shorten"
    report = verify_log(read_log(out / "bus.mcap"))
    assert report.ok and all(v.generations == 30 for v in report.islands)
