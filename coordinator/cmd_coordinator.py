"""`archipel coordinator`: a run's coordinator alone; islands come from elsewhere."""

from __future__ import annotations

import logging
import sys
from typing import Any

import click

from coordinator.bus_options import mode_option, zenoh_config_option
from coordinator.errors import InputError
from coordinator.run_folder import write_run_folder
from coordinator.run_options import (
    Interrupts,
    Progress,
    build_run,
    coordinator_options,
    log_summary,
    run_options,
    run_summary,
    zenoh_error,
)
from coordinator.service import Coordinator


@click.command(short_help="A run's coordinator; islands join from elsewhere.")
@run_options
@click.option(
    "--listen",
    metavar="ENDPOINT",
    multiple=True,
    help="Listen here for islands, e.g. tcp/0.0.0.0:7447 (repeatable).",
)
@click.option(
    "--connect",
    metavar="ENDPOINT",
    multiple=True,
    help="Connect to a zenoh router (or peer) here (repeatable).",
)
@mode_option
@zenoh_config_option
@click.option(
    "--islands",
    type=click.IntRange(1, 100_000),
    default=None,
    help="Wait for this many islands before the run starts (islands that join first wait "
    "paused); without it the run starts at once and islands may join at any time.",
)
@click.option("--verbose", "-v", count=True, help="Log more (-v info, -vv debug).")
def coordinator(
    listen: tuple[str, ...],
    connect: tuple[str, ...],
    mode: str,
    islands: int | None,
    verbose: int,
    **kw: Any,
) -> None:
    """Coordinate run --run NAME on SCENARIO (or a built-in --problem) for islands started
    elsewhere (`archipel island --connect ENDPOINT --run NAME`).

    Serves the run configuration, hands out island ids, assigns the topology over the
    islands present, merges their fronts, takes `archipel ctl` commands and stops on the
    first rule that fires; the run also ends when every island that joined has gone. Writes
    the same result folder as `archipel run`.

    Exit codes: 0 done, 2 bad input, 130 interrupted (the results so far are written).
    """
    logging.basicConfig(
        level=[logging.WARNING, logging.INFO, logging.DEBUG][min(verbose, 2)],
        format="%(name)s: %(levelname)s %(message)s",
    )
    if not listen and not connect:
        raise InputError("give --listen ENDPOINT and/or --connect ENDPOINT")
    for e in (*listen, *connect):
        if "/" not in e:
            raise InputError(f"endpoint {e!r} is not of the form tcp/HOST:PORT")
    if kw["run_name"] is None:
        raise InputError("--run NAME is required (the islands and ctl use it)")
    setup = build_run(islands or 1, kw)
    opts = coordinator_options(
        setup, listen=list(listen), connect=list(connect), mode=mode, expected=islands
    )
    try:
        coord = Coordinator(opts)
    except ValueError as e:
        raise InputError(str(e)) from None
    progress = Progress(kw["quiet"])
    ints = Interrupts()
    interrupted = False

    def on_tick(c: Coordinator) -> None:
        nonlocal interrupted
        if ints.requested and c.stop_reason is None:
            interrupted = True
            c.stop(f"interrupted: {ints.requested}")
        progress(c)

    if not kw["quiet"]:
        where = ", ".join((*listen, *connect))
        click.echo(f"coordinator of run {setup.run!r} on {where}", err=True)
    try:
        with ints:
            try:
                coord.open()
            except Exception as e:  # a listener that cannot bind, an unreachable router
                raise InputError(f"cannot open the zenoh session: {zenoh_error(e)}") from None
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
            summary = write_run_folder(setup.out, coord, summary, title=setup.title)
    except KeyboardInterrupt:
        sys.exit(130)
    finally:
        coord.close()
    click.echo((setup.out / "summary.txt").read_text())
    click.echo(f"stopped by {coord.stop_reason}; results in {setup.out}/")
    if interrupted:
        sys.exit(130)
