"""NSGA-III reference points and survival, checked against pymoo 0.6.2 as an oracle."""

from __future__ import annotations

from math import comb

import moocore
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from archipel.shared.moea.refpoints import RefDirs, das_dennis, das_dennis_two_layer, n_das_dennis
from archipel.shared.moea.survival import (
    Normalisation,
    associate,
    extreme_points,
    nadir_point,
    niching,
    normalise,
    nsga3_survival,
    update_ideal_worst,
    update_normalisation,
)

pytest.importorskip("pymoo")
from pymoo.algorithms.moo import nsga3 as pm_nsga3  # noqa: E402
from pymoo.core.population import Population  # noqa: E402
from pymoo.core.problem import Problem  # noqa: E402
from pymoo.functions import load_function  # noqa: E402
from pymoo.util.ref_dirs import get_reference_directions  # noqa: E402

pm_perp_dist = load_function("calc_perpendicular_distance")

REFS4 = RefDirs(das_dennis(4, 6))


# --------------------------------------------------------------------------- helpers


def pymoo_survival(
    survival: pm_nsga3.ReferenceDirectionSurvival,
    F: np.ndarray,
    CV: np.ndarray,
    n: int,
    seed: int,
) -> np.ndarray:
    """Indices pymoo's feasible-first ReferenceDirectionSurvival keeps (it keeps its memory)."""
    problem = Problem(n_var=1, n_obj=F.shape[1], n_ieq_constr=1)
    pop = Population.new("F", F, "CV", CV[:, None])
    idx = survival.do(
        problem, pop, n_survive=n, random_state=np.random.default_rng(seed), return_indices=True
    )
    return np.asarray(idx, dtype=int)


def last_front_split(F: np.ndarray, n_keep: int) -> tuple[np.ndarray, int]:
    """Pareto ranks of F and the index of the front where n_keep is reached."""
    ranks = moocore.pareto_rank(F)
    cum = np.cumsum(np.bincount(ranks))
    return ranks, int(np.searchsorted(cum, n_keep))


def check_survival(F: np.ndarray, CV: np.ndarray, n: int, sel: np.ndarray) -> None:
    """Invariants every feasible-first NSGA-III selection must satisfy."""
    N = F.shape[0]
    n_eff = max(0, min(n, N))
    assert sel.dtype.kind == "i"
    assert sel.shape == (n_eff,)
    assert np.unique(sel).shape == (n_eff,), "survivors are not distinct"
    assert np.all((sel >= 0) & (sel < N))
    feas = CV <= 0
    n_feas = int(feas.sum())
    sel_feas = sel[feas[sel]]
    sel_inf = sel[~feas[sel]]
    # feasible first, infeasible after, infeasible by CV ascending
    assert np.array_equal(sel[: sel_feas.shape[0]], sel_feas)
    assert np.all(np.diff(CV[sel_inf]) >= 0)
    if n_feas >= n_eff:
        assert sel_inf.shape[0] == 0
    else:
        assert sel_feas.shape[0] == n_feas
        k = n_eff - n_feas
        assert np.array_equal(CV[sel_inf], np.sort(CV[~feas])[:k])
    # fronts before the split front all survive, none after it
    n_keep = min(n_feas, n_eff)
    if n_keep > 0:
        fidx = np.flatnonzero(feas)
        ranks, last = last_front_split(F[fidx], n_keep)
        chosen = np.isin(fidx, sel)
        assert chosen[ranks < last].all()
        assert not chosen[ranks > last].any()
        first = ranks == 0
        if first.sum() <= n_eff:
            assert chosen[first].all()


