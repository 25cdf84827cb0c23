"""The progress of a run seen from outside the coordinator (`archipel island`): a thread
polls the coordinator's status, names the islands of this process as they join, and
writes the run's status line, the one `archipel run` shows."""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Callable

from archipel.coordinator.client import RunClient
from archipel.coordinator.progress import RunLine
from archipel.shared.status_line import StatusLine


class RunWatch(StatusLine):
    """Poll run ``run``'s status every ``every`` seconds (5 off a terminal) from a thread;
    ``pids()`` are this machine's island processes whose join is announced."""

    def __init__(
        self,
        endpoints: list[str],
        run: str,
        mode: str,
        secret: bytes | None,
        pids: Callable[[], set[int]],
        quiet: bool,
        every: float | None = None,
    ) -> None:
        super().__init__(quiet)
        self.endpoints, self.run, self.mode, self.secret, self.pids = (
            endpoints,
            run,
            mode,
            secret,
            pids,
        )
        self.every = every if every is not None else (0.5 if self.tty else 5.0)
        self.host = socket.gethostname()[:255]
        self.announced: set[str] = set()
        self.line = RunLine()
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._loop, name="archipel-run-watch", daemon=True)

    def __enter__(self) -> RunWatch:
        if not self.quiet:
            self.thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop.set()
        if self.thread.is_alive():
            self.thread.join(timeout=5.0)
        self.close()

    def _loop(self) -> None:
        t0 = time.monotonic()
        try:
            with RunClient(self.endpoints, self.run, self.mode, 2.0, secret=self.secret) as cl:
                last = -1e9
                while not self.stop.wait(min(self.every, 1.0)):  # joins are named within 1 s
                    try:
                        st = cl.status()
                    except Exception:  # the coordinator is gone or slow: the island says why
                        continue
                    for i in st.get("islands", []):
                        mine = i.get("host") == self.host and i.get("pid") in self.pids()
                        if mine and i["id"] not in self.announced:
                            self.announced.add(i["id"])
                            self.say(f"island {i['id']} joined run {self.run!r} (pid {i['pid']})")
                    if time.monotonic() - last >= self.every:
                        last = time.monotonic()
                        self.write(self.line(st, float(st.get("elapsed_s", last - t0))))
        except Exception:  # no second session: the islands run on without the line
            return
