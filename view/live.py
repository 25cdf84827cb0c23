"""A running run for the view, read-only: a background thread asks the coordinator's
``coordinator/status`` queryable (as ``archipel ctl status`` does) every ``interval``
seconds and listens to its ``coordinator/front`` and ``events`` puts on the same session.
Each change wakes :attr:`changed`, which the page's event stream waits on. Errors (nothing
answers, an unknown run, a bad endpoint) are kept in ``error`` and retried, never raised."""

from __future__ import annotations

import threading
import time
from collections import deque
from typing import Any

from archipel.coordinator.client import RunClient
from archipel.shared.bus import keys as bus_keys
from archipel.shared.bus.auth import run_auth
from archipel.shared.bus.schema import Limits
from archipel.shared.bus.session import Inbox
from archipel.shared.errors import ArchipelError
from archipel.shared.log.reader import jsonable
from archipel.view.model import RunProblem

HISTORY = 5000  # hypervolume points kept (one per status poll)
EVENTS = 2000  # events kept


class LiveSource:
    """The live view of run ``run`` reached on ``connect`` (see the module docstring)."""

    mode = "live"

    def __init__(
        self,
        connect: list[str],
        run: str,
        *,
        mode: str = "peer",
        timeout: float = 5.0,
        interval: float = 1.0,
        secret: bytes | None = None,
    ) -> None:
        self.connect, self.run, self.zmode = connect, run, mode
        self.timeout, self.interval, self.secret = timeout, interval, secret
        self.loading = True
        self.error: str | None = None
        self.note: str | None = None
        self.latest: dict[str, Any] | None = None
        self.points: deque[dict[str, Any]] = deque(maxlen=HISTORY)
        self.events: deque[dict[str, Any]] = deque(maxlen=EVENTS)
        self.problem: RunProblem | None = None
        self.front_body: dict[str, Any] | None = None
        self.changed = threading.Condition()
        self.seq = 0
        self._stop = threading.Event()
        self._client: RunClient | None = None
        self._lock = threading.Lock()  # one query at a time on the client (status, command)

    def start(self) -> None:
        """Start polling on a daemon thread."""
        threading.Thread(target=self._loop, name="view-live", daemon=True).start()

    def close(self) -> None:
        """Stop polling (the thread closes its session)."""
        self._stop.set()

    def _bump(self) -> None:
        with self.changed:
            self.seq += 1
            self.changed.notify_all()

    def _loop(self) -> None:
        while not self._stop.is_set():
            try:
                with RunClient(
                    self.connect, self.run, self.zmode, self.timeout, secret=self.secret
                ) as cl:
                    self._follow(cl)
            except (ArchipelError, ValueError) as e:
                self.error = str(e)
                if self.latest is not None:
                    self.error = f"{e} (showing the last status received)"
            finally:
                self._client = None
                self.loading = False
                self._bump()
            self._stop.wait(max(1.0, self.interval))

    def _follow(self, cl: RunClient) -> None:
        """Poll one session until it fails or the view stops."""
        with self._lock:
            first = cl.status()
        if self.problem is None:
            with self._lock:
                self.problem = RunProblem.from_config(cl.config())
        if not self.events:
            self.events.extend(jsonable(first.get("events") or []))
        auth = run_auth(self.run, self.secret)
        pb = self.problem.problem if self.problem else None
        limits = (
            Limits(n_var=pb.n_var, n_obj=pb.n_obj, n_con=len(pb.constraint_names))
            if pb is not None
            else None
        )
        assert cl.session is not None
        fronts = Inbox("view front", expect="coordinator_front", limits=limits, auth=auth)
        events = Inbox("view events", expect="events", auth=auth)
        fronts.subscribe(cl.session, bus_keys.coordinator_front(self.run))
        events.subscribe(cl.session, bus_keys.events(self.run))
        self._client = cl
        try:
            status, polled = first, time.monotonic()
            while not self._stop.is_set():
                self._take(status, fronts, events)
                self._stop.wait(max(0.0, self.interval - (time.monotonic() - polled)))
                polled = time.monotonic()
                with self._lock:
                    status = cl.status()
        finally:
            fronts.close()
            events.close()

    def _take(self, status: dict[str, Any], fronts: Inbox, events: Inbox) -> None:
        """One poll's news: the status, its hypervolume point, new events and fronts."""
        status = jsonable(status)
        t = float(status.get("elapsed_s") or 0.0)
        for m in events.drain():
            self.events.append(
                {
                    "time_s": t,
                    "event": m.body["event"],
                    "island": m.body.get("island"),
                    "reason": m.body["reason"],
                    "details": jsonable(dict(m.body.get("details") or {})),
                }
            )
        got = fronts.drain()
        if got:
            self.front_body = dict(got[-1].body)
        self.points.append(
            {
                "t": t,
                "islands": {i["id"]: i.get("hv") for i in status.get("islands", [])},
                "gens": {i["id"]: i.get("gen") for i in status.get("islands", [])},
                "merged": (status.get("archive") or {}).get("hv"),
            }
        )
        self.latest, self.error, self.loading = status, None, False
        self._bump()

    def state(self) -> dict[str, Any]:
        """Everything the page needs at once (the stream then sends :meth:`update`)."""
        return {
            "mode": self.mode,
            "run": self.run,
            "source": ", ".join(self.connect),
            "scene": self.problem.scene() if self.problem else None,
            "points": list(self.points),
            **self.update(),
        }

    def update(self) -> dict[str, Any]:
        """The latest status, hypervolume point, events and front version."""
        return {
            "seq": self.seq,
            "loading": self.loading,
            "error": self.error,
            "note": self.note,
            "status": self.latest,
            "point": self.points[-1] if self.points else None,
            "events": list(self.events)[-200:],
            "front_version": None if self.front_body is None else int(self.front_body["version"]),
        }

    def status(self, frame: int | None = None) -> dict[str, Any] | None:
        """The latest status, as ``ctl status --json`` shows it."""
        return self.latest

    def front(self, frame: int | None = None) -> dict[str, Any] | None:
        """The latest merged front heard on ``coordinator/front``."""
        return None if self.problem is None else self.problem.front(self.front_body)

    def member(self, i: int, frame: int | None = None) -> dict[str, Any] | None:
        """Member ``i`` of the latest merged front."""
        return None if self.problem is None else self.problem.member(self.front_body, i)

    def control(self, command: str) -> dict[str, Any]:
        """Send pause, resume or stop to the coordinator; its reply body."""
        cl = self._client
        if cl is None:
            raise ArchipelError(self.error or "not connected to the run")
        args = {"reason": "stop: requested by archipel view"} if command == "stop" else {}
        with self._lock:
            return jsonable(cl.command(command, args))
