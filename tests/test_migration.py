"""Migration policies: diverse emigrants from the first front, immigrant checks, settings."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from archipel.island.migration import (
    MigrationSettings,
    NeighbourFilter,
    immigrant_population,
    select_emigrants,
)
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


class Square:
    """A toy problem on [0, 1]^2 (or other bounds): F = (x0, x1^2), one constraint
    x0 + x1 <= 1.5."""

    n_var, n_obj, constraint_names = 2, 2, ("sum",)

    def __init__(self, xl=0.0, xu=1.0) -> None:
        self.xl, self.xu = np.broadcast_to(xl, (2,)), np.broadcast_to(xu, (2,))

    def evaluate(self, X):
        X = np.asarray(X, dtype=float)
        CV = np.maximum(0.0, X.sum(axis=1) - 1.5)
        return Population(X, np.column_stack([X[:, 0], X[:, 1] ** 2]), CV[:, None], CV)


def batch(X, problem=None) -> Population:
    """Rows of X with the values ``problem`` (a Square) gives them: an honest batch."""
    return (problem or Square()).evaluate(X)


def test_immigrants_concatenated_re_evaluated_and_refused_by_reason():
    good = batch([[0.1, 0.2], [0.0, 1.0]])
    out_of_bounds = batch([[0.5, 0.5], [1.5, 0.5], [-0.1, 0.0]])
    nan = batch([[0.5, 0.5], [0.5, 0.5], [0.2, 0.2]])
    nan.F[0, 0], nan.CV[1] = np.nan, -1.0
    wrong_shape = Population(np.zeros((1, 3)), np.zeros((1, 2)), np.zeros((1, 1)), np.zeros(1))
    forged = batch([[0.3, 0.3], [0.9, 0.9], [0.4, 0.4]])
    forged.F[0] = -100.0  # better than anything
    forged.V[1], forged.CV[1] = 0.0, 0.0  # infeasible (0.9 + 0.9 > 1.5), claimed feasible
    pop, refused = immigrant_population([good, out_of_bounds, nan, wrong_shape, forged], Square())
    assert refused == {
        "out_of_bounds": 2,
        "non_finite": 2,
        "shape": 1,
        "mismatch": 1,
        "false_feasible": 1,
    }
    np.testing.assert_array_equal(
        pop.X, [[0.1, 0.2], [0.0, 1.0], [0.5, 0.5], [0.2, 0.2], [0.4, 0.4]]
    )
    assert pop.F.shape == (5, 2) and pop.V.shape == (5, 1) and pop.CV.shape == (5,)
    assert pop.X.dtype == np.float64


def test_immigrants_off_in_the_last_bits_are_kept_as_sent():
    sent = batch([[0.1, 0.3], [0.6, 0.7]])
    sent.F[:, 1] *= 1 + 1e-14  # the sender's evaluation, off in the last bits
    pop, refused = immigrant_population([sent], Square())
    assert refused == {} and pop.F.tobytes() == sent.F.tobytes()


def test_immigrants_empty_and_scalar_bounds():
    pop, refused = immigrant_population([], Square())
    assert len(pop) == 0 and refused == {} and pop.X.shape == (0, 2)
    wide = Square(0.0, [1.0, 2.0])
    pop, refused = immigrant_population([batch([[0.5, 2.0]], wide)], Square())
    assert len(pop) == 0 and refused == {"out_of_bounds": 1}
    pop, refused = immigrant_population([batch([[0.5, 2.0]], wide)], wide)
    assert len(pop) == 1 and refused == {}


def test_batches_only_from_in_neighbours_of_the_current_or_just_previous_topology():
    f = NeighbourFilter(grace=2.0)
    b = {src: {"src": src} for src in "abcz"}
    assert f.admit([b["a"]], 0.0) == ([], 0)  # no topology yet: held
    f.adopt(["a", "b"], 0.5)
    assert f.admit([], 0.6) == ([b["a"]], 0)  # the topology came: taken
    f.adopt(["c"], 3.0)  # b is no longer an in-neighbour, but for a grace
    assert f.admit([b["z"]], 3.5) == ([], 0)  # z may be in a topology not here yet
    assert f.admit([b["b"], b["c"]], 4.9) == ([b["b"], b["c"]], 0)
    assert f.admit([b["b"]], 5.1) == ([], 0)  # the grace is over: b waits
    assert f.admit([], 5.6) == ([], 1)  # z was held too long
    assert f.admit([], 7.2) == ([], 1)  # b too
    assert f.held == [] and not f.accepts("z", 7.2)
    small = NeighbourFilter(limit=2)
    assert small.admit([b["z"], b["z"], b["z"]], 0.0) == ([], 1)  # the oldest held goes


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
