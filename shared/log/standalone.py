"""A run's bus recorded by a process of its own (`archipel record`): its own zenoh session
(peer or client mode, multicast scouting off) on the run's endpoint, the recorder on
``archipel/<run>/**`` until SIGINT/SIGTERM or a duration, and the run configuration asked
once from the coordinator's ``config`` queryable (queries are not pub/sub, so the recorder
would not see it otherwise)."""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import zenoh

from archipel.shared.bus import keys as bus_keys
from archipel.shared.bus.session import (
    close_session,
    make_config,
    open_session,
    query,
    wait_connected,
    zenoh_error,
)
from archipel.shared.errors import InputError, Unreachable
from archipel.shared.log.recorder import Recorder, RecorderStats, stop_on_signals

log = logging.getLogger("archipel.record")


@dataclass(frozen=True)
class RecordOptions:
    """Where to record from (``connect`` and/or ``listen``, zenoh ``mode``), how long to
    wait for the endpoint, whether to ask for the configuration, and the file's chunking."""

    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    mode: str = "peer"
    connect_timeout: float = 5.0
    ask_config: bool = True
    chunk_size: int = 128 * 1024
    flush_interval: float = 1.0
    force: bool = False


def record_run(
    run_name: str,
    output: Path,
    opts: RecordOptions,
    duration: float | None = None,
    say: Callable[[str], None] = lambda _: None,
    progress: Callable[[RecorderStats], None] | None = None,
) -> RecorderStats:
    """Record run ``run_name`` into ``output`` until SIGINT/SIGTERM or ``duration`` seconds,
    then finish the file; ``say`` gets one line per step. InputError for bad input,
    Unreachable when nothing answers on ``opts.connect`` within ``opts.connect_timeout``."""
    try:
        run = bus_keys.check_name(run_name, "run name")
    except ValueError as e:
        raise InputError(str(e)) from None
    connect, listen, mode = opts.connect, opts.listen, opts.mode
    if not connect and not listen:
        raise InputError("give --connect ENDPOINT (or --listen ENDPOINT)")
    if mode == "client" and listen:
        raise InputError("--listen needs --mode peer (a zenoh client does not listen)")
    if output.exists() and not opts.force:
        raise InputError(f"{output}: exists (pass --force to overwrite)")
    if not output.parent.is_dir():
        raise InputError(f"{output.parent}: no such folder")
    where = ", ".join(connect or listen)
    with stop_on_signals() as stop:
        try:
            cfg = make_config(mode, listen=listen, connect=connect, multicast=False)
            if connect and mode == "client":  # retry the router until the timeout, then fail
                cfg.insert_json5("connect/timeout_ms", str(int(opts.connect_timeout * 1000)))
            session = open_session(cfg)
        except ValueError as e:
            raise InputError(str(e)) from None
        except zenoh.ZError as e:  # a bad endpoint; client mode: no router answered in time
            why = zenoh_error(e)
            bad = Unreachable if "Unable to connect" in why else InputError
            raise bad(f"cannot open a zenoh session on {where}: {why}") from None
        try:
            if connect and not wait_connected(session, opts.connect_timeout):
                raise Unreachable(
                    f"nothing answered on {where} within {opts.connect_timeout:g} s "
                    "(is the run up? is the endpoint right?)"
                )
            try:
                rec = Recorder(
                    session,
                    run,
                    output,
                    overwrite=opts.force,
                    chunk_size=opts.chunk_size,
                    flush_interval=opts.flush_interval,
                )
            except OSError as e:
                raise InputError(f"{output}: {e.strerror or e}") from None
            say(f"recording run {run} from {where} into {output}")
            if opts.ask_config and not stop.is_set():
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
                say(
                    "run configuration stored"
                    if body is not None
                    else "no coordinator answered the config query; recording without it"
                )
            return rec.run_until(stop, duration, progress, progress_every=5.0)
        finally:
            with contextlib.suppress(Exception):
                close_session(session)
