"""Operators against pymoo 0.6.2 (bit for bit by replaying the documented draws), plus
statistical and property tests of bounds, masks, selection rules and determinism."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from archipel.shared.moea import operators as op
from archipel.shared.moea.operators import (
    binary_tournament,
    block_sbx,
    pair_mask,
    polynomial_mutation,
    sbx,
    segmented_mask,
)

pymoo_sbx = pytest.importorskip("pymoo.operators.crossover.sbx")
pymoo_pm = pytest.importorskip("pymoo.operators.mutation.pm")
pymoo_misc = pytest.importorskip("pymoo.util.misc")


class FeedRandom:
    """A stand-in for pymoo's ``random_state`` that hands out prepared arrays in order."""

    def __init__(self, *arrays: np.ndarray) -> None:
        self.arrays = list(arrays)

    def random(self, size=None):
        a = self.arrays.pop(0)
        shape = size if isinstance(size, tuple) else (size,)
        assert a.shape == shape, (a.shape, shape)
        return a.copy()


def as_uniform(mask: np.ndarray) -> np.ndarray:
    """Uniforms that reproduce a boolean draw under ``u < p`` for any 0 < p < 0.99."""
    return np.where(mask, 0.0, 0.99)


def ks_statistic(a: np.ndarray, b: np.ndarray) -> float:
    """Two-sample Kolmogorov-Smirnov distance."""
    a, b = np.sort(a), np.sort(b)
    grid = np.concatenate([a, b])
    cdf_a = np.searchsorted(a, grid, side="right") / a.size
    cdf_b = np.searchsorted(b, grid, side="right") / b.size
    return float(np.max(np.abs(cdf_a - cdf_b)))


def random_case(rng: np.random.Generator, n_pairs: int, n_var: int):
    """Parents within mixed bounds, with some equal and some boundary values, one fixed var."""
    xl = rng.uniform(-5.0, 1.0, n_var)
    xu = xl + rng.uniform(0.1, 6.0, n_var)
    xu[0] = xl[0]  # a fixed variable: never crossed nor mutated
    P1 = xl + rng.random((n_pairs, n_var)) * (xu - xl)
    P2 = xl + rng.random((n_pairs, n_var)) * (xu - xl)
    P2[:, 1] = P1[:, 1]  # identical values: too close to cross
    P1[:, 2] = xl[2]  # on the bounds
    P2[:, 3] = xu[3]
    return P1, P2, xl, xu


# ---------------------------------------------------------------------------------------------
# SBX
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("eta", [2.0, 15.0, 30.0])
@pytest.mark.parametrize("use_active", [False, True])
def test_sbx_matches_pymoo_bit_for_bit(eta: float, use_active: bool) -> None:
    rng = np.random.default_rng(11)
    n_pairs, n_var = 37, 23
    P1, P2, xl, xu = random_case(rng, n_pairs, n_var)
    active = rng.random((n_pairs, n_var)) < 0.6 if use_active else None
    seed = 1234
    C1, C2 = sbx(P1, P2, xl, xu, eta, np.random.default_rng(seed), active=active)

    # Replay the documented draws: coins for prob_var, u per crossed variable, swap coins.
    replay = np.random.default_rng(seed)
    coins = op._coins(replay, n_pairs * n_var, 0.5).reshape(n_pairs, n_var)
    if active is not None:
        coins &= active
    crossed = coins & (np.abs(P1 - P2) > 1e-14) & (xl != xu)
    n_cross = int(crossed.sum())
    u = replay.random(n_cross)
    swap = op._coins(replay, n_cross, 0.5)

    full = np.ones((n_pairs, 1))
    Q = pymoo_sbx.cross_sbx(
        np.stack([P1, P2]),
        xl,
        xu,
        eta * full,
        0.5 * full,
        0.5 * full,
        random_state=FeedRandom(as_uniform(coins), u, as_uniform(swap)),
    )
    np.testing.assert_array_equal(C1, Q[0])
    np.testing.assert_array_equal(C2, Q[1])
    assert n_cross > 0.3 * n_pairs * n_var * (0.6 if use_active else 1.0)


