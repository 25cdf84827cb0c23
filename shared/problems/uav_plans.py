"""Trajectory plans for the UAV problem given as JSON: checked point by point and evaluated.

A plan file holds, in grid coordinates, one object ``{"trajectories": [[[x, y, z], ...], ...],
"speeds": [[v, ...], ...]}`` or a list of them. Every point is checked (count, finiteness,
slice x, start/target, y and altitude bounds, speeds), with errors naming the file and the
JSON path; the plans are then evaluated with the same vectorised UAVProblem the optimiser uses.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from archipel.shared.errors import InputError
from archipel.shared.problems.uav import UAVProblem
from archipel.shared.scenario import ScenarioError, load_scenario

_TOL = 1e-6  # grid units: how far x may be from its slice, start/target from the scenario's
_KEYS = ("trajectories", "speeds")


def _num(v: float) -> str:
    """A number as a person would write it (no trailing .0, at most 10 significant digits)."""
    return f"{v:.10g}"


def _pt(p: Any) -> str:
    return "[" + ", ".join(_num(float(c)) for c in p) + "]"


def _show(value: Any, limit: int = 50) -> str:
    """A user's JSON value, shortened for a message."""
    text = json.dumps(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


class _Checker:
    """Validates one trajectory object against a problem; errors name file and JSON path."""

    def __init__(self, problem: UAVProblem, source: str) -> None:
        self.pb = problem
        self.source = source

    def fail(self, where: str, problem: str) -> InputError:
        return InputError(
            f"{self.source}: {where}: {problem}" if where else f"{self.source}: {problem}"
        )

    def numbers(self, value: Any, where: str, count: int, what: str) -> np.ndarray:
        if not isinstance(value, list):
            raise self.fail(where, f"expected a list of {count} {what}, got {_show(value)}")
        if len(value) != count:
            raise self.fail(where, f"expected {count} {what}, got {len(value)}")
        return np.asarray(value, dtype=object)

    def trajectory_set(self, obj: Any, where: str) -> tuple[np.ndarray, np.ndarray | None]:
        pb, sc = self.pb, self.pb.scenario
        at = (lambda s: f"{where}.{s}") if where else (lambda s: s)
        if not isinstance(obj, dict):
            raise self.fail(where, f'expected an object {{"trajectories": ...}}, got {_show(obj)}')
        unknown = sorted(set(obj) - set(_KEYS))
        if unknown:
            raise self.fail(where, f"unknown key {unknown[0]!r} (allowed: {', '.join(_KEYS)})")
        if "trajectories" not in obj:
            raise self.fail(where, 'missing key "trajectories"')
        trajs = obj["trajectories"]
        q, n = pb.q, pb.n
        if not isinstance(trajs, list):
            raise self.fail(
                at("trajectories"), f"expected a list of {q} trajectories, got {_show(trajs)}"
            )
        if len(trajs) != q:
            raise self.fail(
                at("trajectories"),
                f"expected {q} trajectories (one per UAV of the scenario), got {len(trajs)}",
            )
        points = np.empty((q, n + 1, 3))
        ylo, yhi = sc.space.y
        zlo, zhi = sc.uavs.altitude
        for u, traj in enumerate(trajs):
            tw = at(f"trajectories[{u}]")
            if not isinstance(traj, list):
                raise self.fail(tw, f"expected a list of {n + 1} points, got {_show(traj)}")
            if len(traj) != n + 1:
                raise self.fail(tw, f"expected {n + 1} points, got {len(traj)}")
            for j, p in enumerate(traj):
                pw = f"{tw}[{j}]"
                if not (isinstance(p, list) and len(p) == 3 and all(_is_number(c) for c in p)):
                    raise self.fail(pw, f"expected a point [x, y, z] of 3 numbers, got {_show(p)}")
                for axis, c in zip("xyz", p, strict=True):
                    if not math.isfinite(c):
                        raise self.fail(pw, f"{axis} is not a finite number ({c})")
                points[u, j] = p
            self._geometry(points[u], u, tw, (ylo, yhi), (zlo, zhi))
        speeds = self._speeds(obj, at)
        return points, speeds

    def _geometry(
        self,
        pts: np.ndarray,
        u: int,
        where: str,
        ybounds: tuple[float, float],
        zbounds: tuple[float, float],
    ) -> None:
        pb = self.pb
        n = pb.n
        for j, ref, name in (
            (0, pb.starts[u], f"the start of UAV {u}"),
            (n, pb.target, "the target"),
        ):
            if np.max(np.abs(pts[j] - ref)) > _TOL:
                raise self.fail(f"{where}[{j}]", f"must be {name} {_pt(ref)}, got {_pt(pts[j])}")
        off = np.abs(pts[:, 0] - pb.slice_x[u]) > _TOL
        if off.any():
            j = int(np.argmax(off))
            raise self.fail(
                f"{where}[{j}]",
                f"x = {_num(pts[j, 0])} is off its slice: point {j} of UAV {u} lies at "
                f"x = {_num(pb.slice_x[u, j])} (x_start + (x_target - x_start) j / {n})",
            )
        (ylo, yhi), (zlo, zhi) = ybounds, zbounds
        for j in range(1, n):
            y, z = pts[j, 1], pts[j, 2]
            if not ylo <= y <= yhi:
                raise self.fail(
                    f"{where}[{j}]", f"y = {_num(y)} outside space.y [{_num(ylo)}, {_num(yhi)}]"
                )
            if not zlo <= z <= zhi:
                raise self.fail(
                    f"{where}[{j}]",
                    f"z = {_num(z)} outside the altitude band uavs.altitude "
                    f"[{_num(zlo)}, {_num(zhi)}]",
                )

    def _speeds(self, obj: dict[str, Any], at: Any) -> np.ndarray | None:
        pb, sc = self.pb, self.pb.scenario
        q, n = pb.q, pb.n
        rng = sc.uavs.speed_range
        if rng is None:
            if "speeds" in obj:
                raise self.fail(
                    at("speeds"),
                    "this scenario has no speed variables (uavs.speed_range is not set): "
                    f'every UAV flies at uavs.speed = {_num(sc.uavs.speed)}; remove "speeds"',
                )
            return None
        if "speeds" not in obj:
            raise self.fail(
                at("speeds"),
                f"required: this scenario's segment speeds are decision variables "
                f"(uavs.speed_range); give {q} lists of {n} speeds",
            )
        raw = obj["speeds"]
        if not isinstance(raw, list):
            raise self.fail(
                at("speeds"), f"expected a list of {q} lists of {n} speeds, got {_show(raw)}"
            )
        if len(raw) != q:
            raise self.fail(at("speeds"), f"expected {q} lists (one per UAV), got {len(raw)}")
        out = np.empty((q, n))
        for u, row in enumerate(raw):
            rw = at(f"speeds[{u}]")
            if not isinstance(row, list):
                raise self.fail(rw, f"expected a list of {n} speeds, got {_show(row)}")
            if len(row) != n:
                raise self.fail(rw, f"expected {n} speeds (one per segment), got {len(row)}")
            for k, v in enumerate(row):
                if not _is_number(v):
                    raise self.fail(f"{rw}[{k}]", f"expected a number, got {_show(v)}")
                if not math.isfinite(v):
                    raise self.fail(f"{rw}[{k}]", f"is not a finite number ({v})")
                if not rng[0] <= v <= rng[1]:
                    raise self.fail(
                        f"{rw}[{k}]",
                        f"{_num(v)} outside uavs.speed_range [{_num(rng[0])}, {_num(rng[1])}]",
                    )
                out[u, k] = v
        return out


def _report(problem: UAVProblem, F: np.ndarray, V: np.ndarray, cv: float) -> dict[str, Any]:
    reported = F * problem.signs
    return {
        "objectives": {k: float(v) for k, v in zip(problem.objective_names, reported, strict=True)},
        "violations": {k: float(v) for k, v in zip(problem.constraint_names, V, strict=True)},
        "cv": float(cv),
        "feasible": bool(np.all(V == 0.0)),
    }


def evaluate_file(scenario: Path, traj: Path) -> Any:
    """The objectives and violations of the plans in ``traj`` on ``scenario``, JSON-ready (an
    object, or a list for a list); InputError naming the file and place of bad input."""
    try:
        sc = load_scenario(scenario)
    except ScenarioError as exc:
        raise InputError(str(exc)) from None
    source = str(traj)
    try:
        text = Path(traj).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError(f"{source}: file not found") from None
    except IsADirectoryError:
        raise InputError(f"{source}: is a folder, not a JSON file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{source}: cannot read: {exc}") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(
            f"{source}: not valid JSON: {exc.msg} (line {exc.lineno}, column {exc.colno})"
        ) from None
    problem = UAVProblem(sc)
    check = _Checker(problem, source)
    many = isinstance(data, list)
    items = data if many else [data]
    if many and not items:
        raise InputError(f"{source}: an empty list: give at least one trajectory object")
    parsed = [check.trajectory_set(obj, f"[{i}]" if many else "") for i, obj in enumerate(items)]
    pts = np.stack([p for p, _ in parsed])
    speeds = np.stack([s for _, s in parsed]) if problem.has_speeds else None  # type: ignore[misc]
    ev = problem.evaluate(problem.encode(pts, speeds))
    results = [_report(problem, ev.F[i], ev.V[i], ev.CV[i]) for i in range(len(items))]
    return results if many else results[0]
