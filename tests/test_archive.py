"""The merged archive: bounded, non-dominated, duplicate-free, deterministic."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from archipel.coordinator.archive import Archive, dominated_or_equal
from archipel.shared.moea.indicators import normalised_hypervolume
from archipel.shared.moea.population import Population
from archipel.shared.moea.ranking import constrained_nondominated
from archipel.shared.moea.refpoints import RefDirs, das_dennis

REFS = RefDirs(das_dennis(2, 12))


def evaluate(X: np.ndarray) -> Population:
    """A toy constrained bi-objective problem: F = (x0, 1 - x0 + x1), CV = max(0, x2 - 0.7).

    The Pareto set is x1 = 0, x2 <= 0.7; F and CV are functions of X, so repeated X agree.
    """
    X = np.asarray(X, dtype=float)
    F = np.column_stack([X[:, 0], 1.0 - X[:, 0] + X[:, 1]])
    CV = np.maximum(0.0, X[:, 2] - 0.7)
    return Population(X, F, CV[:, None], CV)


def random_pop(rng: np.random.Generator, n: int, grid: int = 10) -> Population:
    """n random solutions on a coarse grid (so that repeated X are common)."""
    return evaluate(rng.integers(0, grid + 1, (n, 3)) / grid)


def rows(P: Population) -> set[tuple[float, ...]]:
    return {tuple(r) for r in P.X.tolist()}


def first_front(P: Population) -> Population:
    _, first = np.unique(P.X, axis=0, return_index=True)
    P = P.take(np.sort(first))
    return P.take(constrained_nondominated(P.F, P.CV))


def brute_dominated_or_equal(front: Population, by: Population) -> bool:
    def weakly(b: int, a: int) -> bool:
        fa, fb = front.CV[a] <= 0, by.CV[b] <= 0
        if fa and fb:
            return bool(np.all(by.F[b] <= front.F[a]))
        if fb:
            return True
        return not fa and by.CV[b] <= front.CV[a]

    return all(any(weakly(b, a) for b in range(len(by))) for a in range(len(front)))


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 2**32 - 1),
    capacity=st.integers(1, 30),
    sizes=st.lists(st.integers(0, 40), min_size=1, max_size=8),
)
def test_invariants_over_random_sequences(seed, capacity, sizes):
    rng = np.random.default_rng(seed)
    archive = Archive(capacity, REFS, 3, 2, 1)
    twin = Archive(capacity, REFS, 3, 2, 1)
    for i, n in enumerate(sizes):
        pop = random_pop(rng, n)
        before = archive.version
        changed = archive.add(pop, source=str(i % 3))
        assert twin.add(pop, source=str(i % 3)) == changed
        assert archive.version == before + int(changed)
        P = archive.population
        assert len(P) <= capacity
        assert constrained_nondominated(P.F, P.CV).all()  # nothing dominated
        assert np.unique(P.X, axis=0).shape[0] == len(P)  # no repeated X
        assert sum(archive.contributors.values()) == len(P)
        if P.feasible.any():
            assert P.feasible.all()  # feasible beats infeasible
    # a deterministic function of the inputs in order
    np.testing.assert_array_equal(archive.population.X, twin.population.X)
    np.testing.assert_array_equal(archive.sources, twin.sources)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), na=st.integers(0, 40), nb=st.integers(0, 40))
def test_under_capacity_is_the_first_front_of_the_union(seed, na, nb):
    rng = np.random.default_rng(seed)
    A, B = random_pop(rng, na), random_pop(rng, nb)
    archive = Archive(na + nb + 1, REFS, 3, 2, 1)
    archive.add(A, "1")
    archive.add(B, "2")
    assert rows(archive.population) == rows(first_front(Population.concat(A, B)))
    # the test "the merged front dominates or equals each island's final front" holds exactly
    # when the capacity is never exceeded
    for island in (A, B):
        front = first_front(island)
        assert dominated_or_equal(front, archive.population)
        assert brute_dominated_or_equal(front, archive.population)


def test_dominated_population_changes_nothing():
    archive = Archive(50, REFS, 3, 2, 1)
    front = evaluate([[0.0, 0.0, 0.0], [0.5, 0.0, 0.0], [1.0, 0.0, 0.0]])
    assert archive.add(front, "1")
    X, version = archive.population.X.copy(), archive.version
    dominated = evaluate([[0.2, 0.3, 0.0], [0.5, 0.1, 0.5], [0.5, 0.0, 0.9]])
    assert not archive.add(dominated, "2")
    assert not archive.add(front, "3")  # the same solutions again: duplicates
    assert not archive.add(Population.empty(3, 2, 1), "4")
    assert archive.version == version
    np.testing.assert_array_equal(archive.population.X, X)
    assert archive.contributors == {"1": 3}


def test_feasible_beats_infeasible_and_min_cv_until_then():
    archive = Archive(50, REFS, 3, 2, 1)
    assert archive.add(evaluate([[0.0, 0.0, 0.9], [1.0, 0.0, 0.8], [0.5, 0.5, 0.8]]), "1")
    # no feasible yet: the minimum-CV solutions, whatever their objectives
    assert rows(archive.population) == {(1.0, 0.0, 0.8), (0.5, 0.5, 0.8)}
    assert archive.hv(np.zeros(2), np.full(2, 2.0)) == 0.0
    assert archive.add(evaluate([[0.5, 0.9, 0.1]]), "2")  # poor objectives but feasible
    assert rows(archive.population) == {(0.5, 0.9, 0.1)}
    assert archive.contributors == {"2": 1}


def test_duplicates_keep_the_first_source():
    archive = Archive(50, REFS, 3, 2, 1)
    a = evaluate([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    assert archive.add(a, "1")
    assert len(archive) == 2
    assert archive.add(evaluate([[1.0, 0.0, 0.0], [0.5, 0.0, 0.0]]), "2")
    assert archive.contributors == {"1": 2, "2": 1}
    source_of = dict(zip(map(tuple, archive.population.X.tolist()), archive.sources, strict=True))
    assert source_of[(1.0, 0.0, 0.0)] == "1"


def test_truncation_spreads_over_the_front():
    archive = Archive(13, REFS, 3, 2, 1)
    x0 = np.linspace(0.0, 1.0, 121)
    X = np.column_stack([x0, np.zeros_like(x0), np.zeros_like(x0)])
    assert archive.add(evaluate(X), "1")
    P = archive.population
    assert len(P) == 13
    # one member near each of the 13 reference directions of a linear front: both ends kept
    assert P.F[:, 0].min() == 0.0 and P.F[:, 0].max() == 1.0
    assert np.diff(np.sort(P.F[:, 0])).min() > 0.04
    # members cannot be changed from outside
    with pytest.raises(ValueError):
        P.X[0, 0] = 5.0


def test_hv_of_feasible_members():
    archive = Archive(50, REFS, 3, 2, 1)
    pop = evaluate([[0.2, 0.0, 0.0], [0.6, 0.0, 0.0], [0.1, 0.0, 0.9]])
    archive.add(pop)
    assert archive.contributors == {}  # no source given
    ideal, ref = np.zeros(2), np.full(2, 1.5)
    feasible = archive.population.F[archive.population.feasible]
    assert archive.hv(ideal, ref) == pytest.approx(normalised_hypervolume(feasible, ideal, ref))
    assert archive.hv(ideal, ref) > 0.0


def test_shape_mismatch_and_bad_rows():
    archive = Archive(10, REFS, 3, 2, 1)
    with pytest.raises(ValueError, match="shapes"):
        archive.add(Population(np.zeros((1, 2)), np.zeros((1, 2)), np.zeros((1, 1)), np.zeros(1)))
    bad = evaluate([[0.1, 0.0, 0.0], [0.3, 0.0, 0.0]])
    bad.F[1, 0] = np.nan
    assert archive.add(bad, "1")
    assert rows(archive.population) == {(0.1, 0.0, 0.0)}
    with pytest.raises(ValueError, match="capacity"):
        Archive(0, REFS, 3, 2, 1)


def test_dominated_or_equal_cases():
    def P(F, CV):
        F, CV = np.asarray(F, float), np.asarray(CV, float)
        return Population(np.zeros((len(F), 1)), F, CV[:, None], CV)

    by = P([[0.0, 1.0], [1.0, 0.0]], [0.0, 0.0])
    assert dominated_or_equal(P([[0.0, 1.0], [2.0, 0.5]], [0.0, 0.0]), by)
    assert not dominated_or_equal(P([[0.5, 0.5]], [0.0]), by)
    assert dominated_or_equal(P([[-5.0, -5.0]], [1.0]), by)  # infeasible loses to feasible
    assert not dominated_or_equal(P([[0.0, 1.0]], [0.0]), P([[0.0, 0.0]], [0.1]))
    assert dominated_or_equal(P([[0.0, 0.0]], [0.2]), P([[9.0, 9.0]], [0.2]))  # equal CV
    assert dominated_or_equal(P(np.zeros((0, 2)), []), by)
    assert not dominated_or_equal(by, P(np.zeros((0, 2)), []))
    rng = np.random.default_rng(1)
    for _ in range(30):
        a = P(rng.integers(0, 4, (8, 2)), rng.integers(0, 2, 8) * rng.integers(0, 3, 8))
        b = P(rng.integers(0, 4, (6, 2)), rng.integers(0, 2, 6) * rng.integers(0, 3, 6))
        assert dominated_or_equal(a, b) == brute_dominated_or_equal(a, b)


# -- objective values are re-evaluated, never believed ------------------------------------------
class Toy:
    """The toy problem of :func:`evaluate` as a Problem on [0, 1]^3, counting the rows and
    calls it evaluates."""

    name, n_var, n_obj = "toy", 3, 2
    xl, xu = np.zeros(3), np.ones(3)
    objective_names, constraint_names = ("f1", "f2"), ("c",)

    def __init__(self) -> None:
        self.rows = self.calls = 0

    def evaluate(self, X: np.ndarray):
        self.rows += len(X)
        self.calls += 1
        return evaluate(X)


def checked(capacity: int = 50) -> tuple[Archive, Toy]:
    toy = Toy()
    return Archive(capacity, REFS, 3, 2, 1, problem=toy), toy


def honest_front() -> Population:
    return evaluate(np.column_stack([np.linspace(0.0, 1.0, 6), np.zeros(6), np.zeros(6)]))


def rows_of(archive: Archive) -> set[tuple[float, ...]]:
    return rows(archive.population)


def test_forged_objective_values_are_refused_and_counted():
    archive, _ = checked()
    assert archive.add(honest_front(), "0")
    before, version = archive.population.X.copy(), archive.version
    forged = evaluate([[0.3, 0.2, 0.0], [0.7, 0.1, 0.0]])
    forged.F[:] = -100.0  # claims to dominate everything
    assert not archive.add(forged, "9")
    assert archive.version == version
    np.testing.assert_array_equal(archive.population.X, before)
    assert archive.refused == {"9": {"mismatch": 2}} and archive.last_refused == {
        "9": {"mismatch": 2}
    }


def test_non_finite_out_of_bounds_and_false_feasible_rows_are_refused_by_reason():
    archive, toy = checked()
    rows = evaluate([[0.1, 0.0, 0.0], [0.2, 0.0, 0.0], [0.3, 0.0, 0.0], [0.4, 0.0, 0.95]])
    rows.F[0, 1] = np.nan  # non-finite
    rows.X[1, 1] = -0.5  # outside [0, 1]
    rows.V[3], rows.CV[3] = 0.0, 0.0  # infeasible (x2 > 0.7), claimed feasible
    assert archive.add(rows, "1")
    assert rows_of(archive) == {(0.3, 0.0, 0.0)}
    assert archive.refused["1"] == {"non_finite": 1, "out_of_bounds": 1, "false_feasible": 1}
    assert toy.rows == 2  # the cheap checks refused two rows without evaluating them


def test_what_a_forged_row_would_have_shadowed_is_merged_after_all():
    """A forged row that dominates its batch makes the honest rows look dominated; once it
    is refused the merge is done again and they enter, checked in their turn."""
    archive, toy = checked()
    honest = honest_front()
    forged = evaluate([[0.5, 0.5, 0.0]])
    forged.F[:] = -100.0
    assert archive.add(Population.concat(forged, honest), "0")
    assert rows_of(archive) == rows(honest)
    np.testing.assert_array_equal(archive.sources, ["0"] * 6)
    assert archive.refused == {"0": {"mismatch": 1}}
    assert toy.calls == 2 and toy.rows == 1 + 6 and archive.rechecked == 7


def test_only_rows_that_would_become_members_are_evaluated_all_in_one_call():
    archive, toy = checked()
    assert archive.add(honest_front(), "0")
    assert toy.rows == 6
    dominated = evaluate([[0.2, 0.3, 0.0], [0.5, 0.1, 0.5], [0.5, 0.0, 0.9]])
    assert not archive.add(dominated, "1") and toy.rows == 6  # nothing new: no evaluation
    assert not archive.add(honest_front(), "2") and toy.rows == 6  # repeated X: none either
    a = evaluate([[0.1, 0.0, 0.0], [0.9, 0.5, 0.0]])  # one new member, one dominated
    b = evaluate([[0.3, 0.0, 0.0]])
    calls = toy.calls
    assert archive.add_many([(a, "1"), (b, "2")])
    assert toy.calls == calls + 1 and toy.rows == 6 + 2
    assert archive.contributors == {"0": 6, "1": 1, "2": 1} and not archive.refused


def test_values_off_in_the_last_bits_are_kept_as_sent_beyond_the_tolerance_refused():
    archive, toy = checked()
    pop = honest_front()
    pop.F[1:] *= 1 + 1e-13  # another batch, another summation order
    assert archive.add(pop, "0") and not archive.refused and toy.calls == 1
    np.testing.assert_array_equal(archive.population.F, pop.F)  # no second merge needed
    pop.F[2] *= 1 + 1e-6  # beyond the tolerance
    archive, _ = checked()
    assert archive.add(pop, "0")
    assert archive.refused == {"0": {"mismatch": 1}} and len(archive) == 5


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1), sizes=st.lists(st.integers(0, 30), min_size=1, max_size=5))
def test_with_honest_inputs_checking_changes_nothing(seed, sizes):
    """Honest rows pass; a checked archive equals an unchecked one, merge by merge, and
    add_many equals the same adds one by one."""
    rng = np.random.default_rng(seed)
    pops = [(random_pop(rng, n), str(i % 2)) for i, n in enumerate(sizes)]
    plain, (one_by_one, _), (at_once, toy) = Archive(12, REFS, 3, 2, 1), checked(12), checked(12)
    for pop, src in pops:
        assert plain.add(pop, src) == one_by_one.add(pop, src)
    at_once.add_many(pops)
    assert toy.calls <= 1 and not one_by_one.refused and not at_once.refused
    for a in (one_by_one, at_once):
        assert a.version == plain.version
        np.testing.assert_array_equal(a.population.X, plain.population.X)
        np.testing.assert_array_equal(a.sources, plain.sources)
