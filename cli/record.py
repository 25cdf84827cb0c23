"""`archipel record`: record a run's bus into an MCAP file, standalone.

Opens its own zenoh session (peer or client mode, multicast scouting off) connected to the
run's endpoint, records ``archipel/<run>/**`` and the run's liveliness tokens with
:class:`shared.log.recorder.Recorder` until SIGINT/SIGTERM or ``--duration``, then finishes
the file (summary and footer) and prints the counts. It also asks the coordinator's
``config`` queryable once, so the file carries the run configuration and scenario when a
coordinator is up (queries are not pub/sub, so the recorder would not see them otherwise).
"""

from __future__ import annotations

import contextlib
import logging
import sys
from pathlib import Path

import click

from archipel.cli.errors import EXIT_FAILED, Command
from archipel.cli.options import flag, mode_option, option, zenoh_config_option
from archipel.shared.bus.session import wait_connected, zenoh_error
from archipel.shared.errors import InputError, Unreachable

log = logging.getLogger("archipel.record")


def _human(n: float) -> str:
    for unit in ("B", "KB", "MB", "GB"):
        if abs(n) < 1000 or unit == "GB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1000
    return f"{n:.1f} GB"  # pragma: no cover


@click.command(cls=Command, short_help="Record a run's bus into an MCAP file.")
@option(
    "--connect",
    metavar="ENDPOINT",
    multiple=True,
    help="Endpoint of the run (the coordinator's listener, or a zenoh router in client "
    "mode), e.g. tcp/127.0.0.1:7447. Repeatable.",
)
@option(
    "--listen",
    metavar="ENDPOINT",
    multiple=True,
    help="Also listen on this endpoint (peer mode), so publishers can connect here.",
)
@option("--run", "run_name", metavar="NAME", required=True, help="The run to record.")
@option(
    "-o",
    "--output",
    type=click.Path(dir_okay=False, path_type=Path),
    required=True,
    help="The MCAP file to write.",
)
@option(
    "--duration",
    type=click.FloatRange(0, min_open=True),
    default=None,
    show_default="until SIGINT/SIGTERM",
    help="Stop after this many seconds.",
)
@mode_option
@zenoh_config_option
@option(
    "--timeout",
    "connect_timeout",
    type=click.FloatRange(0.1, 600),
    default=5.0,
    help="Seconds to wait for the endpoint to answer before giving up.",
)
@option(
    "--config/--no-config",
    "ask_config",
    default=True,
    help="Ask the coordinator for the run configuration and store it in the file.",
)
@option(
    "--chunk-size",
    type=click.IntRange(1024, 64 << 20),
    default=128 * 1024,
    help="Uncompressed bytes per MCAP chunk.",
)
@option(
    "--flush-interval",
    type=click.FloatRange(0.05, 60),
    default=1.0,
    help="Seconds between forced chunk flushes (the most a killed recorder loses).",
)
@flag("--force", help="Overwrite the output file if it exists.")
@flag("--quiet", "-q", help="No progress lines.")
def record(
    connect: tuple[str, ...],
    listen: tuple[str, ...],
    run_name: str,
    output: Path,
    duration: float | None,
    mode: str,
    connect_timeout: float,
    ask_config: bool,
    chunk_size: int,
    flush_interval: float,
    force: bool,
    quiet: bool,
) -> None:
    """Record run NAME's bus (archipel/NAME/**) into an MCAP file until SIGINT/SIGTERM or
    --duration, then finish the file and print the counts. Read it with `archipel replay`.

    Exit codes: 0 done, 1 writing the file failed, 2 bad input, 3 nothing answered on
    --connect within --timeout.

    \b
    Examples:
      archipel record --connect tcp/127.0.0.1:7447 --run r1 -o r1.mcap
      archipel record --mode client --connect tcp/router:7447 --run r1 -o r1.mcap --duration 60
    """
    from archipel.shared.bus import keys as bus_keys

    try:
        run = bus_keys.check_name(run_name, "run name")
    except ValueError as e:
        raise InputError(str(e)) from None
    if not connect and not listen:
        raise InputError("give --connect ENDPOINT (or --listen ENDPOINT)")
    if mode == "client" and listen:
        raise InputError("--listen needs --mode peer (a zenoh client does not listen)")
    if output.exists() and not force:
        raise InputError(f"{output}: exists (pass --force to overwrite)")
    if not output.parent.is_dir():
        raise InputError(f"{output.parent}: no such folder")

    import zenoh

    from archipel.shared.bus.session import close_session, make_config, open_session, query
    from archipel.shared.log.recorder import Recorder, RecorderStats, stop_on_signals

    def progress(st: RecorderStats) -> None:
        if not quiet:
            click.echo(
                f"recording {run}: {st.messages} messages, {_human(st.bytes)}, "
                f"{len(st.channels)} keys, {st.dropped} dropped",
                err=True,
            )

    where = ", ".join(connect or listen)
    with stop_on_signals() as stop:
        try:
            cfg = make_config(mode, listen=listen, connect=connect, multicast=False)
            if connect and mode == "client":  # retry the router until the timeout, then fail
                cfg.insert_json5("connect/timeout_ms", str(int(connect_timeout * 1000)))
            session = open_session(cfg)
        except ValueError as e:
            raise InputError(str(e)) from None
        except zenoh.ZError as e:  # a bad endpoint; client mode: no router answered in time
            why = zenoh_error(e)
            bad = Unreachable if "Unable to connect" in why else InputError
            raise bad(f"cannot open a zenoh session on {where}: {why}") from None
        try:
            if connect and not wait_connected(session, connect_timeout):
                raise Unreachable(
                    f"nothing answered on {where} within {connect_timeout:g} s "
                    "(is the run up? is the endpoint right?)"
                )
            try:
                rec = Recorder(
                    session,
                    run,
                    output,
                    overwrite=force,
                    chunk_size=chunk_size,
                    flush_interval=flush_interval,
                )
            except OSError as e:
                raise InputError(f"{output}: {e.strerror or e}") from None
            if not quiet:
                click.echo(f"recording run {run} from {where} into {output}", err=True)
            if ask_config and not stop.is_set():
                try:
                    replies = query(
                        session, bus_keys.config(run), expect=("config", "checkpoint"), timeout=2.0
                    )
                except Exception as e:  # a bad reply must not stop the recording
                    replies = []
                    log.debug("config query failed: %s", e)
                body = next((m.body for m in replies if m.kind == "config"), None)
                if body is not None:
                    rec.add_config(body.get("config"), body.get("scenario"))
                if not quiet:
                    click.echo(
                        "run configuration stored"
                        if body is not None
                        else "no coordinator answered the config query; recording without it",
                        err=True,
                    )
            final = rec.run_until(stop, duration, progress, progress_every=5.0)
        finally:
            with contextlib.suppress(Exception):
                close_session(session)

    rows = sorted(final.channels.items())
    width = max((len(k) for k, _ in rows), default=3)
    click.echo(f"{output}: {final.messages} messages, {_human(final.bytes)} of payload")
    for key, (n, b) in rows:
        click.echo(f"  {key.ljust(width)}  {n:>9}  {_human(b):>9}")
    size = output.stat().st_size if output.exists() else 0
    click.echo(
        f"keys {len(rows)}, dropped {final.dropped}, file {_human(size)}, {final.elapsed_s:.1f} s"
    )
    if final.error:
        click.echo(f"error: writing {output} failed: {final.error}", err=True)
        sys.exit(EXIT_FAILED)
