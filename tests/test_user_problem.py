"""A user's own problem: the checks of as_problem, its defaults, load_problem and the run
configuration's description of it (fingerprint, missing or changed module)."""

from __future__ import annotations

import sys

import numpy as np
import pytest
from support.user_problem import MODULE, SOURCE, write_module

from archipel.shared.problems.checked import (
    CheckedProblem,
    ProblemError,
    as_problem,
    generation0_box,
    hv_box_note,
)
from archipel.shared.problems.dtlz import make_dtlz
from archipel.shared.problems.registry import problem_from_config, with_hv_box
from archipel.shared.problems.user import (
    ProblemModuleError,
    load_problem,
    python_problem_config,
)


class Plain:
    """Two objectives of a box, the smallest problem of the protocol."""

    n_var, n_obj, xl, xu = 3, 2, 0.0, 1.0

    def __init__(self, bad=None):
        self.bad = bad

    def evaluate(self, X):
        F = np.stack([X.sum(axis=1), (1 - X).sum(axis=1)], axis=1)
        if self.bad is not None:
            F[17, 1] = self.bad
        return F


def test_defaults_are_filled_in():
    p = as_problem(Plain(), name="plain")
    assert isinstance(p, CheckedProblem)
    assert p.name == "plain" and p.n_constr == 0
    assert p.objective_names == ("f1", "f2") and p.variable_names == ("x0", "x1", "x2")
    assert p.xl.tolist() == [0, 0, 0] and p.xu.tolist() == [1, 1, 1]
    assert p.signs.tolist() == [1, 1]
    ev = p.evaluate(np.full((5, 3), 0.5))
    assert ev.F.shape == (5, 2) and ev.V.shape == (5, 0) and ev.CV.tolist() == [0] * 5


def test_internal_problems_pass_through():
    d = make_dtlz("dtlz2", 3)
    assert as_problem(d) is d
    p = as_problem(Plain())
    assert as_problem(p) is p


@pytest.mark.parametrize(("bad", "word"), [(np.nan, "nan"), (np.inf, "inf"), (-np.inf, "-inf")])
def test_non_finite_objectives_name_the_first_bad_row(bad, word):
    p = as_problem(Plain(bad=bad), name="mine")
    with pytest.raises(ProblemError) as e:
        p.evaluate(np.zeros((20, 3)))
    assert str(e.value) == f"problem 'mine': F row 17 is {word} (objective 'f2')"


def test_a_wrong_shape_says_what_was_expected():
    class Wrong(Plain):
        n_obj = 3

    with pytest.raises(ProblemError) as e:
        as_problem(Wrong(), name="mine").evaluate(np.zeros((100, 3)))
    assert (
        str(e.value) == "problem 'mine': evaluate returned F of shape (100, 2), expected (100, 3)"
    )


def test_a_raising_evaluate_is_one_line():
    class Raises(Plain):
        def evaluate(self, X):
            return 1 / 0

    with pytest.raises(ProblemError) as e:
        as_problem(Raises(), name="mine").evaluate(np.zeros((4, 3)))
    assert str(e.value) == "problem 'mine': evaluate raised ZeroDivisionError: division by zero"


def test_constraints_follow_pymoo_and_bad_rows_are_named():
    class Constrained(Plain):
        n_constr = 2
        constraint_names = ("budget", "mass")

        def evaluate(self, X):
            G = np.stack([X[:, 0] - 0.5, np.full(len(X), -1.0)], axis=1)
            if len(X) == 9:
                G[4, 1] = np.nan
            return {"F": super().evaluate(X), "G": G}

    p = as_problem(Constrained(), name="c")
    X = np.zeros((3, 3))
    X[:, 0] = [0.2, 0.5, 0.9]
    ev = p.evaluate(X)
    assert ev.V[:, 0].tolist() == pytest.approx([0, 0, 0.4]) and ev.V[:, 1].tolist() == [0, 0, 0]
    assert ev.CV.tolist() == pytest.approx([0, 0, 0.4])
    with pytest.raises(ProblemError, match=r"^problem 'c': G row 4 is nan \(constraint 'mass'\)$"):
        p.evaluate(np.zeros((9, 3)))

    class NoG(Constrained):
        def evaluate(self, X):
            return Plain.evaluate(self, X)

    with pytest.raises(ProblemError, match="evaluate returned no G, expected"):
        as_problem(NoG(), name="c").evaluate(X)


def test_maximised_objectives_are_negated_inside_and_reported_with_their_sign():
    class Max(Plain):
        senses = ("min", "max")

    p = as_problem(Max())
    assert p.signs.tolist() == [1, -1]
    X = np.full((2, 3), 0.25)
    assert p.evaluate(X).F[:, 1] * p.signs[1] == pytest.approx(Plain().evaluate(X)[:, 1])
    with pytest.raises(ProblemError, match="senses must be 2 of 'min'/'max'"):
        as_problem(type("Bad", (Plain,), {"senses": ("min", "up")})())


def test_missing_attributes_and_bad_bounds_are_refused():
    with pytest.raises(
        ProblemError, match=r"^problem 'X': has no n_obj \(its number of objectives\)$"
    ):
        as_problem(type("X", (), {"n_var": 2, "xl": 0, "xu": 1, "evaluate": Plain.evaluate})())
    with pytest.raises(ProblemError, match="xl must be below xu, variable 1"):
        as_problem(type("B", (Plain,), {"xl": [0, 1, 0]})())
    with pytest.raises(ProblemError, match="xu of shape \\(2,\\) is neither a scalar nor 3"):
        as_problem(type("B", (Plain,), {"xu": [1, 1]})())


