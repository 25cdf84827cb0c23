"""The Python API: :func:`solve` (one island in this process, the engine of `archipel solve`)
and :func:`run` (the local archipelago of `archipel run`: island processes and a coordinator
over zenoh on loopback), both returning a :class:`~archipel.result.Result`.

A problem is an object of the user protocol (docs/python-api.md), an adapter's
(:mod:`archipel.problems`), an internal problem, or a ``"MODULE:ATTR"`` reference. Island
processes rebuild the problem by importing it, so :func:`run` needs a reference to it: a
``"MODULE:ATTR"`` string, a problem by name (``from_pymoo("dtlz2", n_obj=4)``), or an object
bound to a top-level name of an importable module or of the script being run (spawned
islands re-run the script as ``__mp_main__``, so its run must sit under
``if __name__ == "__main__":``).
"""

from __future__ import annotations

import dataclasses
import re
import sys
import tempfile
from collections.abc import Callable
from math import comb
from pathlib import Path
from types import ModuleType
from typing import Any

from archipel.result import Result, copy_folder
from archipel.shared.errors import InputError
from archipel.shared.moea.registry import ALGORITHMS
from archipel.shared.problems.checked import SEGMENTABLE, as_problem, is_internal
from archipel.shared.problems.spec import ProblemSpec, build_problem
from archipel.shared.scenario.model import AlgorithmSettings

__all__ = ["run", "solve"]

Callback = Callable[[dict[str, Any]], None]
PARAMETERS = tuple(
    f.name
    for f in dataclasses.fields(AlgorithmSettings)
    if f.name not in ("population", "generations", "runs")
)


def _algorithms(algorithm: str | list[str] | tuple[str, ...]) -> str:
    """The algorithm name(s), checked, comma-separated."""
    names = algorithm.split(",") if isinstance(algorithm, str) else list(algorithm)
    names = [str(n).strip().lower() for n in names]
    for n in names:
        if n not in ALGORITHMS:
            known = ", ".join(sorted(ALGORITHMS))
            raise InputError(f"algorithm: unknown {n!r}; choose from {known}")
    return ",".join(names)


def _parameters(params: dict[str, Any]) -> dict[str, Any]:
    """The algorithm parameters, every name checked."""
    for k in params:
        if k not in PARAMETERS:
            raise InputError(
                f"unknown parameter {k!r}; the algorithm parameters are {', '.join(PARAMETERS)}"
            )
    return dict(params)


def _partitions(n_obj: int, population: int, params: dict[str, Any]) -> dict[str, Any]:
    """``params`` with NSGA-III's Das-Dennis ``partitions`` when not given: the largest set
    of at most ``population`` directions (p = 6, 84 directions, for 4 objectives and 100)."""
    if "partitions" in params or n_obj < 2:
        return params
    p = 1
    while comb(p + n_obj, n_obj - 1) <= population:
        p += 1
    return {**params, "partitions": p}


def _check_structure(spec: ProblemSpec, algorithms: str) -> None:
    """InputError when DSNSGA-III is asked for on a user problem without its structure."""
    p = spec.problem
    user = not is_internal(getattr(p, "user", p))
    if "dsnsga3" in algorithms.split(",") and user and not all(hasattr(p, a) for a in SEGMENTABLE):
        raise InputError(
            f"algorithm dsnsga3 needs a problem with variable blocks and a threat area "
            f"({', '.join(SEGMENTABLE)}), which {p.name!r} does not have; use nsga3, "
            "rvea or grea"
        )


def _spec(problem: Any, problem_args: dict[str, Any] | None) -> ProblemSpec:
    """The problem as a ProblemSpec: a MODULE:ATTR loaded, an object checked."""
    if isinstance(problem, str):
        if ":" not in problem:
            raise InputError(f"problem: {problem!r} is not MODULE:ATTR (e.g. mymodule:MyProblem)")
        return build_problem(None, problem, None, None, problem_args)
    if problem_args:
        raise InputError("problem_args go with a 'MODULE:ATTR' problem only")
    p = as_problem(problem, name=type(problem).__name__)
    return ProblemSpec(p, None, AlgorithmSettings(), _label(p.name))