def test_sbx_distribution_matches_pymoo() -> None:
    n = 20000
    P1 = np.tile([0.2, 0.05, 0.6], (n, 1))
    P2 = np.tile([0.7, 0.1, 0.95], (n, 1))
    xl, xu = np.zeros(3), np.ones(3)
    C1, C2 = sbx(P1, P2, xl, xu, 15.0, np.random.default_rng(3), prob_var=0.9)
    full = np.ones((n, 1))
    Q = pymoo_sbx.cross_sbx(
        np.stack([P1, P2]),
        xl,
        xu,
        15.0 * full,
        0.9 * full,
        0.5 * full,
        random_state=np.random.default_rng(4),
    )
    # critical KS distance at alpha = 1e-4 for two samples of 20000: ~0.0195
    for j in range(3):
        assert ks_statistic(C1[:, j], Q[0][:, j]) < 0.0195
        assert ks_statistic(C2[:, j], Q[1][:, j]) < 0.0195
    # per-variable crossover rate prob_var, children symmetric in the pair
    crossed = C1[:, 0] != P1[:, 0]
    assert abs(np.mean(crossed) - 0.9) < 0.01
    assert abs(np.mean((C1[:, 0] < C2[:, 0])[crossed]) - 0.5) < 0.02


def test_sbx_identical_parents_give_identical_children() -> None:
    rng = np.random.default_rng(0)
    P = rng.random((9, 14))
    C1, C2 = sbx(P, P.copy(), 0.0, 1.0, 30.0, rng, prob_var=1.0)
    np.testing.assert_array_equal(C1, P)
    np.testing.assert_array_equal(C2, P)


def test_sbx_active_mask_respected() -> None:
    rng = np.random.default_rng(5)
    P1, P2, xl, xu = random_case(rng, 40, 30)
    active = rng.random((40, 30)) < 0.4
    C1, C2 = sbx(P1, P2, xl, xu, 30.0, rng, prob_var=1.0, active=active)
    np.testing.assert_array_equal(C1[~active], P1[~active])
    np.testing.assert_array_equal(C2[~active], P2[~active])
    crossable = active & (np.abs(P1 - P2) > 1e-14) & (xl != xu)
    assert np.mean(((C1 != P1) | (C2 != P2))[crossable]) > 0.95
    none = np.zeros((40, 30), dtype=bool)
    C1, C2 = sbx(P1, P2, xl, xu, 30.0, rng, prob_var=1.0, active=none)
    np.testing.assert_array_equal(C1, P1)
    np.testing.assert_array_equal(C2, P2)


def test_sbx_does_not_modify_inputs_and_checks_shapes() -> None:
    rng = np.random.default_rng(6)
    P1, P2, xl, xu = random_case(rng, 5, 8)
    saved = [a.copy() for a in (P1, P2, xl, xu)]
    active = np.ones((5, 8), dtype=bool)
    sbx(P1, P2, xl, xu, 30.0, rng, active=active)
    for a, b in zip(saved, (P1, P2, xl, xu), strict=True):
        np.testing.assert_array_equal(a, b)
    assert active.all()
    with pytest.raises(ValueError):
        sbx(P1, P2[:4], xl, xu, 30.0, rng)
    with pytest.raises(ValueError):
        sbx(P1, P2, xl, xu, 30.0, rng, active=active[:, :3])


@settings(max_examples=60, deadline=None)
@given(
    n_pairs=st.integers(0, 12),
    n_var=st.integers(1, 20),
    eta=st.floats(0.5, 100.0),
    prob_var=st.sampled_from([0.0, 0.3, 0.5, 1.0]),
    seed=st.integers(0, 2**32 - 1),
)
def test_sbx_property_bounds_and_shapes(n_pairs, n_var, eta, prob_var, seed) -> None:
    rng = np.random.default_rng(seed)
    xl = rng.uniform(-10, 10, n_var)
    xu = xl + rng.choice([0.0, 1e-9, 1.0, 100.0], n_var)
    P1 = xl + rng.random((n_pairs, n_var)) * (xu - xl)
    P2 = xl + rng.random((n_pairs, n_var)) * (xu - xl)
    P2[rng.random((n_pairs, n_var)) < 0.2] = xl.max() if n_var else 0.0
    P2 = np.clip(P2, xl, xu)
    C1, C2 = sbx(P1, P2, xl, xu, eta, rng, prob_var=prob_var)
    for C in (C1, C2):
        assert C.shape == (n_pairs, n_var) and C.dtype == np.float64
        assert np.all(np.isfinite(C))
        assert np.all((xl <= C) & (xu >= C))
    if prob_var == 0.0:
        np.testing.assert_array_equal(C1, P1)


