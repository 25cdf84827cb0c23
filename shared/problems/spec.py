"""The problem a command optimises: a scenario file, a built-in problem name or a user's
``MODULE:ATTR``, with the algorithm settings that go with it."""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from archipel.shared.errors import InputError
from archipel.shared.problems.base import Problem
from archipel.shared.problems.dtlz import make_dtlz
from archipel.shared.problems.uav import UAVProblem
from archipel.shared.scenario import ScenarioError, load_scenario
from archipel.shared.scenario.model import AlgorithmSettings, Scenario


@dataclass(frozen=True)
class ProblemSpec:
    """A problem, its scenario (None otherwise), settings and label; for a user problem its
    ``MODULE:ATTR`` reference and arguments."""

    problem: Problem
    scenario: Scenario | None
    settings: AlgorithmSettings
    label: str
    ref: str | None = None
    args: dict[str, Any] = field(default_factory=dict)


def is_user_ref(problem_name: str | None) -> bool:
    """A --problem value that names a user problem (MODULE:ATTR), not a built-in one."""
    return problem_name is not None and ":" in problem_name


def build_problem(
    scenario: Path | None,
    problem_name: str | None,
    objectives: int | None = None,
    variables: int | None = None,
    problem_args: dict[str, Any] | None = None,
) -> ProblemSpec:
    """Exactly one of a scenario file, a built-in problem name or a user's MODULE:ATTR (with
    its --problem-arg values)."""
    if scenario is not None and is_user_ref(problem_name):
        raise InputError(
            f"give either a SCENARIO or --problem {problem_name} (a problem of your own), not both"
        )
    if (scenario is None) == (problem_name is None):
        raise InputError("give either a SCENARIO file or --problem NAME (not both)")
    if problem_args and not is_user_ref(problem_name):
        raise InputError("--problem-arg applies to --problem MODULE:ATTR only")
    if is_user_ref(problem_name):
        return _user_problem(problem_name.strip(), dict(problem_args or {}), objectives, variables)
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


def _user_problem(
    ref: str, args: dict[str, Any], objectives: int | None, variables: int | None
) -> ProblemSpec:
    """A user's problem: loaded, checked, labelled by its name."""
    from archipel.shared.problems.user import load_problem

    if objectives is not None or variables is not None:
        raise InputError(
            "--objectives and --variables apply to a built-in --problem only "
            f"({ref} sets its own; pass its arguments with --problem-arg)"
        )
    problem = load_problem(ref, args)
    label = re.sub(r"[^A-Za-z0-9_.-]+", "-", problem.name).strip("-") or "problem"
    return ProblemSpec(problem, None, AlgorithmSettings(), label, ref=ref, args=args)


def default_algorithm(spec: ProblemSpec) -> str:
    """The algorithm when none is given: DSNSGA-III, NSGA-III for a user's problem."""
    return "nsga3" if spec.ref is not None else "dsnsga3"


def check_algorithms(spec: ProblemSpec, names: str) -> None:
    """InputError when an algorithm of ``names`` (comma-separated) needs structure a user's
    problem does not have: DSNSGA-III needs a Segmentable problem."""
    from archipel.shared.problems.checked import SEGMENTABLE

    if spec.ref is None or all(hasattr(spec.problem, a) for a in SEGMENTABLE):
        return
    if "dsnsga3" in (n.strip().lower() for n in names.split(",")):
        raise InputError(
            f"--algorithm dsnsga3 needs a problem with variable blocks and a threat area "
            f"({', '.join(SEGMENTABLE)}), which {spec.ref} does not have; use nsga3, rvea or grea"
        )