def check_water_filling(
    Fn_S: np.ndarray,
    ranks_S: np.ndarray,
    last: int,
    chosen_S: np.ndarray,
    refs: RefDirs = REFS4,
) -> None:
    """After niching: a niche that kept unselected members has a count >= any niche that
    received a pick minus one; a count-0 niche that received a pick kept its closest member."""
    niche, dist = associate(Fn_S, refs)
    H = refs.n_points
    before = ranks_S < last
    in_last = ranks_S == last
    rho = np.bincount(niche[before], minlength=H)
    picked = in_last & chosen_S
    left = in_last & ~chosen_S
    final = rho + np.bincount(niche[picked], minlength=H)
    if picked.any() and left.any():
        assert final[niche[left]].min() >= final[niche[picked]].max() - 1
    for j in np.unique(niche[picked]):
        if rho[j] == 0:
            members = in_last & (niche == j)
            assert dist[picked & (niche == j)].min() == dist[members].min()


# --------------------------------------------------------------------------- reference points


@pytest.mark.parametrize(
    ("M", "p"), [(2, 1), (2, 7), (3, 12), (4, 5), (4, 6), (4, 7), (4, 8), (5, 6), (8, 3)]
)
def test_das_dennis_matches_pymoo(M: int, p: int) -> None:
    W = das_dennis(M, p)
    assert W.shape == (comb(p + M - 1, M - 1), M) == (n_das_dennis(M, p), M)
    np.testing.assert_array_equal(W, get_reference_directions("das-dennis", M, n_partitions=p))
    np.testing.assert_allclose(W.sum(axis=1), 1.0, rtol=0, atol=1e-15)


def test_das_dennis_sizes_and_degenerate() -> None:
    assert das_dennis(4, 6).shape == (84, 4)
    assert das_dennis(4, 7).shape == (120, 4)
    np.testing.assert_array_equal(das_dennis(3, 0), np.full((1, 3), 1 / 3))
    np.testing.assert_array_equal(das_dennis(1, 5), [[1.0]])
    with pytest.raises(ValueError):
        das_dennis(0, 3)
    with pytest.raises(ValueError):
        das_dennis(3, -1)


@pytest.mark.parametrize(("M", "po", "pi"), [(8, 3, 2), (10, 3, 2), (15, 2, 1), (3, 3, 3)])
def test_two_layer_matches_pymoo_multilayer(M: int, po: int, pi: int) -> None:
    expected = get_reference_directions(
        "multi-layer",
        get_reference_directions("das-dennis", M, n_partitions=po, scaling=1.0),
        get_reference_directions("das-dennis", M, n_partitions=pi, scaling=0.5),
    )
    W = das_dennis_two_layer(M, po, pi)
    np.testing.assert_array_equal(W, expected)
    inner = W[n_das_dennis(M, po) :]
    assert inner.min() >= 1 / (2 * M) - 1e-15  # the inner layer is w/2 + 1/(2M)


def test_refdirs_unit_and_frozen() -> None:
    R = RefDirs(das_dennis(3, 4))
    np.testing.assert_allclose(np.linalg.norm(R.unit, axis=1), 1.0, rtol=1e-15)
    assert (R.n_points, R.n_obj) == (15, 3)
    with pytest.raises(ValueError):
        R.unit[0, 0] = 2.0
    with pytest.raises(ValueError):
        RefDirs(np.zeros((2, 3)))


# --------------------------------------------------------------------------- normalisation


@pytest.mark.parametrize(("M", "p"), [(2, 5), (3, 12), (4, 6), (5, 4)])
def test_shifted_simplex_normalises_to_10_11(M: int, p: int) -> None:
    F = das_dennis(M, p) + 10.0
    mem = update_normalisation(F, np.arange(len(F)), Normalisation.initial(M))
    np.testing.assert_array_equal(mem.ideal, np.full(M, 10.0))
    np.testing.assert_array_equal(mem.nadir, np.full(M, 11.0))
    oracle = pm_nsga3.HyperplaneNormalization(M)
    oracle.update(F, nds=np.arange(len(F)))
    np.testing.assert_array_equal(mem.nadir, oracle.nadir_point)
    np.testing.assert_array_equal(mem.extremes, oracle.extreme_points)
    Fn = normalise(F, mem.ideal, mem.nadir)
    np.testing.assert_allclose(Fn, das_dennis(M, p), rtol=0, atol=1e-12)