# ---------------------------------------------------------------------------------------------
# Polynomial mutation
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("prob", [0.1, 1.0 / 23, 0.7])
def test_pm_matches_pymoo_bit_for_bit(prob: float) -> None:
    rng = np.random.default_rng(21)
    n, n_var = 41, 23
    X, _, xl, xu = random_case(rng, n, n_var)
    seed = 99
    Y = polynomial_mutation(X, xl, xu, 20.0, prob, np.random.default_rng(seed))

    replay = np.random.default_rng(seed)
    pos = op._sparse_positions(replay, n * n_var, prob)
    mask = np.zeros(n * n_var, dtype=bool)
    mask[pos] = True
    mask = mask.reshape(n, n_var)
    u = replay.random(int((mask & (xl != xu)).sum()))
    Z = pymoo_pm.mut_pm(
        X,
        xl,
        xu,
        np.full(n, 20.0),
        np.full(n, 0.5),
        False,
        random_state=FeedRandom(as_uniform(mask), u),
    )
    np.testing.assert_array_equal(Y, Z)


def test_pm_rate_and_bounds() -> None:
    rng = np.random.default_rng(8)
    n, n_var, prob = 301, 200, 0.1  # odd population
    X = rng.uniform(0.2, 0.8, (n, n_var))
    xl, xu = np.zeros(n_var), np.ones(n_var)
    Y = polynomial_mutation(X, xl, xu, 20.0, prob, rng)
    assert Y.shape == X.shape
    assert np.all((xl <= Y) & (xu >= Y))
    rate = np.mean(Y != X)
    sd = np.sqrt(prob * (1 - prob) / X.size)
    assert abs(rate - prob) < 6 * sd
    # per column too (positions are uniform): no column far off
    col_rate = np.mean(Y != X, axis=0)
    assert np.all(np.abs(col_rate - prob) < 6 * np.sqrt(prob * (1 - prob) / n))


def test_pm_distribution_matches_pymoo() -> None:
    n = 20000
    X = np.tile([0.05, 0.5, 0.97], (n, 1))
    xl, xu = np.zeros(3), np.ones(3)
    Y = polynomial_mutation(X, xl, xu, 20.0, 1.0, np.random.default_rng(1))
    Z = pymoo_pm.mut_pm(
        X,
        xl,
        xu,
        np.full(n, 20.0),
        np.full(n, 1.0),
        False,
        random_state=np.random.default_rng(2),
    )
    for j in range(3):
        assert ks_statistic(Y[:, j], Z[:, j]) < 0.0195


def test_pm_fixed_bounds_inputs_and_edge_sizes() -> None:
    rng = np.random.default_rng(9)
    xl = np.array([0.0, 2.0, -1.0])
    xu = np.array([1.0, 2.0, 1.0])
    X = np.clip(rng.random((7, 3)), xl, xu)
    saved = X.copy()
    Y = polynomial_mutation(X, xl, xu, 20.0, 1.0, rng)
    np.testing.assert_array_equal(X, saved)
    assert Y is not X
    np.testing.assert_array_equal(Y[:, 1], 2.0)
    assert np.all(Y[:, [0, 2]] != X[:, [0, 2]])
    np.testing.assert_array_equal(polynomial_mutation(X, xl, xu, 20.0, 0.0, rng), X)
    assert polynomial_mutation(np.empty((0, 3)), xl, xu, 20.0, 0.5, rng).shape == (0, 3)


@settings(max_examples=60, deadline=None)
@given(
    n=st.integers(0, 21),
    n_var=st.integers(1, 15),
    eta=st.floats(0.5, 100.0),
    prob=st.floats(0.0, 1.0),
    seed=st.integers(0, 2**32 - 1),
)
def test_pm_property_bounds_and_shapes(n, n_var, eta, prob, seed) -> None:
    rng = np.random.default_rng(seed)
    xl = rng.uniform(-10, 10, n_var)
    xu = xl + rng.choice([0.0, 1e-9, 1.0, 100.0], n_var)
    X = xl + rng.random((n, n_var)) * (xu - xl)
    X[rng.random((n, n_var)) < 0.2] = 0.0
    X = np.clip(X, xl, xu)
    Y = polynomial_mutation(X, xl, xu, eta, prob, rng)
    assert Y.shape == (n, n_var) and Y.dtype == np.float64
    assert np.all(np.isfinite(Y))
    assert np.all((xl <= Y) & (xu >= Y))


# ---------------------------------------------------------------------------------------------
# Masks
# ---------------------------------------------------------------------------------------------


