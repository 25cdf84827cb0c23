"""The trajectories of a result folder's front as a plans file (``archipel-plans/1``).

Reads ``front.csv`` (exact: its floats are ``repr``), rebuilds the UAV problem from the
scenario ``summary.json`` names (or one given), checks that the scenario still gives the
front's objectives, and lays out the chosen members: objectives, cv, feasibility, every UAV's
points in grid and metric coordinates, its segment speeds when they are decision variables,
and the decision vector. ``archipel evaluate`` reads the file back (``uav_plans``).
"""

from __future__ import annotations

import csv
import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from archipel.shared.errors import InputError
from archipel.shared.problems.uav import UAVProblem
from archipel.shared.scenario import ScenarioError, load_scenario

FORMAT = "archipel-plans/1"
_INNER = re.compile(r"\[([^\[\]{}\"]*)\]")  # a list of numbers only
_AGREE = 1e-9  # relative: how close a re-evaluated objective must be to front.csv's


@dataclass(frozen=True)
class RunFront:
    """A result folder's front: reported objectives F (N, 4), CV (N,), X (N, n_var)."""

    folder: Path
    problem: UAVProblem
    scenario: str
    F: np.ndarray
    CV: np.ndarray
    feasible: np.ndarray
    X: np.ndarray

    def __len__(self) -> int:
        return self.F.shape[0]


