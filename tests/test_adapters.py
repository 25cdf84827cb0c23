"""The ecosystem adapters: pymoo problems evaluate on archipel as pymoo evaluates them, and a
row-wise function is vectorised with its outputs checked."""

from __future__ import annotations

import pickle
import sys

import numpy as np
import pytest
from pymoo.core.individual import calc_cv
from pymoo.problems import get_problem

from archipel.problems import from_function, from_pymoo
from archipel.shared.errors import InputError
from archipel.shared.problems.checked import ProblemError, as_problem


def _sample(problem, n=64, seed=0):
    rng = np.random.default_rng(seed)
    return problem.xl + rng.random((n, problem.n_var)) * (problem.xu - problem.xl)


@pytest.mark.parametrize(
    ("name", "kw"),
    [
        ("zdt1", {}),
        ("dtlz2", {"n_obj": 4}),
        ("mw1", {}),
        ("c1dtlz1", {"n_obj": 3, "n_var": 7}),
        ("g5", {}),  # two inequality and three equality constraints
    ],
)
def test_pymoo_problems_agree_with_pymoo(name, kw):
    ref = get_problem(name, **kw)
    p = as_problem(from_pymoo(name, **kw))
    X = _sample(p)
    out = ref.evaluate(X, return_as_dictionary=True)
    ev = p.evaluate(X)
    assert (p.n_var, p.n_obj) == (ref.n_var, ref.n_obj)
    assert p.name == ref.name()
    np.testing.assert_array_equal(p.xl, np.broadcast_to(ref.xl, (ref.n_var,)))
    np.testing.assert_array_equal(ev.F, out["F"])
    assert ev.V.shape == (len(X), ref.n_ieq_constr + ref.n_eq_constr)
    np.testing.assert_allclose(ev.CV, calc_cv(out.get("G"), out.get("H")), rtol=1e-12, atol=0)
    if ref.n_ieq_constr + ref.n_eq_constr:
        assert (ev.CV > 0).any()  # the sample has infeasible points: the test can fail
    else:
        assert not ev.CV.any()


def test_a_pymoo_problem_object_pickles_and_keeps_its_box():
    p = from_pymoo(get_problem("dtlz2", n_obj=3))
    assert p.recipe is None  # an object has no recipe: a name has
    q = pickle.loads(pickle.dumps(p))
    X = _sample(p, 8)
    np.testing.assert_array_equal(q.evaluate(X), p.evaluate(X))
    assert np.all(p.hv_ideal < p.hv_reference)
    assert from_pymoo("dtlz2", n_obj=3).recipe == (
        "archipel.problems:from_pymoo",
        {"problem": "dtlz2", "n_obj": 3},
    )


def test_from_pymoo_refuses_what_is_not_a_pymoo_problem():
    with pytest.raises(InputError, match="expected a pymoo Problem"):
        from_pymoo(object())
    with pytest.raises(InputError, match="from_pymoo\\('nope'\\)"):
        from_pymoo("nope")


def test_from_pymoo_without_pymoo_says_how_to_get_it(monkeypatch):
    monkeypatch.setitem(sys.modules, "pymoo.core.problem", None)  # import fails as if absent
    with pytest.raises(InputError, match="from_pymoo needs pymoo, an optional extra"):
        from_pymoo("zdt1")


def _two(x):
    return x.sum(), (1 - x).sum()


def _constrained(x):
    return [x[0], 1 - x[0] + x[1:].sum()], [0.2 - x[0]]


def test_from_function_is_vectorised_row_by_row():
    p = as_problem(from_function(_two, [0, 0, 0], [1, 1, 1], n_obj=2))
    X = _sample(p, 10)
    ev = p.evaluate(X)
    np.testing.assert_array_equal(ev.F, np.stack([X.sum(1), (1 - X).sum(1)], axis=1))
    assert p.name == "_two" and p.n_var == 3
    c = as_problem(from_function(_constrained, 0.0, 1.0, 2, 1, n_var=4, name="c"))
    X = _sample(c, 10, seed=3)
    ev = c.evaluate(X)
    np.testing.assert_array_equal(ev.CV, np.maximum(0.2 - X[:, 0], 0))
    assert (ev.CV > 0).any() and (ev.CV == 0).any()
    assert pickle.loads(pickle.dumps(from_function(_two, 0, 1, 2, n_var=2))).f is _two


def test_from_function_bad_outputs_say_which_row():
    def short(x):
        return [x[0]] if x[0] > 0.5 else [x[0], x[1]]

    p = as_problem(from_function(short, [0, 0], [1, 1], 2))
    X = np.array([[0.1, 0.1], [0.9, 0.1]])
    with pytest.raises(ProblemError, match="row 1: short returned 1 objectives"):
        p.evaluate(X)
    nan = as_problem(from_function(lambda x: [x[0], np.nan], [0, 0], [1, 1], 2, name="n"))
    with pytest.raises(ProblemError, match="F row 0 is nan"):
        nan.evaluate(X)
    with pytest.raises(ProblemError, match=r"must return \(objectives, constraints\)"):
        as_problem(from_function(lambda x: [1.0, 2.0, 3.0], [0, 0], [1, 1], 2, 1)).evaluate(X)
