"""Constrained non-dominated ranking against moocore and a brute-force definition."""

from __future__ import annotations

import moocore
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from archipel.shared.moea.ranking import (
    constrained_nondominated,
    constrained_ranks,
    nondominated_mask,
    pareto_ranks,
)


def brute_force_ranks(F: np.ndarray, CV: np.ndarray) -> np.ndarray:
    """Fronts by peeling, with Deb's constrained domination written out pairwise."""
    n = F.shape[0]
    feas = CV <= 0
    dom = np.zeros((n, n), dtype=bool)  # dom[a, b]: a constrained-dominates b
    for a in range(n):
        for b in range(n):
            if feas[a] and not feas[b]:
                dom[a, b] = True
            elif not feas[a] and not feas[b]:
                dom[a, b] = CV[a] < CV[b]
            elif feas[a] and feas[b]:
                dom[a, b] = bool(np.all(F[a] <= F[b]) and np.any(F[a] < F[b]))
    ranks = np.full(n, -1)
    left = np.ones(n, dtype=bool)
    r = 0
    while left.any():
        front = left & ~dom[left].any(axis=0)
        ranks[front] = r
        left &= ~front
        r += 1
    return ranks


@st.composite
def cases(draw: st.DrawFn) -> tuple[np.ndarray, np.ndarray]:
    n = draw(st.integers(0, 25))
    m = draw(st.integers(1, 4))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    F = rng.integers(0, draw(st.sampled_from([2, 4, 100])), (n, m)).astype(float)
    p_inf = draw(st.sampled_from([0.0, 0.4, 1.0]))
    CV = np.where(rng.random(n) < p_inf, rng.integers(1, 4, n) * 0.25, 0.0)
    return F, CV


@settings(max_examples=300, deadline=None)
@given(cases())
def test_constrained_ranks_brute_force(case: tuple[np.ndarray, np.ndarray]) -> None:
    F, CV = case
    ranks = constrained_ranks(F, CV)
    np.testing.assert_array_equal(ranks, brute_force_ranks(F, CV))
    np.testing.assert_array_equal(constrained_nondominated(F, CV), ranks == 0)
    feas = CV <= 0
    if feas.any():
        np.testing.assert_array_equal(ranks[feas], moocore.pareto_rank(F[feas]))


@settings(max_examples=200, deadline=None)
@given(cases())
def test_nondominated_mask_is_rank_zero(case: tuple[np.ndarray, np.ndarray]) -> None:
    F, _ = case
    np.testing.assert_array_equal(nondominated_mask(F), pareto_ranks(F) == 0)
    strict = nondominated_mask(F, keep_weakly=False)
    assert not (strict & ~nondominated_mask(F)).any()
    if F.shape[0]:
        # one copy of each distinct non-dominated point survives keep_weakly=False
        assert len(np.unique(F[strict], axis=0)) == strict.sum()


def test_moocore_ranks_are_zero_based() -> None:
    F = np.array([[1.0, 2.0], [2.0, 1.0], [2.0, 2.0], [3.0, 3.0], [1.0, 2.0]])
    np.testing.assert_array_equal(pareto_ranks(F), [0, 0, 1, 2, 0])


def test_edge_cases() -> None:
    empty = np.zeros((0, 3))
    assert constrained_ranks(empty, np.zeros(0)).shape == (0,)
    assert constrained_nondominated(empty, np.zeros(0)).shape == (0,)
    assert nondominated_mask(empty).shape == (0,)
    assert pareto_ranks(empty).shape == (0,)
    np.testing.assert_array_equal(constrained_ranks(np.ones((1, 3)), [0.0]), [0])
    np.testing.assert_array_equal(constrained_ranks(np.ones((1, 3)), [2.0]), [0])
    # all infeasible: dense ranks by CV
    F = np.random.default_rng(0).random((6, 2))
    CV = np.array([0.5, 0.1, 0.5, 0.3, 0.1, 2.0])
    np.testing.assert_array_equal(constrained_ranks(F, CV), [2, 0, 2, 1, 0, 3])
    np.testing.assert_array_equal(constrained_nondominated(F, CV), CV == 0.1)
    # infeasible ranks start after the last feasible rank
    F = np.array([[1.0, 1.0], [2.0, 2.0], [0.0, 0.0], [0.0, 0.0]])
    CV = np.array([0.0, 0.0, 1.0, 0.5])
    np.testing.assert_array_equal(constrained_ranks(F, CV), [0, 1, 3, 2])
    # duplicates share a rank; pymoo-style (N, 1) CV accepted
    F = np.array([[1.0, 1.0], [1.0, 1.0], [2.0, 0.0]])
    np.testing.assert_array_equal(constrained_ranks(F, np.zeros((3, 1))), [0, 0, 0])
    with pytest.raises(ValueError):
        constrained_ranks(F, np.zeros(4))
    with pytest.raises(ValueError):
        pareto_ranks(np.zeros(3))


def test_nan_cv_is_infeasible_and_last() -> None:
    F = np.zeros((3, 2))
    CV = np.array([np.nan, 1.0, 0.0])
    np.testing.assert_array_equal(constrained_ranks(F, CV), [2, 1, 0])