def _scenario_of(folder: Path, given: Path | None) -> tuple[Path, str | None]:
    """The scenario file of the run, and the problem name summary.json records (if any)."""
    summary_path = folder / "summary.json"
    recorded: dict[str, Any] = {}
    if summary_path.is_file():
        try:
            recorded = json.loads(summary_path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise InputError(f"{summary_path}: cannot read: {exc}") from None
        if not isinstance(recorded, dict):
            raise InputError(f"{summary_path}: expected a JSON object")
    problem = recorded.get("problem")
    problem = problem if isinstance(problem, str) else None
    if problem is not None and not problem.startswith("uav:"):
        raise InputError(
            f"{folder}: a run of {problem}, which has no trajectories: plans are for UAV scenarios"
        )
    if given is not None:
        return given, problem
    if not recorded:
        raise InputError(f"{folder}: no summary.json to name the scenario: give it with --scenario")
    named = recorded.get("scenario")
    if not isinstance(named, str):
        raise InputError(f"{summary_path}: names no scenario file: give it with --scenario")
    if not Path(named).is_file():
        raise InputError(
            f"{summary_path}: its scenario file {named} is not found from here: give it with "
            "--scenario"
        )
    return Path(named), problem


def _read_front(path: Path, names: list[str], n_var: int) -> np.ndarray:
    """front.csv's rows as floats (N, 4 + 2 + n_var); InputError on another layout."""
    try:
        with path.open(newline="", encoding="utf-8") as fh:
            rows = list(csv.reader(fh))
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: cannot read: {exc}") from None
    want = [*names, "cv", "feasible", *(f"x{j}" for j in range(n_var))]
    if not rows or rows[0] != want:
        got = len(rows[0]) - len(names) - 2 if rows else 0
        raise InputError(
            f"{path}: its columns are not {', '.join(names)}, cv, feasible, x0..x{n_var - 1} "
            f"of this scenario ({got} x columns): another problem, or not archipel's front.csv"
        )
    try:
        data = np.array([[float(v) for v in r] for r in rows[1:]], dtype=np.float64)
    except ValueError as exc:
        raise InputError(f"{path}: {exc}") from None
    if data.size and data.shape[1] != len(want):
        raise InputError(f"{path}: rows must have {len(want)} values like its header")
    return data.reshape(-1, len(want))


def load_run_front(folder: Path, scenario: Path | None = None) -> RunFront:
    """The front of result folder ``folder`` with its problem; ``scenario`` overrides the
    file summary.json names. InputError when the folder, the file or the scenario is wrong,
    also when the scenario no longer gives the front's objectives."""
    if not folder.exists():
        raise InputError(f"{folder}: no such folder")
    if not folder.is_dir():
        raise InputError(f"{folder}: not a folder (give a result folder)")
    if not (folder / "front.csv").is_file():
        raise InputError(
            f"{folder}: no front.csv: not a result folder of archipel solve, run or coordinator"
        )
    path, recorded = _scenario_of(folder, scenario)
    try:
        problem = UAVProblem(load_scenario(path))
    except ScenarioError as exc:
        raise InputError(str(exc)) from None
    if recorded is not None and recorded != problem.name:
        raise InputError(
            f"{folder}: a run of {recorded}, but the scenario {path} is {problem.name}"
        )
    names = list(problem.objective_names)
    data = _read_front(folder / "front.csv", names, problem.n_var)
    m = len(names)
    front = RunFront(
        folder,
        problem,
        str(path),
        F=data[:, :m],
        CV=data[:, m],
        feasible=data[:, m + 1] != 0.0,
        X=data[:, m + 2 :],
    )
    _check_agrees(front, path)
    return front


def _check_agrees(front: RunFront, path: Path) -> None:
    """InputError when re-evaluating the front on the scenario does not give its values."""
    if not len(front):
        return
    pb = front.problem
    F = pb.evaluate(front.X).F * pb.signs
    scale = np.maximum(np.abs(front.F), 1.0)
    off = np.abs(F - front.F) > _AGREE * scale
    if off.any():
        i, k = (int(v) for v in np.argwhere(off)[0])
        raise InputError(
            f"{front.folder / 'front.csv'}: row {i}: {pb.objective_names[k]} is "
            f"{front.F[i, k]!r} but the scenario {path} gives {F[i, k]!r}: the scenario "
            "changed since the run, or it is not the run's (give the run's with --scenario)"
        )


def parse_rows(text: str) -> list[int]:
    """``"0,5,7"`` -> [0, 5, 7]; InputError naming the bad item."""
    out = []
    for item in text.split(","):
        item = item.strip()
        if not item.isdigit():
            raise InputError(
                f"--rows: {item!r} is not a row number (give rows of front.csv, from 0, "
                "separated by commas: --rows 0,5,7)"
            )
        out.append(int(item))
    return out


def select(
    front: RunFront, rows: list[int] | None = None, best: str | None = None
) -> list[tuple[int, str | None]]:
    """The (row, best_for) of the members asked for: ``rows``, the one ``best`` in an
    objective (feasible first, the first row on a tie: best.json's choice), else all."""
    n = len(front)
    if best is not None:
        names = list(front.problem.objective_names)
        if best not in names:
            raise InputError(f"--best: {best!r} is not an objective ({', '.join(names)})")
        if n == 0:
            raise InputError(f"{front.folder / 'front.csv'}: the front is empty")
        k = names.index(best)
        cand = np.flatnonzero(front.feasible) if front.feasible.any() else np.arange(n)
        minimised = front.F[cand, k] * front.problem.signs[k]
        return [(int(cand[np.argmin(minimised)]), best)]
    if rows is None:
        return [(i, None) for i in range(n)]
    for r in rows:
        if r >= n:
            span = f"rows 0..{n - 1}" if n else "no rows"
            raise InputError(
                f"--rows: row {r} is out of range: the front of {front.folder} has {n} "
                f"members ({span})"
            )
    return [(r, None) for r in rows]


def _member(front: RunFront, row: int, best_for: str | None) -> dict[str, Any]:
    """One member of a plans file (the schema of docs/commands.md, ``archipel plans``)."""
    pb = front.problem
    x = front.X[row : row + 1]
    grid = pb.points(x)[0]  # (q, n+1, 3)
    metric = grid * np.array([pb.hs, pb.hs, 1.0])
    speeds = pb.speeds(x)
    out: dict[str, Any] = {"row": row}
    if best_for is not None:
        out["best_for"] = best_for
    out["objectives"] = {k: float(v) for k, v in zip(pb.objective_names, front.F[row], strict=True)}
    out["cv"] = float(front.CV[row])
    out["feasible"] = bool(front.feasible[row])
    uavs = []
    for u in range(pb.q):
        one: dict[str, Any] = {"uav": u, "grid": grid[u].tolist(), "metric": metric[u].tolist()}
        if speeds is not None:
            one["speeds"] = speeds[0, u].tolist()
        uavs.append(one)
    out["uavs"] = uavs
    out["x"] = x[0].tolist()
    return out


def plans_document(front: RunFront, chosen: list[tuple[int, str | None]]) -> dict[str, Any]:
    """The plans file of the ``chosen`` members of ``front``, JSON-ready."""
    pb = front.problem
    return {
        "format": FORMAT,
        "run_dir": str(front.folder),
        "problem": pb.name,
        "scenario": front.scenario,
        "front_size": len(front),
        "objectives": list(pb.objective_names),
        "maximised": [k for k, s in zip(pb.objective_names, pb.signs, strict=True) if s < 0],
        "uavs": pb.q,
        "segments": pb.n,
        "horizontal_scale": pb.hs,
        "speed_variables": pb.has_speeds,
        "members": [_member(front, r, b) for r, b in chosen],
    }


def plans_text(doc: dict[str, Any]) -> str:
    """A plans file as text: indented, each list of numbers (a point, speeds, x) on one line."""
    text = json.dumps(doc, indent=1, allow_nan=False)
    return (
        _INNER.sub(lambda m: "[" + ", ".join(v.strip() for v in m[1].split(",")) + "]", text) + "\n"
    )
