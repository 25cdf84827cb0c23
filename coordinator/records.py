"""What the coordinator knows about one island: :class:`IslandRecord` and its status row."""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from typing import Any

from archipel.coordinator.history import History
from archipel.shared.moea.population import Population

__all__ = ["RATE_WINDOW_S", "IslandRecord"]

RATE_WINDOW_S = 3.0  # evaluations per second over this window


@dataclass
class IslandRecord:
    """What the coordinator knows about one island."""

    id: str
    host: str = ""
    pid: int | None = None
    alive: bool = False
    state: str = "expected"  # expected, running, finished, left, failed, respawning, away, lost
    joined_at: float | None = None
    gone_at: float | None = None  # liveliness DELETE time, awaiting the verdict
    history: History = field(default_factory=History)
    last: dict[str, Any] | None = None  # latest stats body
    rates: deque = field(default_factory=lambda: deque(maxlen=256))
    last_consumed: dict[str, Any] | None = None
    batches_in: int = 0
    batches_out: int = 0
    last_sent: dict[str, Any] | None = None
    max_batch: int = -1
    final: bool = False
    last_front: Population | None = None
    front_gen: int = -1
    checkpoint: dict[str, Any] | None = None  # latest checkpoint body
    respawns: int = 0
    paused_sent_at: float = 0.0
    want_paused: bool | None = None  # a targeted pause/resume; None: follow the run
    respawned_at: float = 0.0

    @property
    def gen(self) -> int:
        """The generation of the latest statistics (0 before any)."""
        return int(self.last["gen"]) if self.last else 0

    @property
    def evaluations(self) -> int:
        """The evaluations of the latest statistics (0 before any)."""
        return int(self.last["evaluations"]) if self.last else 0

    def rate(self) -> float:
        """Evaluations per second over the last few seconds of statistics."""
        if len(self.rates) < 2:
            return 0.0
        t1, e1 = self.rates[-1]
        t0, e0 = next((t, e) for t, e in self.rates if t1 - t <= RATE_WINDOW_S)
        return (e1 - e0) / (t1 - t0) if t1 > t0 else 0.0

    def status_row(self) -> dict[str, Any]:
        """This island's row of the coordinator's status (plain data for the reply)."""
        last = self.last or {}
        return {
            "id": self.id,
            "alive": self.alive,
            "state": self.state,
            "host": self.host,
            "pid": self.pid,
            "gen": self.gen,
            "evaluations": self.evaluations,
            "evals_per_s": round(self.rate(), 1),
            "front_size": last.get("front_size"),
            "hv": last.get("hv"),
            "pc1": last.get("pc1"),
            "pc2": last.get("pc2"),
            "feasible_share": last.get("feasible_share"),
            "paused": last.get("paused"),
            "last_migration": self.last_consumed,
            "last_sent": self.last_sent,
            "batches_in": self.batches_in,
            "batches_out": self.batches_out,
            "respawns": self.respawns,
            "final": self.final,
            "dropped": dict(last.get("dropped") or {}),
        }
