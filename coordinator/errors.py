"""How commands report bad input: one line naming the problem, exit code 2, no traceback."""

from __future__ import annotations

import re

import click

EXIT_BAD_INPUT = 2


def zenoh_error(e: BaseException) -> str:
    """A zenoh error as one line, without the Rust source locations it carries."""
    text = re.sub(r"\s+at /[^\s\]]+", "", str(e)).strip().rstrip(".")
    return " ".join(text.split())[:300]


class InputError(click.ClickException):
    """A user error (file, field, value); click prints it as `error: ...` and exits with 2."""

    exit_code = EXIT_BAD_INPUT

    def format_message(self) -> str:
        return self.message

    def show(self, file=None) -> None:  # noqa: ANN001 - click's signature
        click.echo(f"error: {self.format_message()}", err=True, file=file)