def test_scaled_shifted_simplex() -> None:
    scale = np.array([1.0, 10.0, 100.0, 1000.0])
    F = das_dennis(4, 6) * scale + 10.0
    mem = update_normalisation(F, np.arange(len(F)), Normalisation.initial(4))
    np.testing.assert_allclose(mem.nadir, 10.0 + scale, rtol=1e-12)
    oracle = pm_nsga3.HyperplaneNormalization(4)
    oracle.update(F, nds=np.arange(len(F)))
    np.testing.assert_array_equal(mem.nadir, oracle.nadir_point)


def test_all_points_equal_uses_fallbacks_without_nan() -> None:
    F = np.full((30, 4), 3.0)
    mem = update_normalisation(F, np.arange(30), Normalisation.initial(4))
    np.testing.assert_array_equal(mem.nadir, np.full(4, 3.0))  # range 0 -> worst of pool
    Fn = normalise(F, mem.ideal, mem.nadir)  # denominator 0 -> 1e-12
    assert np.all(Fn == 0.0)
    sel, mem2 = nsga3_survival(F, np.zeros(30), 10, REFS4, None, np.random.default_rng(0))
    assert np.unique(sel).shape == (10,)
    assert np.all(np.isfinite(mem2.nadir))


def test_front_on_a_line_duplicated_extremes_singular() -> None:
    t = np.linspace(0.0, 1.0, 11)
    F = np.c_[t, 1 - t, np.full(11, 0.5), np.full(11, 0.5)]
    mem = update_normalisation(F, np.arange(11), Normalisation.initial(4))
    # extremes 3 and 4 are the same point -> singular -> worst of front (1, 1, .5, .5);
    # axes 3, 4 have zero range -> worst of pool, still .5 -> 1e-12 denominator
    np.testing.assert_array_equal(mem.extremes[2], mem.extremes[3])
    np.testing.assert_array_equal(mem.nadir, [1.0, 1.0, 0.5, 0.5])
    oracle = pm_nsga3.HyperplaneNormalization(4)
    oracle.update(F, nds=np.arange(11))
    np.testing.assert_array_equal(mem.nadir, oracle.nadir_point)
    assert np.all(np.isfinite(normalise(F, mem.ideal, mem.nadir)))
    sel, _ = nsga3_survival(F, None, 5, REFS4, None, np.random.default_rng(1))
    assert np.unique(sel).shape == (5,)


@pytest.mark.parametrize(
    ("E", "worst", "wof", "wop", "expected"),
    [
        # regular hyperplane: intercepts 3, 3 (<= worst)
        ([[1.0, 2.0], [2.0, 1.0]], [5.0, 5.0], [2.0, 2.0], [6.0, 6.0], [3.0, 3.0]),
        # intercepts beyond the cumulative worst are capped at it
        ([[1.0, 2.0], [2.0, 1.0]], [2.5, 4.0], [2.0, 2.0], [6.0, 6.0], [2.5, 3.0]),
        # negative intercept -> worst of front
        ([[1.0, 0.5], [3.0, 1.0]], [5.0, 5.0], [2.0, 1.5], [6.0, 6.0], [2.0, 1.5]),
        # singular (duplicated extremes) -> worst of front
        ([[1.0, 1.0], [1.0, 1.0]], [5.0, 5.0], [2.0, 1.5], [6.0, 6.0], [2.0, 1.5]),
        # tiny range on axis 1 -> worst of population on that axis
        ([[1.0, 1.0], [1.0, 1.0]], [5.0, 5.0], [2.0, 1e-7], [6.0, 7.0], [2.0, 7.0]),
        # intercept below 1e-6 rejects the plane
        ([[1e-7, 0.0], [0.0, 1.0]], [5.0, 5.0], [2.0, 3.0], [6.0, 7.0], [2.0, 3.0]),
    ],
)
def test_nadir_point_fallbacks(E, worst, wof, wop, expected) -> None:  # noqa: ANN001
    ideal = np.zeros(2)
    args = [np.asarray(a, dtype=float) for a in (E, worst, wof, wop)]
    got = nadir_point(args[0], ideal, *args[1:])
    np.testing.assert_allclose(got, expected, rtol=1e-12)
    oracle = pm_nsga3.get_nadir_point(args[0], ideal.copy(), *[a.copy() for a in args[1:]])
    np.testing.assert_array_equal(got, oracle)


