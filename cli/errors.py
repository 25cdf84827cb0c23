"""How every command reports the project's errors: one ``error: ...`` line on stderr and an
exit code by kind (2 bad input, 3 nothing answered, 1 anything else), no traceback; and what
a full or failing disk cost a finished run (5 results in a fallback folder, 6 log
incomplete)."""

from __future__ import annotations

import os
import signal
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any

import click

from archipel.cli.interrupt import EXIT_INTERRUPTED, interrupted
from archipel.shared.errors import ArchipelError, InputError, Unreachable

EXIT_FAILED = 1
EXIT_BAD_INPUT = 2
EXIT_UNREACHABLE = 3
EXIT_RESULTS_ELSEWHERE = 5  # the results could not be written to --out: a fallback folder has them
EXIT_LOG_INCOMPLETE = 6  # the bus log stopped early (its file is readable up to there)


def exit_code(e: ArchipelError) -> int:
    """The exit code for an error of the project."""
    if isinstance(e, InputError):
        return EXIT_BAD_INPUT
    if isinstance(e, Unreachable):
        return EXIT_UNREACHABLE
    return EXIT_FAILED


class CliError(click.ClickException):
    """An error click prints as ``error: <message>`` before exiting with ``exit_code``."""

    def __init__(self, message: str, code: int = EXIT_FAILED) -> None:
        super().__init__(message)
        self.exit_code = code

    def show(self, file: IO[Any] | None = None) -> None:
        click.echo(f"error: {self.format_message()}", err=True, file=file)


def disk_losses(write_error: str | None, out: Path, recorder: dict[str, Any] | None) -> int:
    """Say, one line each, what the disk cost a finished run: a log that stopped early, results
    written to the fallback folder ``out``; returns the exit code (0 when nothing)."""
    code = 0
    if recorder and recorder.get("error"):
        click.echo(
            f"error: the log {recorder['path']} is incomplete: recording stopped after "
            f"{recorder['messages']} messages ({recorder['error']}); it is readable up to there",
            err=True,
        )
        code = EXIT_LOG_INCOMPLETE
    if write_error:
        click.echo(f"error: {write_error}; the results are in {out}/ instead", err=True)
        code = EXIT_RESULTS_ELSEWHERE
    return code


@contextmanager
def _raising_interrupts() -> Iterator[None]:
    """Within: Ctrl-C raises KeyboardInterrupt, for the command to handle; outside, the
    entry point's quiet exit (:func:`archipel.cli.interrupt.interrupted`) stays in place, so
    click never sees one (it would print "Aborted!" and exit with 1)."""
    swap = (
        signal.getsignal(signal.SIGINT) is interrupted
        and threading.current_thread() is threading.main_thread()
    )
    if swap:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        yield
    finally:
        if swap:
            signal.signal(signal.SIGINT, interrupted)


@contextmanager
def reported() -> Iterator[None]:
    """Turn an ArchipelError raised inside into the CliError click reports, and a Ctrl-C
    that reaches the command before it handles signals itself (while it starts) into exit
    130, as after any other interruption."""
    with _raising_interrupts():
        try:
            yield
        except ArchipelError as e:
            raise CliError(str(e), exit_code(e)) from None
        except KeyboardInterrupt:
            click.echo("interrupted", err=True)
            # exit at once: a Ctrl-C that went through an extension module's start-up code
            # (run by the C API while a command imports it) makes the interpreter end itself
            # by SIGINT at exit (exit -2) even when caught; everything above has unwound
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(EXIT_INTERRUPTED)


class Command(click.Command):
    """A command whose option callbacks and body may raise the project's errors."""

    def make_context(self, *args: Any, **kwargs: Any) -> click.Context:
        with reported():
            return super().make_context(*args, **kwargs)

    def invoke(self, ctx: click.Context) -> Any:
        with reported():
            return super().invoke(ctx)


class Group(click.Group):
    """A group that reports the project's errors, of commands that do too."""

    command_class = Command
    group_class = type  # subgroups are of this class

    def make_context(self, *args: Any, **kwargs: Any) -> click.Context:
        with reported():
            return super().make_context(*args, **kwargs)

    def invoke(self, ctx: click.Context) -> Any:
        with reported():
            return super().invoke(ctx)
