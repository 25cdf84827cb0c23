"""The files of a result folder: front, best per objective, history, summary.

Every file is a pure function of the run's inputs and seed (no clocks, no host names), so the
same seed gives the same files bit for bit. Floats are written with ``repr`` (shortest
round-trip form). Each file is written atomically (:mod:`shared.atomic`): a full disk leaves
the file absent or whole, never cut short.
"""

from __future__ import annotations

import csv
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from archipel.shared.atomic import replacing, write_text
from archipel.shared.moea.population import Population
from archipel.shared.problems.base import Problem


def _json_dump(obj: Any, path: Path) -> None:
    write_text(path, json.dumps(obj, indent=2, allow_nan=False) + "\n")


def front_records(problem: Problem, pop: Population) -> list[dict[str, Any]]:
    """One dict per solution: reported objectives, cv, feasible, decision variables."""
    reported = pop.F * problem.signs
    out = []
    for i in range(len(pop)):
        rec: dict[str, Any] = {
            n: float(v) for n, v in zip(problem.objective_names, reported[i], strict=True)
        }
        rec["cv"] = float(pop.CV[i])
        rec["feasible"] = bool(pop.CV[i] <= 0.0)
        rec["x"] = [float(v) for v in pop.X[i]]
        out.append(rec)
    return out


def variable_names(problem: Problem) -> list[str]:
    """The decision variables' names: the problem's (a user's may name them), else x0.."""
    names = getattr(problem, "variable_names", None)
    return list(names) if names is not None else [f"x{j}" for j in range(problem.n_var)]


def write_front(out: Path, problem: Problem, pop: Population) -> None:
    """front.csv and front.json: objectives by name, then cv, feasible, the variables by
    name (x0..x{D-1} unless the problem names them)."""
    names = list(problem.objective_names)
    header = names + ["cv", "feasible"] + variable_names(problem)
    reported = pop.F * problem.signs
    with replacing(out / "front.csv") as tmp, tmp.open("w", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(header)
        for i in range(len(pop)):
            w.writerow(
                [repr(float(v)) for v in reported[i]]
                + [repr(float(pop.CV[i])), int(pop.CV[i] <= 0.0)]
                + [repr(float(v)) for v in pop.X[i]]
            )
    _json_dump(
        {
            "objectives": names,
            "constraints": list(problem.constraint_names),
            "variables": variable_names(problem),
            "solutions": front_records(problem, pop),
        },
        out / "front.json",
    )


def best_per_objective(problem: Problem, pop: Population) -> list[dict[str, Any]]:
    """For each objective, the front member best in it (the paper's Table 2), with its
    trajectories when the problem has them. Prefers feasible solutions."""
    if len(pop) == 0:
        return []
    feasible = pop.feasible
    candidates = np.flatnonzero(feasible) if feasible.any() else np.arange(len(pop))
    reported = pop.F * problem.signs
    rows = []
    for k, name in enumerate(problem.objective_names):
        i = int(candidates[np.argmin(pop.F[candidates, k])])
        row: dict[str, Any] = {
            "best_for": name,
            "objectives": {
                n: float(v) for n, v in zip(problem.objective_names, reported[i], strict=True)
            },
            "violations": {
                n: float(v) for n, v in zip(problem.constraint_names, pop.V[i], strict=True)
            },
            "cv": float(pop.CV[i]),
            "feasible": bool(feasible[i]),
        }
        if hasattr(problem, "describe"):
            row.update(problem.describe(pop.X[i]))
        else:
            row["x"] = [float(v) for v in pop.X[i]]
        rows.append(row)
    return rows


def write_history(out: Path, rows: Sequence[dict[str, Any]], name: str = "history") -> None:
    """history.csv and history.json: one row per generation."""
    if not rows:
        return
    header = list(rows[0])
    with replacing(out / f"{name}.csv") as tmp, tmp.open("w", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(header)
        for r in rows:
            w.writerow([repr(r[h]) if isinstance(r[h], float) else r[h] for h in header])
    _json_dump(list(rows), out / f"{name}.json")


def derived_objectives(problem: Problem) -> dict[str, dict[str, str]]:
    """Objectives that repeat another, as ``{name: {"as": other, "why": ...}}``: with one
    speed and no slowing weather a plan's time is exactly its distance / speed, so the plan
    best for time is the one best for distance."""
    speed = getattr(problem, "fixed_speed", None)
    names = problem.objective_names
    if speed is None or "time" not in names or "distance" not in names:
        return {}
    why = f"time = distance / {speed:g} (one speed, no slowing weather)"
    return {"time": {"as": "distance", "why": why}}


def senses(problem: Problem) -> str:
    """Which objectives are minimised and which maximised, in one line."""
    pairs = list(zip(problem.objective_names, problem.signs, strict=True))
    lo, hi = [n for n, s in pairs if s > 0], [n for n, s in pairs if s < 0]
    parts = [f"{', '.join(lo)} minimised"] if lo else []
    return "objectives: " + "; ".join(parts + ([f"{', '.join(hi)} maximised"] if hi else []))


def table(
    best: Sequence[dict[str, Any]],
    names: Sequence[str],
    derived: dict[str, dict[str, str]] | None = None,
) -> str:
    """The best-per-objective table as aligned text (the paper's Table 2); the row of a
    ``derived`` objective says why instead of repeating another row's numbers."""
    derived = derived or {}
    head = ["best for"] + list(names) + ["cv"]
    lines = [head]
    for row in best:
        if row["best_for"] not in derived:
            lines.append(
                [row["best_for"]]
                + [f"{row['objectives'][n]:.2f}" for n in names]
                + [f"{row['cv']:.3g}"]
            )
    widths = [max(len(r[c]) for r in lines) for c in range(len(head))]
    text = [
        "  ".join(
            cell.rjust(w) if c else cell.ljust(w)
            for c, (cell, w) in enumerate(zip(r, widths, strict=True))
        )
        for r in lines
    ]
    order = [row["best_for"] for row in best]
    for name, d in derived.items():  # in the place of its row
        if name in order:
            line = f"{name.ljust(widths[0])}  as best for {d['as']}: {d['why']}"
            text.insert(1 + order.index(name), line)
    return "\n".join(text)


def write_summary(out: Path, summary: dict[str, Any], text: str) -> None:
    """summary.json (machine) and summary.txt (person)."""
    _json_dump(summary, out / "summary.json")
    write_text(out / "summary.txt", text.rstrip() + "\n")
