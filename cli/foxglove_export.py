"""The Foxglove file `archipel run --foxglove` and `archipel record --foxglove` write beside
the bus log when the recording ends."""

from __future__ import annotations

from pathlib import Path

import click


def write_foxglove(log: Path, out: Path, *, overwrite: bool) -> None:
    """Export the bus log ``log`` for Foxglove to ``out``; a log that cannot be exported is
    said in one line, not fatal (the results and the log are written already)."""
    from archipel.shared.log.reader import LogError
    from archipel.view.foxglove import export_foxglove

    try:
        done = export_foxglove(log, out, overwrite=overwrite)
    except LogError as e:
        click.echo(f"warning: no Foxglove file: {e}", err=True)
        return
    click.echo(
        f"Foxglove file: {out} ({done['messages']} messages on {len(done['topics'])} topics)"
    )