def threat_case(rng: np.random.Generator, n_pairs: int = 200, per_block: int = 12):
    blocks = np.repeat(np.arange(3), per_block)
    n_var = blocks.size
    t1 = rng.random((n_pairs, n_var)) < 0.3
    t2 = rng.random((n_pairs, n_var)) < 0.3
    return blocks, t1, t2


def test_segmented_mask_extremes() -> None:
    rng = np.random.default_rng(1)
    blocks, t1, t2 = threat_case(rng)
    m = segmented_mask(blocks, t1, t2, 1.0, 0.0, rng)
    np.testing.assert_array_equal(m, t1 | t2)
    m = segmented_mask(blocks, t1, t2, 0.0, 1.0, rng)
    np.testing.assert_array_equal(m, ~(t1 | t2))
    assert segmented_mask(blocks, t1, t2, 1.0, 1.0, rng).all()
    assert not segmented_mask(blocks, t1, t2, 0.0, 0.0, rng).any()


def test_segmented_mask_blocks_are_whole_and_independent() -> None:
    rng = np.random.default_rng(2)
    n_pairs = 4000
    blocks, t1, t2 = threat_case(rng, n_pairs)
    threat = t1 | t2
    m = segmented_mask(blocks, t1, t2, 0.3, 0.7, rng)
    # one decision per (pair, block, segment): constant over each segment
    decisions = {}
    for b in range(3):
        cols = blocks == b
        for seg, sel in (("threat", threat), ("other", ~threat)):
            s = sel[:, cols]
            vals = np.where(s, m[:, cols], -1)
            has = s.any(axis=1)
            first = np.max(vals, axis=1)
            assert np.all((vals == -1) | (vals == first[:, None]))
            decisions[b, seg] = (first[has] == 1, has)
    for b in range(3):
        assert abs(decisions[b, "threat"][0].mean() - 0.3) < 0.03
        assert abs(decisions[b, "other"][0].mean() - 0.7) < 0.03
    # independence across blocks and between the two segments of one block
    keys = list(decisions)
    for i, ka in enumerate(keys):
        for kb in keys[i + 1 :]:
            (da, ha), (db, hb) = decisions[ka], decisions[kb]
            a = np.zeros(n_pairs)
            a[ha] = da
            c = np.zeros(n_pairs)
            c[hb] = db
            both = ha & hb
            r = np.corrcoef(a[both], c[both])[0, 1]
            assert abs(r) < 0.08, (ka, kb, r)


def test_segmented_mask_validates_shapes() -> None:
    rng = np.random.default_rng(3)
    blocks, t1, t2 = threat_case(rng, 5)
    with pytest.raises(ValueError):
        segmented_mask(blocks, t1, t2[:, :-1], 0.5, 0.5, rng)
    with pytest.raises(ValueError):
        segmented_mask(blocks[:-1], t1, t2, 0.5, 0.5, rng)


def test_pair_mask() -> None:
    rng = np.random.default_rng(4)
    assert pair_mask(7, 5, 1.0, rng).all()
    assert not pair_mask(7, 5, 0.0, rng).any()
    m = pair_mask(20000, 4, 0.9, rng)
    assert m.shape == (20000, 4)
    assert np.all(m == m[:, :1])
    assert abs(m[:, 0].mean() - 0.9) < 0.01


@pytest.mark.parametrize("p", [0.5, 0.1, 0.77, 1e-3])
def test_coins_rate(p: float) -> None:
    c = op._coins(np.random.default_rng(5), 200_000, p)
    assert c.dtype == bool and c.shape == (200_000,)
    assert abs(c.mean() - p) < 5 * np.sqrt(p * (1 - p) / c.size)


# ---------------------------------------------------------------------------------------------
# Tournament
# ---------------------------------------------------------------------------------------------


def test_tournament_candidates_are_pymoo_permutations_and_rule_holds() -> None:
    rng = np.random.default_rng(6)
    n, n_select = 37, 50
    CV = np.where(rng.random(n) < 0.5, 0.0, rng.integers(1, 5, n).astype(float))
    seed = 77
    winners = binary_tournament(CV, n_select, np.random.default_rng(seed))
    perms = pymoo_misc.random_permutations(3, n, random_state=np.random.default_rng(seed))
    pairs = perms[: 2 * n_select].reshape(n_select, 2)
    a, b = pairs[:, 0], pairs[:, 1]
    assert np.all((winners == a) | (winners == b))
    ca, cb, cw = CV[a], CV[b], CV[winners]
    infeasible = (ca > 0) | (cb > 0)
    assert np.all(cw[infeasible] == np.minimum(ca, cb)[infeasible])


