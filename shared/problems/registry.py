"""Problems by description: the part of a run configuration that names the problem.

A run configuration travels over the bus, so the problem is described by plain data (the
scenario's TOML layout, or a built-in name) and rebuilt identically in every process.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from archipel.shared.problems.base import Problem
from archipel.shared.problems.dtlz import make_dtlz
from archipel.shared.problems.uav import UAVProblem
from archipel.shared.scenario import scenario_from_dict, scenario_to_dict
from archipel.shared.scenario.model import Scenario


def scenario_problem_config(scenario: Scenario) -> dict[str, Any]:
    """Describe a scenario problem; raster paths resolve against the scenario's folder."""
    base = Path(scenario.source).resolve().parent if scenario.source else Path.cwd()
    return {"kind": "scenario", "scenario": scenario_to_dict(scenario), "base_dir": str(base)}


def builtin_problem_config(name: str, n_obj: int, n_var: int | None = None) -> dict[str, Any]:
    """Describe a built-in problem (DTLZ1-4)."""
    return {"kind": "builtin", "name": name, "n_obj": int(n_obj), "n_var": n_var}


def problem_from_config(cfg: dict[str, Any]) -> tuple[Problem, Scenario | None]:
    """Rebuild the problem a configuration describes; ValueError (or ScenarioError, a
    ValueError) names what is wrong."""
    kind = cfg.get("kind") if isinstance(cfg, dict) else None
    if kind == "scenario":
        sc = scenario_from_dict(cfg.get("scenario"), "<run config>", cfg.get("base_dir"))
        return UAVProblem(sc), sc
    if kind == "builtin":
        return make_dtlz(str(cfg.get("name")), int(cfg.get("n_obj", 4)), cfg.get("n_var")), None
    raise ValueError(f"problem.kind: must be 'scenario' or 'builtin', got {kind!r}")
