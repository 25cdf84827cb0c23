"""The standalone coordinator's lifecycle: build (or resume) it, open its session, serve the
run to its end and write the run folder. No printing, no exit: the caller reports."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from archipel.coordinator.node import Coordinator
from archipel.coordinator.progress import NoProgress, ProgressSink
from archipel.coordinator.run_folder import write_run_folder
from archipel.coordinator.run_setup import (
    RunSetup,
    coordinator_options,
    log_summary,
    run_summary,
)
from archipel.shared.bus.session import wait_connected, zenoh_error
from archipel.shared.errors import InputError, Unreachable
from archipel.shared.interrupts import Interrupts


@dataclass
class Served:
    """What a served run left: its summary (as written to the run folder), why it stopped,
    whether it was interrupted."""

    summary: dict[str, Any]
    stop_reason: str | None
    interrupted: bool
    out: Path


@dataclass
class Resumed:
    """A coordinator rebuilt from a bus log, not yet open: the logs it read, the notes on
    them and a description of what it found."""

    setup: RunSetup
    coord: Coordinator
    logs: list[str]
    notes: list[str] = field(default_factory=list)
    description: str = ""
    islands: int = 0  # the islands the log shows

    def results_exist(self) -> bool:
        """Whether the run folder already holds a summary."""
        return (self.setup.out / "summary.json").exists()

    def write_results(self) -> None:
        """Write the run folder of a run the log shows terminated."""
        summary = run_summary("coordinator", self.setup, self.coord, self.islands)
        summary.update(resumed_from=self.logs, log=None)
        write_run_folder(self.setup.out, self.coord, summary, title=self.setup.title)


def check_endpoints(listen: list[str], connect: list[str]) -> None:
    """InputError unless there is an endpoint and each is of the form tcp/HOST:PORT."""
    if not listen and not connect:
        raise InputError("give --listen ENDPOINT and/or --connect ENDPOINT")
    for e in (*listen, *connect):
        if "/" not in e:
            raise InputError(f"endpoint {e!r} is not of the form tcp/HOST:PORT")


def new_coordinator(
    setup: RunSetup,
    *,
    listen: list[str],
    connect: list[str],
    mode: str,
    islands: int | None,
    secret: bytes | None = None,
) -> Coordinator:
    """A coordinator for ``setup`` (waiting for ``islands`` before it starts, if given;
    authenticating with the run ``secret``, if given), not yet open; InputError on options
    it refuses."""
    opts = coordinator_options(
        setup, listen=listen, connect=connect, mode=mode, expected=islands, secret=secret
    )
    try:
        return Coordinator(opts)
    except ValueError as e:
        raise InputError(str(e)) from None


def resume_coordinator(
    path: Path,
    kw: dict[str, Any],
    given: set[str],
    *,
    islands: int | None,
    rejoin_wait: float,
    listen: list[str],
    connect: list[str],
    mode: str,
    secret: bytes | None = None,
) -> Resumed:
    """Rebuild the coordinator from the log at ``path`` (``kw``: the run options, ``given``:
    those given explicitly); InputError on a bad log or a contradicting option."""
    from archipel.coordinator.resume import describe, resume  # reads mcap: only when resuming

    t = time.perf_counter()
    try:
        setup, coord, chain = resume(
            path,
            kw,
            given,
            islands=islands,
            rejoin_wait=rejoin_wait,
            listen=listen,
            connect=connect,
            mode=mode,
            secret=secret,
        )
    except ValueError as e:
        raise InputError(f"--resume: {e}") from None
    return Resumed(
        setup=setup,
        coord=coord,
        logs=[str(p) for p in chain.paths],
        notes=list(chain.notes),
        description=describe(coord, chain, time.perf_counter() - t),
        islands=len(chain.islands),
    )


def serve_run(
    setup: RunSetup,
    coord: Coordinator,
    *,
    listen: list[str],
    connect: list[str],
    connect_timeout: float,
    resumed_from: list[str] | None = None,
    progress: ProgressSink | None = None,
    interrupts: Interrupts | None = None,
) -> Served:
    """Open ``coord``'s session, serve the run until it stops and write the run folder.
    Unreachable when nothing answers on ``connect`` (without ``listen``, within
    ``connect_timeout`` s; 0 waits forever), InputError when the session cannot open;
    KeyboardInterrupt (a third Ctrl-C while writing) propagates."""
    progress = progress if progress is not None else NoProgress()
    ints = interrupts if interrupts is not None else Interrupts()
    interrupted = False

    def on_tick(c: Coordinator) -> None:
        nonlocal interrupted
        if ints.requested and c.stop_reason is None:
            interrupted = True
            c.stop(f"interrupted: {ints.requested}")
        progress(c)

    where = ", ".join((*listen, *connect))
    try:
        with ints:
            try:
                coord.open()
            except Exception as e:  # a listener that cannot bind, an unreachable router
                why = zenoh_error(e)
                bad = Unreachable if "Unable to connect" in why else InputError
                raise bad(f"cannot open the zenoh session on {where}: {why}") from None
            if connect and not listen and connect_timeout > 0:  # a peer retries forever
                assert coord.session is not None
                if not wait_connected(coord.session, connect_timeout):
                    raise Unreachable(
                        f"nothing answered on {', '.join(connect)} within {connect_timeout:g} s "
                        "(is the router up? --connect-timeout 0 waits as long as it takes)"
                    )
            if resumed_from:
                names = ", ".join(Path(p).name for p in resumed_from)
                coord.event("note", None, f"resumed from {names}", logs=resumed_from)
            try:
                coord.serve(on_tick)
            except KeyboardInterrupt:
                interrupted = True
            coord.linger(timeout=0.5 if interrupted else 3.0)
            progress(coord, force=True)
            progress.close()
            n = len([r for r in coord.islands.values() if r.joined_at is not None])
            summary = run_summary("coordinator", setup, coord, n)
            summary["recorder"] = log_summary(coord)
            summary["interrupted"] = interrupted
            if resumed_from:
                summary["resumed_from"] = resumed_from
            summary = write_run_folder(setup.out, coord, summary, title=setup.title)
    finally:
        coord.close()
    return Served(
        summary=summary, stop_reason=coord.stop_reason, interrupted=interrupted, out=setup.out
    )
