"""The standalone coordinator's lifecycle: build (or resume) it, open its session, serve the
run to its end and write the run folder. No printing, no exit: the caller reports."""

from __future__ import annotations

import time
from collections.abc import Callable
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
from archipel.shared.bus import keys as bus_keys
from archipel.shared.bus.session import token_alive, wait_connected, zenoh_error
from archipel.shared.errors import ArchipelError, InputError, Unreachable
from archipel.shared.fallback import Written, write_or_fall_back
from archipel.shared.interrupts import Interrupts

ALIVE_CHECK_S = 1.0  # seconds to look for another coordinator's token (and a peer first)


@dataclass
class Served:
    """What a served run left: its summary (as written to the run folder), why it stopped,
    whether it was interrupted, where the results are (a fallback folder when writing to
    the run folder failed, ``write_error`` saying why)."""

    summary: dict[str, Any]
    stop_reason: str | None
    interrupted: bool
    out: Path
    write_error: str | None = None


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

    def write_results(self) -> Written[dict[str, Any]]:
        """Write the run folder of a run the log shows terminated (to a fallback folder
        when that fails)."""
        summary = run_summary("coordinator", self.setup, self.coord, self.islands)
        summary.update(resumed_from=self.logs, log=None)
        self.coord.finalise()
        return write_or_fall_back(
            self.setup.out,
            lambda d: write_run_folder(d, self.coord, summary, title=self.setup.title),
        )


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
    on_open: Callable[[], None] | None = None,
) -> Served:
    """Open ``coord``'s session, serve the run until it stops and write the run folder
    (to a fallback folder when that fails). Unreachable when nothing answers on
    ``connect`` (without ``listen``, within ``connect_timeout`` s; 0 waits forever),
    InputError when the session cannot open or another coordinator of the run is live on
    the bus; ``on_open`` runs once the coordinator is open and alone. KeyboardInterrupt (a
    third Ctrl-C while writing) propagates."""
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

    def alone(session: Any) -> None:
        """Wait for the bus (a peer retries forever), then refuse a live coordinator."""
        if connect and not listen and connect_timeout > 0:
            if not wait_connected(session, connect_timeout):
                raise Unreachable(
                    f"nothing answered on {', '.join(connect)} within {connect_timeout:g} s "
                    "(is the router up? --connect-timeout 0 waits as long as it takes)"
                )
        elif connect:
            wait_connected(session, ALIVE_CHECK_S)
        if token_alive(session, bus_keys.alive_coordinator(setup.run), ALIVE_CHECK_S):
            then = (
                "--resume continues a run whose coordinator is gone"
                if resumed_from
                else "stop it first, or give this run another --run"
            )
            raise InputError(
                f"run {setup.run!r} already has a live coordinator on {where} (its "
                f"alive/coordinator token is on the bus); {then}"
            )

    try:
        with ints:
            try:
                coord.open(alone)
            except ArchipelError:
                raise
            except OSError as e:  # the log cannot be created
                raise InputError(f"--record {setup.record}: {e.strerror or e}") from None
            except Exception as e:  # a listener that cannot bind, an unreachable router
                why = zenoh_error(e)
                bad = Unreachable if "Unable to connect" in why else InputError
                raise bad(f"cannot open the zenoh session on {where}: {why}") from None
            if on_open is not None:
                on_open()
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
            coord.finalise()
            written = write_or_fall_back(
                setup.out, lambda d: write_run_folder(d, coord, summary, title=setup.title)
            )
    finally:
        coord.close()
    return Served(
        summary=written.value,
        stop_reason=coord.stop_reason,
        interrupted=interrupted,
        out=written.out,
        write_error=written.error,
    )
