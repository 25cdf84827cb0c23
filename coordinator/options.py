"""How a coordinator runs: :class:`CoordinatorOptions` (the run configuration itself is a
:class:`RunConfig`), shared by the run state and the bus node."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from archipel.coordinator.termination import TerminationRules
from archipel.shared.runconfig import RunConfig

__all__ = ["REJOIN_WAIT_S", "CoordinatorOptions"]

REJOIN_WAIT_S = 10.0  # a resumed coordinator waits this long for the islands to come back


@dataclass
class CoordinatorOptions:
    """How a coordinator runs (the run configuration itself is a :class:`RunConfig`)."""

    run: str
    config: RunConfig
    listen: list[str] = field(default_factory=list)
    connect: list[str] = field(default_factory=list)
    mode: str = "peer"
    scenario_text: str | None = None
    expected: int | None = None  # wait for this many islands before starting the clock
    reserved_ids: tuple[str, ...] = ()  # ids the local launcher hands out itself
    archive_capacity: int = 1000
    rules: TerminationRules = field(default_factory=TerminationRules)
    front_throttle: float = 1.0  # seconds between coordinator/front publications
    front_rate: float = 100_000.0  # bytes/s coordinator/front averages at most (0: unbounded)
    final_wait: float = 15.0  # seconds to wait for final fronts after stop
    fail_grace: float = 1.0  # seconds a vanished island has to show its final checkpoint
    stop_when_empty: bool = True  # stop once every island that joined has gone
    record: Path | None = None  # record the whole bus into this MCAP file (None: no log)
    scenario_name: str | None = None  # the scenario attachment's name in the log
    resumed_from: tuple[str, ...] = ()  # the logs this run was rebuilt from, oldest first
    rejoin_wait: float = REJOIN_WAIT_S  # after a resume: seconds for the islands to come back
    secret: bytes | None = field(default=None, repr=False)  # the run secret (None: no tags)
