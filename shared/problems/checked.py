"""A user's own problem made into an internal :class:`~archipel.shared.problems.base.Problem`:
defaults filled in, every evaluation checked.

The user protocol (also in docs/problems.md) is plain attributes and methods on any object:

- ``n_var``, ``n_obj`` (ints), ``n_constr`` (int, default 0);
- ``xl``, ``xu``: lower and upper bounds, arrays of ``n_var`` or scalars broadcast;
- optional ``name`` (default: the name given to :func:`as_problem`, else the class name),
  ``objective_names`` (default f1..fM), ``constraint_names`` (g1..gC), ``variable_names``
  (x0..), ``senses`` ("min" or "max" per objective, default all "min": a maximised objective
  is negated inside and reported with its own sign);
- optional ``sample(n, rng) -> X`` (the initial population; default uniform in the bounds) and
  ``repair(X, rng) -> X`` (applied to every new population, whatever the algorithm); what
  they return is checked and clipped to the bounds;
- optional ``blocks``, ``threat_mask(X)`` and ``pc_objectives`` (see
  :class:`~archipel.shared.problems.base.Segmentable`): the structure DSNSGA-III needs;
- optional hypervolume box, in the objectives' own values: ``hv_box() -> (ideal, reference)``
  or attributes ``hv_ideal`` and ``hv_reference`` (ideal better than reference in every
  objective). Without one the box is taken from generation 0 (:func:`generation0_box`),
  fixed for the run;
- ``evaluate(X) -> F`` or ``(F, G)`` or a dict with "F" and "G": X is (n, n_var), F is
  (n, n_obj), G is (n, n_constr) with G <= 0 feasible (pymoo's convention); inside archipel
  the violations are V = max(G, 0) and CV = sum(V).

A wrong shape, a NaN or an infinity in F or G, or an evaluate that raises gives a
:class:`ProblemError` that names the problem, what is wrong and the first bad row.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from archipel.shared.errors import InputError
from archipel.shared.problems.base import Evaluation, Problem

__all__ = [
    "CheckedProblem",
    "ProblemError",
    "as_problem",
    "fix_hv_box",
    "generation0_box",
    "hv_box_source",
    "hv_box_note",
    "is_internal",
]

SEGMENTABLE = ("blocks", "threat_mask", "pc_objectives")  # what DSNSGA-III needs of a problem
BOX_MARGIN = 0.10  # the generation-0 box is widened by this share of its range each way
BOX_SAMPLE_STREAM = 0x68765F626F78  # spawn key of the generation-0 sample ("hv_box")


class ProblemError(InputError):
    """A user problem that does not follow the protocol, said in one line naming it."""


def is_internal(obj: Any) -> bool:
    """A problem archipel made (UAV, DTLZ, or one already checked): used as it is."""
    from archipel.shared.problems.dtlz import DTLZ
    from archipel.shared.problems.uav import UAVProblem

    return isinstance(obj, CheckedProblem | DTLZ | UAVProblem)


def as_problem(obj: Any, name: str | None = None) -> Problem:
    """``obj`` (an object following the user protocol) as an internal Problem; internal
    problems pass through unchanged. ``name`` names it when ``obj`` has no ``name``.
    ProblemError when an attribute is missing or bad."""
    if is_internal(obj):
        return obj
    return CheckedProblem(obj, name)


def _names(obj: Any, attr: str, prefix: str, n: int, start: int, label: str) -> tuple[str, ...]:
    names = getattr(obj, attr, None)
    if names is None:
        return tuple(f"{prefix}{i + start}" for i in range(n))
    names = tuple(str(s) for s in names)
    if len(names) != n:
        raise ProblemError(f"problem {label!r}: {attr} has {len(names)} names, expected {n}")
    return names


def _count(obj: Any, attr: str, label: str, low: int, default: int | None = None) -> int:
    v = getattr(obj, attr, default)
    if v is None:
        what = {"n_var": "variables", "n_obj": "objectives"}.get(attr, "constraints")
        raise ProblemError(f"problem {label!r}: has no {attr} (its number of {what})")
    if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < low:
        raise ProblemError(f"problem {label!r}: {attr} must be an integer >= {low}, got {v!r}")
    return int(v)


class CheckedProblem(Problem):
    """A user problem behind the internal protocol: minimised F (maximised objectives
    negated), violations from G, shapes and finiteness checked on every call."""

    def __init__(self, obj: Any, name: str | None = None) -> None:
        label = str(getattr(obj, "name", None) or name or type(obj).__name__)
        self.user = obj
        self.name = label
        if not callable(getattr(obj, "evaluate", None)):
            raise ProblemError(f"problem {label!r}: has no evaluate(X) method")
        self.n_var = _count(obj, "n_var", label, 1)
        self.n_obj = _count(obj, "n_obj", label, 1)
        self.n_constr = _count(obj, "n_constr", label, 0, default=0)
        self.xl, self.xu = (self._bound(obj, a) for a in ("xl", "xu"))
        if not np.all(self.xl < self.xu):
            i = int(np.flatnonzero(~(self.xl < self.xu))[0])
            raise ProblemError(
                f"problem {label!r}: xl must be below xu, variable {i} has "
                f"xl={self.xl[i]:g}, xu={self.xu[i]:g}"
            )
        self.objective_names = _names(obj, "objective_names", "f", self.n_obj, 1, label)
        self.constraint_names = _names(obj, "constraint_names", "g", self.n_constr, 1, label)
        self.variable_names = _names(obj, "variable_names", "x", self.n_var, 0, label)
        senses = tuple(getattr(obj, "senses", None) or ("min",) * self.n_obj)
        if len(senses) != self.n_obj or any(s not in ("min", "max") for s in senses):
            raise ProblemError(
                f"problem {label!r}: senses must be {self.n_obj} of 'min'/'max', got {senses!r}"
            )
        self.senses = senses
        self.signs = np.array([-1.0 if s == "max" else 1.0 for s in senses])
        self.hv_source: str | None = None  # who set the box: "the problem", "generation 0"
        self.hv_ideal = np.full(self.n_obj, np.nan)
        self.hv_reference = np.full(self.n_obj, np.nan)
        box = self._given_box(obj)
        if box is not None:
            self.set_hv_box(*box, source="the problem")
        if callable(getattr(obj, "sample", None)):
            self.sample = self._sample
        if callable(getattr(obj, "repair", None)):
            self.repair = self._repair
            self.repair_always = True  # whatever the algorithm: the user gave it to be used
        if all(hasattr(obj, a) for a in SEGMENTABLE):  # DSNSGA-III's structure, as given
            self.blocks = np.asarray(obj.blocks, dtype=np.int64)
            self.threat_mask = obj.threat_mask
            self.pc_objectives = tuple(tuple(int(i) for i in pair) for pair in obj.pc_objectives)

    def __repr__(self) -> str:
        return f"CheckedProblem({self.name!r}, n_var={self.n_var}, n_obj={self.n_obj})"

    # -- set-up --------------------------------------------------------------------------
    def _bound(self, obj: Any, attr: str) -> np.ndarray:
        v = getattr(obj, attr, None)
        if v is None:
            raise ProblemError(f"problem {self.name!r}: has no {attr} (bounds)")
        try:
            b = np.broadcast_to(np.asarray(v, dtype=float), (self.n_var,)).copy()
        except (ValueError, TypeError):
            shape = np.shape(v)
            raise ProblemError(
                f"problem {self.name!r}: {attr} of shape {shape} is neither a scalar nor "
                f"{self.n_var} values"
            ) from None
        if not np.all(np.isfinite(b)):
            raise ProblemError(f"problem {self.name!r}: {attr} must be finite")
        return b

    def _given_box(self, obj: Any) -> tuple[np.ndarray, np.ndarray] | None:
        if callable(getattr(obj, "hv_box", None)):
            return self._call("hv_box", obj.hv_box)
        ideal, ref = getattr(obj, "hv_ideal", None), getattr(obj, "hv_reference", None)
        if ideal is None and ref is None:
            return None
        if ideal is None or ref is None:
            raise ProblemError(f"problem {self.name!r}: give both hv_ideal and hv_reference")
        return ideal, ref

    def set_hv_box(
        self, ideal: Any, reference: Any, *, source: str, internal: bool = False
    ) -> None:
        """Fix the hypervolume box: (ideal, reference) in the objectives' own values (or in
        minimised space with ``internal``); ideal better than reference in each objective."""
        box = []
        for what, v in (("ideal", ideal), ("reference", reference)):
            a = np.asarray(v, dtype=float).reshape(-1)
            if a.shape != (self.n_obj,) or not np.all(np.isfinite(a)):
                raise ProblemError(
                    f"problem {self.name!r}: hypervolume {what} must be {self.n_obj} finite "
                    f"values, got {np.asarray(v).tolist()!r}"
                )
            box.append(a if internal else a * self.signs)
        lo, hi = box
        if not np.all(lo < hi):
            j = int(np.flatnonzero(~(lo < hi))[0])
            raise ProblemError(
                f"problem {self.name!r}: hypervolume ideal must be better than the reference "
                f"in every objective ('{self.objective_names[j]}' is not)"
            )
        self.hv_ideal, self.hv_reference = lo, hi
        self.hv_source = source

    def hv_box(self) -> tuple[np.ndarray, np.ndarray]:
        """The (ideal, reference) box in minimised space; the problem's or generation 0's."""
        if self.hv_source is None:
            raise ProblemError(
                f"problem {self.name!r}: no hypervolume box yet (it is fixed from generation 0 "
                "when the run is set up)"
            )
        return self.hv_ideal.copy(), self.hv_reference.copy()

    # -- calls ---------------------------------------------------------------------------
    def _call(self, what: str, fn: Any, *args: Any) -> Any:
        try:
            return fn(*args)
        except ProblemError:
            raise
        except Exception as e:  # noqa: BLE001 - any failure of user code is reported in one line
            text = " ".join(str(e).split()) or "(no message)"
            raise ProblemError(
                f"problem {self.name!r}: {what} raised {type(e).__name__}: {text}"
            ) from e

    def _array(
        self, what: str, v: Any, n: int, cols: int, names: Sequence[str], by: str = "evaluate"
    ) -> np.ndarray:
        """``v`` (``what`` returned ``by`` a user method) as a finite float (n, cols) array, or
        ProblemError naming the first bad row."""
        try:
            a = np.asarray(v, dtype=float)
        except (ValueError, TypeError):
            raise ProblemError(
                f"problem {self.name!r}: {by} returned {what} that is not numeric "
                f"({type(v).__name__})"
            ) from None
        if a.ndim == 1 and cols == 1 and a.shape[0] == n:
            a = a.reshape(n, 1)
        if a.shape != (n, cols):
            raise ProblemError(
                f"problem {self.name!r}: {by} returned {what} of shape {a.shape}, "
                f"expected ({n}, {cols})"
            )
        bad = ~np.isfinite(a)
        if bad.any():
            r, c = (int(i) for i in np.argwhere(bad)[0])
            word = "nan" if np.isnan(a[r, c]) else "inf" if a[r, c] > 0 else "-inf"
            kind = {"F": "objective", "G": "constraint"}.get(what, "variable")
            raise ProblemError(
                f"problem {self.name!r}: {what} row {r} is {word} ({kind} '{names[c]}')"
            )
        return a

    def _x(self, by: str, v: Any, n: int) -> np.ndarray:
        a = self._array("X", v, n, self.n_var, self.variable_names, by)
        return np.clip(a, self.xl, self.xu)

    def evaluate(self, X: np.ndarray) -> Evaluation:
        """Evaluate a population through the user's evaluate, checked; F minimised."""
        X = np.asarray(X, dtype=float)
        n = X.shape[0]
        out = self._call("evaluate", self.user.evaluate, X.copy())
        if isinstance(out, dict):
            if "F" not in out:
                raise ProblemError(f"problem {self.name!r}: evaluate returned a dict without 'F'")
            F, G = out["F"], out.get("G")
        elif isinstance(out, tuple):
            if len(out) != 2:
                raise ProblemError(
                    f"problem {self.name!r}: evaluate returned a tuple of {len(out)}, "
                    "expected (F, G)"
                )
            F, G = out
        else:
            F, G = out, None
        F = self._array("F", F, n, self.n_obj, self.objective_names) * self.signs
        if self.n_constr == 0:
            if G is not None and np.size(G) != 0:
                raise ProblemError(f"problem {self.name!r}: evaluate returned G but n_constr is 0")
            V = np.zeros((n, 0))
        else:
            if G is None:
                raise ProblemError(
                    f"problem {self.name!r}: evaluate returned no G, expected ({n}, "
                    f"{self.n_constr}) (n_constr is {self.n_constr})"
                )
            V = np.maximum(self._array("G", G, n, self.n_constr, self.constraint_names), 0.0)
        return Evaluation(F=F, V=V, CV=V.sum(axis=1))

    def _sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """The user's initial population (n, n_var), checked and clipped to the bounds."""
        return self._x("sample", self._call("sample", self.user.sample, n, rng), n)

    def _repair(self, X: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """The user's repair of X, checked and clipped to the bounds."""
        n = np.asarray(X).shape[0]
        return self._x("repair", self._call("repair", self.user.repair, X.copy(), rng), n)


def generation0_box(problem: Problem, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """A hypervolume box (minimised space) from a generation 0 drawn with the run's seed:
    the ideal and nadir of its feasible members (all, if none is), widened by 10 % of the
    range (of 1 where the range is 0). Deterministic, so every process computes the same."""
    rng = np.random.default_rng([int(seed), BOX_SAMPLE_STREAM])
    if hasattr(problem, "sample"):
        X = problem.sample(n, rng)
    else:
        X = problem.xl + rng.random((n, problem.n_var)) * (problem.xu - problem.xl)
    if hasattr(problem, "repair"):
        X = problem.repair(X, rng)
    ev = problem.evaluate(X)
    F = ev.F[ev.CV <= 0] if np.any(ev.CV <= 0) else ev.F
    lo, hi = F.min(axis=0), F.max(axis=0)
    span = np.where(hi > lo, hi - lo, 1.0)
    return lo - BOX_MARGIN * span, hi + BOX_MARGIN * span


def fix_hv_box(problem: Problem, n: int, seed: int) -> None:
    """Give a user problem without a hypervolume box the one of :func:`generation0_box`
    (population ``n``, the run's ``seed``); any other problem keeps its own."""
    if isinstance(problem, CheckedProblem) and problem.hv_source is None:
        ideal, ref = generation0_box(problem, n, seed)
        problem.set_hv_box(ideal, ref, source="generation 0", internal=True)


def hv_box_source(problem: Problem) -> str:
    """Where a problem's hypervolume box comes from: "the problem" or "generation 0"."""
    return getattr(problem, "hv_source", None) or "the problem"


def hv_box_note(problem: Problem) -> str | None:
    """The line a summary states about a box taken from generation 0, in reported values;
    None for a box the problem gives."""
    if getattr(problem, "hv_source", None) != "generation 0":
        return None
    ideal, ref = problem.hv_box()
    signs = np.asarray(problem.signs, float)

    def fmt(a: np.ndarray) -> str:
        return "(" + ", ".join(f"{v:.6g}" for v in a * signs) + ")"

    return f"hypervolume box taken from generation 0: ideal {fmt(ideal)}, reference {fmt(ref)}"