def test_tournament_infeasible_never_beats_feasible() -> None:
    w = binary_tournament(np.array([0.0, 3.0]), 1000, np.random.default_rng(1))
    assert np.all(w == 0)
    w = binary_tournament(np.array([2.0, 0.5]), 1000, np.random.default_rng(2))
    assert np.all(w == 1)


def test_tournament_ties_are_random() -> None:
    for CV in (np.zeros(2), np.array([1.0, 1.0])):
        w = binary_tournament(CV, 20000, np.random.default_rng(3))
        assert abs(w.mean() - 0.5) < 0.02
    # the worst individual only wins if it meets itself, i.e. never within one permutation
    CV = np.arange(10, dtype=float)
    w = binary_tournament(CV, 5, np.random.default_rng(4))
    assert 9 not in w


def test_tournament_shapes() -> None:
    rng = np.random.default_rng(7)
    CV = rng.random(7)
    for k in (0, 1, 3, 7, 15):
        w = binary_tournament(CV, k, rng)
        assert w.shape == (k,) and w.dtype == np.intp
        assert np.all((w >= 0) & (w < 7))
    with pytest.raises(ValueError):
        binary_tournament(np.empty(0), 2, rng)


# ---------------------------------------------------------------------------------------------
# Determinism
# ---------------------------------------------------------------------------------------------


def variation(seed: int):
    rng = np.random.default_rng(seed)
    data = np.random.default_rng(0)
    X = data.random((31, 24))
    CV = np.where(data.random(31) < 0.4, data.random(31), 0.0)
    blocks = np.repeat(np.arange(3), 8)
    par = binary_tournament(CV, 32, rng).reshape(16, 2)
    t = data.random((31, 24)) < 0.3
    act = segmented_mask(blocks, t[par[:, 0]], t[par[:, 1]], 0.8, 0.6, rng)
    C1, C2 = sbx(X[par[:, 0]], X[par[:, 1]], 0.0, 1.0, 30.0, rng, active=act)
    Q = polynomial_mutation(np.concatenate([C1, C2])[:31], 0.0, 1.0, 20.0, 0.1, rng)
    return Q, rng.bit_generator.state


def test_same_seed_same_bits() -> None:
    Q1, s1 = variation(42)
    Q2, s2 = variation(42)
    assert Q1.tobytes() == Q2.tobytes()
    assert s1 == s2
    Q3, _ = variation(43)
    assert Q3.tobytes() != Q1.tobytes()


def test_block_sbx_blends_whole_segments():
    rng = np.random.default_rng(4)
    P1 = rng.uniform(0.2, 0.8, (20, 8))
    P2 = rng.uniform(0.2, 0.8, (20, 8))
    segment = np.tile([0, 0, 0, 1, 1, 2, 2, 2], (20, 1))
    active = np.tile([True, True, True, False, False, True, True, True], (20, 1))
    C1, C2 = block_sbx(P1, P2, 0.0, 1.0, 30.0, np.random.default_rng(9), active, segment)
    assert np.array_equal(C1[:, 3:5], P1[:, 3:5]) and np.array_equal(C2[:, 3:5], P2[:, 3:5])
    # inside an opened segment every variable moves by the same fraction towards the mate
    t = (C1 - P1) / (P2 - P1)
    for cols in ([0, 1, 2], [5, 6, 7]):
        assert np.allclose(t[:, cols], t[:, cols[:1]], atol=1e-9)
    inside = (C1 > 0) & (C1 < 1) & (C2 > 0) & (C2 < 1)
    assert np.allclose((C1 + C2)[inside], (P1 + P2)[inside])  # the mean is kept
    again = block_sbx(P1, P2, 0.0, 1.0, 30.0, np.random.default_rng(9), active, segment)
    assert np.array_equal(again[0], C1) and np.array_equal(again[1], C2)


def test_block_sbx_stays_in_bounds():
    rng = np.random.default_rng(1)
    P1, P2 = rng.random((50, 6)), rng.random((50, 6))
    segment = np.zeros((50, 6), dtype=np.intp)
    C1, C2 = block_sbx(P1, P2, 0.0, 1.0, 2.0, rng, np.ones((50, 6), bool), segment)
    assert (C1 >= 0).all() and (C1 <= 1).all() and (C2 >= 0).all() and (C2 <= 1).all()
