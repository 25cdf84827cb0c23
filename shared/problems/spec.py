"""The problem a command optimises: a scenario file or a built-in problem name, with the
algorithm settings that go with it."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from archipel.shared.errors import InputError
from archipel.shared.problems.base import Problem
from archipel.shared.problems.dtlz import make_dtlz
from archipel.shared.problems.uav import UAVProblem
from archipel.shared.scenario import ScenarioError, load_scenario
from archipel.shared.scenario.model import AlgorithmSettings, Scenario


@dataclass(frozen=True)
class ProblemSpec:
    """A problem, its scenario (None for a built-in problem), settings and label."""

    problem: Problem
    scenario: Scenario | None
    settings: AlgorithmSettings
    label: str


def build_problem(
    scenario: Path | None,
    problem_name: str | None,
    objectives: int | None = None,
    variables: int | None = None,
) -> ProblemSpec:
    """Exactly one of a scenario file or a built-in problem name."""
    if (scenario is None) == (problem_name is None):
        raise InputError("give either a SCENARIO file or --problem NAME (not both)")
    if scenario is not None:
        if objectives is not None or variables is not None:
            raise InputError("--objectives and --variables apply to --problem only")
        try:
            sc = load_scenario(scenario)
        except ScenarioError as exc:
            raise InputError(str(exc)) from None
        return ProblemSpec(UAVProblem(sc), sc, sc.algorithm, sc.name)
    name = problem_name.strip().lower()
    m = objectives or 4
    try:
        problem = make_dtlz(name, m, variables)
    except ValueError as exc:
        raise InputError(f"--problem: {exc}") from None
    return ProblemSpec(problem, None, AlgorithmSettings(), f"{name}-m{m}")
