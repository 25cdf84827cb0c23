"""Other libraries' problems, and plain Python functions, in archipel's user problem protocol.

Each adapter is a small picklable object with ``n_var``, ``n_obj``, ``n_constr``, ``xl``,
``xu``, names and ``evaluate(X) -> F`` or ``(F, G)`` (G <= 0 feasible), which
:func:`archipel.shared.problems.checked.as_problem` checks like any problem of a user's.
pymoo is optional: it is imported only by :func:`from_pymoo`, which says so when it is absent.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from math import comb
from typing import Any

import numpy as np

from archipel.shared.errors import InputError
from archipel.shared.moea.refpoints import das_dennis

__all__ = ["EQ_TOLERANCE", "FunctionProblem", "PymooProblem", "from_function", "from_pymoo"]

#: an equality constraint h(x) = 0 counts as met when |h(x)| <= this (pymoo's default)
EQ_TOLERANCE = 1e-4


def _pymoo() -> Any:
    """pymoo's problem module, or InputError saying how to get it."""
    try:
        from pymoo.core.problem import Problem  # noqa: F401 - the check that pymoo is there
        from pymoo.problems import get_problem
    except ImportError:
        raise InputError(
            "from_pymoo needs pymoo, an optional extra: pip install 'pymoo==0.6.2'"
        ) from None
    return get_problem


class PymooProblem:
    """A pymoo Problem with archipel's protocol: inequality constraints G as they are,
    equality constraints H as |H| - 1e-4 <= 0 (so the violation is pymoo's)."""

    def __init__(self, problem: Any) -> None:
        from pymoo.core.problem import Problem

        if not isinstance(problem, Problem):
            raise InputError(
                f"from_pymoo: expected a pymoo Problem or a pymoo problem name, got "
                f"{type(problem).__name__}"
            )
        if problem.xl is None or problem.xu is None:
            raise InputError(f"from_pymoo: {problem.name()} has no bounds (xl, xu)")
        self.pymoo = problem
        self.recipe: tuple[str, dict[str, Any]] | None = None  # set by from_pymoo(name)
        self.name = problem.name()
        self.n_var = int(problem.n_var)
        self.n_obj = int(problem.n_obj)
        self.n_ieq = int(problem.n_ieq_constr)
        self.n_eq = int(problem.n_eq_constr)
        self.n_constr = self.n_ieq + self.n_eq
        self.xl = np.broadcast_to(np.asarray(problem.xl, float), (self.n_var,)).copy()
        self.xu = np.broadcast_to(np.asarray(problem.xu, float), (self.n_var,)).copy()
        self.constraint_names = tuple(f"g{i + 1}" for i in range(self.n_ieq)) + tuple(
            f"h{i + 1}" for i in range(self.n_eq)
        )
        front = self.pareto_front()
        if front is not None:  # the box of its known front, 10 % beyond the nadir
            lo, hi = front.min(axis=0), front.max(axis=0)
            self.hv_ideal, self.hv_reference = lo, hi + 0.1 * np.where(hi > lo, hi - lo, 1.0)

    def __repr__(self) -> str:
        return f"from_pymoo({self.name}, n_var={self.n_var}, n_obj={self.n_obj})"

    def pareto_front(self, n_points: int = 1000) -> np.ndarray | None:
        """pymoo's samples of the Pareto front (n, n_obj), or None when it has none; a front
        that pymoo draws from reference directions (DTLZ beyond 3 objectives) gets the
        largest Das-Dennis set of at most ``n_points``."""
        try:
            pf = self.pymoo.pareto_front()
        except Exception:  # noqa: BLE001 - it needs directions, or has no known front
            pf = None
        if pf is None and self.n_obj > 3:
            p = 1
            while comb(p + self.n_obj, self.n_obj - 1) <= n_points:
                p += 1
            try:
                pf = self.pymoo.pareto_front(ref_dirs=das_dennis(self.n_obj, p))
            except Exception:  # noqa: BLE001 - many pymoo problems have no known front
                pf = None
        if pf is None or np.shape(pf)[-1] != self.n_obj:
            return None
        return np.asarray(pf, float)

    def evaluate(self, X: np.ndarray) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
        """pymoo's F, and its G and |H| - tolerance side by side when it has constraints."""
        out = self.pymoo.evaluate(X, return_as_dictionary=True)
        F = out["F"]
        if self.n_constr == 0:
            return F
        parts = []
        if self.n_ieq:
            parts.append(np.asarray(out["G"], float).reshape(len(X), self.n_ieq))
        if self.n_eq:
            H = np.asarray(out["H"], float).reshape(len(X), self.n_eq)
            parts.append(np.abs(H) - EQ_TOLERANCE)
        return F, np.hstack(parts)


