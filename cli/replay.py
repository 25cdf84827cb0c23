"""`archipel replay`: summarise a recorded run (an MCAP file) and draw it, re-execute it
(``--verify``) or put it back on a bus (``--republish``).

Reads the file with :func:`coordinator.summary.summarise` (a full read with CRC validation;
an unfinished or damaged file is salvaged and the command says how much was read and where
it stopped), prints the summary (or ``--json``), and writes the pictures of
:func:`shared.plots.write_replay_pictures`. ``--export-json`` writes a JSON-encoded MCAP
mirror for viewers that cannot decode msgpack; ``--export-foxglove`` an MCAP file of
Foxglove's own schemas (:mod:`view.foxglove`).
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Any

import click

from archipel.cli.ctl import refused_text
from archipel.cli.errors import EXIT_FAILED, EXIT_INTERRUPTED, Command
from archipel.cli.options import flag, mode_option, option, zenoh_config_option
from archipel.shared.bus.auth import load_secret
from archipel.shared.errors import InputError


def _human(n: float) -> str:
    for unit in ("B", "KB", "MB", "GB"):
        if abs(n) < 1000 or unit == "GB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1000
    return f"{n:.1f} GB"  # pragma: no cover


def _table(head: list[str], rows: list[list[str]], right: set[int]) -> list[str]:
    widths = [max(len(r[c]) for r in [head, *rows]) for c in range(len(head))]

    def line(r: list[str]) -> str:
        cells = [
            c.rjust(w) if i in right else c.ljust(w)
            for i, (c, w) in enumerate(zip(r, widths, strict=True))
        ]
        return "  " + "  ".join(cells).rstrip()

    return [line(head), *(line(r) for r in rows)]


def _say(line: str) -> None:
    click.echo(line, err=True)


def summary_text(s: dict[str, Any]) -> str:
    """The summary as text for people."""
    name = Path(s["file"]).name
    lines = []
    if s["complete"]:
        checked = [k.replace("_", " ") for k, v in s["crc_checks"].items() if v]
        state = f"complete (CRCs checked: {', '.join(checked) or 'none'})"
    else:
        state = "INCOMPLETE (salvaged)"
    lines.append(f"{name}: run {s['run'] or '?'}, {state}")
    if s["note"]:
        lines.append(f"  {s['note']}")
    dropped = s["recorder"].get("dropped")
    islands = s["islands"]
    lines.append(
        f"  {s['duration_s']:.3f} s, {len(islands)} islands ({' '.join(islands) or '-'}), "
        f"{s['messages']} messages, {_human(s['bytes'])} of payload in {s['chunks']} chunks"
        + (f", recorder dropped {dropped}" if dropped is not None else "")
    )
    lines.append("messages by kind:")
    lines += _table(
        ["kind", "messages", "bytes"],
        [[k, str(v["messages"]), str(v["bytes"])] for k, v in s["kinds"].items()],
        {1, 2},
    )
    lines.append("messages by key:")
    lines += _table(
        ["key", "kind", "messages", "bytes", "undecodable"],
        [
            [k, v["kind"], str(v["messages"]), str(v["bytes"]), str(v["undecodable"] or "")]
            for k, v in s["keys"].items()
        ],
        {2, 3, 4},
    )
    bad = s["undecodable"]
    if bad["total"]:
        reasons = ", ".join(f"{k} {v}" for k, v in bad["reasons"].items())
        lines.append(f"undecodable: {bad['total']} ({reasons})")
    if s["migrations"]:
        lines.append("migrations (src -> dst):")
        lines += _table(
            ["src", "dst", "batches", "emigrants"],
            [[m["src"], m["dst"], str(m["batches"]), str(m["rows"])] for m in s["migrations"]],
            {2, 3},
        )
    else:
        lines.append("migrations: none")
    ev = ", ".join(f"{k} {v}" for k, v in s["events"].items()) or "none"
    live = s["liveliness"]
    lines.append(f"events: {ev}; liveliness: {live['joined']} joined, {live['left']} left")
    refused = ((s.get("status") or {}).get("dropped") or {}).get("archive")
    if refused:
        lines.append(f"front rows refused by the archive: {refused_text(refused)}")
    t = s["termination"]
    lines.append(
        f"termination: {t['reason']} (at {t['t_s']:.3f} s)" if t else "termination: none recorded"
    )
    f = s["final_front"]
    if f:
        hv = "-" if f["hv"] is None else f"{f['hv']:.6f}"
        box = s["hypervolume"]["box"]["source"]
        ver = f", version {f['version']}" if f.get("version") is not None else ""
        lines.append(
            f"final front: {f['size']} solutions ({f['feasible']} feasible), hv {hv} "
            f"(box from {box}){ver}, from {f['source']}"
        )
    else:
        lines.append("final front: none recorded")
    return "\n".join(lines)


@click.command(cls=Command, short_help="Summarise and draw a recorded run (MCAP).")
@click.argument("file", type=click.Path(dir_okay=False, path_type=Path))
@option(
    "-o",
    "--out",
    "out_dir",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    show_default="replay/ next to FILE",
    help="Folder for the pictures.",
)
@flag("--json", "as_json", help="Print the summary as JSON.")
@option(
    "--export-json",
    "export_to",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Also write a JSON-encoded MCAP mirror here (message_encoding json).",
)
@option(
    "--export-foxglove",
    "foxglove_to",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Also write an MCAP file for Foxglove here: the 3-D scene, statistics per island, "
    "events (needs the foxglove extra).",
)
@flag("--no-plots", help="Do not write the pictures.")
@flag("--strict", help="Fail unless the file is complete and passes every CRC check.")
@flag("--force", help="Overwrite the --export-json or --export-foxglove file if it exists.")
@flag(
    "--verify",
    help="Re-execute the islands from the recorded configuration, seed and consumed "
    "batches and check every statistic, front, checkpoint and emigrant batch bit for bit "
    "(exit 1 on the first difference).",
)
@option(
    "--island",
    "verify_islands",
    metavar="ID",
    multiple=True,
    show_default="every island",
    help="With --verify: only this island (repeatable).",
)
@option(
    "--republish",
    "republish_to",
    metavar="ENDPOINT",
    default=None,
    help="Instead: put the messages back on the bus at ENDPOINT (a router in client mode, "
    "or a listening peer), serving coordinator/status so `archipel ctl watch` shows the run.",
)
@option(
    "--republish-listen",
    metavar="ENDPOINT",
    default=None,
    help="Like --republish, but listen on ENDPOINT: `ctl`/`record --connect ENDPOINT` reach it.",
)
@option(
    "--speed",
    type=click.FloatRange(0),
    default=1.0,
    help="With --republish: times the recorded pace (0: as fast as possible).",
)
@option(
    "--run",
    "as_run",
    metavar="NAME",
    default=None,
    show_default="the recorded one",
    help="With --republish: republish under this run name.",
)
@option(
    "--linger",
    type=click.FloatRange(0, 3600),
    default=3.0,
    help="With --republish: seconds the status stays up after the last message.",
)
@mode_option
@zenoh_config_option
def replay(
    file: Path,
    out_dir: Path | None,
    as_json: bool,
    export_to: Path | None,
    foxglove_to: Path | None,
    no_plots: bool,
    strict: bool,
    force: bool,
    verify: bool,
    verify_islands: tuple[str, ...],
    republish_to: str | None,
    republish_listen: str | None,
    speed: float,
    as_run: str | None,
    linger: float,
    mode: str,
) -> None:
    """Summarise the recorded run FILE: islands, duration, messages and bytes per key,
    migrations between each pair, termination reason; write the migration graph, the
    hypervolume over time and the final front as pictures.

    With --verify, re-execute the run instead and report, per island, what was checked
    and the first difference if any. Exit codes: 0 done (verified), 1 a difference or a
    log that cannot be re-executed, 2 bad input (no such file, nothing readable).

    With --republish (or --republish-listen), put the recorded messages back on a bus at
    --speed times the recorded pace instead, serving the run's status for `archipel ctl`.
    Exit codes: 0 done, 2 bad input, 3 nothing answered on ENDPOINT, 130 interrupted.

    \b
    Examples:
      archipel replay results/run/bus.mcap
      archipel replay results/run/bus.mcap --verify
      archipel replay results/run/bus.mcap --export-foxglove run.foxglove.mcap
      archipel replay results/run/bus.mcap --republish-listen tcp/127.0.0.1:7448 --speed 10
    """
    from archipel.coordinator.summary import summarise
    from archipel.shared.log.reader import LogError, export_json, read_log

    if not file.is_file():
        raise InputError(f"{file}: no such file")
    if verify_islands and not verify:
        raise InputError("--island needs --verify")
    if verify:
        try:
            lg = read_log(file, strict=strict)
        except LogError as e:
            raise InputError(str(e)) from None
        verify_command(lg, verify_islands or None, as_json)
        return
    if republish_to is not None or republish_listen is not None:
        from archipel.coordinator.republish import RepublishOptions, run_republish

        opts = RepublishOptions(
            connect=(republish_to,) if republish_to else (),
            listen=(republish_listen,) if republish_listen else (),
            mode=mode,
            speed=speed,
            run=as_run,
            linger=linger,
            secret=load_secret(None)[0],  # ARCHIPEL_SECRET: ctl of that run trusts the replies
        )
        if run_republish(file, opts, strict=strict, say=_say).interrupted:
            sys.exit(EXIT_INTERRUPTED)
        return
    try:
        lg = read_log(file, strict=strict)
        summary = summarise(file, log=lg)
    except LogError as e:
        raise InputError(str(e)) from None
    if lg.salvaged:
        click.echo(f"warning: {lg.note}", err=True)
    foxglove = None
    if foxglove_to is not None:
        from archipel.view.foxglove import export_foxglove

        try:
            foxglove = export_foxglove(file, foxglove_to, overwrite=force)
        except LogError as e:
            raise InputError(str(e)) from None
    pictures: list[Path] = []
    if not no_plots:
        from archipel.shared.plots import write_replay_pictures

        pictures = write_replay_pictures(summary, out_dir or file.parent / "replay")
    exported = None
    if export_to is not None:
        try:
            exported = export_json(file, export_to, overwrite=force)
        except LogError as e:
            raise InputError(str(e)) from None
    if as_json:
        summary["pictures"] = [str(p) for p in pictures]
        if exported is not None:
            summary["export_json"] = {"path": str(export_to), **exported}
        if foxglove is not None:
            summary["export_foxglove"] = {"path": str(foxglove_to), **foxglove}
        click.echo(json.dumps(summary, indent=1))
        return
    click.echo(summary_text(summary))
    if pictures:
        click.echo(f"pictures: {', '.join(str(p) for p in pictures)}")
    if exported is not None:
        click.echo(
            f"JSON mirror: {export_to} ({exported['messages']} messages, "
            f"{exported['channels']} channels, message_encoding json)"
        )
    if foxglove is not None:
        click.echo(
            f"Foxglove file: {foxglove_to} ({foxglove['messages']} messages on "
            f"{len(foxglove['topics'])} topics)"
        )


def verify_command(lg: Any, islands: tuple[str, ...] | None, as_json: bool) -> None:
    """``replay --verify``: re-execute, print the verdicts, exit 1 unless all agree."""
    from archipel.island.verify import verify_log

    if lg.salvaged:
        click.echo(f"warning: {lg.note}", err=True)
    shown = [time.monotonic()]

    def progress(island: str, gen: int) -> None:
        now = time.monotonic()
        if not as_json and now - shown[0] >= 2.0:
            shown[0] = now
            click.echo(f"  re-executing island {island}: generation {gen}", err=True)

    try:
        report = verify_log(lg, islands, progress)
    except ValueError as e:
        raise InputError(f"{lg.path}: {e}") from None
    if as_json:
        click.echo(json.dumps(report.as_dict(), indent=1))
    else:
        click.echo(verify_text(report))
    if not report.ok:
        sys.exit(EXIT_FAILED)


def verify_text(report: Any) -> str:
    """The verdicts of ``replay --verify`` for people."""
    lines = [f"{Path(report.file).name}: re-executed {len(report.islands)} islands"]
    for v in report.islands:
        if v.ok:
            state = "identical"
        elif v.difference is not None:
            state = "DIFFERS"
        else:
            state = "NOT VERIFIED"
        start = f" from generation {v.first_gen}" if v.first_gen > 0 else ""
        lines.append(
            f"  island {v.island}: {state}{start}: {v.generations} generations re-executed, "
            f"{v.stats} statistics, {v.fronts} fronts, {v.checkpoints} checkpoints, "
            f"{v.emigrations} emigrations compared, {v.lives} "
            f"{'life' if v.lives == 1 else 'lives'}, {v.seconds:.1f} s"
        )
        if v.skipped:
            lines.append(f"    {v.skipped} statistics before the first checkpoint not checked")
        if v.difference is not None:
            d = v.difference
            lines.append(f"    generation {d.gen}: {d.what}: {d.recorded} != {d.recomputed}")
        if v.problem:
            lines.append(f"    cannot verify: {v.problem}")
    first = report.first_difference
    if first is not None:
        lines.append(f"first difference: {first}")
    elif report.ok:
        lines.append("every island re-executed bit for bit")
    return "\n".join(lines)
