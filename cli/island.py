"""`archipel island`: island processes for a run whose coordinator runs elsewhere."""

from __future__ import annotations

import logging
import os
import sys
import time
from pathlib import Path
from typing import Any

import click

from archipel.cli.errors import Command
from archipel.cli.options import (
    flag,
    insecure_option,
    mode_option,
    option,
    quiet_option,
    secret_file_option,
    verbose_option,
    zenoh_config_option,
)
from archipel.coordinator.client import NoAnswer, RunClient
from archipel.coordinator.watch import RunWatch
from archipel.island.launcher import Launcher
from archipel.island.process import ORPHAN_TIMEOUT_S
from archipel.shared.bus.auth import resolve_secret
from archipel.shared.bus.session import uses_tls
from archipel.shared.errors import InputError
from archipel.shared.interrupts import Interrupts

EXIT_CANNOT_RESUME = 4  # as island.process.EXIT_NO_CHECKPOINT
log = logging.getLogger("archipel.island")


@click.command(cls=Command, short_help="Island processes for a run coordinated elsewhere.")
@option(
    "--connect",
    metavar="ENDPOINT",
    required=True,
    multiple=True,
    help="The coordinator's endpoint (peer mode) or a zenoh router's (client mode); "
    "repeat it to give a client routers to fall back on.",
)
@option("--run", "run_name", metavar="NAME", required=True, help="The run to join.")
@option(
    "--count",
    type=click.IntRange(1, 1024),
    default=1,
    help="Island processes to start.",
)
@option(
    "--id",
    "island_id",
    metavar="ID",
    default=None,
    show_default="a new id from the coordinator",
    help="Join as this island id (one island; it resumes from the coordinator's "
    "checkpoint for that id if there is one) instead of asking for a new one.",
)
@flag(
    "--resume",
    help="With --id: continue that island from the checkpoint the coordinator holds for it "
    "(after a crash, or after the coordinator was resumed from its log); fail with exit "
    "code 4 when it holds none, or when that island is still running, instead of starting "
    "afresh.",
)
@mode_option
@zenoh_config_option
@secret_file_option
@insecure_option
@option(
    "--timeout",
    type=click.FloatRange(0.1, 3600),
    default=10.0,
    help="Seconds to wait for the coordinator to answer.",
)
@option(
    "--orphan-timeout",
    type=click.FloatRange(1, 7 * 86400),
    default=ORPHAN_TIMEOUT_S,
    metavar="SECONDS",
    help="When the coordinator's liveliness token is gone (it was killed, its host lost), "
    "evolve on this long in case it is resumed (`archipel coordinator --resume`), then "
    "publish a checkpoint and exit with code 5.",
)
@quiet_option("No lines on start, join and progress (errors and the last line stay).")
@verbose_option
def island(
    connect: tuple[str, ...],
    run_name: str,
    count: int,
    island_id: str | None,
    resume: bool,
    mode: str,
    timeout: float,
    orphan_timeout: float,
    secret_file: Path | None,
    insecure: bool,
    quiet: bool,
    verbose: int,
) -> None:
    """Run --count island processes for run --run NAME: each joins (gets an id from the
    coordinator), fetches the run configuration and evolves until the run stops it or it
    reaches the generation limit. Ctrl-C stops them cleanly (final fronts are sent).
    Messages are authenticated with the run secret (--secret-file or ARCHIPEL_SECRET); a
    plain (non-TLS) run without one is refused unless --insecure.

    Exit codes: 0 done, 2 bad input or configuration (an --id that is running), 3 no
    coordinator answered within
    --timeout, 4 --resume but the coordinator holds no checkpoint for the island, or the
    island is still running, 5 the coordinator was gone for --orphan-timeout.

    \b
    Examples:
      archipel island --connect tcp/coordinator-host:7447 --run r1 --count 4
      archipel island --mode client --connect tcp/router:7447 --run r1 --id 3 --resume
    """
    level = [logging.WARNING, logging.INFO, logging.DEBUG][min(verbose, 2)]
    logging.basicConfig(level=level, format="%(name)s: %(levelname)s %(message)s")
    for e in connect:
        if "/" not in e:
            raise InputError(f"--connect: {e!r} is not of the form tcp/HOST:PORT")
    endpoints = list(connect)
    if island_id is not None and count != 1:
        raise InputError("--id names one island; it cannot be used with --count > 1")
    if resume and island_id is None:
        raise InputError("--resume needs --id ID: the island whose checkpoint to continue from")
    secret, _ = resolve_secret(secret_file, insecure, tls=uses_tls(endpoints))
    t0 = time.monotonic()
    try:
        with RunClient(endpoints, run_name, mode, timeout, secret=secret) as cl:
            config = cl.config()  # a coordinator is there, and serves this run
            _check_user_problem(config, run_name, island_id)
            if resume and island_id is not None and cl.island_running(island_id):
                click.echo(
                    f"error: cannot resume island {island_id}: it is running (its liveliness "
                    f"token is on the bus of run {run_name!r}); --resume continues a stopped "
                    "island",
                    err=True,
                )
                sys.exit(EXIT_CANNOT_RESUME)
            if not resume and island_id is not None and cl.island_running(island_id):
                raise InputError(
                    f"island {island_id} of run {run_name!r} is already running on "
                    f"{', '.join(endpoints)} (its liveliness token is on the bus); give "
                    "another --id, or none for a new one"
                )
            if not quiet:  # after the refusals: a refused island starts nothing
                click.echo(_answered(cl, run_name, endpoints, count, timeout), err=True)
        log.debug("the coordinator answered in %.2f s", time.monotonic() - t0)
    except ValueError as e:
        raise InputError(str(e)) from None
    if count == 1:
        with RunWatch(endpoints, run_name, mode, secret, lambda: {os.getpid()}, quiet):
            last = _one(
                endpoints, run_name, island_id, mode, timeout, resume, orphan_timeout, secret
            )
        click.echo(last, err=True)
        return
    codes: dict[str, int | None] = {}
    launcher = Launcher(
        endpoints,
        run_name,
        mode=mode,
        join_timeout=timeout,
        orphan_timeout=orphan_timeout,
        secret=secret,
    )

    def pids() -> set[int]:
        return {s.process.pid for s in launcher.slots.values() if s.process.pid is not None}

    with (
        Interrupts() as ints,
        launcher as la,
        RunWatch(endpoints, run_name, mode, secret, pids, quiet),
    ):
        la.start_many([None] * count)
        try:
            while la.running() and not ints.event.wait(0.2):
                pass
        except KeyboardInterrupt:
            pass
        codes = la.stop_all(wait=0.0 if ints.requested else 10.0)
    bad = [c for c in codes.values() if c]
    click.echo(
        f"{len(codes)} island processes of run {run_name!r} ended: "
        f"{len(codes) - len(bad)} with exit 0"
        + (f", exit codes {sorted(c for c in bad if c is not None)}" if bad else ""),
        err=True,
    )
    if bad:
        sys.exit(max(bad) if all(c > 0 for c in bad) else 1)


