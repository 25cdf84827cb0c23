"""A run's set-up from plain option values: the problem, the run configuration the islands
fetch, the stopping rules and the coordinator's options; and the summary of a finished run.

The values are those of `archipel run` and `archipel coordinator` (the problem options mirror
`archipel solve`; the rest describe the archipelago and the stopping rules), as a dict keyed
by option name.
"""

from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from archipel.coordinator.node import Coordinator
from archipel.coordinator.options import CoordinatorOptions
from archipel.coordinator.termination import TerminationRules
from archipel.shared.errors import InputError
from archipel.shared.problems.capacity import check_bus, check_memory
from archipel.shared.problems.checked import hv_box_source
from archipel.shared.problems.registry import (
    builtin_problem_config,
    scenario_problem_config,
    with_hv_box,
)
from archipel.shared.problems.spec import (
    ProblemSpec,
    build_problem,
    check_algorithms,
    default_algorithm,
)
from archipel.shared.problems.user import python_problem_config
from archipel.shared.runconfig import RunConfig, settings_from_dict

__all__ = ["RunSetup", "build_run", "coordinator_options", "log_summary", "run_summary"]


@dataclass(frozen=True)
class RunSetup:
    """Everything a coordinator needs, built from the shared options."""

    spec: ProblemSpec
    config: RunConfig
    rules: TerminationRules
    run: str
    out: Path
    archive_size: int
    scenario_path: Path | None
    title: str
    record: Path | None  # the bus log, or None with --no-record


def _run_name(text: str) -> str:
    name = re.sub(r"[^A-Za-z0-9_.-]+", "-", text).strip("-")[:64]
    return name or "run"


def build_run(islands: int, kw: dict[str, Any], default_name: str | None = None) -> RunSetup:
    """Validate the shared options (InputError on bad input) into a :class:`RunSetup`."""
    scenario = kw["scenario"]
    spec = build_problem(
        scenario, kw["problem_name"], kw["objectives"], kw["variables"], kw.get("problem_args")
    )
    algorithms = kw["algorithm"] or default_algorithm(spec)
    check_algorithms(spec, algorithms)
    settings = spec.settings
    if kw.get("settings"):  # algorithm settings by name (the Python API's parameters)
        try:
            settings = settings_from_dict({**dataclasses.asdict(settings), **kw["settings"]})
        except ValueError as e:
            raise InputError(str(e)) from None
    if kw["pc_rule"] is not None:
        settings = dataclasses.replace(settings, pc_rule=kw["pc_rule"])
    if kw["local_search"] is not None:
        settings = dataclasses.replace(settings, local_search=kw["local_search"])
    if settings.local_search != "off" and spec.scenario is None:
        raise InputError(f"--local-search {settings.local_search} needs a UAV scenario")
    if kw.get("pc_means") is not None:
        settings = dataclasses.replace(settings, pc_means=kw["pc_means"])
    if kw["pc_scope"] is not None:
        settings = dataclasses.replace(settings, pc_scope=kw["pc_scope"])
    n = kw["population"] if kw["population"] is not None else settings.population
    check_memory(spec, n, from_option=kw["population"] is not None)
    check_bus(spec, n, from_option=kw["population"] is not None)
    gens = kw["generations"] if kw["generations"] is not None else settings.generations
    settings = dataclasses.replace(settings, generations=gens)  # RVEA's schedule reads it
    if spec.scenario is not None:
        problem_cfg = scenario_problem_config(spec.scenario)
    elif spec.ref is not None:
        problem_cfg = python_problem_config(spec.ref, spec.args)
        problem_cfg = with_hv_box(problem_cfg, spec.problem, n, kw["seed"])
    else:
        problem_cfg = builtin_problem_config(
            kw["problem_name"].strip().lower(), spec.problem.n_obj, kw["variables"]
        )
    try:
        config = RunConfig(
            problem=problem_cfg,
            algorithm=",".join(a.strip().lower() for a in algorithms.split(",")),
            settings=dataclasses.asdict(settings),
            population=n,
            generations=gens,
            seed=kw["seed"],
            migration={
                "interval": kw["migration_interval"],
                "size": kw["migration_size"],
                "topology": kw["topology"],
                "k": kw["k"],
                "mode": kw["migration_mode"],
            },
            pc_scope=settings.pc_scope,
            front_every=kw["front_every"],
            checkpoint_every=kw["checkpoint_every"],
            label=spec.label,
        )
        rules = TerminationRules(
            generations=gens if gens > 0 else None,
            evaluations=kw["max_evaluations"],
            wall_time=kw["wall_time"],
            hv_window=kw["hv_window"],
            hv_threshold=kw["hv_threshold"],
        )
    except ValueError as e:
        raise InputError(str(e)) from None
    name = kw["run_name"] or default_name or _run_name(f"{spec.label}-s{kw['seed']}")
    if not re.fullmatch(r"[A-Za-z0-9_.-]{1,64}", name):
        raise InputError(f"--run: {name!r} must match [A-Za-z0-9_.-]+ (at most 64 characters)")
    algo = algorithms.replace(",", "+")
    out = kw["out"] or Path("results") / f"run-{spec.label}-{algo}-i{islands}-s{kw['seed']}"
    archive_size = kw["archive_size"] or max(200, n * max(islands, 1))
    title = f"{algo}, {islands} islands on {spec.label}, seed {kw['seed']}"
    if kw["no_record"] and kw["record_path"] is not None:
        raise InputError("--record and --no-record contradict each other")
    record = None if kw["no_record"] else (kw["record_path"] or out / "bus.mcap")
    return RunSetup(spec, config, rules, name, out, archive_size, scenario, title, record)


