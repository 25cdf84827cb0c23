"""What :func:`archipel.solve` and :func:`archipel.run` return: the final front as arrays, the
per-generation history as columns, and a way to write the result folder the CLI writes."""

from __future__ import annotations

import shutil
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from archipel.shared.errors import ArchipelError, InputError
from archipel.shared.fallback import Written
from archipel.shared.moea.population import Population
from archipel.shared.moea.ranking import constrained_nondominated
from archipel.shared.problems.base import Problem

__all__ = ["Best", "Result"]


@dataclass(frozen=True)
class Best:
    """One front member: its row in the result, decision vector, reported objectives, CV."""

    index: int
    x: np.ndarray
    f: np.ndarray
    cv: float
    feasible: bool


def history_columns(rows: Sequence[dict[str, Any]]) -> dict[str, np.ndarray]:
    """Per-generation rows as one array per column (NaN where a row lacks the value)."""
    names = list(dict.fromkeys(k for r in rows for k in r))
    cols = {}
    for k in names:
        vals = [r.get(k) for r in rows]
        cols[k] = np.array([np.nan if v is None else v for v in vals], dtype=float)
    return cols


@dataclass(frozen=True, eq=False)
class Result:
    """The first (constrained) front of a solve or a run: ``X`` (n, n_var), ``F`` (n, n_obj)
    in reported signs (a maximised objective as large as it is), ``CV`` (n,) total violation,
    ``feasible`` (n,) mask; ``history`` one array per column of history.csv; ``summary`` what
    summary.json holds. :meth:`save` writes the result folder the command line writes."""

    problem: Problem
    X: np.ndarray
    F: np.ndarray
    CV: np.ndarray
    feasible: np.ndarray
    history: dict[str, np.ndarray]
    summary: dict[str, Any]
    _write: Callable[[Path], Written[Any]] = field(repr=False)
    keep: Any = field(default=None, repr=False)  # what must live as long as the result

    @classmethod
    def of(
        cls,
        problem: Problem,
        pop: Population,
        history: Sequence[dict[str, Any]],
        summary: dict[str, Any],
        write: Callable[[Path], Written[Any]],
        keep: Any = None,
    ) -> Result:
        """The result of a final population (internal, minimised): its first constrained
        front, as the result folder's front.csv holds it, and the history rows."""
        front = pop.take(np.flatnonzero(constrained_nondominated(pop.F, pop.CV)))
        return cls(
            problem=problem,
            X=np.array(front.X, float),
            F=np.asarray(front.F, float) * problem.signs,
            CV=np.array(front.CV, float),
            feasible=np.asarray(front.CV) <= 0.0,
            history=history_columns(history),
            summary=summary,
            _write=write,
            keep=keep,
        )

    @property
    def objective_names(self) -> tuple[str, ...]:
        """The objectives' names, the columns of ``F``."""
        return tuple(self.problem.objective_names)

    def __len__(self) -> int:
        return self.X.shape[0]

    def __repr__(self) -> str:
        return (
            f"Result({self.problem.name}: {len(self)} solutions, {int(self.feasible.sum())} "
            f"feasible, objectives {', '.join(self.objective_names)})"
        )

    def best(self, objective: str | int) -> Best:
        """The front member best in ``objective`` (a name or an index), feasible ones first."""
        names = self.objective_names
        if isinstance(objective, str):
            if objective not in names:
                raise InputError(f"best: no objective {objective!r}; the objectives are {names}")
            k = names.index(objective)
        elif isinstance(objective, int | np.integer) and -len(names) <= objective < len(names):
            k = int(objective) % len(names)
        else:
            raise InputError(f"best: objective must be a name or an index < {len(names)}")
        if len(self) == 0:
            raise ArchipelError("best: the result has no solutions")
        rows = np.flatnonzero(self.feasible) if self.feasible.any() else np.arange(len(self))
        minimised = self.F[rows, k] * self.problem.signs[k]
        i = int(rows[np.argmin(minimised)])
        x, f = self.X[i].copy(), self.F[i].copy()
        return Best(i, x, f, float(self.CV[i]), bool(self.feasible[i]))

    def save(self, out: str | Path) -> Path:
        """Write the result folder (front.csv/json, best.json, history.csv/json,
        summary.json/txt, pictures; for a run also islands/, archive.*, events.json) to
        ``out``; returns it. ArchipelError naming the fallback folder if ``out`` failed."""
        written = self._write(Path(out))
        if written.error is not None:
            raise ArchipelError(
                f"could not write {out} ({written.error}); the results are in {written.out}"
            )
        return written.out


def copy_folder(src: Path) -> Callable[[Path], Written[None]]:
    """A writer that copies a finished run folder ``src`` to its argument."""

    def write(out: Path) -> Written[None]:
        if out.resolve() != src.resolve():
            try:
                shutil.copytree(src, out, dirs_exist_ok=True)
            except OSError as e:
                return Written(None, src, f"{e.strerror or e}")
        return Written(None, out)

    return write
