"""Resuming a run from its bus log: what ``archipel coordinator --resume FILE`` does.

A coordinator's log holds the run configuration (metadata; the coordinator's own settings --
stopping rules, archive capacity, expected islands, the logs it continues -- under the key
``coordinator``), the scenario (an attachment) and every message of the run. :func:`read_chain`
reads it, salvaging an unfinished file (a killed coordinator leaves one: its complete chunks
are kept), together with the logs it continues: a resumed coordinator records into a new log
and names the earlier ones in ``resumed_from``, so a run resumed twice is rebuilt from all
of them. :func:`resume` checks the command line against the log, builds the coordinator and
rebuilds its state with :meth:`Coordinator.replay`.

Decisions:

* Options that define the run (the problem, algorithm, population, generations, seed, pc
  rule and scope, migration settings, front and checkpoint cadence, archive size, run name)
  come from the log. Giving one with a different value is an error naming both values; the
  same value is accepted.
* The stopping rules other than generations (``--max-evaluations``, ``--wall-time``,
  ``--hv-window``, ``--hv-threshold``) and ``--islands`` replace the recorded ones when given.
* The wall-time rule counts from the original start, including the time the coordinator was
  down (the islands kept evolving). The hypervolume-stagnation window starts again.
* The new log is ``<out>/bus.mcap`` if that is free, else the first free ``<out>/bus.<n>.mcap``
  (n = 1, 2, ...); ``--record PATH`` may name any file but one of the logs resumed from. The
  result folder defaults to the folder holding FILE.
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import Any

from archipel.coordinator.node import Coordinator
from archipel.coordinator.options import CoordinatorOptions
from archipel.coordinator.run_setup import RunSetup
from archipel.coordinator.termination import TerminationRules
from archipel.coordinator.topology import natural_key
from archipel.shared.bus import codec
from archipel.shared.bus import keys as bus_keys
from archipel.shared.bus.schema import Limits
from archipel.shared.log.reader import Log, LogError, read_log
from archipel.shared.problems.spec import ProblemSpec
from archipel.shared.runconfig import RunConfig, settings_from_dict

__all__ = ["LogChain", "check_options", "describe", "next_log_path", "read_chain", "resume"]

# option name -> (flag, its value in the recorded run configuration)
FROM_LOG: dict[str, tuple[str, Callable[[RunConfig], Any]]] = {
    "algorithm": ("--algorithm", lambda c: c.algorithm),
    "population": ("--population", lambda c: c.population),
    "generations": ("--generations", lambda c: c.generations),
    "seed": ("--seed", lambda c: c.seed),
    "pc_rule": ("--pc-rule", lambda c: c.settings.get("pc_rule")),
    "local_search": ("--local-search", lambda c: c.settings.get("local_search", "off")),
    "pc_means": ("--pc-means", lambda c: c.settings.get("pc_means")),
    "pc_scope": ("--pc-scope", lambda c: c.pc_scope),
    "migration_interval": ("--migration-interval", lambda c: c.migration["interval"]),
    "migration_size": ("--migration-size", lambda c: c.migration["size"]),
    "topology": ("--topology", lambda c: c.migration["topology"]),
    "migration_mode": ("--migration-mode", lambda c: c.migration["mode"]),
    "k": ("--k", lambda c: c.migration["k"]),
    "front_every": ("--front-every", lambda c: c.front_every),
    "checkpoint_every": ("--checkpoint-every", lambda c: c.checkpoint_every),
}
# stopping-rule option -> its TerminationRules field (the command line wins when given)
RULES = {
    "max_evaluations": "evaluations",
    "wall_time": "wall_time",
    "hv_window": "hv_window",
    "hv_threshold": "hv_threshold",
}


class LogChain:
    """The logs of one run, oldest first, as read for a resume: the run name, its
    configuration and scenario, the recorded coordinator settings and the time origin."""

    def __init__(self, logs: list[Log]) -> None:
        self.logs = logs
        self.paths = tuple(lg.path.resolve() for lg in logs)
        last = logs[-1]
        raw = last.config or {}
        self.settings: dict[str, Any] = dict(raw.get("coordinator") or {})
        self.config = RunConfig.from_dict(raw)
        self.run = last.run or ""
        att = last.scenario
        self.scenario_text = att.text if att is not None else None
        self.scenario_name = att.name if att is not None else None
        first = logs[0]
        started = first.metadata.get("archipel", {}).get("started_ns")
        self.origin_ns = int(started) if started else int(first.start_time or time.time_ns())
        self.rejected: Counter[str] = Counter()  # recorded messages the replay left out

    @property
    def notes(self) -> list[str]:
        """One line per log that was not read completely (unfinished or damaged)."""
        return [lg.note for lg in self.logs if lg.note]

    @property
    def snapshots(self) -> int:
        """How many coordinator/front messages the logs hold."""
        topic = bus_keys.coordinator_front(self.run)
        return sum(lg.counts.get(topic, (0, 0))[0] for lg in self.logs)

    @property
    def islands(self) -> list[str]:
        """The island ids that published statistics, in natural order."""
        ids = set()
        for lg in self.logs:
            for topic in lg.counts:
                m = bus_keys.parse(topic)
                if m is not None and m.kind == "stats":
                    ids.add(m.fields["island"])
        return sorted(ids, key=natural_key)

    def messages(self, limits: Limits) -> Iterator[tuple[float, codec.Message]]:
        """Every valid protocol message of the logs, in order, with its receive time in
        seconds since the run's start; invalid ones (and messages whose ids differ from
        their key's, as the live inboxes check) are counted in ``rejected``."""
        ids: dict[str, dict[str, str] | None] = {}  # topic -> the ids its key names
        for lg in self.logs:
            for r in lg.records(limits=limits):
                m = r.message
                if m is None:
                    if r.liveliness is None:
                        self.rejected[r.reason or "undecodable"] += 1
                    continue
                if r.topic not in ids:
                    key = bus_keys.parse(r.topic)
                    ids[r.topic] = None if key is None else dict(key.fields)
                want = ids[r.topic]
                if (
                    m.kind != r.kind
                    or want is None
                    or any(m.body.get(k, v) != v for k, v in want.items() if k != "run")
                ):
                    self.rejected["key_mismatch"] += 1
                    continue
                yield (r.log_time - self.origin_ns) / 1e9, m


