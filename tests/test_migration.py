"""Migration policies: diverse emigrants from the first front, immigrant checks, settings."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from archipel.island.migration import MigrationSettings, immigrant_population, select_emigrants
from archipel.shared.moea.population import Population
from archipel.shared.moea.ranking import constrained_nondominated
from archipel.shared.moea.refpoints import RefDirs, das_dennis
from archipel.shared.moea.survival import Normalisation, associate, normalise


def population(F: np.ndarray, CV: np.ndarray | None = None, n_var: int = 3) -> Population:
    n = F.shape[0]
    CV = np.zeros(n) if CV is None else CV
    X = np.arange(n * n_var, dtype=float).reshape(n, n_var)
    return Population(X, F, CV[:, None], CV)


def known_memory(ideal: np.ndarray, nadir: np.ndarray) -> Normalisation:
    return Normalisation(ideal, nadir.copy(), None, nadir)


@settings(max_examples=150, deadline=None)
@given(
    n_pop=st.integers(1, 60),
    n_obj=st.integers(2, 4),
    n=st.integers(0, 25),
    infeasible=st.floats(0.0, 1.0),
    use_memory=st.booleans(),
    seed=st.integers(0, 2**32 - 1),
)
def test_emigrants_properties(n_pop, n_obj, n, infeasible, use_memory, seed):
    rng = np.random.default_rng(seed)
    F = rng.random((n_pop, n_obj))
    F[:, -1] = 1.0 - F[:, :-1].mean(axis=1) + 0.1 * rng.random(n_pop)  # a spread-out front
    CV = np.where(rng.random(n_pop) < infeasible, rng.integers(1, 4, n_pop).astype(float), 0.0)
    pop = population(F, CV)
    refs = RefDirs(das_dennis(n_obj, 4))
    memory = (
        known_memory(F.min(axis=0) - 0.1, F.max(axis=0) + 0.1)
        if use_memory
        else Normalisation.initial(n_obj)
    )
    picked = select_emigrants(pop, n, refs, memory, np.random.default_rng(seed))
    front = constrained_nondominated(F, CV).nonzero()[0]
    assert picked.shape == (min(n, front.shape[0]),)
    assert np.unique(picked).shape == picked.shape
    assert np.isin(picked, front).all()
    if front.shape[0] > n > 0:
        Ff = F[front]
        ideal, nadir = (
            (memory.ideal, memory.nadir) if use_memory else (Ff.min(axis=0), Ff.max(axis=0))
        )
        niche, _ = associate(normalise(F[picked], ideal, nadir.copy()), refs)
        all_niches, _ = associate(normalise(Ff, ideal, nadir.copy()), refs)
        n_distinct = min(n, np.unique(all_niches).shape[0])
        assert np.unique(niche[:n_distinct]).shape[0] == n_distinct
    again = select_emigrants(pop, n, refs, memory, np.random.default_rng(seed))
    np.testing.assert_array_equal(picked, again)


def test_least_crowded_niche_first_and_closest_first():
    refs = RefDirs(das_dennis(2, 2))  # directions (0, 1), (.5, .5), (1, 0)
    memory = known_memory(np.zeros(2), np.ones(2))
    # one lone member near (1, 0); three near the centre (one on the line); two near (0, 1)
    F = np.array(
        [
            [0.5, 0.5],
            [0.45, 0.56],
            [0.56, 0.45],
            [0.05, 1.0],
            [0.0, 1.05],
            [1.0, 0.0],
        ]
    )
    pop = population(F)
    for seed in range(20):
        rng = np.random.default_rng(seed)
        assert select_emigrants(pop, 1, refs, memory, rng).tolist() == [5]
        # then the two-member niche (its member on the line), then the centre's on the line
        picks = select_emigrants(pop, 3, refs, memory, np.random.default_rng(seed)).tolist()
        assert picks == [5, 4, 0]
        # round two: the second closest of the crowded niches, after every niche had one
        picks = select_emigrants(pop, 5, refs, memory, np.random.default_rng(seed)).tolist()
        assert picks[:4] == [5, 4, 0, 3] and picks[4] in (1, 2)


def test_dominated_members_never_emigrate():
    F = np.array([[0.0, 1.0], [1.0, 0.0], [2.0, 2.0], [3.0, 3.0], [0.5, 0.5]])
    pop = population(F)
    refs = RefDirs(das_dennis(2, 3))
    picks = select_emigrants(pop, 2, refs, Normalisation.initial(2), np.random.default_rng(0))
    assert set(picks.tolist()) <= {0, 1, 4}
    everyone = select_emigrants(pop, 10, refs, Normalisation.initial(2), np.random.default_rng(0))
    assert sorted(everyone.tolist()) == [0, 1, 4]


def test_infeasible_front_is_the_minimum_cv():
    F = np.array([[0.0, 1.0], [1.0, 0.0], [0.5, 0.5], [0.2, 0.2]])
    CV = np.array([2.0, 1.0, 1.0, 3.0])
    pop = population(F, CV)
    refs = RefDirs(das_dennis(2, 3))
    picks = select_emigrants(pop, 1, refs, Normalisation.initial(2), np.random.default_rng(0))
    assert picks.tolist()[0] in (1, 2)
    picks = select_emigrants(pop, 5, refs, Normalisation.initial(2), np.random.default_rng(0))
    assert sorted(picks.tolist()) == [1, 2]


def batch(X, F=None, CV=None) -> Population:
    X = np.asarray(X, dtype=float)
    n = X.shape[0]
    F = np.zeros((n, 2)) if F is None else np.asarray(F, dtype=float)
    CV = np.zeros(n) if CV is None else np.asarray(CV, dtype=float)
    return Population(X, F, CV[:, None], CV)


def test_immigrants_concatenated_and_checked():
    xl, xu = np.zeros(2), np.ones(2)
    good = batch([[0.1, 0.2], [0.0, 1.0]])
    out_of_bounds = batch([[0.5, 0.5], [1.5, 0.5], [-0.1, 0.0]])
    nan = batch([[0.5, 0.5], [0.5, 0.5]], F=[[np.nan, 0.0], [0.0, 0.0]], CV=[0.0, -1.0])
    wrong_shape = batch([[0.1, 0.2, 0.3]])
    pop, dropped = immigrant_population([good, out_of_bounds, nan, wrong_shape], 2, 2, 1, xl, xu)
    assert dropped == 2 + 2 + 1
    np.testing.assert_array_equal(pop.X, [[0.1, 0.2], [0.0, 1.0], [0.5, 0.5]])
    assert pop.F.shape == (3, 2) and pop.V.shape == (3, 1) and pop.CV.shape == (3,)
    assert pop.X.dtype == np.float64


def test_immigrants_empty_and_scalar_bounds():
    pop, dropped = immigrant_population([], 2, 2, 1, 0.0, 1.0)
    assert len(pop) == 0 and dropped == 0 and pop.X.shape == (0, 2)
    pop, dropped = immigrant_population([batch([[0.5, 2.0]])], 2, 2, 1, 0.0, 1.0)
    assert len(pop) == 0 and dropped == 1
    pop, dropped = immigrant_population([batch([[0.5, 2.0]])], 2, 2, 1, 0.0, [1.0, 2.0])
    assert len(pop) == 1 and dropped == 0


def test_settings_defaults_and_validation():
    s = MigrationSettings()
    assert (s.interval, s.size, s.topology, s.k, s.mode) == (10, 5, "ring", 2, "async")
    MigrationSettings(interval=1, size=0, topology="none", mode="sync")
    for kwargs, field in [
        ({"interval": 0}, "interval"),
        ({"size": -1}, "size"),
        ({"k": 0}, "k"),
        ({"interval": 2.5}, "interval"),
        ({"size": True}, "size"),
        ({"topology": "star"}, "topology"),
        ({"mode": "bsp"}, "mode"),
    ]:
        with pytest.raises(ValueError, match=f"migration.{field}"):
            MigrationSettings(**kwargs)
