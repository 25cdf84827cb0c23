"""`archipel router`: a Zenoh router in this Python process, until SIGINT/SIGTERM.

The same thing as ``zenohd`` for archipel's needs (routing, liveliness, queries), with the
cluster settings of :data:`shared.bus.session.CLUSTER` (2 s lease, timestamping, quick
reconnection to the routers it connects to) and nothing to install. It imports neither the
optimiser nor numpy, so a restarted router is back in a fraction of a second.
"""

from __future__ import annotations

import json
import os
import signal
import sys
import threading
from types import FrameType
from typing import Any

import click

from archipel.cli.errors import Command
from archipel.cli.options import option, zenoh_config_option
from archipel.shared.bus.session import zenoh_error
from archipel.shared.errors import InputError

DEFAULT_LISTEN = "tcp/0.0.0.0:7447"
# zenoh's receive runtime has 2 threads. A router forwards from the receive task of the
# sender's link, so each sender whose publication waits on the full queue of a host that
# stopped reading holds one; with none spare, nothing else is read or closed (not even the
# dead link) and the live nodes' leases expire too (zenoh issue #1876).
RX_THREADS = 8
RUNTIME_ENV = "ZENOH_RUNTIME"


def _transport_event(event: Any) -> None:
    """Print one line per node that connects or leaves (with --verbose)."""
    try:
        import zenoh

        t = event.transport
        what = "connected" if event.kind == zenoh.SampleKind.PUT else "left"
        click.echo(f"router: {t.whatami} {t.zid} {what}", err=True)
    except Exception as e:  # never raise into zenoh
        click.echo(f"router: transport event: {e}", err=True)


def _for_router(cfg: Any, key: str) -> list[str]:
    """The endpoints at ``key`` (zenoh's defaults are per mode: the router's)."""
    value = json.loads(cfg.get_json(key))
    return list(value.get("router") or [] if isinstance(value, dict) else value or [])


@click.command(
    cls=Command, short_help="A Zenoh router (what islands on other machines connect to)."
)
@option(
    "--listen",
    metavar="ENDPOINT",
    multiple=True,
    show_default=f"{DEFAULT_LISTEN}, or the --zenoh-config file's",
    help="Listen here (repeatable).",
)
@option(
    "--connect",
    metavar="ENDPOINT",
    multiple=True,
    help="Another router to mesh with (repeatable); retried until it answers, and "
    "again whenever the link drops.",
)
@option(
    "--multicast/--no-multicast",
    default=False,
    help="Multicast scouting (find routers and peers on the LAN by themselves); with "
    "--zenoh-config, the file decides.",
)
@option(
    "--lease-ms",
    type=click.IntRange(100, 600_000),
    default=None,
    show_default="2000",
    help="Link lease: a silent node is declared gone after this long.",
)
@option(
    "--rx-threads",
    type=click.IntRange(2, 512),
    default=None,
    show_default=str(RX_THREADS),
    help="Zenoh receive threads: spare ones keep the router "
    "serving live nodes while a link to a host that stopped reading blocks others; give "
    "about one per island behind this router on large runs. Not with the "
    f"{RUNTIME_ENV} environment variable, which then decides.",
)
@zenoh_config_option
@option("--verbose", "-v", count=True, help="Print every node that connects or leaves.")
def router(
    listen: tuple[str, ...],
    connect: tuple[str, ...],
    multicast: bool,
    lease_ms: int | None,
    rx_threads: int | None,
    verbose: int,
) -> None:
    """Run a Zenoh router until SIGINT or SIGTERM, then close it cleanly.

    Islands, coordinators, `archipel ctl` and recorders on other machines connect to it in
    client mode (`--mode client --connect tcp/THIS_HOST:7447`); routers on several hosts
    connect to each other with --connect and form a mesh. Multicast scouting is off unless
    --multicast. See deploy/README.md.

    Exit codes: 0 stopped by a signal, 2 bad input or an endpoint it cannot listen on.

    \b
    Examples:
      archipel router
      archipel router --listen tcp/0.0.0.0:7447 --connect tcp/other-host:7447 -v
    """
    import zenoh

    from archipel.shared.bus.session import (
        close_session,
        make_config,
        open_session,
        zenoh_config_file,
    )

    if not listen and zenoh_config_file() is None:  # with a file, its endpoints
        listen = (DEFAULT_LISTEN,)
    try:
        cfg = make_config(
            "router", listen=listen, connect=connect, multicast=multicast, lease_ms=lease_ms
        )
    except ValueError as e:
        raise InputError(str(e)) from None
    lease = cfg.get_json("transport/link/tx/lease")
    where, dial = (_for_router(cfg, k) for k in ("listen/endpoints", "connect/endpoints"))
    scouting = json.loads(cfg.get_json("scouting/multicast/enabled"))
    stop = threading.Event()

    def on_signal(signum: int, frame: FrameType | None) -> None:
        stop.set()

    if RUNTIME_ENV in os.environ:
        if rx_threads is not None:
            raise InputError(f"--rx-threads: {RUNTIME_ENV} is set and decides the threads")
    else:  # read by zenoh when its first session opens
        os.environ[RUNTIME_ENV] = f"(rx: (worker_threads: {rx_threads or RX_THREADS}))"
    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        try:
            session = open_session(cfg)
        except zenoh.ZError as e:
            raise InputError(f"cannot start the router: {zenoh_error(e)}") from None
        try:
            if verbose:
                session.info.declare_transport_events_listener(_transport_event, history=True)
            click.echo(
                f"router {session.zid()} listening on {', '.join(where)}"
                + (f", connecting to {', '.join(dial)}" if dial else "")
                + f" (lease {lease} ms, multicast {'off' if scouting is False else 'on'})",
                err=True,
            )
            sys.stderr.flush()
            while not stop.wait(0.5):
                pass
        finally:
            close_session(session)
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    click.echo("router stopped", err=True)
