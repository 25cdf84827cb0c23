"""Trajectory plans for the UAV problem given as JSON: checked point by point and evaluated.

A plan file holds, in grid coordinates, one object ``{"trajectories": [[[x, y, z], ...], ...],
"speeds": [[v, ...], ...]}`` or a list of them (``best.json``'s rows are such objects: their
reported keys are ignored), or is a plans file of ``archipel plans`` (``"format":
"archipel-plans/1"``, whose members' "metric" points and "x" must agree with their "grid"
points and speeds). Every point is checked (count, finiteness, slice x, start/target, y and
altitude bounds, speeds), with errors naming the file and the JSON path; the plans are then
evaluated with the same vectorised UAVProblem the optimiser uses.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from archipel.shared.errors import InputError
from archipel.shared.problems.uav import UAVProblem
from archipel.shared.run_plans import FORMAT
from archipel.shared.scenario import ScenarioError, load_scenario

_TOL = 1e-6  # grid units: how far x may be from its slice, start/target from the scenario's
_KEYS = ("trajectories", "speeds")
_REPORT_KEYS = ("best_for", "objectives", "violations", "cv", "feasible")  # best.json's
_MEMBER_KEYS = ("row", "best_for", "objectives", "cv", "feasible", "uavs", "x")
_UAV_KEYS = ("uav", "grid", "metric", "speeds")
_METRIC_TOL = 1e-9  # relative: how far "metric" may be from (hs x, hs y, z) of "grid"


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

    def trajectory_set(self, obj: Any, where: str) -> tuple[np.ndarray, np.ndarray | None]:
        """The points (q, n+1, 3) and speeds (q, n) or None of one trajectory object."""
        at = (lambda s: f"{where}.{s}") if where else (lambda s: s)
        if not isinstance(obj, dict):
            raise self.fail(where, f'expected an object {{"trajectories": ...}}, got {_show(obj)}')
        unknown = sorted(set(obj) - set(_KEYS) - set(_REPORT_KEYS))
        if unknown:
            raise self.fail(
                where,
                f"unknown key {unknown[0]!r} (allowed: {', '.join(_KEYS)}; best.json's "
                f"{', '.join(_REPORT_KEYS)} are read and ignored)",
            )
        if "trajectories" not in obj:
            raise self.fail(where, 'missing key "trajectories"')
        trajs = obj["trajectories"]
        q = self.pb.q
        if not isinstance(trajs, list):
            raise self.fail(
                at("trajectories"), f"expected a list of {q} trajectories, got {_show(trajs)}"
            )
        if len(trajs) != q:
            raise self.fail(
                at("trajectories"),
                f"expected {q} trajectories (one per UAV of the scenario), got {len(trajs)}",
            )
        points = np.stack(
            [self.trajectory(t, u, at(f"trajectories[{u}]")) for u, t in enumerate(trajs)]
        )
        speeds = self.speed_set(obj, at)
        return points, speeds

    def trajectory(self, traj: Any, u: int, where: str) -> np.ndarray:
        """The n+1 grid points of UAV ``u``, checked (slices, start, target, bounds)."""
        sc, n = self.pb.scenario, self.pb.n
        if not isinstance(traj, list):
            raise self.fail(where, f"expected a list of {n + 1} points, got {_show(traj)}")
        if len(traj) != n + 1:
            raise self.fail(where, f"expected {n + 1} points, got {len(traj)}")
        points = np.empty((n + 1, 3))
        for j, p in enumerate(traj):
            pw = f"{where}[{j}]"
            if not (isinstance(p, list) and len(p) == 3 and all(_is_number(c) for c in p)):
                raise self.fail(pw, f"expected a point [x, y, z] of 3 numbers, got {_show(p)}")
            for axis, c in zip("xyz", p, strict=True):
                if not math.isfinite(c):
                    raise self.fail(pw, f"{axis} is not a finite number ({c})")
            points[j] = p
        self._geometry(points, u, where, sc.space.y, sc.uavs.altitude)
        return points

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

    def speed_set(self, obj: dict[str, Any], at: Any) -> np.ndarray | None:
        """The speeds (q, n) of a trajectory object, or None when speed is no variable."""
        q, n = self.pb.q, self.pb.n
        if not self.needs_speeds("speeds" in obj, at("speeds")):
            return None
        raw = obj["speeds"]
        if not isinstance(raw, list):
            raise self.fail(
                at("speeds"), f"expected a list of {q} lists of {n} speeds, got {_show(raw)}"
            )
        if len(raw) != q:
            raise self.fail(at("speeds"), f"expected {q} lists (one per UAV), got {len(raw)}")
        return np.stack([self.speed_row(row, at(f"speeds[{u}]")) for u, row in enumerate(raw)])

    def needs_speeds(self, given: bool, where: str) -> bool:
        """Whether speeds are to be read; InputError when given without, or missing with,
        speed variables."""
        sc, q, n = self.pb.scenario, self.pb.q, self.pb.n
        if sc.uavs.speed_range is None:
            if given:
                raise self.fail(
                    where,
                    "this scenario has no speed variables (uavs.speed_range is not set): "
                    f'every UAV flies at uavs.speed = {_num(sc.uavs.speed)}; remove "speeds"',
                )
            return False
        if not given:
            raise self.fail(
                where,
                f"required: this scenario's segment speeds are decision variables "
                f"(uavs.speed_range); give {q} lists of {n} speeds",
            )
        return True

    def speed_row(self, row: Any, where: str) -> np.ndarray:
        """The n segment speeds of one UAV, checked against uavs.speed_range."""
        n = self.pb.n
        rng = self.pb.scenario.uavs.speed_range
        assert rng is not None
        if not isinstance(row, list):
            raise self.fail(where, f"expected a list of {n} speeds, got {_show(row)}")
        if len(row) != n:
            raise self.fail(where, f"expected {n} speeds (one per segment), got {len(row)}")
        out = np.empty(n)
        for k, v in enumerate(row):
            if not _is_number(v):
                raise self.fail(f"{where}[{k}]", f"expected a number, got {_show(v)}")
            if not math.isfinite(v):
                raise self.fail(f"{where}[{k}]", f"is not a finite number ({v})")
            if not rng[0] <= v <= rng[1]:
                raise self.fail(
                    f"{where}[{k}]",
                    f"{_num(v)} outside uavs.speed_range [{_num(rng[0])}, {_num(rng[1])}]",
                )
            out[k] = v
        return out

    def member(self, obj: Any, where: str) -> tuple[np.ndarray, np.ndarray | None]:
        """The points and speeds of one member of a plans file (``members[i]``); its
        "metric" points and its decision vector "x", when given, must agree with them."""
        pb = self.pb
        if not isinstance(obj, dict):
            raise self.fail(where, f'expected an object {{"uavs": ...}}, got {_show(obj)}')
        unknown = sorted(set(obj) - set(_MEMBER_KEYS))
        if unknown:
            raise self.fail(
                where, f"unknown key {unknown[0]!r} (allowed: {', '.join(_MEMBER_KEYS)})"
            )
        uavs = obj.get("uavs")
        if not isinstance(uavs, list) or len(uavs) != pb.q:
            got = f"{len(uavs)}" if isinstance(uavs, list) else _show(uavs)
            raise self.fail(
                f"{where}.uavs", f"expected a list of {pb.q} objects (one per UAV), got {got}"
            )
        points = np.empty((pb.q, pb.n + 1, 3))
        rows = []
        for u, one in enumerate(uavs):
            uw = f"{where}.uavs[{u}]"
            if not isinstance(one, dict):
                raise self.fail(uw, f'expected an object {{"grid": ...}}, got {_show(one)}')
            bad = sorted(set(one) - set(_UAV_KEYS))
            if bad:
                raise self.fail(uw, f"unknown key {bad[0]!r} (allowed: {', '.join(_UAV_KEYS)})")
            if "uav" in one and one["uav"] != u:
                raise self.fail(
                    f"{uw}.uav", f"must be {u} (its place in the list), got {_show(one['uav'])}"
                )
            if "grid" not in one:
                raise self.fail(uw, 'missing key "grid"')
            points[u] = self.trajectory(one["grid"], u, f"{uw}.grid")
            if "metric" in one:
                self._metric(one["metric"], points[u], f"{uw}.metric")
            if self.needs_speeds("speeds" in one, f"{uw}.speeds"):
                rows.append(self.speed_row(one["speeds"], f"{uw}.speeds"))
        speeds = np.stack(rows) if rows else None
        if "x" in obj:
            self._vector(obj["x"], pb.encode(points, speeds), f"{where}.x")
        return points, speeds

    def _metric(self, value: Any, grid: np.ndarray, where: str) -> None:
        """InputError unless ``value`` is ``grid`` in metric coordinates (hs x, hs y, z)."""
        hs = self.pb.hs
        want = grid * np.array([hs, hs, 1.0])
        ok = isinstance(value, list) and len(value) == len(want)
        ok = ok and all(
            isinstance(p, list) and len(p) == 3 and all(_is_number(c) for c in p) for p in value
        )
        if not ok:
            raise self.fail(where, f"expected {len(want)} points [x, y, z], got {_show(value)}")
        got = np.array(value, dtype=np.float64)
        off = np.abs(got - want) > _METRIC_TOL * np.maximum(np.abs(want), 1.0)
        if off.any():
            j = int(np.argwhere(off)[0][0])
            raise self.fail(
                f"{where}[{j}]",
                f"{_pt(got[j])} is not the grid point {_pt(grid[j])} in metric coordinates "
                f"{_pt(want[j])} (x and y times space.horizontal_scale = {_num(hs)}): edit "
                '"grid", and remove "metric" or change it too',
            )

    def _vector(self, value: Any, want: np.ndarray, where: str) -> None:
        """InputError unless ``value`` is exactly the decision vector ``want``."""
        if not (
            isinstance(value, list)
            and len(value) == want.size
            and all(_is_number(v) for v in value)
        ):
            raise self.fail(where, f"expected {want.size} numbers, got {_show(value)}")
        got = np.array(value, dtype=np.float64)
        off = got != want
        if off.any():
            j = int(np.argmax(off))
            raise self.fail(
                where,
                f"x{j} = {got[j]!r} disagrees with the grid points and speeds, which give "
                f'{want[j]!r} (docs/problems.md lays out x): edit "grid", and remove "x" or '
                "change it too",
            )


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
    items, ids, parsed = _parse(check, data, source)
    pts = np.stack([p for p, _ in parsed])
    speeds = np.stack([s for _, s in parsed]) if problem.has_speeds else None  # type: ignore[misc]
    ev = problem.evaluate(problem.encode(pts, speeds))
    results = [
        {**ids[i], **_report(problem, ev.F[i], ev.V[i], ev.CV[i])} for i in range(len(parsed))
    ]
    return results if items else results[0]


def _parse(
    check: _Checker, data: Any, source: str
) -> tuple[bool, list[dict[str, Any]], list[tuple[np.ndarray, np.ndarray | None]]]:
    """Whether the file gives a list of results, the keys that name each result (best.json's
    ``best_for``, a plans file's ``row``), and each plan's points and speeds."""
    if isinstance(data, dict) and "format" in data:
        if data["format"] != FORMAT:
            raise InputError(
                f"{source}: format: {_show(data['format'])} is not {FORMAT!r} (the format "
                "archipel plans writes)"
            )
        members = data.get("members")
        if not isinstance(members, list) or not members:
            raise InputError(f"{source}: members: expected a list of at least one member")
        ids = [
            {k: m[k] for k in ("row", "best_for") if k in m} if isinstance(m, dict) else {}
            for m in members
        ]
        return True, ids, [check.member(m, f"members[{i}]") for i, m in enumerate(members)]
    many = isinstance(data, list)
    items = data if many else [data]
    if many and not items:
        raise InputError(f"{source}: an empty list: give at least one trajectory object")
    ids = [
        {"best_for": o["best_for"]} if isinstance(o, dict) and "best_for" in o else {}
        for o in items
    ]
    parsed = [check.trajectory_set(obj, f"[{i}]" if many else "") for i, obj in enumerate(items)]
    return many, ids, parsed
