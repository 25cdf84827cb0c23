"""The run configuration: what every island of a run must agree on, as plain data.

The coordinator builds it from the CLI options and serves it on ``archipel/<run>/config``; each
island rebuilds the same problem and algorithm from it (``shared.problems.registry``
describes the problem), so nothing but data crosses process boundaries.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from archipel.shared.moea.base import Algorithm
from archipel.shared.moea.dynamic_pc import PC_MEANS
from archipel.shared.moea.registry import ALGORITHMS, make_algorithm
from archipel.shared.problems.base import Problem
from archipel.shared.problems.registry import problem_from_config
from archipel.shared.scenario.model import AlgorithmSettings, Scenario

__all__ = [
    "MIGRATION_DEFAULTS",
    "PC_SCOPES",
    "Built",
    "RunConfig",
    "settings_from_dict",
]

PC_SCOPES = ("local", "global")
TOPOLOGIES = ("ring", "full", "random", "none")
MIGRATION_MODES = ("async", "sync")
MIGRATION_DEFAULTS: Mapping[str, Any] = {
    "interval": 10,
    "size": 5,
    "topology": "ring",
    "k": 2,
    "mode": "async",
}


def settings_from_dict(d: Mapping[str, Any]) -> AlgorithmSettings:
    """AlgorithmSettings from its ``asdict`` form (lists back to tuples); unknown or
    ill-typed fields raise ValueError naming the field."""
    known = {f.name: f for f in dataclasses.fields(AlgorithmSettings)}
    # a configuration written before pc_means existed averaged the reported values
    kwargs: dict[str, Any] = {} if "pc_means" in d else {"pc_means": "raw"}
    for k, v in d.items():
        if k not in known:
            raise ValueError(f"settings.{k}: unknown algorithm setting")
        default = getattr(AlgorithmSettings, k, None)
        if isinstance(default, tuple):
            if not isinstance(v, list | tuple):
                raise ValueError(f"settings.{k}: expected a list, got {type(v).__name__}")
            v = tuple(v)
        elif isinstance(default, bool):
            if not isinstance(v, bool):
                raise ValueError(f"settings.{k}: expected a bool, got {v!r}")
        elif isinstance(default, int | float) and (
            isinstance(v, bool) or not isinstance(v, int | float)
        ):
            raise ValueError(f"settings.{k}: expected a number, got {v!r}")
        elif isinstance(default, str) and not isinstance(v, str):
            raise ValueError(f"settings.{k}: expected a string, got {v!r}")
        kwargs[k] = v
    if kwargs["pc_means"] not in PC_MEANS:
        got = kwargs["pc_means"]
        raise ValueError(f"settings.pc_means: must be one of {PC_MEANS}, got {got!r}")
    return AlgorithmSettings(**kwargs)


def _int(d: Mapping[str, Any], name: str, low: int, where: str = "") -> int:
    v = d.get(name)
    if isinstance(v, bool) or not isinstance(v, int) or v < low:
        raise ValueError(f"{where}{name}: must be an integer >= {low}, got {v!r}")
    return v


@dataclass(frozen=True)
class Built:
    """What an island process needs, rebuilt from a :class:`RunConfig`."""

    problem: Problem
    scenario: Scenario | None
    settings: AlgorithmSettings
    algorithm: Algorithm


@dataclass(frozen=True)
class RunConfig:
    """One run: problem, algorithm and its settings, per-island population and generation
    limit, root seed, migration settings and the bus cadence (fronts, checkpoints)."""

    problem: dict[str, Any]
    algorithm: str = "dsnsga3"
    settings: dict[str, Any] = field(
        default_factory=lambda: dataclasses.asdict(AlgorithmSettings())
    )
    population: int = 100
    generations: int = 1100  # per island
    seed: int = 1
    migration: dict[str, Any] = field(default_factory=lambda: dict(MIGRATION_DEFAULTS))
    pc_scope: str = "local"
    front_every: int = 10  # generations between island front publications
    checkpoint_every: int = 250  # generations between periodic checkpoints (0: only on request)
    label: str = ""

    def __post_init__(self) -> None:
        for name in self.algorithms:
            if name not in ALGORITHMS:
                raise ValueError(
                    f"algorithm: {name!r} is not one of {sorted(ALGORITHMS)} "
                    "(a comma-separated list gives islands different algorithms)"
                )
        if self.pc_scope not in PC_SCOPES:
            raise ValueError(f"pc_scope: must be one of {PC_SCOPES}, got {self.pc_scope!r}")
        d = dataclasses.asdict(self)
        _int(d, "population", 4)
        _int(d, "generations", 0)
        _int(d, "seed", 0)
        _int(d, "front_every", 1)
        _int(d, "checkpoint_every", 0)
        m = {**MIGRATION_DEFAULTS, **self.migration}
        unknown = set(m) - set(MIGRATION_DEFAULTS)
        if unknown:
            raise ValueError(f"migration: unknown setting(s) {sorted(unknown)}")
        _int(m, "interval", 1, "migration.")
        _int(m, "size", 0, "migration.")
        _int(m, "k", 1, "migration.")
        if m["topology"] not in TOPOLOGIES:
            raise ValueError(f"migration.topology: must be one of {TOPOLOGIES}")
        if m["mode"] not in MIGRATION_MODES:
            raise ValueError(f"migration.mode: must be one of {MIGRATION_MODES}, got {m['mode']!r}")
        object.__setattr__(self, "migration", m)
        # validated, and normalised to the asdict form (tuples), so equal configs compare equal
        object.__setattr__(self, "settings", dataclasses.asdict(settings_from_dict(self.settings)))

    @property
    def algorithms(self) -> tuple[str, ...]:
        """The algorithm names: one, or several for an archipelago of mixed islands."""
        return tuple(a.strip() for a in str(self.algorithm).split(","))

    def algorithm_for(self, index: int) -> str:
        """The algorithm of the island with seed index ``index``: round-robin over the list."""
        names = self.algorithms
        return names[index % len(names)]

    def to_dict(self) -> dict[str, Any]:
        """Plain data for the bus (the ``config`` message's ``config`` map)."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> RunConfig:
        """Inverse of :meth:`to_dict`; unknown keys are ignored (a newer coordinator may add
        some), bad values raise ValueError naming the field."""
        names = {f.name for f in dataclasses.fields(cls)}
        if not isinstance(d, Mapping) or not isinstance(d.get("problem"), Mapping):
            raise ValueError("config: missing problem description")
        try:
            return cls(**{k: v for k, v in d.items() if k in names})
        except TypeError as e:
            raise ValueError(f"config: {e}") from None

    def build(self, island: int | None = None) -> Built:
        """Rebuild the problem and the algorithm of island ``island`` (a seed index; None:
        the first algorithm, e.g. for the coordinator); ValueError if the problem is bad."""
        problem, scenario = problem_from_config(dict(self.problem))
        settings = settings_from_dict(self.settings)
        name = self.algorithms[0] if island is None else self.algorithm_for(island)
        algo = make_algorithm(name, problem, settings, self.population)
        return Built(problem, scenario, settings, algo)