def coordinator_options(setup: RunSetup, **kw: Any) -> CoordinatorOptions:
    """CoordinatorOptions for a setup; ``kw`` sets the endpoints and the rest."""
    text = setup.scenario_path.read_text() if setup.scenario_path is not None else None
    return CoordinatorOptions(
        run=setup.run,
        config=setup.config,
        scenario_text=text,
        archive_capacity=setup.archive_size,
        rules=setup.rules,
        record=setup.record,
        scenario_name=setup.scenario_path.name if setup.scenario_path is not None else None,
        **kw,
    )


def log_summary(coord: Coordinator) -> dict[str, Any] | None:
    """Finish the run's bus log and say what it holds (None when not recording)."""
    st = coord.close_recorder()
    if st is None:
        return None
    return {
        "path": st.path,
        "messages": st.messages,
        "bytes": st.bytes,
        "channels": len(st.channels),
        "dropped": st.dropped,
        "invalid": st.invalid,
        "invalid_dropped": st.invalid_dropped,
        "invalid_dropped_bytes": st.invalid_dropped_bytes,
        "invalid_dropped_by_key": st.invalid_dropped_by_key,
        "late": st.late,
        "unauthenticated": st.unauthenticated,
        "error": st.error,
    }


def run_summary(command: str, setup: RunSetup, coord: Coordinator, islands: int) -> dict:
    """The summary fields of an island run (write_run_folder adds the results)."""
    cfg = setup.config
    ideal, ref = setup.spec.problem.hv_box()
    return {
        "command": command,
        "run": setup.run,
        "problem": setup.spec.problem.name,
        "scenario": str(setup.scenario_path) if setup.scenario_path else None,
        "algorithm": cfg.algorithm,
        "seed": cfg.seed,
        "islands_requested": islands,
        "population": cfg.population,
        "reference_points": coord.algorithm.ref_dirs.n_points,
        "generations_requested": cfg.generations,
        "generations_done": max((r.gen for r in coord.islands.values()), default=0),
        "migration": dict(cfg.migration),
        "pc_scope": cfg.pc_scope,
        "front_every": cfg.front_every,
        "log": str(setup.record) if setup.record is not None else None,
        "rules": dataclasses.asdict(setup.rules),
        "settings": cfg.settings,
        "hypervolume_box": {
            "space": "minimised objectives (coordination negated), normalised to "
            "(F - ideal) / (reference - ideal); reference point 1 in each objective",
            "ideal": ideal.tolist(),
            "reference": ref.tolist(),
            "source": hv_box_source(setup.spec.problem),
        },
    }