def _label(name: str) -> str:
    """A problem's name as a result folder's label ([A-Za-z0-9_.-]+)."""
    return re.sub(r"[^A-Za-z0-9_.-]+", "-", name).strip("-") or "problem"


def solve(
    problem: Any,
    algorithm: str = "nsga3",
    population: int = 100,
    generations: int = 100,
    seed: int = 0,
    callback: Callback | None = None,
    *,
    problem_args: dict[str, Any] | None = None,
    quiet: bool = True,
    **params: Any,
) -> Result:
    """Optimise ``problem`` on one island in this process (`archipel solve`'s engine):
    ``algorithm`` by name (nsga3, dsnsga3, rvea, grea), ``params`` its settings by name
    (e.g. ``eta_c=20``, ``partitions=12``); ``callback(row)`` after every generation with
    that generation's history row and ``time_s``. The same seed gives the same result.
    Without ``partitions`` NSGA-III's directions are the largest Das-Dennis set of at most
    ``population`` (the command line's default is 6)."""
    from archipel.island.solve import solve_spec, write_solve_folder

    algorithm = _algorithms(algorithm)
    if "," in algorithm:
        raise InputError("solve runs one algorithm; several go with run (one per island)")
    spec = _spec(problem, problem_args)
    _check_structure(spec, algorithm)
    names = spec.problem.objective_names

    def progress(stats: Any, elapsed: float) -> None:
        callback({**stats.as_row(names), "time_s": elapsed})

    result, summary = solve_spec(
        spec,
        algorithm,
        population=population,
        generations=generations,
        seed=seed,
        overrides=_partitions(spec.problem.n_obj, population, _parameters(params)),
        quiet=quiet,
        progress=progress if callback is not None else None,
    )
    return Result.of(
        spec.problem,
        result.state.pop,
        result.history,
        summary,
        lambda out: write_solve_folder(out, spec, result, summary),
    )


# -- run: a problem the island processes can rebuild --------------------------------------


def _bound_name(obj: Any, mod: ModuleType | None) -> str | None:
    """The top-level name ``obj`` is bound to in ``mod``, if any."""
    if mod is None:
        return None
    return next((k for k, v in vars(mod).items() if v is obj and not k.startswith("__")), None)


def _reference(problem: Any, caller: str | None) -> tuple[str, dict[str, Any]]:
    """A (MODULE:ATTR, arguments) from which island processes rebuild ``problem``."""
    recipe = getattr(problem, "recipe", None)
    if recipe is not None:
        return recipe
    homes = [caller, "__main__", type(problem).__module__]
    homes += [getattr(getattr(problem, "f", None), "__module__", None)]
    for home in dict.fromkeys(h for h in homes if h and not h.startswith("archipel.")):
        mod = sys.modules.get(home)
        name = _bound_name(problem, mod)
        if name is None:
            continue
        if home == "__main__" and not getattr(mod, "__file__", None):
            raise InputError(
                "run: the problem is defined in an interactive session, which island "
                "processes cannot import; define it in a module and pass 'module:name'"
            )
        return f"{home}:{name}", {}
    raise InputError(
        "run: island processes cannot rebuild this problem; bind it to a top-level name of "
        "your script or module (problem = ...), or pass 'module:name'"
    )


class _RunProgress:
    """A coordinator progress sink that calls ``callback`` when the run moved on."""

    def __init__(self, callback: Callback) -> None:
        self.callback = callback
        self.last: tuple[int, int] | None = None

    def __call__(self, coord: Any, force: bool = False) -> None:
        recs = list(coord.islands.values())
        gens = {r.id: r.gen for r in recs}
        evaluations = sum(r.evaluations for r in recs)
        key = (sum(gens.values()), len(coord.archive))
        if key == self.last and not force:
            return
        self.last = key
        self.callback(
            {
                "time_s": coord.now_s(),
                "gen": min(gens.values(), default=0),
                "islands": gens,
                "evaluations": evaluations,
                "archive_size": len(coord.archive),
                "hv": coord.hv(),
            }
        )

    def close(self) -> None:
        pass


