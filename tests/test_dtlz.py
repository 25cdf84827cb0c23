"""DTLZ1-4: pymoo agreement, known front values, front samples and the Problem protocol."""

from __future__ import annotations

from math import comb

import numpy as np
import pytest

from archipel.shared.problems.base import Evaluation, Problem
from archipel.shared.problems.dtlz import DTLZ1, DTLZ2, DTLZ3, DTLZ4, make_dtlz

pymoo_problems = pytest.importorskip("pymoo.problems")

NAMES = ["dtlz1", "dtlz2", "dtlz3", "dtlz4"]


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("n_obj", [2, 3, 4, 5, 8])
def test_matches_pymoo(name: str, n_obj: int) -> None:
    problem = make_dtlz(name, n_obj)
    oracle = pymoo_problems.get_problem(name, n_var=problem.n_var, n_obj=n_obj)
    X = np.random.default_rng(n_obj).random((300, problem.n_var))
    X[:5] = np.round(X[:5])  # corners
    F = problem.evaluate(X).F
    G = oracle.evaluate(X)
    np.testing.assert_allclose(F, G, rtol=1e-12, atol=1e-12)


def test_custom_n_var_matches_pymoo() -> None:
    problem = make_dtlz("DTLZ3", 4, n_var=20)
    assert problem.k == 17
    oracle = pymoo_problems.get_problem("dtlz3", n_var=20, n_obj=4)
    X = np.random.default_rng(0).random((50, 20))
    np.testing.assert_allclose(problem.evaluate(X).F, oracle.evaluate(X), rtol=1e-12)


@pytest.mark.parametrize("cls", [DTLZ2, DTLZ3, DTLZ4])
@pytest.mark.parametrize("n_obj", [2, 3, 4, 6])
def test_sphere_front_at_optimal_distance(cls, n_obj: int) -> None:
    problem = cls(n_obj)
    rng = np.random.default_rng(1)
    X = problem.optimal_solutions(rng.random((200, n_obj - 1)))
    np.testing.assert_allclose(X[:, n_obj - 1 :], 0.5)
    F = problem.evaluate(X).F
    np.testing.assert_allclose(np.sum(F**2, axis=1), 1.0, rtol=1e-12)
    assert np.all(F >= 0)


@pytest.mark.parametrize("n_obj", [2, 3, 4, 6])
def test_dtlz1_front_at_optimal_distance(n_obj: int) -> None:
    problem = DTLZ1(n_obj)
    X = problem.optimal_solutions(np.random.default_rng(2).random((200, n_obj - 1)))
    F = problem.evaluate(X).F
    np.testing.assert_allclose(F.sum(axis=1), 0.5, rtol=1e-12)
    assert np.all(F >= 0)


def test_off_front_is_dominated_side() -> None:
    rng = np.random.default_rng(3)
    for name in NAMES:
        problem = make_dtlz(name, 4)
        X = rng.random((100, problem.n_var))
        F = problem.evaluate(X).F
        if name == "dtlz1":
            assert np.all(F.sum(axis=1) >= 0.5 - 1e-12)
        else:
            assert np.all(np.sum(F**2, axis=1) >= 1 - 1e-12)


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("n_obj", [2, 3, 4, 7])
def test_pareto_front_samples(name: str, n_obj: int) -> None:
    problem = make_dtlz(name, n_obj)
    Z = problem.pareto_front(500)
    assert Z.ndim == 2 and Z.shape[1] == n_obj
    assert n_obj <= Z.shape[0] <= 500
    # the largest Das-Dennis set within the budget
    p = next(p for p in range(1, 1000) if comb(p + n_obj, n_obj - 1) > 500)
    assert Z.shape[0] == comb(p + n_obj - 1, n_obj - 1)
    assert np.all(Z >= 0)
    if name == "dtlz1":
        np.testing.assert_allclose(Z.sum(axis=1), 0.5, rtol=1e-12)
    else:
        np.testing.assert_allclose(np.linalg.norm(Z, axis=1), 1.0, rtol=1e-12)
    assert np.unique(Z, axis=0).shape[0] == Z.shape[0]
    assert np.all(problem.hv_reference >= Z)


def test_pareto_front_has_the_extremes() -> None:
    Z = make_dtlz("dtlz2", 4).pareto_front(1000)
    assert Z.shape == (969, 4)
    for j in range(4):
        assert np.any(np.all(np.isclose(Z, np.eye(4)[j]), axis=1))


@pytest.mark.parametrize("name", NAMES)
def test_problem_protocol(name: str) -> None:
    problem = make_dtlz(name, 4)
    k = 5 if name == "dtlz1" else 10
    assert problem.n_obj == 4 and problem.n_var == 4 + k - 1 and problem.k == k
    assert problem.name == name.upper()
    np.testing.assert_array_equal(problem.xl, np.zeros(problem.n_var))
    np.testing.assert_array_equal(problem.xu, np.ones(problem.n_var))
    assert problem.objective_names == ("f1", "f2", "f3", "f4")
    assert problem.constraint_names == ()
    np.testing.assert_array_equal(problem.signs, np.ones(4))
    np.testing.assert_array_equal(problem.hv_ideal, np.zeros(4))
    np.testing.assert_allclose(problem.hv_reference, 0.55 if name == "dtlz1" else 1.1)
    ideal, reference = problem.hv_box()
    np.testing.assert_array_equal(ideal, problem.hv_ideal)
    np.testing.assert_array_equal(reference, problem.hv_reference)
    X = np.random.default_rng(0).random((7, problem.n_var))
    saved = X.copy()
    ev = problem.evaluate(X)
    np.testing.assert_array_equal(X, saved)
    assert ev.F.shape == (7, 4) and ev.V.shape == (7, 0) and ev.CV.shape == (7,)
    np.testing.assert_array_equal(ev.CV, 0.0)
    assert problem.evaluate(np.empty((0, problem.n_var))).F.shape == (0, 4)
    with pytest.raises(ValueError):
        problem.evaluate(X[:, :-1])


class _Square(Problem):
    """A problem of one's own that names its box: f = (x, 1 - x) on [0, 1]."""

    name, n_var, n_obj = "square", 1, 2
    xl, xu = np.zeros(1), np.ones(1)
    objective_names, constraint_names = ("a", "b"), ()
    signs = np.ones(2)
    hv_ideal, hv_reference = (0, 0), [1, 2]

    def evaluate(self, X: np.ndarray) -> Evaluation:
        F = np.concatenate([X, 1.0 - X], axis=1)
        return Evaluation(F, np.zeros((len(X), 0)), np.zeros(len(X)))


def test_hv_box_default_reads_the_problems_ideal_and_reference() -> None:
    ideal, reference = _Square().hv_box()
    assert ideal.dtype == reference.dtype == np.float64
    np.testing.assert_array_equal(ideal, [0.0, 0.0])
    np.testing.assert_array_equal(reference, [1.0, 2.0])


def test_dtlz4_alpha_and_factory_errors() -> None:
    assert DTLZ4(3).alpha == 100.0
    with pytest.raises(ValueError):
        make_dtlz("dtlz9", 3)
    with pytest.raises(ValueError):
        make_dtlz("dtlz2", 1)
    with pytest.raises(ValueError):
        make_dtlz("dtlz2", 4, n_var=3)
    assert make_dtlz(" Dtlz1 ", 3).n_var == 7
