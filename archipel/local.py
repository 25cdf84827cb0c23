"""The local archipelago: a coordinator and N island processes on this machine, composed.

Island and coordinator are peers; this top layer starts both, stops the run when it can no
longer go on, and writes the run folder. No printing, no exit: the caller reports.
"""

from __future__ import annotations

import logging
import socket
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from archipel.coordinator.node import Coordinator
from archipel.coordinator.progress import NoProgress, ProgressSink
from archipel.coordinator.run_folder import write_run_folder
from archipel.coordinator.run_setup import RunSetup, coordinator_options, log_summary, run_summary
from archipel.island.launcher import Launcher
from archipel.shared.bus.auth import new_secret
from archipel.shared.bus.session import free_tcp_port, local_endpoint, zenoh_error
from archipel.shared.errors import ArchipelError, InputError
from archipel.shared.fallback import write_or_fall_back
from archipel.shared.interrupts import Interrupts
from archipel.shared.moea.population import Population


@dataclass
class RunOutcome:
    """What a finished local run left: its summary (as written to the run folder), why it
    stopped, whether it was interrupted, the island processes' exit codes, where the results
    are (a fallback folder when writing to the run folder failed, ``write_error`` saying
    why), the merged archive and the merged per-generation history."""

    summary: dict[str, Any]
    stop_reason: str | None
    interrupted: bool
    out: Path
    elapsed_s: float
    exit_codes: dict[str, int | None] = field(default_factory=dict)
    write_error: str | None = None
    archive: Population | None = None
    history: list[dict[str, Any]] = field(default_factory=list)


def run_local(
    setup: RunSetup,
    islands: int,
    *,
    respawn: bool = False,
    listen: str | None = None,
    island_log_level: int = logging.WARNING,
    progress: ProgressSink | None = None,
    interrupts: Interrupts | None = None,
    secret: bytes | None = None,
) -> RunOutcome:
    """Run ``setup`` on ``islands`` island processes of this machine and a coordinator in
    this process (listening on ``listen``, a free loopback port by default), and write the
    run folder (to a fallback folder when that fails). Every message is authenticated with
    the run ``secret`` (a fresh one by default, handed to the islands at spawn). Raises
    InputError for a bad listener or log path, ArchipelError when islands exit before
    joining; KeyboardInterrupt (a third Ctrl-C while writing) propagates."""
    secret = secret if secret is not None else new_secret()
    if listen is None:
        listen = local_endpoint(free_tcp_port())
    elif "/" not in listen:
        raise InputError(f"--listen: {listen!r} is not of the form tcp/HOST:PORT")
    progress = progress if progress is not None else NoProgress()
    ints = interrupts if interrupts is not None else Interrupts()
    ids = tuple(str(i) for i in range(islands))
    launcher = Launcher(listen, setup.run, log_level=island_log_level, secret=secret)

    def respawn_island(island: str) -> bool:
        if not (respawn and launcher.respawn(island)):
            return False
        coord.record(island).pid = launcher.pid(island)
        return True

    opts = coordinator_options(
        setup, listen=[listen], expected=islands, reserved_ids=ids, secret=secret
    )
    try:
        coord = Coordinator(opts, on_failed=respawn_island)
    except ValueError as e:
        raise InputError(str(e)) from None
    interrupted = False
    failed_to_start: dict[str, int | None] = {}
    rules = _StoppingRules(launcher, ints, progress, failed_to_start)

    try:
        coord.open()
    except OSError as e:  # the log cannot be created
        coord.close()
        raise InputError(f"--record {setup.record}: {e.strerror or e}") from None
    except Exception as e:  # the port is taken, or the endpoint is not a valid locator
        coord.close()
        raise InputError(f"--listen {listen}: {zenoh_error(e)}") from None
    try:
        with ints:
            try:
                launcher.start_many(ids)
                for i in ids:
                    rec = coord.record(i)
                    rec.host, rec.pid = socket.gethostname(), launcher.pid(i)
                try:
                    coord.serve(rules)
                except KeyboardInterrupt:  # a second Ctrl-C: stop waiting for final fronts
                    interrupted = True
            finally:
                interrupted = interrupted or rules.interrupted
                codes = launcher.stop_all(wait=0.0 if interrupted else 10.0)
            coord.linger(timeout=0.5 if interrupted else 2.0)
            progress(coord, force=True)
            progress.close()
            if failed_to_start:
                codes_text = ", ".join(f"{i}: {x}" for i, x in sorted(failed_to_start.items()))
                raise ArchipelError(
                    f"island processes exited before joining (exit codes {codes_text}); "
                    "see the messages above"
                )
            summary = run_summary("run", setup, coord, islands)
            summary["recorder"] = log_summary(coord)
            summary["interrupted"] = interrupted
            summary["exit_codes"] = dict(codes)
            coord.finalise()
            written = write_or_fall_back(
                setup.out, lambda d: write_run_folder(d, coord, summary, title=setup.title)
            )
    finally:
        coord.close()
    return RunOutcome(
        summary=written.value,
        stop_reason=coord.stop_reason,
        interrupted=interrupted,
        out=written.out,
        elapsed_s=coord.now_s(),
        exit_codes=dict(codes),
        write_error=written.error,
        archive=coord.archive.population,
        history=coord.merged_history(),
    )


class _StoppingRules:
    """The per-tick rules of a local run: an interrupt, an island that died before joining
    (it would keep the others waiting forever), every island process gone; then progress."""

    def __init__(
        self,
        launcher: Launcher,
        ints: Interrupts,
        progress: Callable[[Coordinator], None],
        failed_to_start: dict[str, int | None],
    ) -> None:
        self.launcher = launcher
        self.ints = ints
        self.progress = progress
        self.failed_to_start = failed_to_start
        self.interrupted = False

    def __call__(self, c: Coordinator) -> None:
        if self.ints.requested and c.stop_reason is None:
            self.interrupted = True
            c.stop(f"interrupted: {self.ints.requested}")
        if c.stop_reason is None and not c.started:
            dead = {i: x for i, x in self.launcher.exited().items() if not c.islands[i].joined_at}
            if dead:
                self.failed_to_start.update(dead)
                c.stop(f"islands: island {', '.join(dead)} exited before joining")
        # every process gone, and no verdict or respawn pending (a killed island is
        # respawned even after the others finished)
        pending = any(
            r.gone_at is not None or r.state == "respawning" or (r.alive and not r.final)
            for r in c.islands.values()
        )  # (alive: its token not withdrawn yet, so no verdict yet either)
        if c.stop_reason is None and not self.launcher.running() and not pending:
            c.stop("islands: every island process exited")
        self.progress(c)