def run(
    problem: Any,
    islands: int = 4,
    algorithm: str | list[str] = "nsga3",
    population: int = 100,
    generations: int = 100,
    seed: int = 0,
    callback: Callback | None = None,
    *,
    problem_args: dict[str, Any] | None = None,
    out: str | Path | None = None,
    force: bool = False,
    record: bool = False,
    migration_interval: int = 10,
    migration_size: int = 5,
    topology: str = "ring",
    migration_mode: str = "async",
    k: int = 2,
    pc_scope: str | None = None,
    front_every: int = 10,
    checkpoint_every: int = 50,
    archive_size: int | None = None,
    max_evaluations: int | None = None,
    wall_time: float | None = None,
    hv_window: int | None = None,
    hv_threshold: float = 1e-4,
    **params: Any,
) -> Result:
    """Optimise ``problem`` on ``islands`` island processes of this machine and a coordinator
    in this process, as `archipel run` does (real zenoh on loopback); the merged front.
    ``algorithm`` may list one per island; the run folder goes to ``out`` (a temporary
    folder by default, which :meth:`Result.save` copies), with the bus log if ``record``;
    ``callback(status)`` whenever the run moves on (``gen``, ``islands``, ``evaluations``,
    ``archive_size``, ``hv``, ``time_s``)."""
    from archipel.coordinator.out_claim import claim_run_folder
    from archipel.coordinator.progress import NoProgress
    from archipel.coordinator.run_setup import build_run
    from archipel.local import run_local
    from archipel.shared.errors import ArchipelError
    from archipel.shared.problems.capacity import check_cores

    algorithms = _algorithms(algorithm)
    if isinstance(problem, str):
        ref, args = problem, dict(problem_args or {})
    elif problem_args:
        raise InputError("problem_args go with a 'MODULE:ATTR' problem only")
    else:
        caller = sys._getframe(1).f_globals.get("__name__")
        ref, args = _reference(problem, caller)
    given = _parameters(params)
    check_cores(islands, ignore=False)
    tmp = tempfile.TemporaryDirectory(prefix="archipel-run-") if out is None else None
    folder = Path(tmp.name) / "run" if tmp is not None else Path(out)
    kw: dict[str, Any] = {
        "scenario": None,
        "problem_name": ref,
        "problem_args": args,
        "objectives": None,
        "variables": None,
        "algorithm": algorithms,
        "population": population,
        "generations": generations,
        "seed": seed,
        "pc_rule": None,
        "local_search": None,
        "pc_means": None,
        "pc_scope": pc_scope,
        "settings": _partitions(_spec(problem, problem_args).problem.n_obj, population, given),
        "migration_interval": migration_interval,
        "migration_size": migration_size,
        "topology": topology,
        "k": k,
        "migration_mode": migration_mode,
        "front_every": front_every,
        "checkpoint_every": checkpoint_every,
        "max_evaluations": max_evaluations,
        "wall_time": wall_time,
        "hv_window": hv_window,
        "hv_threshold": hv_threshold,
        "run_name": None,
        "out": folder,
        "archive_size": archive_size,
        "no_record": not record,
        "record_path": None,
    }
    setup = build_run(islands, kw)
    _check_structure(setup.spec, algorithms)
    sink = _RunProgress(callback) if callback is not None else NoProgress()
    with claim_run_folder(setup, islands, force=force):
        outcome = run_local(setup, islands, progress=sink)
    if outcome.write_error is not None:
        raise ArchipelError(
            f"could not write {folder} ({outcome.write_error}); the results are in {outcome.out}"
        )
    return Result.of(
        setup.spec.problem,
        outcome.archive,
        outcome.history,
        outcome.summary,
        copy_folder(outcome.out),
        keep=tmp,
    )