def test_extreme_points_and_nadir_match_pymoo_random() -> None:
    rng = np.random.default_rng(7)
    for trial in range(200):
        M = int(rng.integers(2, 6))
        F = rng.random((int(rng.integers(1, 40)), M)) * rng.choice([1e-3, 1.0, 1e3], M)
        if trial % 3 == 0:
            F = np.round(F, 1)  # ties, duplicates, zeroed ASF entries
        ideal = F.min(axis=0) - rng.random(M) * 0.01
        prev = F[rng.integers(0, len(F), M)] if trial % 2 else None
        E = extreme_points(F, ideal, prev)
        E_pm = pm_nsga3.get_extreme_points_c(F, ideal, extreme_points=prev)
        np.testing.assert_array_equal(E, E_pm)
        worst, wof, wop = F.max(axis=0) + 0.1, F.max(axis=0), F.max(axis=0) + 0.05
        got = nadir_point(E, ideal, worst, wof, wop)
        exp = pm_nsga3.get_nadir_point(E, ideal, worst, wof.copy(), wop)
        np.testing.assert_array_equal(got, exp)


def test_update_ideal_worst_cumulative() -> None:
    ideal, worst = update_ideal_worst(
        np.array([[1.0, 5.0], [2.0, 3.0]]), np.full(2, np.inf), -np.full(2, np.inf)
    )
    np.testing.assert_array_equal(ideal, [1.0, 3.0])
    np.testing.assert_array_equal(worst, [2.0, 5.0])
    ideal, worst = update_ideal_worst(np.array([[1.5, 2.0]]), ideal, worst)
    np.testing.assert_array_equal(ideal, [1.0, 2.0])
    np.testing.assert_array_equal(worst, [2.0, 5.0])


# --------------------------------------------------------------------------- association


def test_associate_matches_pymoo_perpendicular_distance() -> None:
    rng = np.random.default_rng(3)
    for Fn in (rng.random((200, 4)), np.vstack([das_dennis(4, 6), np.zeros((1, 4))])):
        niche, dist = associate(Fn, REFS4)
        D = pm_perp_dist(Fn, REFS4.Z.copy())
        np.testing.assert_allclose(dist, D.min(axis=1), rtol=0, atol=1e-12)
        np.testing.assert_allclose(D[np.arange(len(Fn)), niche], D.min(axis=1), atol=1e-12)
    # the reference points themselves sit on their own lines
    niche, dist = associate(das_dennis(4, 6), REFS4)
    np.testing.assert_array_equal(niche, np.arange(84))
    assert dist.max() < 1e-15


def test_associate_accepts_plain_array() -> None:
    Fn = np.random.default_rng(0).random((20, 4))
    a = associate(Fn, REFS4)
    b = associate(Fn, das_dennis(4, 6))
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])


# --------------------------------------------------------------------------- niching


def _niching_frequencies(
    picker: str, n_select: int, rho: np.ndarray, niche: np.ndarray, dist: np.ndarray, trials: int
) -> tuple[np.ndarray, dict[tuple[int, ...], int]]:
    """Per-member selection frequency and the distribution of the picked niche counts."""
    freq = np.zeros(len(niche))
    counts: dict[tuple[int, ...], int] = {}
    rng = np.random.default_rng(11)
    for t in range(trials):
        if picker == "ours":
            a = niching(n_select, rho, niche, dist, rng)
        else:
            a = np.asarray(
                pm_nsga3.niching(
                    np.empty(len(niche)),
                    n_select,
                    rho.copy(),
                    niche,
                    dist,
                    random_state=np.random.default_rng(10_000 + t),
                )
            )
        assert np.unique(a).shape == (n_select,)
        freq[a] += 1
        key = tuple(np.bincount(niche[a], minlength=len(rho)))
        counts[key] = counts.get(key, 0) + 1
    return freq / trials, counts


