"""Results that cannot be written where asked go to a fallback folder under the system's
temporary folder, so a full disk or a failing folder does not lose what a run computed."""

from __future__ import annotations

import logging
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Generic, TypeVar

from archipel.shared.errors import ArchipelError

__all__ = ["Written", "write_or_fall_back"]

log = logging.getLogger("archipel.results")
T = TypeVar("T")


@dataclass(frozen=True)
class Written(Generic[T]):
    """Where the results went: ``out`` (the fallback folder when ``error`` says why the
    asked folder failed) and what the writer returned."""

    value: T
    out: Path
    error: str | None = None


def _why(e: OSError) -> str:
    name = f": {e.filename}" if e.filename else ""
    return f"{e.strerror or e}{name}"


def write_or_fall_back(out: Path, write: Callable[[Path], T]) -> Written[T]:
    """``write(out)``; when it fails with an OSError, ``write`` again into a new folder
    under the temporary folder (the writer puts the merged front first). ArchipelError when
    that fails too."""
    try:
        return Written(write(out), out)
    except OSError as e:
        first = f"writing the results to {out}/ failed ({_why(e)})"
    log.warning("%s; writing them to a fallback folder", first)
    try:
        fallback = Path(tempfile.mkdtemp(prefix=f"archipel-{out.name or 'results'}-"))
    except OSError as e:
        raise ArchipelError(f"{first}, and no fallback folder could be made ({_why(e)})") from None
    try:
        return Written(write(fallback), fallback, first)
    except OSError as e:
        raise ArchipelError(
            f"{first}, and to the fallback folder {fallback}/ too ({_why(e)}); what could be "
            "written is there"
        ) from None
