"""Problems by description: the part of a run configuration that names the problem.

A run configuration travels over the bus, so the problem is described by plain data (the
scenario's TOML layout, a built-in name, or a user's ``MODULE:ATTR`` with its arguments and
fingerprint) and rebuilt identically in every process.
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
    if kind == "python":
        from archipel.shared.problems.user import python_problem_from_config

        return python_problem_from_config(cfg), None
    raise ValueError(f"problem.kind: must be 'scenario', 'builtin' or 'python', got {kind!r}")


def with_hv_box(
    cfg: dict[str, Any], problem: Problem, population: int, seed: int
) -> dict[str, Any]:
    """``cfg`` with the hypervolume box fixed for the run when the problem gives none: taken
    from a generation 0 drawn with the run seed (so every island applies the same box)."""
    from archipel.shared.problems.checked import CheckedProblem, fix_hv_box

    if not isinstance(problem, CheckedProblem) or problem.hv_source not in (None, "generation 0"):
        return cfg
    fix_hv_box(problem, population, seed)
    ideal, ref = problem.hv_box()
    box = {"ideal": ideal.tolist(), "reference": ref.tolist(), "source": "generation 0"}
    return {**cfg, "hv_box": box}
