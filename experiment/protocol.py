"""The run matrix of the paper's Section 5 and of the comparisons beyond it.

Every run is a :class:`Job`: a contender (an algorithm with its settings, on one or more
islands), a population, a generation budget and a seed. A job's result depends on nothing
else, so parts that need the same run (the protocol's DSNSGA-III at N = 100 is also the
ablation's formula rule and Fig. 4's N = 100 point) share one stored result.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

from archipel.shared.moea.registry import ALGORITHMS
from archipel.shared.scenario.model import AlgorithmSettings

PARTS = ("protocol", "ablation", "variation", "fig4", "fig3", "islands")  # the run order
PAPER_ALGORITHMS = ("dsnsga3", "nsga3", "rvea", "grea")
PROPOSED = "dsnsga3"
FIG3_STEPS = 12  # Fig. 3: generations G/11, 2G/11, ..., 12G/11 (100..1200 for G = 1100)
FIG4_FACTORS = (0.5, 0.75, 1.0, 1.25, 1.5)  # Fig. 4: populations 50..150 for N = 100
ISLAND_COUNTS = (2, 4)  # islands of N/K individuals: K x N/K x G evaluations, as 1 x N x G
NAMES = {"dsnsga3": "DSNSGA-III", "nsga3": "NSGA-III", "rvea": "RVEA", "grea": "GrEA"}


@dataclass(frozen=True)
class Contender:
    """An algorithm with its settings, on ``islands`` islands (1: a plain solve)."""

    label: str
    algorithm: str
    title: str
    islands: int = 1
    overrides: tuple[tuple[str, Any], ...] = ()

    def settings(
        self, base: AlgorithmSettings, population: int, generations: int
    ) -> AlgorithmSettings:
        """The scenario's settings with this run's budget and the contender's overrides
        (RVEA reads ``generations`` for its penalty schedule and adaptation period)."""
        return replace(base, population=population, generations=generations, **dict(self.overrides))


@dataclass(frozen=True)
class Job:
    """One independent run; ``population`` is per island."""

    contender: Contender
    population: int
    generations: int
    seed: int

    @property
    def key(self) -> str:
        """Where the result lives under ``<out>/runs``, without the suffix."""
        c = self.contender
        return f"{c.label}/N{self.population}-G{self.generations}/s{self.seed}"

    @property
    def evaluations(self) -> int:
        """Evaluations the run makes (initial populations included): the cost estimate."""
        return self.contender.islands * self.population * (self.generations + 1)

    @property
    def processes(self) -> int:
        """Processes the run keeps busy (an island run has one per island)."""
        return self.contender.islands


def paper_contender(algorithm: str) -> Contender:
    """One of the paper's four algorithms with the scenario's settings."""
    return Contender(algorithm, algorithm, NAMES.get(algorithm, algorithm))


# pc1 = pc2 = clip(., 0.8, 0.8) = 0.8 in every generation: the dynamic rule switched off
FIXED_PC = (("pc_initial", 0.8), ("pc_bounds", (0.8, 0.8)))
#: The literal paper: the mutation probability 0.1 per variable and pymoo's per-variable SBX
#: inside an opened segment (``--preset paper-literal``, ``scenarios/paper-literal.toml``).
PRESETS: dict[str, tuple[tuple[str, Any], ...]] = {
    "paper-literal": (("mutation_scope", "variable"), ("segment_sbx", "variable")),
}


def _variant(label: str, title: str, *overrides: tuple[str, Any]) -> Contender:
    return Contender(f"dsnsga3-{label}", PROPOSED, f"DSNSGA-III ({title})", overrides=overrides)


# The ablation grid: DSNSGA-III with one component changed at a time, and its core without
# the paper's two mechanisms (segments and the dynamic probability).
ABLATION = (
    paper_contender(PROPOSED),
    _variant("prose", "prose rule", ("pc_rule", "prose")),
    _variant("raw", "raw pc means", ("pc_means", "raw")),
    _variant("fixed", "fixed pc 0.8", *FIXED_PC),
    _variant("nosegments", "no segments", ("segments", False)),
    _variant("core", "no segments, fixed pc 0.8", ("segments", False), *FIXED_PC),
    _variant("varmutation", "mutation per variable", ("mutation_scope", "variable")),
    _variant("varsbx", "per-variable SBX", ("segment_sbx", "variable")),
    _variant("norepair", "no repair", ("repair", False)),
    _variant("literal", "paper-literal", *PRESETS["paper-literal"]),
)
#: A baseline breeding with DSNSGA-III's variation, its repair switched on by name: segments,
#: dynamic pc, block SBX, per-child mutation and repair are DSNSGA-III's, so only the mating
#: and survival differ from DSNSGA-III (NSGA-III with it is DSNSGA-III itself, bit for bit).
DS_VARIATION = (("variation", "dsnsga3"), ("repair", True))
VARIATION = (
    paper_contender(PROPOSED),
    *(
        Contender(f"{a}-dsvar", a, f"{NAMES[a]} + DSNSGA-III variation", 1, DS_VARIATION)
        for a in ("rvea", "grea")
    ),
)


def island_contender(k: int, population: int) -> Contender:
    """DSNSGA-III on k islands of population/k individuals each."""
    return Contender(
        f"dsnsga3-islands{k}", PROPOSED, f"DSNSGA-III, {k} islands x {population // k}", k
    )


@dataclass(frozen=True)
class Plan:
    """Which runs each part needs, for a population N, a budget G and a number of runs."""

    population: int
    generations: int
    runs: int
    parts: tuple[str, ...]
    protocol: tuple[Contender, ...]
    missing: tuple[str, ...]  # paper algorithms not registered in ALGORITHMS
    preset: str | None = None  # PRESETS name applied under every contender's overrides

    def _preset(self, c: Contender) -> Contender:
        """``c`` with the preset's settings under its own overrides."""
        if self.preset is None:
            return c
        return replace(c, overrides=PRESETS[self.preset] + c.overrides)

    @property
    def proposed(self) -> Contender:
        """DSNSGA-III as the sweeps run it."""
        return self._preset(paper_contender(PROPOSED))

    @property
    def ablation(self) -> tuple[Contender, ...]:
        return ABLATION

    @property
    def variation(self) -> tuple[Contender, ...]:
        return tuple(c for c in VARIATION if c.algorithm in ALGORITHMS)

    @property
    def islands(self) -> tuple[Contender, ...]:
        return (paper_contender(PROPOSED),) + tuple(
            island_contender(k, self.population) for k in ISLAND_COUNTS
        )

    @property
    def fig3_generations(self) -> tuple[int, ...]:
        g = self.generations
        return tuple(sorted({max(1, round(k * g / 11)) for k in range(1, FIG3_STEPS + 1)}))

    @property
    def fig4_populations(self) -> tuple[int, ...]:
        n = self.population
        return tuple(sorted({max(4, round(f * n)) for f in FIG4_FACTORS}))

    def contenders(self, part: str) -> tuple[Contender, ...]:
        """The contenders a part compares at the protocol budget (N, G)."""
        parts = {
            "protocol": self.protocol,
            "ablation": self.ablation,
            "variation": self.variation,
            "islands": self.islands,
        }
        return tuple(self._preset(c) for c in parts[part])

    def budget_contenders(self) -> tuple[Contender, ...]:
        """Every selected contender run at (N, G), each once, in report order."""
        seen: dict[str, Contender] = {}
        for part in ("protocol", "ablation", "variation", "islands"):
            if part in self.parts:
                for c in self.contenders(part):
                    seen.setdefault(c.label, c)
        return tuple(seen.values())

    def jobs(self, part: str) -> list[Job]:
        """The runs of one part, seeds 1..runs, interleaved by seed (contenders share the
        machine's noise)."""
        seeds = range(1, self.runs + 1)
        n, g = self.population, self.generations
        proposed = self.proposed
        if part == "fig3":
            return [Job(proposed, n, self.fig3_generations[-1], s) for s in seeds]
        if part == "fig4":
            return [Job(proposed, p, g, s) for s in seeds for p in self.fig4_populations]
        return [Job(c, n // c.islands, g, s) for s in seeds for c in self.contenders(part)]

    def all_jobs(self) -> list[tuple[str, Job]]:
        """(part, job) for every selected part in run order; a job shared by two parts is
        listed under the first."""
        seen: set[str] = set()
        out = []
        for part in PARTS:
            if part in self.parts:
                for job in self.jobs(part):
                    if job.key not in seen:
                        seen.add(job.key)
                        out.append((part, job))
        return out


def build_plan(
    population: int,
    generations: int,
    runs: int,
    parts: tuple[str, ...],
    preset: str | None = None,
) -> Plan:
    """The plan for the selected parts (with a :data:`PRESETS` name, every contender runs on
    its settings); ValueError names an impossible combination."""
    if preset is not None and preset not in PRESETS:
        raise ValueError(f"unknown preset {preset!r}; choose from {', '.join(sorted(PRESETS))}")
    if preset is not None and "islands" in parts:
        raise ValueError(
            "the islands part runs `archipel run` on the scenario file, which a preset does not "
            "reach: leave it out (--only) or use a scenario file with those settings "
            "(scenarios/paper-literal.toml)"
        )
    unknown = sorted(set(parts) - set(PARTS))
    if unknown:
        raise ValueError(f"unknown part(s) {', '.join(unknown)}; choose from {', '.join(PARTS)}")
    if runs < 1 or population < 4 or generations < 1:
        raise ValueError("need runs >= 1, population >= 4 and generations >= 1")
    if "islands" in parts:
        for k in ISLAND_COUNTS:
            if population % k or population // k < 4:
                raise ValueError(
                    f"the islands part splits N = {population} into {k} islands: N must be "
                    f"a multiple of {k} with >= 4 per island"
                )
    present = tuple(a for a in PAPER_ALGORITHMS if a in ALGORITHMS)
    missing = tuple(a for a in PAPER_ALGORITHMS if a not in ALGORITHMS)
    ordered = tuple(p for p in PARTS if p in parts)
    return Plan(
        population,
        generations,
        runs,
        ordered,
        tuple(paper_contender(a) for a in present),
        missing,
        preset,
    )
