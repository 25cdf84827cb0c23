"""`archipel run`: the embedded default -- a coordinator and N island processes here."""

from __future__ import annotations

import logging
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click

from archipel.cli.errors import EXIT_INTERRUPTED, Command, disk_losses
from archipel.cli.foxglove_export import write_foxglove
from archipel.cli.options import flag, option, verbose_option, zenoh_config_option
from archipel.cli.run_notes import run_notes
from archipel.cli.run_options import run_options
from archipel.coordinator.out_claim import claim_run_folder, log_rate_note
from archipel.coordinator.progress import Progress
from archipel.coordinator.run_setup import build_run
from archipel.local import run_local
from archipel.shared.bus.auth import load_secret, new_secret
from archipel.shared.bus.session import free_tcp_port, local_endpoint
from archipel.shared.errors import InputError
from archipel.shared.interrupts import Interrupts
from archipel.shared.problems.capacity import check_cores, check_memory

if TYPE_CHECKING:
    from archipel.view.server import ViewServer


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
@flag(
    "--ignore-limits",
    help="Start the islands even when their expected memory exceeds two thirds of what "
    "this machine has available, or they are more than 8 a core.",
)
@option(
    "--listen",
    metavar="ENDPOINT",
    default=None,
    show_default="tcp/127.0.0.1:<free port>",
    help="The coordinator's zenoh listener.",
)
@option(
    "--secret-file",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    show_default="$ARCHIPEL_SECRET, else a fresh one kept in memory",
    help="Authenticate the run's messages with the secret in this file (created, mode "
    "0600, when missing), so `archipel ctl --secret-file` can steer the run.",
)
@flag(
    "--view",
    "with_view",
    help="Also serve `archipel view` of the run (read-only) while it runs; see --view-port.",
)
@option(
    "--view-port",
    type=click.IntRange(0, 65535),
    default=8765,
    help="With --view: the page's port on 127.0.0.1 (0: any free one).",
)
@flag(
    "--foxglove",
    help="Also write foxglove.mcap beside bus.mcap when the run ends (as `archipel replay "
    "--export-foxglove` does; needs the foxglove extra).",
)
@zenoh_config_option
@verbose_option
def run(
    islands: int,
    respawn: bool,
    ignore_limits: bool,
    listen: str | None,
    force: bool,
    secret_file: Path | None,
    with_view: bool,
    view_port: int,
    foxglove: bool,
    verbose: int,
    **kw: Any,
) -> None:
    """Optimise SCENARIO (a built-in name or a TOML file; or a built-in --problem, or your
    own --problem MODULE:ATTR, docs/problems.md) on N island processes of this machine.

    A coordinator (this process) listens on loopback (zenoh peer mode, no multicast
    scouting) and starts N island processes with `spawn`. Each island evolves its own
    population (--population, --generations each), sends elites to its neighbours every
    --migration-interval generations and its front to the coordinator, which merges them
    into one archive and stops the run on the first rule that fires (generations per
    island, --max-evaluations, --wall-time, --hv-window).

    Writes to --out the files `solve` writes, for the merged front (front.csv/json,
    best.json, history.csv/json, summary.json/txt, pictures), plus islands/<id>/history.*
    and front.*, archive.csv/json, events.json and hypervolume.png.

    --out must be writable with room for the results and the log (estimated from the run's
    size), not in use by another run, and not hold a finished run unless --force.

    Exit codes: 0 done, 1 the islands could not run, 2 bad input (--out included), 5 the
    results could not be written to --out (they are in the fallback folder named), 6 the
    log is incomplete (the disk filled up, say), 130 interrupted (the results gathered so
    far are written).

    \b
    Examples:
      archipel run paper --islands 4 --generations 500 --out results/paper4
      archipel run contested --islands 2 --migration-mode sync --seed 3
      archipel run --problem dtlz2 --objectives 3 --islands 3 --no-record
      archipel run --problem mymodule:MyProblem --problem-arg size=10 --islands 4
    """
    logging.basicConfig(
        level=[logging.WARNING, logging.INFO, logging.DEBUG][min(verbose, 2)],
        format="%(name)s: %(levelname)s %(message)s",
    )
    check_cores(islands, ignore=ignore_limits)
    setup = build_run(islands, kw)
    if foxglove:
        from archipel.view.foxglove import require_sdk

        if setup.record is None:
            raise InputError("--foxglove needs the bus log: drop --no-record")
        require_sdk()
    secret, created = load_secret(secret_file, create=True)  # None: run_local makes one
    if created:
        click.echo(f"note: created the run secret in {secret_file} (mode 0600)", err=True)
    check_memory(
        setup.spec,
        setup.config.population,
        from_option=kw["population"] is not None,
        islands=islands,
        ignore=ignore_limits,
    )
    page = None
    if with_view:  # the view needs the endpoint and the secret before the run makes them
        listen = listen or local_endpoint(free_tcp_port())
        secret = secret if secret is not None else new_secret()
        page = start_view(listen, setup.run, secret, view_port)
    with claim_run_folder(setup, islands, force=force):
        if (warning := log_rate_note(setup, islands)) is not None:
            click.echo(f"warning: {warning}", err=True)
        try:
            outcome = run_local(
                setup,
                islands,
                respawn=respawn,
                listen=listen,
                island_log_level=logging.WARNING - 10 * min(verbose, 1),
                progress=Progress(kw["quiet"]),
                interrupts=Interrupts(),
                secret=secret,
            )
        except KeyboardInterrupt:  # a third Ctrl-C while writing: the folder may be partial
            sys.exit(EXIT_INTERRUPTED)
        finally:
            if page is not None:
                page.shutdown()
                page.source.close()
                page.server_close()
    summary = outcome.summary
    click.echo((outcome.out / "summary.txt").read_text())
    click.echo(
        f"{islands} islands, {summary['generations_done']} generations, "
        f"{summary['evaluations']} evaluations in {outcome.elapsed_s:.1f} s; "
        f"stopped by {outcome.stop_reason}; results in {outcome.out}/"
    )
    for note in run_notes(summary, setup.record, outcome.elapsed_s):
        click.echo(note)
    if foxglove and setup.record is not None:
        write_foxglove(setup.record, outcome.out / "foxglove.mcap", overwrite=True)
    lost = disk_losses(outcome.write_error, outcome.out, summary.get("recorder"))
    if outcome.interrupted:
        click.echo("interrupted: the results above are those gathered so far", err=True)
        sys.exit(EXIT_INTERRUPTED)
    if lost:
        sys.exit(lost)


def start_view(listen: str, run_name: str, secret: bytes, port: int) -> ViewServer:
    """Serve the live view of this run on 127.0.0.1:``port`` from a thread; the server."""
    import threading

    from archipel.view.live import LiveSource
    from archipel.view.server import ViewServer

    server = ViewServer(("127.0.0.1", port), LiveSource([listen], run_name, secret=secret), None)
    server.source.start()
    threading.Thread(target=server.serve_forever, name="view-http", daemon=True).start()
    click.echo(f"archipel view of run {run_name!r} on {server.url()}", err=True)
    return server
