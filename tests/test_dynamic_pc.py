"""The dynamic crossover probabilities of DSNSGA-III (docs/scenario.md, eqs. 11-14)."""

import numpy as np
import pytest

from archipel.shared.moea.dynamic_pc import dynamic_pc, mean_ratios, segment_probabilities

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
