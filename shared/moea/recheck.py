"""Solutions from elsewhere, checked against the receiver's own evaluation.

Objective and constraint values that arrive over the bus are claims. :func:`recheck`
re-evaluates the decision vectors with the receiver's problem and keeps a row only when its
X is finite and within the bounds [xl, xu] and the claimed F, V and CV agree with the
receiver's own within a tight tolerance (evaluating the same X in a different batch may
differ in the last bits). A kept row keeps the values it came with, confirmed to that
tolerance: replacing them by the receiver's would make a merge depend on how rows happened
to be batched into one evaluation, and a coordinator merging them would have to merge again.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from archipel.shared.moea.population import Population
from archipel.shared.problems.base import Problem

__all__ = ["ATOL", "REASONS", "RTOL", "Rechecked", "counts", "recheck", "screen"]

RTOL = 1e-9  # relative tolerance between a claimed value and the receiver's own
ATOL = 1e-9  # absolute tolerance (values near 0, e.g. a zero threat)
# why a row is refused: a non-finite value or a negative CV; X outside [xl, xu]; claimed
# feasible (CV 0) but infeasible when re-evaluated; any other claimed value that differs
REASONS = ("non_finite", "out_of_bounds", "false_feasible", "mismatch")
_NON_FINITE, _OUT_OF_BOUNDS, _FALSE_FEASIBLE, _MISMATCH = range(1, 5)


@dataclass(frozen=True)
class Rechecked:
    """Per input row 0 (kept) or the code of the reason it was refused for (``reason``:
    ``REASONS[code - 1]``), and the kept rows (``pop``, in input order)."""

    reason: np.ndarray
    pop: Population

    @property
    def ok(self) -> np.ndarray:
        return self.reason == 0


def counts(reason: np.ndarray) -> dict[str, int]:
    """Refused rows by reason name (reasons with none left out) from reason codes."""
    n = np.bincount(reason, minlength=len(REASONS) + 1)
    return {r: int(n[i + 1]) for i, r in enumerate(REASONS) if n[i + 1]}


def screen(pop: Population, xl: np.ndarray, xu: np.ndarray) -> np.ndarray:
    """The cheap checks, no evaluation: 0 for a row that passes, else its reason's code
    (non-finite value or negative CV first, then X outside [xl, xu])."""
    X, F, V, CV = pop.X, pop.F, pop.V, pop.CV
    finite = (
        np.isfinite(X).all(axis=1)
        & np.isfinite(F).all(axis=1)
        & np.isfinite(V).all(axis=1)
        & np.isfinite(CV)
        & (CV >= 0.0)
    )
    inside = ((xl <= X) & (xu >= X)).all(axis=1)
    return np.where(finite, np.where(inside, 0, _OUT_OF_BOUNDS), _NON_FINITE).astype(np.intp)


def _close(claimed: np.ndarray, own: np.ndarray) -> np.ndarray:
    """Per row: every claimed value equals the receiver's within the tolerance."""
    near = np.isclose(claimed, own, rtol=RTOL, atol=ATOL)
    return near.reshape(near.shape[0], -1).all(axis=1)


def recheck(problem: Problem, pop: Population) -> Rechecked:
    """Re-evaluate the rows of ``pop`` (float64 arrays of the problem's shapes) that pass
    :func:`screen`, in one call, and keep those whose claimed values the evaluation
    confirms."""
    xl = np.broadcast_to(np.asarray(problem.xl, dtype=np.float64), (problem.n_var,))
    xu = np.broadcast_to(np.asarray(problem.xu, dtype=np.float64), (problem.n_var,))
    reason = screen(pop, xl, xu)
    todo = np.flatnonzero(reason == 0)
    if todo.shape[0]:
        X = np.ascontiguousarray(pop.X[todo], dtype=np.float64)
        ev = problem.evaluate(X)
        F, V, CV = (np.asarray(a, dtype=np.float64) for a in (ev.F, ev.V, ev.CV))
        own_finite = np.isfinite(F).all(axis=1) & np.isfinite(V).all(axis=1) & np.isfinite(CV)
        false_feasible = (pop.CV[todo] <= 0.0) & ~(CV <= 0.0)
        agree = (
            _close(pop.F[todo], F)
            & _close(pop.V[todo], V)
            & _close(pop.CV[todo][:, None], CV[:, None])
        )
        reason[todo] = np.select(
            [~own_finite, false_feasible, ~agree], [_NON_FINITE, _FALSE_FEASIBLE, _MISMATCH], 0
        )
    return Rechecked(reason, pop.take(np.flatnonzero(reason == 0)))
