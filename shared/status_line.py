"""One status line on stderr, the way every long command shows progress: rewritten in place
on a terminal, one line at a time otherwise (a log, a pipe)."""

from __future__ import annotations

import sys


class StatusLine:
    """Write status lines to stderr; :meth:`close` ends the line a terminal was rewriting."""

    def __init__(self, quiet: bool) -> None:
        self.quiet = quiet
        self.tty = sys.stderr.isatty()

    def write(self, line: str) -> None:
        if self.quiet:
            return
        sys.stderr.write(("\r" + line + "\x1b[K") if self.tty else line + "\n")
        sys.stderr.flush()

    def say(self, line: str) -> None:
        """A line that stays, above the line a terminal is rewriting."""
        if self.quiet:
            return
        sys.stderr.write(("\r" + line + "\x1b[K\n") if self.tty else line + "\n")
        sys.stderr.flush()

    def close(self) -> None:
        if self.tty and not self.quiet:
            sys.stderr.write("\n")
            sys.stderr.flush()
