"""`archipel ctl`: look at and steer a running run through its coordinator."""

from __future__ import annotations

import json
import re
import sys
import time
from pathlib import Path
from typing import Any

import click

from archipel.cli.errors import EXIT_BAD_INPUT, Group
from archipel.cli.options import (
    check_endpoints,
    flag,
    insecure_option,
    mode_option,
    option,
    secret_file_option,
    zenoh_config_option,
)
from archipel.coordinator.client import RunClient
from archipel.shared.bus.auth import resolve_secret
from archipel.shared.bus.session import uses_tls
from archipel.shared.errors import InputError


def _fmt(v: Any, spec: str = "") -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    return format(v, spec) if spec else str(v)


def _drops(d: dict[str, int]) -> str:
    return " ".join(f"{k}={v}" for k, v in sorted(d.items())) if d else "-"


def refused_text(refused: dict[str, dict[str, int]]) -> str:
    """Rows the archive refused, by source island and reason: ``0: mismatch=3; 9: ...``."""
    return "; ".join(f"{i}: {_drops(r)}" for i, r in refused.items()) or "-"


def island_state(i: dict[str, Any], run_state: str | None) -> str:
    """One word for an island's state: a live island paused by the coordinator shows the
    run's word while the run waits for its islands, ``paused`` otherwise."""
    if i.get("paused") and i["alive"] and i["state"] == "running":
        return "waiting" if run_state == "waiting" else "paused"
    return str(i["state"])


def status_table(st: dict[str, Any], run: str) -> str:
    """The status as text: one row per island, then archive, topology, drops, termination."""
    lines = [
        f"run {run}: {st.get('state')}, {st.get('elapsed_s', 0):.1f} s, "
        f"{st.get('algorithm')} on {st.get('problem')}, "
        f"{len(st.get('islands', []))} islands, {st.get('generations')} generations each"
    ]
    head = [
        "island",
        "state",
        "alive",
        "gen",
        "evals/s",
        "front",
        "pc1",
        "pc2",
        "hv",
        "last migration",
        "in/out",
        "dropped",
    ]
    rows = [head]
    for i in st.get("islands", []):
        lm = i.get("last_migration")
        mig = f"gen {lm['gen']} <- {lm['src']}#{lm['batch']}" if lm else "-"
        rows.append(
            [
                i["id"],
                island_state(i, st.get("state")),
                _fmt(i["alive"]),
                _fmt(i["gen"]),
                _fmt(i["evals_per_s"], ".0f"),
                _fmt(i["front_size"]),
                _fmt(i["pc1"], ".3f"),
                _fmt(i["pc2"], ".3f"),
                _fmt(i["hv"], ".4f"),
                mig,
                f"{i['batches_in']}/{i['batches_out']}",
                _drops(i.get("dropped") or {}),
            ]
        )
    widths = [max(len(r[c]) for r in rows) for c in range(len(head))]
    lines += ["  ".join(cell.ljust(w) for cell, w in zip(r, widths, strict=True)) for r in rows]
    a = st.get("archive", {})
    contrib = " ".join(f"{k}:{v}" for k, v in sorted((a.get("contributors") or {}).items()))
    lines.append(
        f"merged archive: {a.get('size', 0)} solutions (version {a.get('version', 0)}), "
        f"hv {a.get('hv', 0.0):.6f}, from {contrib or '-'}"
    )
    t, m = st.get("topology", {}), st.get("migration", {})
    edges = " ".join(f"{s}->{d}" for s, d in t.get("edges", [])) or "none"
    lines.append(
        f"topology: {t.get('kind')} v{t.get('version')}: {edges}; migration every "
        f"{m.get('interval')} generations, {m.get('size')} per batch"
    )
    d = st.get("dropped", {})
    lines.append(f"dropped by the coordinator: {_drops(d.get('coordinator') or {})}")
    lines.append(f"front rows refused by the archive: {refused_text(d.get('archive') or {})}")
    reason = (st.get("termination") or {}).get("reason")
    lines.append(f"termination: {reason or '-'}")
    return "\n".join(lines)


_DECIMAL = re.compile(r"-?[0-9]{1,30}")  # ASCII digits: "²".isdigit() is True, int("²") fails


