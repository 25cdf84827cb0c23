"""Whether a problem, its population and a number of islands fit this machine and the bus,
checked before anything is allocated: :class:`~shared.errors.InputError` names the field
(a scenario file's, or the option that set it) and the memory or message size it needs."""

from __future__ import annotations

import os

from archipel.shared.bus.bounds import PAYLOAD_SLACK, block_bytes
from archipel.shared.bus.schema import DEFAULT_LIMITS
from archipel.shared.errors import InputError
from archipel.shared.memory import (
    ISLAND_BASE_BYTES,
    available_memory,
    human_bytes,
    over_memory,
    population_bytes,
)
from archipel.shared.problems.spec import ProblemSpec
from archipel.shared.scenario.footprint import uav_fields, uav_footprint

__all__ = ["check_bus", "check_cores", "check_memory", "island_bytes"]

IGNORE_HINT = " (--ignore-limits starts them anyway)"
# Island processes one core starts in time: with 40 islands on this project's 2-core machine
# (DTLZ2, 4 GiB resident in all, 680 threads) 34 found no coordinator answering their config
# query within the 10 s start-up wait, and two exited with zenoh's exit-time panic (static_init
# AccessError, a finalised runtime); 16 islands on 2 cores start.
ISLANDS_PER_CORE = 8


def _population_field(spec: ProblemSpec, from_option: bool) -> str:
    """The field that set the population: the option, or the scenario file's."""
    if from_option or spec.scenario is None:
        return "--population"
    return f"{spec.scenario.source}: algorithm.population"


def _problem_sizes(
    spec: ProblemSpec, population: int, from_option: bool
) -> tuple[dict[str, int], dict[str, str]]:
    """Bytes one island needs by the field that sizes them, and what each field holds."""
    field = _population_field(spec, from_option)
    if spec.scenario is None:
        n_var = spec.problem.n_var
        what = f"a population of {population} with {n_var} variables"
        return {field: population_bytes(population, n_var)}, {field: what}
    source = spec.scenario.source
    sizes = uav_footprint(spec.scenario, population)
    what = uav_fields(spec.scenario, population)
    rename = {k: (field if k == "algorithm.population" else f"{source}: {k}") for k in sizes}
    return {rename[k]: v for k, v in sizes.items()}, {rename[k]: v for k, v in what.items()}


def island_bytes(spec: ProblemSpec, population: int) -> int:
    """The resident memory one island process is expected to need for this problem."""
    return ISLAND_BASE_BYTES + sum(_problem_sizes(spec, population, False)[0].values())


def check_memory(
    spec: ProblemSpec,
    population: int,
    *,
    from_option: bool,
    islands: int = 1,
    ignore: bool = False,
) -> None:
    """InputError unless one island, and then ``islands`` island processes (unless
    ``ignore``), fit in this machine's available memory."""
    available = available_memory()
    sizes, what = _problem_sizes(spec, population, from_option)
    over = over_memory(sizes, available, what)
    if over is not None:
        raise InputError(f"{over[0]}: {over[1]}")
    if islands <= 1 or ignore:
        return
    each = ISLAND_BASE_BYTES + sum(sizes.values())
    held = {"--islands": f"{islands} islands of {human_bytes(each)} each"}
    over = over_memory({"--islands": islands * each}, available, held, IGNORE_HINT)
    if over is not None:
        raise InputError(f"{over[0]}: {over[1]}")


def check_cores(islands: int, *, ignore: bool = False, cores: int | None = None) -> None:
    """InputError when more island processes are to start on this machine than its cores
    start before their start-up wait ends (:data:`ISLANDS_PER_CORE` each)."""
    cores = cores if cores is not None else (os.cpu_count() or 1)
    if ignore or islands <= ISLANDS_PER_CORE * cores:
        return
    raise InputError(
        f"--islands: {islands} island processes on {cores} cores: at most "
        f"{ISLANDS_PER_CORE * cores} start in time ({ISLANDS_PER_CORE} a core; beyond, they "
        f"time out waiting for the coordinator){IGNORE_HINT}"
    )


def check_bus(spec: ProblemSpec, population: int, *, from_option: bool) -> None:
    """InputError when a checkpoint of ``population`` members would be larger than the
    bus's message limit (no island could send one, nor a front of that size)."""
    p = spec.problem
    n_con = len(getattr(p, "constraint_names", ()))
    size = block_bytes(population, p.n_var, p.n_obj, n_con) + PAYLOAD_SLACK
    limit = DEFAULT_LIMITS.max_payload
    if size > limit:
        raise InputError(
            f"{_population_field(spec, from_option)}: a checkpoint of {population} members "
            f"of {p.n_var} variables is {human_bytes(size)} on the bus, above its "
            f"{human_bytes(limit)} message limit"
        )
