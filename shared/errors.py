"""The project's exceptions: library code raises these, the command line maps them to
one ``error: ...`` line and an exit code."""

from __future__ import annotations


class ArchipelError(Exception):
    """Something archipel cannot do, said in one line (the CLI exits with 1)."""


class InputError(ArchipelError):
    """Bad input: a file, field or value the user gave (the CLI exits with 2)."""


class Unreachable(ArchipelError):
    """Nothing answered on an endpoint the user gave (the CLI exits with 3)."""
