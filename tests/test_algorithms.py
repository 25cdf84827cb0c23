"""NSGA-III and DSNSGA-III end to end: determinism, convergence, immigrants, the paper."""

from pathlib import Path

import numpy as np
import pytest

from archipel.island.identity import island_rng
from archipel.island.solve import solve
from archipel.shared.moea.indicators import igd
from archipel.shared.moea.population import Population
from archipel.shared.moea.registry import make_algorithm
from archipel.shared.problems.dtlz import make_dtlz
from archipel.shared.problems.uav import UAVProblem
from archipel.shared.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("name", ["nsga3", "dsnsga3"])
def test_same_seed_same_bits(name):
    problem = make_dtlz("dtlz2", 4)
    runs = [solve(make_algorithm(name, problem, population=40), 15, seed=3) for _ in range(2)]
    a, b = (r.state.pop for r in runs)
    assert np.array_equal(a.X, b.X) and np.array_equal(a.F, b.F)
    other = solve(make_algorithm(name, problem, population=40), 15, seed=4).state.pop
    assert not np.array_equal(a.X, other.X)


def _ideal_igd(problem, n_refs_partitions: int) -> tuple[float, np.ndarray]:
    """IGD that the reference-point-projected points themselves reach against a dense front."""
    from archipel.shared.moea.refpoints import das_dennis

    W = das_dennis(problem.n_obj, n_refs_partitions)
    ideal_set = W / np.linalg.norm(W, axis=1, keepdims=True)  # DTLZ2: the unit sphere
    dense = problem.pareto_front(5000)
    return igd(ideal_set, dense), dense


@pytest.mark.parametrize("name", ["nsga3", "dsnsga3"])
def test_dtlz2_four_objectives_converges(name):
    # The best 84 points NSGA-III can aim at (its reference directions projected onto the
    # front) reach IGD_0 against a dense front sample; a converged, well spread population
    # should be within 30% of that (a random population of 100 is about 4 times worse).
    problem = make_dtlz("dtlz2", 4)
    igd0, dense = _ideal_igd(problem, 6)
    res = solve(make_algorithm(name, problem, population=100), 400, seed=1)
    value = igd(res.state.pop.F, dense)
    assert value < 1.3 * igd0, (value, igd0)


def test_immigrant_that_dominates_everyone_survives():
    problem = make_dtlz("dtlz2", 3)
    algo = make_algorithm("nsga3", problem, population=20)
    state = algo.init(island_rng(0))
    for _ in range(3):
        state = algo.step(state)
    x = np.full((1, problem.n_var), 0.5)  # distance variables at 0.5: on the true front
    x[0, :2] = [0.3, 0.6]
    imm = Population.evaluated(problem, x)
    state = algo.step(state, imm)
    assert state.immigrants == 1
    assert any(np.array_equal(row, x[0]) for row in state.pop.X)


def test_dsnsga3_paper_scenario_reaches_zero_threat_feasible():
    # The paper's budget: N = 100, 1100 generations.
    sc = load_scenario(ROOT / "scenarios" / "paper.toml")
    problem = UAVProblem(sc)
    res = solve(make_algorithm("dsnsga3", problem, sc.algorithm), 1100, seed=1)
    pop = res.state.pop
    ok = pop.feasible & (pop.F[:, 2] == 0.0)
    assert ok.any(), "no feasible zero-threat trajectory"
    assert res.history[-1]["feasible_share"] > 0.5