NICHING_CASES = {
    # hand-made: ties for the closest (members 1, 2), count-0, count-1 and crowded niches
    "mixed": (
        6,
        np.array([0, 1, 0, 2, 1, 3]),
        np.array([0, 0, 0, 1, 1, 2, 3, 3, 3, 3, 4, 4, 5]),
        np.array([0.2, 0.1, 0.1, 0.5, 0.3, 0.9, 0.4, 0.3, 0.2, 0.1, 0.6, 0.7, 0.05]),
    ),
    # duplicates: one niche, all at the same distance -> uniform
    "duplicates": (3, np.array([0, 0]), np.zeros(8, dtype=int), np.full(8, 0.25)),
    # a single front (all counts 0), random niches with coarse distances
    "one_front": (
        7,
        np.zeros(5, dtype=int),
        np.array([0, 0, 1, 1, 1, 2, 3, 3, 4, 4, 4, 4]),
        np.array([1, 1, 2, 1, 1, 3, 2, 2, 1, 2, 3, 1]) / 4,
    ),
}


@pytest.mark.parametrize("case", sorted(NICHING_CASES))
def test_niching_distribution_matches_pymoo(case: str) -> None:
    n_select, rho, niche, dist = NICHING_CASES[case]
    trials = 3000
    p, ours = _niching_frequencies("ours", n_select, rho, niche, dist, trials)
    q, theirs = _niching_frequencies("pymoo", n_select, rho, niche, dist, trials)
    tol = 5 * np.sqrt(np.maximum(p * (1 - p), 1e-4) * 2 / trials) + 1e-9
    assert np.all(np.abs(p - q) <= tol), (p, q)
    keys = set(ours) | set(theirs)
    tv = 0.5 * sum(abs(ours.get(k, 0) - theirs.get(k, 0)) for k in keys) / trials
    assert tv < 0.05, (ours, theirs)
    if case == "mixed":
        # by hand: levels 0 = {closest of niche 0, member 5}, 1 = {2nd of niche 0, one each
        # of niches 1 and 4}, then one of the four level-2 members
        expected = {0: 0.625, 1: 0.8125, 2: 0.8125, 5: 1.0, 12: 0.0}
        for i, e in expected.items():
            assert abs(p[i] - e) < 0.04 and abs(q[i] - e) < 0.04, (i, p[i], q[i], e)
    if case == "duplicates":
        np.testing.assert_allclose(p, 3 / 8, atol=0.04)


def test_niching_edge_cases() -> None:
    rng = np.random.default_rng(0)
    niche = np.array([2, 2, 0])
    dist = np.array([0.3, 0.1, 0.2])
    np.testing.assert_array_equal(niching(3, np.zeros(3, int), niche, dist, rng), [0, 1, 2])
    np.testing.assert_array_equal(niching(5, np.zeros(3, int), niche, dist, rng), [0, 1, 2])
    assert niching(0, np.zeros(3, int), niche, dist, rng).shape == (0,)
    # count-0 niches first, each takes its closest member
    np.testing.assert_array_equal(niching(2, np.zeros(3, int), niche, dist, rng), [1, 2])
    # niche 2 already has 5: niche 0 goes first, then a random member of niche 2
    for _ in range(20):
        a = niching(2, np.array([0, 0, 5]), niche, dist, rng)
        assert 2 in a


# --------------------------------------------------------------------------- survival


def test_all_infeasible_picks_lowest_cv_and_keeps_memory() -> None:
    rng = np.random.default_rng(0)
    F = rng.random((50, 4))
    CV = rng.permutation(50) + 1.0
    mem = Normalisation(np.zeros(4), np.ones(4), None, None)
    sel, mem2 = nsga3_survival(F, CV, 10, REFS4, mem, rng)
    np.testing.assert_array_equal(sel, np.argsort(CV)[:10])
    assert mem2 is mem
    # ties in CV: stable by pool index
    CV = np.repeat([3.0, 1.0, 2.0], [4, 4, 4])
    sel, _ = nsga3_survival(F[:12], CV, 6, REFS4, None, rng)
    np.testing.assert_array_equal(sel, [4, 5, 6, 7, 8, 9])