def _check_user_problem(config: dict[str, Any], run: str, island_id: str | None) -> None:
    """InputError, before anything starts, when the run's problem is a user's whose module is
    not importable here or differs from the coordinator's."""
    from archipel.shared.problems.checked import ProblemError
    from archipel.shared.problems.registry import problem_from_config

    problem = config.get("problem") if isinstance(config, dict) else None
    if not isinstance(problem, dict) or problem.get("kind") != "python":
        return
    try:
        problem_from_config(dict(problem))
    except ProblemError as e:
        who = f"island {island_id}" if island_id is not None else "this island"
        raise InputError(f"{who} cannot join run {run!r}: {e}") from None


def _answered(cl: RunClient, run: str, endpoints: list[str], count: int, timeout: float) -> str:
    """The start line: the run and what its coordinator's status says (access control may
    keep an island's credentials from reading it: then the line says so, within 3 s)."""
    try:
        st = cl.status(timeout=min(timeout, 3.0))
        about = (
            f"{st.get('state')}, {st.get('algorithm')} on {st.get('problem')}, "
            f"{st.get('generations')} generations, {len(st.get('islands', []))} of "
            f"{st.get('expected')} islands joined"
        )
    except NoAnswer:
        about = "its status is not readable with these credentials"
    return (
        f"run {run!r}: the coordinator answered on {', '.join(endpoints)} ({about}); "
        f"starting {count} island{'s' if count > 1 else ''}"
    )


def _one(
    connect: list[str],
    run: str,
    island_id: str | None,
    mode: str,
    timeout: float,
    resume: bool,
    orphan_timeout: float,
    secret: bytes | None,
) -> str:
    """One island in this process; SIGINT/SIGTERM stop it cleanly. Returns its last line."""
    from archipel.island.process import IslandError, run_island

    with Interrupts() as ints:
        try:
            res = run_island(
                connect,
                run,
                island_id,
                mode,
                join_timeout=timeout,
                stop_event=ints.event,
                resume=resume,
                orphan_timeout=orphan_timeout,
                secret=secret,
            )
        except IslandError as e:
            click.echo(f"error: {e}", err=True)
            sys.exit(e.exit_code)
    return f"island {res.island}: {res.reason} at generation {res.gen}"
