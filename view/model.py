"""What the view's page draws, as plain JSON data: the merged front (reported objectives,
feasibility, contributors), one member's trajectories, and the UAV scene (terrain grid,
radars, weather box, starts and target). Built from a run configuration and the
``coordinator/front`` body, so live and replayed runs give the same data."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from archipel.shared.log.reader import jsonable
from archipel.shared.problems.base import Problem
from archipel.shared.problems.registry import problem_from_config
from archipel.shared.problems.uav import UAVProblem
from archipel.shared.scenario.model import Scenario

TERRAIN_GRID = 41  # terrain heights sent per axis: enough for the eye, small on the wire


@dataclass
class RunProblem:
    """The problem a run configuration describes, with its scenario for UAV problems."""

    problem: Problem
    scenario: Scenario | None

    @classmethod
    def from_config(cls, config: Mapping[str, Any] | None) -> RunProblem | None:
        """The problem of ``config`` (a run configuration map), or None if it does not build."""
        try:
            problem, scenario = problem_from_config(dict((config or {})["problem"]))
        except (KeyError, TypeError, ValueError):
            return None
        return cls(problem, scenario)

    def front(self, body: Mapping[str, Any] | None) -> dict[str, Any]:
        """The merged archive of a ``coordinator/front`` body as the page shows it: one
        row per member of reported objective values, its violation and feasibility."""
        names = list(self.problem.objective_names)
        if body is None:
            return {"version": None, "objectives": names, "F": [], "CV": [], "feasible": []}
        F = np.asarray(body["F"], dtype=float).reshape(-1, len(names))
        CV = np.asarray(body["CV"], dtype=float)
        return jsonable(
            {
                "version": int(body["version"]),
                "objectives": names,
                "F": F * np.asarray(self.problem.signs, dtype=float),
                "CV": CV,
                "feasible": (CV <= 0.0).tolist(),
                "contributors": list(body.get("contributors") or []),
                "uav": isinstance(self.problem, UAVProblem),
            }
        )

    def member(self, body: Mapping[str, Any] | None, i: int) -> dict[str, Any] | None:
        """Member ``i`` of a ``coordinator/front`` body: its objective values and, for a
        UAV problem, its trajectories (q, n+1, 3) in grid coordinates; None if out of range."""
        if body is None or not 0 <= i < len(body["CV"]):
            return None
        x = np.asarray(body["X"], dtype=float)[i : i + 1]
        out: dict[str, Any] = {
            "index": i,
            "version": int(body["version"]),
            "F": (np.asarray(body["F"], dtype=float)[i] * self.problem.signs).tolist(),
            "CV": float(body["CV"][i]),
        }
        if isinstance(self.problem, UAVProblem):
            out["trajectories"] = np.round(self.problem.points(x)[0], 3).tolist()
        return jsonable(out)

    def scene(self) -> dict[str, Any] | None:
        """The UAV scene in grid coordinates (z in metres), or None for other problems."""
        sc, pb = self.scenario, self.problem
        if sc is None or not isinstance(pb, UAVProblem):
            return None
        xs = np.linspace(*sc.space.x, TERRAIN_GRID)
        ys = np.linspace(*sc.space.y, TERRAIN_GRID)
        GX, GY = np.meshgrid(xs, ys, indexing="xy")  # rows follow y, as a surface wants
        hs = sc.space.horizontal_scale
        w = sc.weather
        return jsonable(
            {
                "name": sc.name,
                "space": {"x": sc.space.x, "y": sc.space.y, "z": sc.space.z},
                "terrain": {"x": xs, "y": ys, "z": np.round(pb.terrain_height(GX, GY), 2)},
                "radars": [
                    {"centre": list(r.centre), "radius": [r.radius / hs, r.radius / hs, r.radius]}
                    for r in sc.radars
                ],
                "weather": None if w is None else {"min": w.box_min, "max": w.box_max},
                "starts": [list(s) for s in sc.uavs.starts],
                "target": list(sc.uavs.target),
            }
        )