def test_initial_memory_ignores_infeasible() -> None:
    F = np.array([[0.0, 0.0, 0.0, 0.0], [1.0, 2.0, 3.0, 4.0], [2.0, 1.0, 3.0, 4.0]])
    CV = np.array([1.0, 0.0, 0.0])
    _, mem = nsga3_survival(F, CV, 2, REFS4, None, np.random.default_rng(0))
    np.testing.assert_array_equal(mem.ideal, [1.0, 1.0, 3.0, 4.0])
    np.testing.assert_array_equal(mem.worst, [2.0, 2.0, 3.0, 4.0])


def test_first_front_kept_when_small_and_sizes() -> None:
    rng = np.random.default_rng(5)
    F = rng.random((200, 4))
    ranks = moocore.pareto_rank(F)
    n1 = int((ranks == 0).sum())
    sel, _ = nsga3_survival(F, np.zeros(200), n1 + 3, REFS4, None, rng)
    assert set(np.flatnonzero(ranks == 0)) <= set(sel)
    assert nsga3_survival(F, None, 0, REFS4, None, rng)[0].shape == (0,)
    np.testing.assert_array_equal(nsga3_survival(F, None, 500, REFS4, None, rng)[0], np.arange(200))
    sel, mem = nsga3_survival(np.zeros((0, 4)), np.zeros(0), 10, REFS4, None, rng)
    assert sel.shape == (0,) and np.all(np.isinf(mem.ideal))


def test_deterministic_given_seed_and_no_global_state(monkeypatch: pytest.MonkeyPatch) -> None:
    def boom(*args: object, **kwargs: object) -> None:
        raise AssertionError("global numpy random state used")

    for name in ("random", "rand", "randn", "randint", "permutation", "shuffle", "choice"):
        monkeypatch.setattr(np.random, name, boom)
    F = np.random.default_rng(1).random((120, 4))
    a = nsga3_survival(F, None, 60, REFS4, None, np.random.default_rng(42))[0]
    b = nsga3_survival(F, None, 60, das_dennis(4, 6), None, np.random.default_rng(42))[0]
    np.testing.assert_array_equal(a, b)
    c = nsga3_survival(F, None, 60, REFS4, None, np.random.default_rng(43))[0]
    assert not np.array_equal(a, c)  # the last front is split, so the seed matters