def from_pymoo(problem: Any, **kwargs: Any) -> PymooProblem:
    """Any pymoo Problem (or a pymoo problem name with its arguments, e.g.
    ``from_pymoo("dtlz2", n_obj=4)``) as a problem archipel optimises. A problem by name
    keeps its ``recipe`` (``archipel.problems:from_pymoo`` and the arguments), from which
    island processes rebuild it."""
    get_problem = _pymoo()
    if isinstance(problem, str):
        name = problem
        try:
            problem = get_problem(name, **kwargs)
        except Exception as e:  # noqa: BLE001 - an unknown name or bad arguments, in one line
            raise InputError(f"from_pymoo({name!r}): {' '.join(str(e).split())}") from None
        wrapped = PymooProblem(problem)
        wrapped.recipe = ("archipel.problems:from_pymoo", {"problem": name, **kwargs})
        return wrapped
    if kwargs:
        raise InputError("from_pymoo: keyword arguments go with a problem name only")
    return PymooProblem(problem)


class FunctionProblem:
    """A function of one decision vector, ``f(x) -> objectives`` or ``(objectives,
    constraints)``, evaluated row by row over a population."""

    def __init__(
        self,
        f: Callable[[np.ndarray], Any],
        xl: Any,
        xu: Any,
        n_obj: int,
        n_constr: int = 0,
        *,
        name: str | None = None,
        objective_names: Sequence[str] | None = None,
        constraint_names: Sequence[str] | None = None,
        variable_names: Sequence[str] | None = None,
        senses: Sequence[str] | None = None,
        n_var: int | None = None,
    ) -> None:
        if not callable(f):
            raise InputError(f"from_function: f must be callable, got {type(f).__name__}")
        lo, hi = np.atleast_1d(np.asarray(xl, float)), np.atleast_1d(np.asarray(xu, float))
        self.n_var = int(n_var if n_var is not None else max(lo.size, hi.size))
        self.f = f
        self.name = name or getattr(f, "__name__", "function")
        self.xl = np.broadcast_to(lo, (self.n_var,)).copy() if lo.size in (1, self.n_var) else lo
        self.xu = np.broadcast_to(hi, (self.n_var,)).copy() if hi.size in (1, self.n_var) else hi
        self.n_obj = int(n_obj)
        self.n_constr = int(n_constr)
        for attr, v in (
            ("objective_names", objective_names),
            ("constraint_names", constraint_names),
            ("variable_names", variable_names),
            ("senses", senses),
        ):
            if v is not None:
                setattr(self, attr, tuple(v))

    def __repr__(self) -> str:
        return f"from_function({self.name}, n_var={self.n_var}, n_obj={self.n_obj})"

    def _row(self, i: int, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        out = self.f(x)
        if self.n_constr:
            if not (isinstance(out, tuple | list) and len(out) == 2):
                raise ValueError(
                    f"row {i}: {self.name} must return (objectives, constraints) "
                    f"({self.n_constr} constraints), got {type(out).__name__}"
                )
            f, g = (np.atleast_1d(np.asarray(v, float)) for v in out)
        else:
            f, g = np.atleast_1d(np.asarray(out, float)), np.zeros(0)
        if f.shape != (self.n_obj,) or g.shape != (self.n_constr,):
            raise ValueError(
                f"row {i}: {self.name} returned {f.size} objectives and {g.size} constraints, "
                f"expected {self.n_obj} and {self.n_constr}"
            )
        return f, g

    def evaluate(self, X: np.ndarray) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
        """F (n, n_obj), with G (n, n_constr) when the function has constraints."""
        rows = [self._row(i, x) for i, x in enumerate(np.asarray(X, float))]
        F = np.array([r[0] for r in rows]).reshape(len(rows), self.n_obj)
        if not self.n_constr:
            return F
        return F, np.array([r[1] for r in rows]).reshape(len(rows), self.n_constr)


def from_function(
    f: Callable[[np.ndarray], Any],
    xl: Any,
    xu: Any,
    n_obj: int,
    n_constr: int = 0,
    **names: Any,
) -> FunctionProblem:
    """A problem from ``f(x)``, one decision vector in and its ``n_obj`` objectives out
    (with ``n_constr``: ``(objectives, constraints)``, g <= 0 feasible); the bounds ``xl``,
    ``xu`` set n_var (or give ``n_var=`` with scalar bounds). Optional keywords: ``name``,
    ``objective_names``, ``constraint_names``, ``variable_names``, ``senses``."""
    return FunctionProblem(f, xl, xu, n_obj, n_constr, **names)
