"""`archipel coordinator`: a run's coordinator alone; islands come from elsewhere."""

from __future__ import annotations

import logging
import sys
from contextlib import ExitStack
from pathlib import Path
from typing import Any

import click
from click.core import ParameterSource

from archipel.cli.errors import EXIT_INTERRUPTED, Command, disk_losses
from archipel.cli.options import (
    insecure_option,
    mode_option,
    option,
    secret_file_option,
    verbose_option,
    zenoh_config_option,
)
from archipel.cli.run_notes import run_notes
from archipel.cli.run_options import run_options
from archipel.coordinator.options import REJOIN_WAIT_S
from archipel.coordinator.out_claim import claim_run_folder, log_rate_note
from archipel.coordinator.progress import Progress
from archipel.coordinator.run_setup import build_run
from archipel.coordinator.serve import (
    Resumed,
    check_endpoints,
    new_coordinator,
    resume_coordinator,
    serve_run,
)
from archipel.shared.bus.auth import resolve_secret
from archipel.shared.bus.session import uses_tls
from archipel.shared.errors import InputError
from archipel.shared.interrupts import Interrupts


@click.command(cls=Command, short_help="A run's coordinator; islands join from elsewhere.")
@run_options
@option(
    "--run",
    "run_name",
    metavar="NAME",
    default=None,
    help="Run name on the bus ([A-Za-z0-9_.-]+); islands and ctl name it. Required, "
    "except with --resume (the recorded one).",
)
@option(
    "--listen",
    metavar="ENDPOINT",
    multiple=True,
    help="Listen here for islands, e.g. tcp/0.0.0.0:7447 (repeatable).",
)
@option(
    "--connect",
    metavar="ENDPOINT",
    multiple=True,
    help="Connect to a zenoh router (or peer) here (repeatable).",
)
@mode_option
@zenoh_config_option
@secret_file_option
@insecure_option
@option(
    "--islands",
    type=click.IntRange(1, 100_000),
    default=None,
    show_default="start at once",
    help="Wait for this many islands before the run starts (islands that join first wait "
    "paused); without it the run starts at once and islands may join at any time.",
)
@option(
    "--resume",
    "resume_path",
    metavar="FILE",
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    default=None,
    help="Continue the run recorded in this bus log (a killed coordinator's <out>/bus.mcap): "
    "configuration, scenario, run name, merged archive, checkpoints, histories and events "
    "come from it. Records into a new log (<out>/bus.<n>.mcap when bus.mcap exists); --out "
    "defaults to FILE's folder.",
)
@option(
    "--rejoin-wait",
    type=click.FloatRange(0, 3600),
    default=REJOIN_WAIT_S,
    help="With --resume: seconds to wait for the islands the log shows running to come "
    "back before counting them as lost.",
)
@option(
    "--connect-timeout",
    type=click.FloatRange(0, 3600),
    default=10.0,
    help="Without --listen: seconds to wait for a router or peer on --connect before giving "
    "up with exit code 3 (0: wait as long as it takes).",
)
@verbose_option
@click.pass_context
def coordinator(
    ctx: click.Context,
    listen: tuple[str, ...],
    connect: tuple[str, ...],
    mode: str,
    islands: int | None,
    resume_path: Path | None,
    rejoin_wait: float,
    connect_timeout: float,
    force: bool,
    secret_file: Path | None,
    insecure: bool,
    verbose: int,
    **kw: Any,
) -> None:
    """Coordinate run --run NAME on SCENARIO (a built-in name or a TOML file; or a built-in
    --problem, or your own --problem MODULE:ATTR, importable on every island host) for
    islands started elsewhere (`archipel island --connect ENDPOINT --run NAME`).

    Serves the run configuration, hands out island ids, assigns the topology over the
    islands present, merges their fronts, takes `archipel ctl` commands and stops on the
    first rule that fires; the run also ends when every island that joined has gone. Writes
    the same result folder as `archipel run`.

    With --resume FILE (no SCENARIO needed) it continues a run whose coordinator died: the
    islands still running reconnect, islands that do not come back within --rejoin-wait
    are counted as lost (restart one with `archipel island --resume --id ID`), and a run
    the log shows terminated gets its result folder written (unless there is one). Options
    that define the run must agree with the log; stopping rules and --islands given replace
    the recorded ones.

    It refuses to start while a coordinator of the same --run is live on the bus (also
    with --resume), and while another run writes to --out; --out must be writable with room
    for the results and the log, and not hold a finished run unless --force.

    Every message is authenticated with the run secret (--secret-file, created when
    missing, or ARCHIPEL_SECRET); a plain (non-TLS) run without one is refused unless
    --insecure.

    Exit codes: 0 done, 2 bad input (a live coordinator of the run, --out included), 3
    nothing answered on --connect (within --connect-timeout, without --listen), 5 the
    results could not be written to --out (they are in the fallback folder named), 6 the
    log is incomplete, 130 interrupted (the results so far are written).

    \b
    Examples:
      archipel coordinator paper --run r1 --listen tcp/0.0.0.0:7447 --islands 8
      archipel coordinator paper --run r1 --mode client --connect tcp/router:7447
      archipel coordinator --resume results/r1/bus.mcap --listen tcp/0.0.0.0:7447
    """
    logging.basicConfig(
        level=[logging.WARNING, logging.INFO, logging.DEBUG][min(verbose, 2)],
        format="%(name)s: %(levelname)s %(message)s",
    )
    check_endpoints(list(listen), list(connect))
    secret, note = resolve_secret(
        secret_file, insecure, tls=uses_tls([*listen, *connect]), create=True
    )
    if note:
        click.echo(f"note: {note}", err=True)
    endpoints: dict[str, Any] = {"listen": list(listen), "connect": list(connect)}
    resumed_from: list[str] = []
    said: list[str] = []  # what to say once the bus shows no other coordinator of the run
    with ExitStack() as held:
        if resume_path is not None:
            given = {
                p.name
                for p in ctx.command.params
                if p.name
                and ctx.get_parameter_source(p.name) not in (None, ParameterSource.DEFAULT)
            }
            resumed = resume_coordinator(
                resume_path,
                kw,
                given,
                islands=islands,
                rejoin_wait=rejoin_wait,
                mode=mode,
                secret=secret,
                **endpoints,
            )
            lock = claim_run_folder(resumed.setup, resumed.islands, force=True, resuming=True)
            held.enter_context(lock)
            if _report_terminated(resumed):
                return
            said = [*(f"note: {n}" for n in resumed.notes), resumed.description]
            setup, coord, resumed_from = resumed.setup, resumed.coord, resumed.logs
        else:
            if kw["run_name"] is None:
                raise InputError("--run NAME is required (the islands and ctl use it)")
            setup = build_run(islands or 1, kw)
            held.enter_context(claim_run_folder(setup, islands or 1, force=force))
            if (warning := log_rate_note(setup, islands or 1)) is not None:
                click.echo(f"warning: {warning}", err=True)
            coord = new_coordinator(setup, mode=mode, islands=islands, secret=secret, **endpoints)
        if not kw["quiet"]:
            said.append(f"coordinator of run {setup.run!r} on {', '.join((*listen, *connect))}")
        try:
            served = serve_run(
                setup,
                coord,
                connect_timeout=connect_timeout,
                resumed_from=resumed_from,
                on_open=lambda: click.echo("\n".join(said), err=True) if said else None,
                progress=Progress(kw["quiet"]),
                interrupts=Interrupts(),
                **endpoints,
            )
        except KeyboardInterrupt:
            sys.exit(EXIT_INTERRUPTED)
    click.echo((served.out / "summary.txt").read_text())
    click.echo(f"stopped by {served.stop_reason}; results in {served.out}/")
    for note in run_notes(served.summary, setup.record, coord.now_s()):
        click.echo(note)
    lost = disk_losses(served.write_error, served.out, served.summary.get("recorder"))
    if served.interrupted:
        sys.exit(EXIT_INTERRUPTED)
    if lost:
        sys.exit(lost)


def _report_terminated(resumed: Resumed) -> bool:
    """For a run the log shows terminated, say what the log held, write its result folder
    (unless there is one) and say so. True when there is nothing left to serve."""
    setup, coord = resumed.setup, resumed.coord
    if not coord.done:
        return False
    for note in resumed.notes:
        click.echo(f"note: {note}", err=True)
    click.echo(resumed.description, err=True)
    said = f"the run had already terminated ({coord.stop_reason})"
    if resumed.results_exist():
        click.echo(f"{said}; its results are in {setup.out}/ (--out DIR writes them again)")
    else:
        click.echo(f"{said}; writing its results", err=True)
        written = resumed.write_results()
        click.echo((written.out / "summary.txt").read_text())
        click.echo(f"stopped by {coord.stop_reason}; results in {written.out}/")
        lost = disk_losses(written.error, written.out, None)
        if lost:
            sys.exit(lost)
    return True