def _read(path: Path) -> Log:
    """The log at ``path``; ValueError when it cannot be read, or when nothing of it can
    (its first chunk is damaged, or it holds none): there is no run state to resume."""
    try:
        lg = read_log(path)
    except LogError as e:
        raise ValueError(str(e)) from None
    if lg.message_count == 0:
        why = lg.problem if lg.salvaged else "it holds no message"
        raise ValueError(f"{path.name}: nothing to resume from: {why}")
    return lg


def read_chain(path: Path) -> LogChain:
    """The log at ``path`` and those it continues (ValueError if one is missing, unreadable,
    or of another run or configuration)."""
    last = _read(path)
    if last.config is None:
        raise ValueError(f"{path.name}: no run configuration recorded (not a coordinator's log)")
    logs = []
    for p in (last.config.get("coordinator") or {}).get("resumed_from") or []:
        q = Path(p) if Path(p).exists() else path.parent / Path(p).name
        if not q.exists():
            raise ValueError(
                f"{path.name} continues {p}, which is missing (a resume needs every log of the run)"
            )
        logs.append(_read(q))
    logs.append(last)
    try:
        chain = LogChain(logs)
        for lg in logs:
            if lg.config is None or RunConfig.from_dict(lg.config) != chain.config:
                raise ValueError(f"{lg.path.name}: another run configuration than {path.name}'s")
            if lg.run != chain.run:
                raise ValueError(f"{lg.path.name}: run {lg.run!r}, not {chain.run!r}")
    except ValueError as e:
        raise ValueError(f"{path.name}: {e}") from None
    return chain


def next_log_path(out: Path) -> Path:
    """``<out>/bus.mcap``, or the first free ``<out>/bus.<n>.mcap``: never an existing log."""
    p, n = out / "bus.mcap", 1
    while p.exists():
        p, n = out / f"bus.{n}.mcap", n + 1
    return p


