"""Options shared by `archipel run` and `archipel coordinator`, and what they build.

The problem options mirror `archipel solve` (SCENARIO or --problem/--objectives/--variables,
--algorithm, --population, --generations, --seed, --pc-rule); the rest describe the
archipelago (migration, pc scope, archive) and the stopping rules.
"""

from __future__ import annotations

import dataclasses
import re
import signal
import sys
import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from types import FrameType
from typing import Any

import click

from archipel.coordinator.errors import InputError
from archipel.coordinator.node import Coordinator
from archipel.coordinator.options import CoordinatorOptions
from archipel.coordinator.problem_spec import ProblemSpec, build_problem
from archipel.coordinator.termination import TerminationRules
from archipel.coordinator.topology import KINDS
from archipel.shared.moea.registry import ALGORITHMS
from archipel.shared.problems.registry import builtin_problem_config, scenario_problem_config
from archipel.shared.runconfig import RunConfig

__all__ = [
    "Interrupts",
    "Progress",
    "RunSetup",
    "build_run",
    "log_summary",
    "run_options",
    "run_summary",
]


def run_options(f: Callable[..., Any]) -> Callable[..., Any]:
    """Decorate a click command with the problem, migration and termination options."""
    opts = [
        click.argument("scenario", required=False, type=click.Path(dir_okay=False, path_type=Path)),
        click.option(
            "--problem",
            "problem_name",
            metavar="NAME",
            help="A built-in problem instead of a scenario: dtlz1, dtlz2, dtlz3, dtlz4.",
        ),
        click.option(
            "--objectives",
            type=click.IntRange(2, 30),
            default=None,
            help="Objectives of a built-in problem (default 4).",
        ),
        click.option(
            "--variables",
            type=click.IntRange(1, 10_000),
            default=None,
            help="Variables of a built-in problem (default M + k - 1).",
        ),
        click.option(
            "--algorithm",
            metavar="NAME[,NAME...]",
            default="dsnsga3",
            show_default=True,
            help=f"One of {', '.join(sorted(ALGORITHMS))}; a comma-separated list gives the "
            "islands different algorithms (island i runs the (i mod k)-th).",
        ),
        click.option(
            "--population",
            type=click.IntRange(4, 100_000),
            default=None,
            help="Population size per island [default: the scenario's, 100].",
        ),
        click.option(
            "--generations",
            type=click.IntRange(0, 10_000_000),
            default=None,
            help="Generations per island [default: the scenario's, 1100].",
        ),
        click.option("--seed", type=click.IntRange(0, 2**63 - 1), default=1, show_default=True),
        click.option(
            "--pc-rule",
            type=click.Choice(["formula", "prose"]),
            default=None,
            help="DSNSGA-III dynamic crossover rule [default: the scenario's].",
        ),
        click.option(
            "--pc-scope",
            type=click.Choice(["local", "global"]),
            default=None,
            help="Dynamic crossover from this island's means (local) or all islands' "
            "population-weighted means (global) [default: the scenario's, local].",
        ),
        click.option(
            "--migration-interval",
            type=click.IntRange(1, 1_000_000),
            default=10,
            show_default=True,
            help="Generations between emigrations.",
        ),
        click.option(
            "--migration-size",
            type=click.IntRange(0, 100_000),
            default=5,
            show_default=True,
            help="Migrants per batch (0: no migration).",
        ),
        click.option(
            "--topology",
            type=click.Choice(list(KINDS)),
            default="ring",
            show_default=True,
            help="Migration topology over the current islands.",
        ),
        click.option(
            "--migration-mode",
            type=click.Choice(["async", "sync"]),
            default="async",
            show_default=True,
            help="async: an island uses the migrants that have arrived; sync: epoch "
            "barriers, it waits for every in-neighbour's batch (reproducible from the seed).",
        ),
        click.option(
            "--k",
            type=click.IntRange(1, 4096),
            default=2,
            show_default=True,
            help="Out-degree of the random topology.",
        ),
        click.option(
            "--front-every",
            type=click.IntRange(1, 1_000_000),
            default=10,
            show_default=True,
            help="Generations between the fronts an island sends the coordinator.",
        ),
        click.option(
            "--checkpoint-every",
            type=click.IntRange(0, 1_000_000),
            default=50,
            show_default=True,
            help="Generations between island checkpoints (0: on request only).",
        ),
        click.option(
            "--archive-size",
            type=click.IntRange(1, 10_000_000),
            default=None,
            help="Capacity of the merged archive [default: population x islands, >= 200].",
        ),
        click.option(
            "--max-evaluations",
            type=click.IntRange(1, 2**62),
            default=None,
            help="Stop when all islands together made this many evaluations.",
        ),
        click.option(
            "--wall-time",
            type=click.FloatRange(0, None, min_open=True),
            default=None,
            help="Stop after this many seconds.",
        ),
        click.option(
            "--hv-window",
            type=click.IntRange(1, 10_000_000),
            default=None,
            help="Stop when the merged hypervolume gains less than --hv-threshold over this "
            "many generations (of the slowest island).",
        ),
        click.option(
            "--hv-threshold",
            type=click.FloatRange(0, None),
            default=1e-4,
            show_default=True,
            help="Relative hypervolume gain for --hv-window.",
        ),
        click.option(
            "--run",
            "run_name",
            metavar="NAME",
            default=None,
            help="Run name on the bus ([A-Za-z0-9_.-]+).",
        ),
        click.option(
            "--out",
            type=click.Path(file_okay=False, path_type=Path),
            default=None,
            help="Result folder [default: results/run-<problem>-<algorithm>-s<seed>].",
        ),
        click.option(
            "--record",
            "record_path",
            type=click.Path(dir_okay=False, path_type=Path),
            default=None,
            help="Record the whole bus into this MCAP file [default: <out>/bus.mcap].",
        ),
        click.option("--no-record", is_flag=True, help="Do not record the bus (no bus.mcap)."),
        click.option("--quiet", is_flag=True, help="No progress display."),
    ]
    for o in reversed(opts):
        f = o(f)
    return f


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
    spec = build_problem(scenario, kw["problem_name"], kw["objectives"], kw["variables"])
    settings = spec.settings
    if kw["pc_rule"] is not None:
        settings = dataclasses.replace(settings, pc_rule=kw["pc_rule"])
    if kw["pc_scope"] is not None:
        settings = dataclasses.replace(settings, pc_scope=kw["pc_scope"])
    n = kw["population"] if kw["population"] is not None else settings.population
    gens = kw["generations"] if kw["generations"] is not None else settings.generations
    settings = dataclasses.replace(settings, generations=gens)  # RVEA's schedule reads it
    if spec.scenario is not None:
        problem_cfg = scenario_problem_config(spec.scenario)
    else:
        problem_cfg = builtin_problem_config(
            kw["problem_name"].strip().lower(), spec.problem.n_obj, kw["variables"]
        )
    try:
        config = RunConfig(
            problem=problem_cfg,
            algorithm=",".join(a.strip().lower() for a in kw["algorithm"].split(",")),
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
    algo = kw["algorithm"].replace(",", "+")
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
        "late": st.late,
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
        },
    }