def _parse_assignments(items: tuple[str, ...]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for it in items:
        if "=" not in it:
            raise InputError(f"set: expected KEY=VALUE, got {it!r}")
        k, v = it.split("=", 1)
        k, v = k.strip(), v.strip()
        if not k:
            raise InputError(f"set: empty key in {it!r}")
        out[k] = int(v) if _DECIMAL.fullmatch(v) else v  # the coordinator checks the rest
    return out


class Ctl:
    """The group's options, handed to each subcommand; checked when a subcommand runs, so
    every subcommand's --help works without them."""

    def __init__(
        self,
        connect: list[str],
        run: str | None,
        mode: str,
        timeout: float,
        as_json: bool,
        secret_file: Path | None = None,
        insecure: bool = False,
    ):
        self.connect, self.run, self.mode = connect, run or "", mode
        self.timeout, self.as_json = timeout, as_json
        self.given_run = run is not None
        self.secret_file, self.insecure = secret_file, insecure

    def client(self, steer: bool = False) -> RunClient:
        """A client of the run's coordinator; InputError for missing or bad options, and for
        a command that ``steer``s a plain run without the run secret (unless --insecure)."""
        usage = "(archipel ctl --connect ENDPOINT --run NAME SUBCOMMAND)"
        if not self.connect:
            raise InputError(f"missing option --connect ENDPOINT {usage}")
        if not self.given_run:
            raise InputError(f"missing option --run NAME {usage}")
        check_endpoints(self.connect)
        secret, _ = resolve_secret(
            self.secret_file, self.insecure, tls=not steer or uses_tls(self.connect)
        )
        try:
            return RunClient(self.connect, self.run, self.mode, self.timeout, secret=secret)
        except ValueError as e:
            raise InputError(str(e)) from None


@click.group(cls=Group, short_help="Status of a running run, and commands to it.")
@option(
    "--connect",
    "connect",
    metavar="ENDPOINT",
    multiple=True,
    help="The coordinator's (or a router's) endpoint, e.g. tcp/127.0.0.1:7447 (repeatable); "
    "required.",
)
@option("--run", "run_name", metavar="NAME", help="The run's name; required.")
@mode_option
@zenoh_config_option
@secret_file_option
@insecure_option
@option(
    "--timeout",
    type=click.FloatRange(0.1, 600),
    default=5.0,
    help="Seconds to wait for an answer.",
)
@flag("--json", "as_json", help="Print JSON (for scripts).")
@click.pass_context
def ctl(
    ctx: click.Context,
    connect: tuple[str, ...],
    run_name: str | None,
    mode: str,
    timeout: float,
    secret_file: Path | None,
    insecure: bool,
    as_json: bool,
) -> None:
    """Look at and steer a running run: status, watch, pause, resume, stop, set, checkpoint,
    front.

    --connect and --run come before the subcommand.

    Commands that steer (pause, resume, stop, set, checkpoint, front) are signed with the run
    secret (--secret-file or ARCHIPEL_SECRET); on a plain (non-TLS) run they are refused
    without one unless --insecure. status and watch check the reply when given the secret.

    Exit codes: 0 done, 1 an error reply, 2 bad input or a refused command, 3 nothing
    answered in --timeout.

    \b
    Examples:
      archipel ctl --connect tcp/127.0.0.1:7447 --run r1 status
      archipel ctl --connect tcp/127.0.0.1:7447 --run r1 set migration_interval=5
      archipel ctl --mode client --connect tcp/router:7447 --run r1 stop
    """
    ctx.obj = Ctl(list(connect), run_name, mode, timeout, as_json, secret_file, insecure)


_json_opt = flag("--json", "as_json", help="Print JSON (for scripts).")


@ctl.command()
@_json_opt
@click.pass_obj
def status(c: Ctl, as_json: bool) -> None:
    """Per island: generation, evaluations/s, front size, pc1/pc2, last migration, alive;
    and the merged archive.

    \b
    Example:
      archipel ctl --connect tcp/127.0.0.1:7447 --run r1 status --json
    """
    with c.client() as cl:
        st = cl.status()
    if as_json or c.as_json:
        click.echo(json.dumps(st, indent=2))
    else:
        click.echo(status_table(st, c.run))


@ctl.command()
@_json_opt
@option(
    "--interval",
    type=click.FloatRange(0.1, 3600),
    default=1.0,
    help="Seconds between refreshes.",
)
@click.pass_obj
def watch(c: Ctl, as_json: bool, interval: float) -> None:
    """The status, refreshed every --interval seconds until Ctrl-C (or the run ends).

    \b
    Example:
      archipel ctl --connect tcp/127.0.0.1:7447 --run r1 watch --interval 2
    """
    tty = sys.stdout.isatty()
    try:
        with c.client() as cl:
            while True:
                st = cl.status()
                if as_json or c.as_json:
                    click.echo(json.dumps(st))
                else:
                    text = status_table(st, c.run)
                    click.echo(("\x1b[H\x1b[2J" + text) if tty else text + "\n")
                if st.get("state") == "finished":
                    return
                time.sleep(interval)
    except KeyboardInterrupt:
        return


def _command(c: Ctl, command: str, args: dict[str, Any], target: tuple[str, ...]) -> None:
    with c.client(steer=True) as cl:
        reply = cl.command(command, args, list(target) or None)
    if c.as_json:
        click.echo(json.dumps(reply))
    if not reply["ok"]:
        if not c.as_json:
            click.echo(f"error: {command} refused: {reply['message']}", err=True)
        sys.exit(EXIT_BAD_INPUT)
    if not c.as_json:
        click.echo(f"ok: {reply['message']} (control seq {reply.get('seq')})")


_target = option(
    "--island",
    "target",
    multiple=True,
    metavar="ID",
    show_default="all",
    help="Only these islands (repeatable).",
)


@ctl.command()
@_target
@click.pass_obj
def pause(c: Ctl, target: tuple[str, ...]) -> None:
    """Pause the islands (they keep draining the bus and send a heartbeat).

    \b
    Example:
      archipel ctl --connect tcp/127.0.0.1:7447 --run r1 pause --island 0 --island 2
    """
    _command(c, "pause", {}, target)


@ctl.command()
@_target
@click.pass_obj
def resume(c: Ctl, target: tuple[str, ...]) -> None:
    """Resume paused islands.

    \b
    Example:
      archipel ctl --connect tcp/127.0.0.1:7447 --run r1 resume
    """
    _command(c, "resume", {}, target)


@ctl.command()
@option(
    "--reason",
    default="stop: requested by ctl",
    help="Why, as the run's termination reason records it.",
)
@click.pass_obj
def stop(c: Ctl, reason: str) -> None:
    """Stop the run: islands send their final fronts and the coordinator writes results.

    \b
    Example:
      archipel ctl --connect tcp/127.0.0.1:7447 --run r1 stop --reason "good enough"
    """
    if not reason.startswith("stop"):
        reason = f"stop: {reason}"
    _command(c, "stop", {"reason": reason}, ())


@ctl.command(name="set")
@click.argument("assignments", nargs=-1, required=True, metavar="KEY=VALUE...")
@_target
@click.pass_obj
def set_(c: Ctl, assignments: tuple[str, ...], target: tuple[str, ...]) -> None:
    """Change settings while running: migration_interval, migration_size, topology
    (ring|full|random|none), k, checkpoint_every, front_every.

    \b
    Examples:
      archipel ctl --connect tcp/127.0.0.1:7447 --run r1 set topology=random k=3
      archipel ctl --connect tcp/127.0.0.1:7447 --run r1 set migration_size=10 --island 1
    """
    _command(c, "set", _parse_assignments(assignments), target)


@ctl.command()
@_target
@click.pass_obj
def checkpoint(c: Ctl, target: tuple[str, ...]) -> None:
    """Ask the islands for a checkpoint now.

    \b
    Example:
      archipel ctl --connect tcp/127.0.0.1:7447 --run r1 checkpoint
    """
    _command(c, "checkpoint", {}, target)


@ctl.command()
@_target
@click.pass_obj
def front(c: Ctl, target: tuple[str, ...]) -> None:
    """Ask the islands for a full front at their next front (every member, not a delta):
    what a late observer or a recorder that missed deltas needs to rebuild the fronts.

    \b
    Example:
      archipel ctl --connect tcp/127.0.0.1:7447 --run r1 front --island 0
    """
    _command(c, "front", {}, target)