def check_options(chain: LogChain, kw: Mapping[str, Any], given: set[str]) -> None:
    """ValueError if a command-line option that defines the run contradicts the log."""
    name = chain.logs[-1].path.name
    where = f"the run configuration comes from the log ({name})"
    if given & {"problem_name", "problem_args", "objectives", "variables"}:
        raise ValueError(
            f"{where}: leave out --problem, --problem-arg, --objectives and --variables"
        )
    if "scenario" in given and kw["scenario"] is not None:
        try:
            text = Path(kw["scenario"]).read_text()
        except OSError as e:
            raise ValueError(f"{kw['scenario']}: {e.strerror or e}") from None
        if text != chain.scenario_text:
            raise ValueError(f"{where}: {kw['scenario']} is not the scenario it recorded")
    for opt, (flag, value) in FROM_LOG.items():
        v = kw[opt]
        if opt == "algorithm" and isinstance(v, str):  # as build_run spells it
            v = ",".join(a.strip().lower() for a in v.split(","))
        if opt in given and v is not None and v != value(chain.config):
            raise ValueError(f"{where}: {flag} {kw[opt]} contradicts its {value(chain.config)}")
    if "run_name" in given and kw["run_name"] != chain.run:
        raise ValueError(f"{where}: --run {kw['run_name']} contradicts its run {chain.run}")
    cap = chain.settings.get("archive_capacity")
    if "archive_size" in given and cap is not None and kw["archive_size"] != cap:
        raise ValueError(f"{where}: --archive-size {kw['archive_size']} contradicts its {cap}")


def resume(
    path: Path,
    kw: Mapping[str, Any],
    given: set[str],
    *,
    islands: int | None,
    rejoin_wait: float,
    listen: list[str],
    connect: list[str],
    mode: str,
    secret: bytes | None = None,
) -> tuple[RunSetup, Coordinator, LogChain]:
    """Read the log chain ending at ``path``, check the command line (``kw``: the shared run
    options, ``given``: those given explicitly) against it and rebuild a coordinator from
    it, not yet open. ValueError on a bad log or a contradicting option."""
    chain = read_chain(path)
    check_options(chain, kw, given)
    cfg, settings = chain.config, chain.settings
    recorded = dict(settings.get("rules") or {})
    rules = TerminationRules(
        generations=cfg.generations if cfg.generations > 0 else None,
        **{
            field: kw[opt] if opt in given else recorded.get(field, kw[opt])
            for opt, field in RULES.items()
        },
    )
    n = len(chain.islands)
    capacity = (
        settings.get("archive_capacity") or kw["archive_size"] or max(200, cfg.population * n)
    )
    out = kw["out"] or path.parent
    record = None
    if not kw["no_record"]:
        record = kw["record_path"] or next_log_path(out)
        if record.resolve() in chain.paths:
            raise ValueError(f"--record {record}: that is a log this run resumes from")
    opts = CoordinatorOptions(
        run=chain.run,
        config=cfg,
        listen=listen,
        connect=connect,
        mode=mode,
        scenario_text=chain.scenario_text,
        expected=islands if "islands" in given else settings.get("expected"),
        archive_capacity=int(capacity),
        rules=rules,
        record=record,
        scenario_name=chain.scenario_name,
        resumed_from=tuple(str(p) for p in chain.paths),
        rejoin_wait=rejoin_wait,
        secret=secret,
    )
    coord = Coordinator(opts)
    coord.replay(
        chain.messages(coord.limits), (time.time_ns() - chain.origin_ns) / 1e9, chain.snapshots
    )
    spec = ProblemSpec(coord.problem, coord.scenario, settings_from_dict(cfg.settings), cfg.label)
    title = f"{cfg.algorithm.replace(',', '+')}, {n} islands on {cfg.label}, seed {cfg.seed}"
    setup = RunSetup(spec, cfg, rules, chain.run, out, int(capacity), None, title, record)
    return setup, coord, chain


def describe(coord: Coordinator, chain: LogChain, seconds: float) -> str:
    """One line on what a resume rebuilt, for the command to print."""
    names = " + ".join(p.name for p in chain.paths)
    gens = " ".join(
        f"{r.id}:{r.gen}({r.state})"
        for r in sorted(coord.islands.values(), key=lambda r: natural_key(r.id))
        if r.joined_at is not None or r.last is not None
    )
    skipped = sum(chain.rejected.values())
    return (
        f"resumed run {chain.run!r} from {names} in {seconds:.2f} s: "
        f"{sum(lg.message_count for lg in chain.logs)} messages, islands {gens or '-'}, "
        f"archive of {len(coord.archive)} at version {coord.archive.version}, "
        f"{coord.now_s():.1f} s after the start"
        + (f", {skipped} invalid messages left out" if skipped else "")
    )
