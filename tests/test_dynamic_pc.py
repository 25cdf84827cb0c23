"""The dynamic crossover probabilities of DSNSGA-III (docs/scenario.md, eqs. 11-14)."""

from functools import cache
from pathlib import Path

import numpy as np
import pytest

from archipel.island.process import Island
from archipel.shared.moea.dynamic_pc import (
    PC_MEANS,
    dynamic_pc,
    mean_ratios,
    normalised_means,
    segment_probabilities,
)
from archipel.shared.moea.registry import make_algorithm
from archipel.shared.problems.uav import UAVProblem
from archipel.shared.runconfig import settings_from_dict
from archipel.shared.scenario import load_scenario
from archipel.shared.scenario.model import AlgorithmSettings

ROOT = Path(__file__).resolve().parents[1]

PC_OBJ = ((2, 1), (0, 3))  # (threat, time) -> pc1; (distance, coordination) -> pc2


def test_ratio_is_one_when_previous_mean_is_zero():
    r = mean_ratios(np.array([5.0, 0.0, 3.0]), np.array([0.0, 0.0, 2.0]))
    assert r.tolist() == [1.0, 1.0, 1.5]


@pytest.mark.parametrize(
    ("ra", "rb", "formula", "prose"),
    [
        (1.1, 1.05, 0.8 * 1.1, 0.8),  # both grew: formula scales
        (0.9, 0.95, 0.8 * 0.95, 0.8),  # both shrank: formula scales by the larger ratio
        (1.2, 0.9, 0.8, 0.8 * 1.2),  # opposite directions: prose scales
        (1.0, 1.0, 0.8, 0.8),  # unchanged: both sides of 1 at once -> formula, x1
        (2.0, 1.5, 1.0, 0.8),  # clipped at the upper bound
        (0.05, 0.1, 0.1, 0.8),  # clipped at the lower bound
    ],
)
def test_formula_and_prose_rules(ra, rb, formula, prose):
    assert dynamic_pc(ra, rb, rule="formula") == pytest.approx(formula)
    assert dynamic_pc(ra, rb, rule="prose") == pytest.approx(prose)


def test_generation_zero_uses_base():
    assert segment_probabilities(None, None, PC_OBJ) == (0.8, 0.8)


def test_segments_use_their_own_objectives():
    prev = np.array([100.0, 10.0, 50.0, 1000.0])
    cur = np.array([90.0, 9.0, 60.0, 1100.0])  # threat up, time down; distance down, coord up
    pc1, pc2 = segment_probabilities(cur, prev, PC_OBJ)
    assert pc1 == 0.8 and pc2 == 0.8  # both pairs disagree in direction
    cur2 = np.array([90.0, 9.0, 40.0, 950.0])  # everything down
    pc1, pc2 = segment_probabilities(cur2, prev, PC_OBJ)
    assert pc1 == pytest.approx(0.8 * 0.9)  # max(40/50, 9/10)
    assert pc2 == pytest.approx(0.8 * 0.95)  # max(90/100, 950/1000)


def test_unknown_rule_is_refused():
    with pytest.raises(ValueError, match="pc rule"):
        dynamic_pc(1.0, 1.0, rule="other")


@cache
def paper_problem() -> UAVProblem:
    return UAVProblem(load_scenario(ROOT / "scenarios" / "paper.toml"))


def test_normalised_means_use_the_populations_own_ideal_and_nadir():
    F = np.array([[0.0, 10.0, 5.0], [1.0, 30.0, 5.0], [3.0, 20.0, 5.0]])
    # (mean - min) / (max - min) per objective; a flat objective gives 0
    assert normalised_means(F).tolist() == pytest.approx([(4 / 3) / 3, 0.5, 0.0])
    assert normalised_means(F * 1000.0 + 7.0) == pytest.approx(normalised_means(F))


def test_raw_basis_is_the_reported_means_and_normalised_lies_in_the_unit_box():
    problem = paper_problem()
    raw = make_algorithm("dsnsga3", problem, AlgorithmSettings(pc_means="raw"), 20)
    norm = make_algorithm("dsnsga3", problem, AlgorithmSettings(), 20)
    state = norm.init(np.random.default_rng(3))
    assert np.array_equal(raw.pc_basis(state.pop.F), state.means)
    basis = norm.pc_basis(state.pop.F)
    assert ((basis >= 0) & (basis <= 1)).all() and not np.allclose(basis, state.means)


def test_normalised_means_drive_pc_and_differ_from_raw():
    problem = paper_problem()
    spread, used = {}, {}
    for mode in PC_MEANS:
        algo = make_algorithm("dsnsga3", problem, AlgorithmSettings(pc_means=mode), 40)
        state = algo.init(np.random.default_rng(11))
        pcs = []
        for _ in range(30):
            state = algo.step(state)
            pcs.append((state.pc1, state.pc2))
        used[mode] = np.array(pcs[1:])  # generation 1 breeds with the base
        spread[mode] = np.ptp(used[mode], axis=0)
    assert (spread["normalised"] > 0.02).all()
    assert not np.allclose(used["normalised"], used["raw"])


def test_a_configuration_without_pc_means_is_read_as_raw():
    assert settings_from_dict({}).pc_means == "raw"
    assert settings_from_dict({"pc_means": "normalised"}).pc_means == "normalised"
    with pytest.raises(ValueError, match="pc_means"):
        settings_from_dict({"pc_means": "other"})
    assert AlgorithmSettings().pc_means == "normalised"
    assert load_scenario(ROOT / "scenarios" / "paper.toml").algorithm.pc_means == "normalised"


def test_global_means_use_the_same_islands_for_both_generations():
    problem = paper_problem()
    algo = make_algorithm("dsnsga3", problem, AlgorithmSettings(), 10)
    state = algo.step(algo.init(np.random.default_rng(5)))
    island = Island.__new__(Island)
    island.algo, island.members = algo, ("0", "1", "2")
    own_now, own_before = algo.pc_basis(state.pop.F), state.prev_means
    one, two = np.full(4, 0.25), np.full(4, 0.75)
    # island 1 sent two generations, island 2 only its first: island 2 is left out of both
    island.others = {"1": (3, 30, one, two), "2": (0, 50, two, None)}
    cur, prev = island.global_pc_means(state)
    assert cur == pytest.approx((10 * own_now + 30 * one) / 40)
    assert prev == pytest.approx((10 * own_before + 30 * two) / 40)
    island.others["2"] = (1, 50, one, two)
    cur, prev = island.global_pc_means(state)
    assert cur == pytest.approx((10 * own_now + 80 * one) / 90)
    assert prev == pytest.approx((10 * own_before + 80 * two) / 90)
