"""The coordinator's live status line on stderr, for `archipel run` and `archipel coordinator`."""

from __future__ import annotations

from typing import Protocol

from archipel.coordinator.node import Coordinator
from archipel.shared.status_line import StatusLine


class ProgressSink(Protocol):
    """Where a run's progress goes: called after every tick (``force`` at the end), closed
    once the run is over."""

    def __call__(self, coord: Coordinator, force: bool = False) -> None: ...

    def close(self) -> None: ...


class NoProgress:
    """A progress sink that shows nothing (a run driven from Python)."""

    def __call__(self, coord: Coordinator, force: bool = False) -> None:
        pass

    def close(self) -> None:
        pass


class Progress(StatusLine):
    """One live status line on stderr (rewritten in place on a terminal, every few
    seconds otherwise): generation and evaluations per island, merged front, hypervolume."""

    def __init__(self, quiet: bool, every: float | None = None) -> None:
        super().__init__(quiet)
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
        self.write(line)
