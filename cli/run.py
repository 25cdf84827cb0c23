"""`archipel run`: the embedded default -- a coordinator and N island processes here."""

from __future__ import annotations

import logging
import socket
import sys
from typing import Any

import click

from archipel.cli.errors import EXIT_INTERRUPTED, Command
from archipel.cli.options import flag, option, verbose_option, zenoh_config_option
from archipel.cli.run_options import run_options
from archipel.coordinator.node import Coordinator
from archipel.coordinator.progress import Progress
from archipel.coordinator.run_folder import write_run_folder
from archipel.coordinator.run_setup import build_run, coordinator_options, log_summary, run_summary
from archipel.island.launcher import Launcher
from archipel.shared.bus.session import free_tcp_port, local_endpoint, zenoh_error
from archipel.shared.errors import ArchipelError, InputError
from archipel.shared.interrupts import Interrupts

log = logging.getLogger("archipel.run")


@click.command(cls=Command, short_help="Run N island processes and a coordinator on this machine.")
@run_options
@option(
    "--run",
    "run_name",
    metavar="NAME",
    default=None,
    show_default="<problem>-s<seed>",
    help="Run name on the bus ([A-Za-z0-9_.-]+).",
)
@option(
    "--islands",
    type=click.IntRange(1, 256),
    default=2,
    help="Island processes to start on this machine.",
)
@flag("--respawn", help="Restart a dead island from its last checkpoint (<= 3 times).")
@option(
    "--listen",
    metavar="ENDPOINT",
    default=None,
    show_default="tcp/127.0.0.1:<free port>",
    help="The coordinator's zenoh listener.",
)
@zenoh_config_option
@verbose_option
def run(islands: int, respawn: bool, listen: str | None, verbose: int, **kw: Any) -> None:
    """Optimise SCENARIO (a built-in name or a TOML file; or a built-in --problem) on N
    island processes of this machine.

    A coordinator (this process) listens on loopback (zenoh peer mode, no multicast
    scouting) and starts N island processes with `spawn`. Each island evolves its own
    population (--population, --generations each), sends elites to its neighbours every
    --migration-interval generations and its front to the coordinator, which merges them
    into one archive and stops the run on the first rule that fires (generations per
    island, --max-evaluations, --wall-time, --hv-window).

    Writes to --out the files `solve` writes, for the merged front (front.csv/json,
    best.json, history.csv/json, summary.json/txt, pictures), plus islands/<id>/history.*
    and front.*, archive.csv/json, events.json and hypervolume.png.

    Exit codes: 0 done, 1 the islands could not run, 2 bad input, 130 interrupted (the
    results gathered so far are written).

    \b
    Examples:
      archipel run paper --islands 4 --generations 500 --out results/paper4
      archipel run contested --islands 2 --migration-mode sync --seed 3
      archipel run --problem dtlz2 --objectives 3 --islands 3 --no-record
    """
    logging.basicConfig(
        level=[logging.WARNING, logging.INFO, logging.DEBUG][min(verbose, 2)],
        format="%(name)s: %(levelname)s %(message)s",
    )
    setup = build_run(islands, kw)
    if listen is None:
        listen = local_endpoint(free_tcp_port())
    elif "/" not in listen:
        raise InputError(f"--listen: {listen!r} is not of the form tcp/HOST:PORT")
    ids = tuple(str(i) for i in range(islands))
    launcher = Launcher(listen, setup.run, log_level=logging.WARNING - 10 * min(verbose, 1))

    def respawn_island(island: str) -> bool:
        if not (respawn and launcher.respawn(island)):
            return False
        coord.record(island).pid = launcher.pid(island)
        return True

    opts = coordinator_options(setup, listen=[listen], expected=islands, reserved_ids=ids)
    try:
        coord = Coordinator(opts, on_failed=respawn_island)
    except ValueError as e:
        raise InputError(str(e)) from None
    progress = Progress(kw["quiet"])
    ints = Interrupts()
    interrupted = False
    failed_to_start: dict[str, int | None] = {}

    def on_tick(c: Coordinator) -> None:
        nonlocal interrupted
        if ints.requested and c.stop_reason is None:
            interrupted = True
            c.stop(f"interrupted: {ints.requested}")
        if c.stop_reason is None and not c.started:
            # an island that died before joining would keep the others waiting forever
            dead = {i: x for i, x in launcher.exited().items() if not c.islands[i].joined_at}
            if dead:
                failed_to_start.update(dead)
                c.stop(f"islands: island {', '.join(dead)} exited before joining")
        # every process gone, and no verdict or respawn pending (a killed island is
        # respawned even after the others finished)
        pending = any(
            r.gone_at is not None or r.state == "respawning" or (r.alive and not r.final)
            for r in c.islands.values()
        )  # (alive: its token not withdrawn yet, so no verdict yet either)
        if c.stop_reason is None and not launcher.running() and not pending:
            c.stop("islands: every island process exited")
        progress(c)

    try:
        coord.open()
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
                    coord.serve(on_tick)
                except KeyboardInterrupt:  # a second Ctrl-C: stop waiting for final fronts
                    interrupted = True
            finally:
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
            summary = write_run_folder(setup.out, coord, summary, title=setup.title)
    except KeyboardInterrupt:  # a third Ctrl-C while writing: the folder may be partial
        sys.exit(EXIT_INTERRUPTED)
    finally:
        coord.close()
    click.echo((setup.out / "summary.txt").read_text())
    click.echo(
        f"{len(ids)} islands, {summary['generations_done']} generations, "
        f"{summary['evaluations']} evaluations in {coord.now_s():.1f} s; "
        f"stopped by {coord.stop_reason}; results in {setup.out}/"
    )
    if interrupted:
        click.echo("interrupted: the results above are those gathered so far", err=True)
        sys.exit(EXIT_INTERRUPTED)
