"""A recorded run for the view: the log read once into frames, each the coordinator's
status at one recorded time (rebuilt by :class:`coordinator.replay.ReplayStatus`, as
``archipel replay`` and the republisher do) and the merged archive recorded last before it.
The page's slider picks a frame; nothing is re-read."""

from __future__ import annotations

import threading
from pathlib import Path
from typing import Any

from archipel.coordinator.replay import ReplayStatus
from archipel.shared.log.reader import LogError, jsonable, read_log
from archipel.view.model import RunProblem

FRAMES = 240  # status snapshots taken over a log, evenly spaced in recorded time


class ReplaySource:
    """The frames of the log at ``path``, read on a background thread (:meth:`start`); a log
    that cannot be read leaves ``error`` set instead, for the page to show."""

    mode = "replay"

    def __init__(self, path: Path, frames: int = FRAMES) -> None:
        self.path = Path(path)
        self.n_frames = max(2, frames)
        self.loading = True
        self.error: str | None = None
        self.note: str | None = None
        self.run: str | None = None
        self.duration = 0.0
        self.frames: list[dict[str, Any]] = []  # statuses, each with "t" (recorded seconds)
        self.fronts: list[dict[str, Any] | None] = []  # the coordinator/front body per frame
        self.events: list[dict[str, Any]] = []
        self.problem: RunProblem | None = None
        self.changed = threading.Condition()
        self.seq = 0

    def start(self) -> None:
        """Read the log on a daemon thread."""
        threading.Thread(target=self._load, name="view-replay", daemon=True).start()

    def close(self) -> None:
        """Nothing to release: the log is read once."""

    def _load(self) -> None:
        try:
            self._read()
        except LogError as e:
            self.error = f"{self.path.name}: {e}"
        except Exception as e:  # a log this reader cannot follow: say so on the page
            self.error = f"{self.path.name}: cannot replay this log: {type(e).__name__}: {e}"
        finally:
            with self.changed:
                self.loading = False
                self.seq += 1
                self.changed.notify_all()

    def _read(self) -> None:
        lg = read_log(self.path)
        self.run, self.note = lg.run, lg.note if lg.salvaged else None
        if lg.message_count == 0 or lg.start_time is None:
            raise LogError("the log holds no messages")
        self.problem = RunProblem.from_config(lg.config)
        rs = ReplayStatus(lg.config)
        if rs.replay is None or self.problem is None:
            raise LogError("its recorded run configuration does not rebuild the run")
        t0, end = lg.start_time, lg.end_time or lg.start_time
        self.duration = (end - t0) / 1e9
        step = self.duration / (self.n_frames - 1)
        due, t, front = 0.0, 0.0, None
        for r in lg.records(limits=rs.limits):
            t = max(t, (r.log_time - t0) / 1e9)
            while t > due and len(self.frames) < self.n_frames - 1:
                self._frame(rs, due, front, False)
                due += step
            rs.add(r, t)
            m = r.message
            if m is not None and m.kind == "coordinator_front":
                front = m.body
        while len(self.frames) < self.n_frames - 1:
            self._frame(rs, due, front, False)
            due += step
        self._frame(rs, self.duration, front, lg.complete)
        self.events = jsonable(rs.replay.state.events)

    def _frame(self, rs: ReplayStatus, t: float, front: Any, finished: bool) -> None:
        status = rs.snapshot(t, finished=finished)
        del status["replay"]
        status["t"] = round(t, 3)
        self.frames.append(jsonable(status))
        self.fronts.append(front)

    def _index(self, frame: int | None) -> int:
        return len(self.frames) - 1 if frame is None else max(0, min(frame, len(self.frames) - 1))

    def state(self) -> dict[str, Any]:
        """Everything the page needs at once: the frames and the whole event log."""
        return {
            "mode": self.mode,
            "run": self.run,
            "source": str(self.path),
            "loading": self.loading,
            "error": self.error,
            "note": self.note,
            "duration": self.duration,
            "frames": self.frames,
            "events": self.events,
            "scene": self.problem.scene() if self.problem and not self.loading else None,
        }

    def status(self, frame: int | None = None) -> dict[str, Any] | None:
        """The status of ``frame`` (default: the last), as ``ctl status --json`` shows it."""
        if self.loading or not self.frames:
            return None
        st = dict(self.frames[self._index(frame)])
        del st["t"]
        return st

    def front(self, frame: int | None = None) -> dict[str, Any] | None:
        """The merged front shown at ``frame`` (default: the last)."""
        if self.loading or self.problem is None or not self.frames:
            return None
        return self.problem.front(self.fronts[self._index(frame)])

    def member(self, i: int, frame: int | None = None) -> dict[str, Any] | None:
        """Member ``i`` of the front shown at ``frame``."""
        if self.loading or self.problem is None or not self.frames:
            return None
        return self.problem.member(self.fronts[self._index(frame)], i)

    def control(self, command: str) -> dict[str, Any]:
        """A recording cannot be steered."""
        raise PermissionError("a recorded run cannot be steered")