@st.composite
def pools(draw: st.DrawFn) -> tuple[np.ndarray, np.ndarray, int, int]:
    M = draw(st.integers(2, 5))
    N = draw(st.integers(1, 60))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    kind = draw(st.sampled_from(["float", "coarse", "dup"]))
    if kind == "float":
        F = rng.random((N, M)) * rng.choice([1e-3, 1.0, 1e4], M)
    elif kind == "coarse":
        F = rng.integers(0, 4, (N, M)).astype(float)  # many ties and duplicates
    else:
        F = np.repeat(rng.random((-(-N // 4), M)), 4, axis=0)[:N]
    p_inf = draw(st.sampled_from([0.0, 0.3, 0.8, 1.0]))
    CV = np.where(rng.random(N) < p_inf, rng.integers(1, 4, N) * 0.5, 0.0)
    n = draw(st.integers(0, N + 3))
    return F, CV, n, seed


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(pools())
def test_survival_properties(pool: tuple[np.ndarray, np.ndarray, int, int]) -> None:
    F, CV, n, seed = pool
    refs = RefDirs(das_dennis(F.shape[1], 4))
    sel, mem = nsga3_survival(F, CV, n, refs, None, np.random.default_rng(seed))
    check_survival(F, CV, n, sel)
    feas = np.flatnonzero(CV <= 0)
    if feas.shape[0]:
        for v in (mem.ideal, mem.worst, mem.extremes, mem.nadir):
            assert np.all(np.isfinite(v))
        assert np.all(mem.nadir >= mem.ideal)
        if n > 0:
            ranks, last = last_front_split(F[feas], min(n, feas.shape[0]))
            S = ranks <= last
            Fn_S = normalise(F[feas][S], mem.ideal, mem.nadir)
            chosen_S = np.isin(feas, sel)[S]
            check_water_filling(Fn_S, ranks[S], last, chosen_S, refs)
    # a second generation with memory still satisfies the invariants
    sel2, _ = nsga3_survival(F[::-1], CV[::-1], n, refs, mem, np.random.default_rng(seed + 1))
    check_survival(F[::-1], CV[::-1], n, sel2)


@pytest.mark.parametrize("constrained", [False, True])
def test_against_pymoo_over_generations(constrained: bool) -> None:
    """Same memory (ideal, worst, extremes, nadir) as pymoo generation after generation, the
    same fully kept fronts, the same infeasible fill, and water-filled niche counts."""
    rng = np.random.default_rng(2024)
    Z = das_dennis(4, 6)
    survival = pm_nsga3.ReferenceDirectionSurvival(Z)
    mem = None
    scale = np.array([1.0, 10.0, 100.0, 1000.0])
    for gen in range(25):
        F = rng.random((200, 4)) ** (1 + gen % 3) * scale + 5.0 - 0.01 * gen
        CV = np.where(rng.random(200) < 0.3, rng.random(200), 0.0) if constrained else np.zeros(200)
        n = 100
        theirs = pymoo_survival(survival, F, CV, n, seed=gen)
        ours, mem = nsga3_survival(F, CV, n, REFS4, mem, np.random.default_rng(gen))
        norm = survival.norm
        np.testing.assert_allclose(mem.ideal, norm.ideal_point, rtol=1e-12, atol=0)
        np.testing.assert_allclose(mem.worst, norm.worst_point, rtol=1e-12, atol=0)
        np.testing.assert_allclose(mem.extremes, norm.extreme_points, rtol=1e-12, atol=0)
        np.testing.assert_allclose(mem.nadir, norm.nadir_point, rtol=1e-12, atol=0)
        check_survival(F, CV, n, ours)
        check_survival(F, CV, n, theirs)
        feas = np.flatnonzero(CV <= 0)
        ranks, last = last_front_split(F[feas], min(n, len(feas)))
        S = ranks <= last
        Fn_S = normalise(F[feas][S], mem.ideal, mem.nadir)
        for sel in (ours, theirs):
            chosen = np.isin(feas, sel)
            assert chosen[ranks < last].all() and not chosen[ranks > last].any()
            check_water_filling(Fn_S, ranks[S], last, chosen[S])
        assert np.isin(feas, ours).sum() == np.isin(feas, theirs).sum()
        # infeasible fill is deterministic (distinct CVs)
        np.testing.assert_array_equal(np.sort(ours[CV[ours] > 0]), np.sort(theirs[CV[theirs] > 0]))


def test_niche_counts_distribution_against_pymoo() -> None:
    """One pool, many seeds: mean survivors per niche agree with pymoo's within noise."""
    rng = np.random.default_rng(99)
    F = rng.random((200, 4))
    trials = 150
    ours = np.zeros(84)
    theirs = np.zeros(84)
    mem = update_normalisation(F, moocore.pareto_rank(F) == 0, Normalisation.initial(4))
    niche, _ = associate(normalise(F, mem.ideal, mem.nadir), REFS4)
    for t in range(trials):
        survival = pm_nsga3.ReferenceDirectionSurvival(das_dennis(4, 6))
        b = pymoo_survival(survival, F, np.zeros(200), 100, seed=t)
        a, _ = nsga3_survival(F, None, 100, REFS4, None, np.random.default_rng(t))
        ours += np.bincount(niche[a], minlength=84)
        theirs += np.bincount(niche[b], minlength=84)
    ours /= trials
    theirs /= trials
    assert np.abs(ours - theirs).max() < 0.3, np.abs(ours - theirs).max()
    assert abs(ours.sum() - 100) < 1e-9
