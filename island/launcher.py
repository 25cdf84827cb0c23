"""The local launcher: island processes on this machine, started with ``spawn``.

Never fork after ``zenoh.open`` (the child hangs): every island is a fresh interpreter from
:func:`shared.bus.session.mp_context`. The launcher remembers each process by island id,
restarts one on request (it then resumes from the checkpoint the coordinator serves), and
always ends them all -- wait, SIGTERM (the island stops cleanly), SIGKILL -- with timeouts,
also when the caller is unwinding from an exception.
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Iterable
from dataclasses import dataclass, field
from multiprocessing.process import BaseProcess

from archipel.island.process import ORPHAN_TIMEOUT_S, island_main
from archipel.shared.bus.session import mp_context

__all__ = ["Launcher"]

log = logging.getLogger("archipel.launcher")


@dataclass
class _Slot:
    island: str
    process: BaseProcess
    starts: int = 1
    exitcodes: list[int] = field(default_factory=list)


class Launcher:
    """Island processes by id: :meth:`start`, :meth:`respawn`, :meth:`poll`, :meth:`stop_all`.

    Use as a context manager so :meth:`stop_all` runs whatever happens."""

    def __init__(
        self,
        endpoint: str | list[str],
        run: str,
        *,
        mode: str = "peer",
        join_timeout: float = 10.0,
        log_level: int = logging.WARNING,
        orphan_timeout: float = ORPHAN_TIMEOUT_S,
        secret: bytes | None = None,
    ) -> None:
        self.endpoint = endpoint
        self.secret = secret  # handed to each island through the spawn pipe, not argv or env
        self.run = run
        self.mode = mode
        self.join_timeout = join_timeout
        self.log_level = log_level
        self.orphan_timeout = orphan_timeout
        self.slots: dict[str, _Slot] = {}
        self._ctx = mp_context()

    def _spawn(self, island: str | None) -> BaseProcess:
        p = self._ctx.Process(
            target=island_main,
            args=(self.endpoint, self.run, island, self.mode, os.getpid(), self.join_timeout),
            kwargs={
                "log_level": self.log_level,
                "orphan_timeout": self.orphan_timeout,
                "secret": self.secret,
            },
            name=f"archipel-island-{island if island is not None else 'new'}",
            daemon=False,
        )
        p.start()
        return p

    def start(self, island: str | None) -> BaseProcess:
        """Start one island process (``None``: it asks the coordinator for an id)."""
        p = self._spawn(island)
        key = island if island is not None else f"pid{p.pid}"
        self.slots[key] = _Slot(key, p)
        return p

    def start_many(self, islands: Iterable[str | None]) -> None:
        """Start one process per id (``None``: it asks the coordinator for one)."""
        for i in islands:
            self.start(i)

    def pid(self, island: str) -> int | None:
        """The current process id of island ``island`` (None if it is not ours)."""
        slot = self.slots.get(island)
        return slot.process.pid if slot is not None else None

    def respawn(self, island: str) -> bool:
        """Restart island ``island`` once its old process is gone; False if it is not
        ours or still running."""
        slot = self.slots.get(island)
        if slot is None:
            return False
        old = slot.process
        old.join(timeout=2.0)
        if old.is_alive():
            log.warning("island %s: old process %s still alive; not respawning", island, old.pid)
            return False
        slot.exitcodes.append(old.exitcode if old.exitcode is not None else -1)
        slot.process = self._spawn(island)
        slot.starts += 1
        log.info("island %s respawned as pid %s", island, slot.process.pid)
        return True

    def running(self) -> list[str]:
        """Ids whose process is alive."""
        return [i for i, s in self.slots.items() if s.process.is_alive()]

    def exited(self) -> dict[str, int | None]:
        """Ids whose current process has exited, with its exit code."""
        return {i: s.process.exitcode for i, s in self.slots.items() if not s.process.is_alive()}

    def stop_all(self, wait: float = 10.0, term_wait: float = 5.0) -> dict[str, int | None]:
        """Join every process (``wait`` seconds in all), then SIGTERM the rest, then SIGKILL.
        Returns the exit codes. Never raises."""

        deadline = time.monotonic() + wait
        procs = [s.process for s in self.slots.values()]
        for p in procs:
            try:
                p.join(timeout=max(0.0, deadline - time.monotonic()))
            except Exception as e:  # pragma: no cover - join does not raise in practice
                log.debug("join failed: %s", e)
        for action, timeout in (("terminate", term_wait), ("kill", 5.0)):
            alive = [p for p in procs if p.is_alive()]
            if not alive:
                break
            (log.warning if action == "kill" else log.info)(
                "%s %d island process(es)", action, len(alive)
            )
            for p in alive:
                try:
                    getattr(p, action)()
                except Exception as e:
                    log.debug("%s failed: %s", action, e)
            end = time.monotonic() + timeout
            for p in alive:
                p.join(timeout=max(0.0, end - time.monotonic()))
        return {i: s.process.exitcode for i, s in self.slots.items()}

    def __enter__(self) -> Launcher:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop_all(wait=0.0 if exc[0] is not None else 10.0)