class Interrupts:
    """SIGINT/SIGTERM as a flag: the first asks the run to stop cleanly (``requested``),
    a second raises KeyboardInterrupt to stop waiting. Restores the old handlers on exit."""

    def __init__(self) -> None:
        self.requested: str | None = None
        self.event = threading.Event()  # set with ``requested``, for loops that wait on it
        self._old: dict[int, Any] = {}

    def _handler(self, signum: int, frame: FrameType | None) -> None:
        if self.requested is not None:
            raise KeyboardInterrupt
        self.requested = "Ctrl-C" if signum == signal.SIGINT else signal.Signals(signum).name
        self.event.set()

    def __enter__(self) -> Interrupts:
        for s in (signal.SIGINT, signal.SIGTERM):
            self._old[s] = signal.signal(s, self._handler)
        return self

    def __exit__(self, *exc: object) -> None:
        for s, h in self._old.items():
            signal.signal(s, h)


class Progress:
    """One live status line on stderr (rewritten in place on a terminal, every few
    seconds otherwise): generation and evaluations per island, merged front, hypervolume."""

    def __init__(self, quiet: bool, every: float | None = None) -> None:
        self.quiet = quiet
        self.tty = sys.stderr.isatty()
        self.every = every if every is not None else (0.25 if self.tty else 5.0)
        self.last = -1e9

    def __call__(self, coord: Coordinator, force: bool = False) -> None:
        if self.quiet:
            return
        now = coord.now_s()
        if not force and now - self.last < self.every:
            return
        self.last = now
        st = coord.status
        isl = st.get("islands", [])
        parts = []
        for i in isl:
            mark = "" if i["alive"] else ("+" if i["state"] == "finished" else "x")
            parts.append(f"{i['id']}:{i['gen']}{mark}")
        evals = sum(i["evaluations"] for i in isl)
        rate = sum(i["evals_per_s"] for i in isl if i["alive"])
        a = st.get("archive", {})
        line = (
            f"{now:6.1f}s {st.get('state', '?'):8s} gen {' '.join(parts) or '-'}  "
            f"evals {evals} ({rate / 1000:.1f}k/s)  merged front {a.get('size', 0)}  "
            f"hv {a.get('hv', 0.0):.4f}"
        )
        click.echo(("\r" + line + "\x1b[K") if self.tty else line, err=True, nl=not self.tty)

    def close(self) -> None:
        if self.tty and not self.quiet:
            click.echo("", err=True)
