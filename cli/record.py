"""`archipel record`: record a run's bus into an MCAP file, standalone
(:func:`shared.log.standalone.record_run`), then print the counts."""

from __future__ import annotations

import sys
from pathlib import Path

import click

from archipel.cli.errors import EXIT_LOG_INCOMPLETE, Command
from archipel.cli.options import flag, mode_option, option, quiet_option, zenoh_config_option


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
@flag(
    "--foxglove",
    help="Also write OUTPUT's Foxglove export beside it (r1.mcap: r1.foxglove.mcap) when the "
    "recording ends (as `archipel replay --export-foxglove`; needs the foxglove extra).",
)
@flag("--force", help="Overwrite the output file (and the Foxglove one) if it exists.")
@quiet_option()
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
    foxglove: bool,
    force: bool,
    quiet: bool,
) -> None:
    """Record run NAME's bus (archipel/NAME/**) into an MCAP file until SIGINT/SIGTERM or
    --duration, then finish the file and print the counts. Read it with `archipel replay`.

    Exit codes: 0 done, 2 bad input, 3 nothing answered on --connect within --timeout, 6
    the log is incomplete (writing the file failed, the disk filled up say; it is readable
    up to there).

    \b
    Examples:
      archipel record --connect tcp/127.0.0.1:7447 --run r1 -o r1.mcap
      archipel record --mode client --connect tcp/router:7447 --run r1 -o r1.mcap --duration 60
    """
    from archipel.shared.log.recorder import RecorderStats
    from archipel.shared.log.standalone import RecordOptions, record_run

    def say(line: str) -> None:
        if not quiet:
            click.echo(line, err=True)

    def progress(st: RecorderStats) -> None:
        say(
            f"recording {run_name}: {st.messages} messages, {_human(st.bytes)}, "
            f"{len(st.channels)} keys, {st.dropped} dropped"
        )

    if foxglove:
        from archipel.view.foxglove import require_sdk

        require_sdk()
    opts = RecordOptions(
        connect=connect,
        listen=listen,
        mode=mode,
        connect_timeout=connect_timeout,
        ask_config=ask_config,
        chunk_size=chunk_size,
        flush_interval=flush_interval,
        force=force,
    )
    final = record_run(run_name, output, opts, duration, say, progress)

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
        click.echo(
            f"error: the log {output} is incomplete: recording stopped after {final.messages} "
            f"messages ({final.error}); it is readable up to there",
            err=True,
        )
    if foxglove and final.messages:
        from archipel.cli.foxglove_export import write_foxglove

        write_foxglove(output, output.with_suffix(".foxglove.mcap"), overwrite=force)
    if final.error:
        sys.exit(EXIT_LOG_INCOMPLETE)
