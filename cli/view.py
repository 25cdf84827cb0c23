"""`archipel view`: a web page of a running run (live, read-only unless --control) or of a
recorded one (a run folder or its bus.mcap, with a time slider), served by archipel."""

from __future__ import annotations

import secrets
import signal
import threading
from pathlib import Path
from typing import TYPE_CHECKING

import click

from archipel.cli.errors import Command
from archipel.cli.options import (
    check_endpoints,
    connect_option,
    flag,
    mode_option,
    option,
    secret_file_option,
    zenoh_config_option,
)
from archipel.shared.bus import keys as bus_keys
from archipel.shared.bus.auth import load_secret, resolve_secret
from archipel.shared.bus.session import uses_tls
from archipel.shared.errors import InputError

if TYPE_CHECKING:
    from archipel.view.server import ViewServer


def log_path(source: Path) -> Path:
    """The bus log of a run folder, or ``source`` itself (a log file)."""
    if source.is_dir():
        logs = sorted(source.glob("bus*.mcap"))
        if (source / "bus.mcap").is_file():
            return source / "bus.mcap"
        if not logs:
            raise InputError(f"{source}: no bus.mcap in this folder")
        return logs[-1]
    if not source.is_file():
        raise InputError(f"{source}: no such file or folder")
    return source


@click.command(cls=Command, short_help="A live web view of a run, or of its recorded log.")
@click.argument("source", required=False, type=click.Path(path_type=Path))
@connect_option("View the live run of --run on this endpoint (the coordinator's or a router's).")
@option("--run", "run_name", metavar="NAME", help="With --connect: the run's name.")
@option("--host", default="127.0.0.1", help="Address to serve the page on.")
@option("--port", type=click.IntRange(0, 65535), default=8765, help="Port (0: any free one).")
@flag(
    "--control",
    help="Allow pause, resume and stop from the page, for callers holding the token printed "
    "at start (live runs only; needs the run secret).",
)
@option(
    "--interval",
    type=click.FloatRange(0.1, 60),
    default=1.0,
    help="Live: seconds between status queries.",
)
@option(
    "--timeout",
    type=click.FloatRange(0.1, 600),
    default=5.0,
    help="Live: seconds to wait for the coordinator's answer.",
)
@option(
    "--frames",
    type=click.IntRange(2, 5000),
    default=240,
    help="Replay: status snapshots taken over the log for the slider.",
)
@mode_option
@zenoh_config_option
@secret_file_option
def view(
    source: Path | None,
    connect: tuple[str, ...],
    run_name: str | None,
    host: str,
    port: int,
    control: bool,
    interval: float,
    timeout: float,
    frames: int,
    mode: str,
    secret_file: Path | None,
) -> None:
    """Serve a web page of a run: per island state, generation, evaluations/s, front size,
    feasible share, pc1/pc2, hypervolume and last migration; the migration graph and the
    events; the hypervolume over time; the merged front (parallel coordinates and a
    scatter matrix: click a member to select it) and, for UAV problems, the selected
    member's trajectories in 3-D and from above. A live page is updated by a server-sent
    event stream; a replayed one has a time slider and play at a chosen speed.

    Give either SOURCE (a run folder or a bus.mcap) or --connect and --run. JSON at
    /api/status (as `archipel ctl status --json`), /api/front and /api/state. Runs until
    Ctrl-C. Exit codes: 0 done, 2 bad input (no such file, port in use).

    \b
    Examples:
      archipel view results/run
      archipel view --connect tcp/127.0.0.1:7447 --run demo --secret-file demo.secret
      archipel view --connect tcp/127.0.0.1:7447 --run demo --control --port 0
    """
    from archipel.view.server import ViewServer

    if source is not None and (connect or run_name):
        raise InputError("give either SOURCE or --connect/--run, not both")
    if source is None:
        if not connect or not run_name:
            raise InputError("give SOURCE (a run folder or bus.mcap), or --connect and --run")
        check_endpoints(connect)
        bus_keys.check_name(run_name, "run name")
    if control and source is not None:
        raise InputError("--control: a recorded run cannot be steered")
    if source is not None:
        from archipel.view.replay import ReplaySource

        src = ReplaySource(log_path(source), frames)
    else:
        from archipel.view.live import LiveSource

        if control:  # steering is signed, as `ctl pause` is
            secret, _ = resolve_secret(secret_file, False, tls=uses_tls(list(connect)))
        else:
            secret, _ = load_secret(secret_file)
        src = LiveSource(
            list(connect), str(run_name), mode=mode, timeout=timeout, interval=interval,
            secret=secret,
        )  # fmt: skip
    token = secrets.token_urlsafe(18) if control else None
    server = ViewServer((host, port), src, token)
    src.start()
    url = server.url()
    click.echo(f"archipel view of {src.mode} run on {url}")
    if token is not None:
        click.echo(f"control token: {token}  (page with control: {url}?token={token})")
    serve(server)


def serve(server: ViewServer) -> None:
    """Serve until SIGINT or SIGTERM, then stop the server and its source."""
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    threading.Thread(target=server.serve_forever, name="view-http", daemon=True).start()
    stop.wait()
    server.shutdown()
    server.source.close()
    server.server_close()
