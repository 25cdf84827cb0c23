"""The `archipel` entry point. Loading the command line takes some tenths of a second
(click, numpy, zenoh): SIGINT gets its quiet handler first
(:func:`archipel.cli.interrupt.interrupted`), then the commands are imported."""

from __future__ import annotations

import signal

from archipel.cli.interrupt import interrupted


def main() -> None:
    """Run the command line, with the quiet SIGINT handler until a command runs."""
    signal.signal(signal.SIGINT, interrupted)
    from archipel.cli.main import main as cli

    cli(prog_name="archipel")