def test_sample_and_repair_are_used_and_checked():
    class Sampled(Plain):
        def sample(self, n, rng):
            return np.full((n, 3), 0.3)

        def repair(self, X, rng):
            return X[:, :2]

    p = as_problem(Sampled(), name="s")
    assert p.sample(4, np.random.default_rng(0)).tolist() == [[0.3] * 3] * 4
    with pytest.raises(
        ProblemError, match=r"^problem 's': repair returned X of shape \(4, 2\), expected \(4, 3\)$"
    ):
        p.repair(np.zeros((4, 3)), np.random.default_rng(0))


def test_the_hv_box_is_taken_from_generation_0_and_widened():
    p = as_problem(Plain())
    with pytest.raises(ProblemError, match="no hypervolume box yet"):
        p.hv_box()
    cfg = with_hv_box({"kind": "python"}, p, population=50, seed=3)
    ideal, ref = p.hv_box()
    rng = np.random.default_rng([3, 0x68765F626F78])
    F = Plain().evaluate(rng.random((50, 3)))
    span = F.max(axis=0) - F.min(axis=0)
    assert ideal == pytest.approx(F.min(axis=0) - 0.1 * span)
    assert ref == pytest.approx(F.max(axis=0) + 0.1 * span)
    assert cfg["hv_box"] == {
        "ideal": ideal.tolist(),
        "reference": ref.tolist(),
        "source": "generation 0",
    }
    assert hv_box_note(p).startswith("hypervolume box taken from generation 0: ideal (")
    # the same seed gives the same box in another process
    assert generation0_box(as_problem(Plain()), 50, 3)[0] == pytest.approx(ideal)


def test_a_given_box_is_in_the_objectives_own_values():
    class Boxed(Plain):
        senses = ("min", "max")
        hv_ideal, hv_reference = (0.0, 3.0), (3.0, 0.0)

    p = as_problem(Boxed())
    ideal, ref = p.hv_box()
    assert ideal.tolist() == [0, -3] and ref.tolist() == [3, 0]
    assert p.hv_source == "the problem" and hv_box_note(p) is None
    assert with_hv_box({"kind": "python"}, p, 10, 1) == {"kind": "python"}
    with pytest.raises(ProblemError, match="ideal must be better than the reference"):
        as_problem(type("B", (Boxed,), {"hv_ideal": (0.0, 0.0)})())


# -- load_problem and the run configuration ---------------------------------------------------
@pytest.fixture
def module(tmp_path, monkeypatch):
    """The test module on sys.path, imported fresh."""
    folder = tmp_path / "mods"
    write_module(folder)
    monkeypatch.syspath_prepend(str(folder))
    monkeypatch.delitem(sys.modules, MODULE, raising=False)
    yield folder
    sys.modules.pop(MODULE, None)


def test_load_problem_takes_an_instance_a_class_or_a_factory(module):
    inst = load_problem(f"{MODULE}:instance", {})
    assert inst.n_var == 4 and inst.name == "mine"
    cls = load_problem(f"{MODULE}:Mine", {"n_var": 5})
    assert cls.n_var == 5 and cls.variable_names[-1] == "v4"
    fac = load_problem(f"{MODULE}:make", {"n_var": 7})
    assert fac.n_var == 7 and fac.senses == ("min", "min", "max")
    with pytest.raises(ProblemModuleError, match="has no attribute 'Nope'"):
        load_problem(f"{MODULE}:Nope", {})
    with pytest.raises(ProblemError, match="is an instance; --problem-arg needs a class"):
        load_problem(f"{MODULE}:instance", {"n_var": 3})
    with pytest.raises(ProblemError, match=r"Mine\(\*\*args\) raised TypeError"):
        load_problem(f"{MODULE}:Mine", {"colour": 3})


def test_the_configuration_rebuilds_the_same_problem_and_checks_its_fingerprint(module):
    cfg = python_problem_config(f"{MODULE}:Mine", {"scale": 2.0, "n_var": 5})
    assert cfg["kind"] == "python" and cfg["args"] == {"n_var": 5, "scale": 2.0}
    assert len(cfg["fingerprint"]) == 64
    other = python_problem_config(f"{MODULE}:Mine", {"scale": 3.0, "n_var": 5})
    assert other["fingerprint"] != cfg["fingerprint"]
    problem, scenario = problem_from_config(cfg)
    assert scenario is None and problem.n_var == 5
    X = np.full((3, 5), 0.5)
    assert (
        pytest.approx(load_problem(cfg["ref"], cfg["args"]).evaluate(X).F) == problem.evaluate(X).F
    )

    (module / f"{MODULE}.py").write_text(SOURCE.replace("0.1 - X.mean", "0.2 - X.mean"))
    with pytest.raises(ProblemModuleError) as e:
        problem_from_config(cfg)
    here = python_problem_config(f"{MODULE}:Mine", cfg["args"])["fingerprint"]
    assert str(e.value) == (
        f"problem module '{MODULE}' differs from the coordinator's (fingerprint "
        f"{here[:12]}... here, {cfg['fingerprint'][:12]}... in the run)"
    )


def test_a_missing_module_is_one_line():
    cfg = {"kind": "python", "ref": "no_such_mod_xyz:P", "args": {}, "fingerprint": "0" * 64}
    with pytest.raises(ProblemModuleError) as e:
        problem_from_config(cfg)
    assert str(e.value) == (
        "problem module 'no_such_mod_xyz' is not importable here (No module named "
        "'no_such_mod_xyz'); install it or put it on PYTHONPATH"
    )
