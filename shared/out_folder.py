"""A result folder claimed for one run: created, writable, with room for what the run will
write, not a finished run's (unless forced), and locked (an fcntl lock file inside it) until
the run has written its results, so a second run into it is refused instead of mixing in."""

from __future__ import annotations

import contextlib
import fcntl
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

from archipel.shared.errors import InputError

__all__ = [
    "LOCK_NAME",
    "FolderLock",
    "Need",
    "check_room",
    "claim",
    "finished_files",
    "human_bytes",
    "make_folder",
]

LOCK_NAME = ".archipel.lock"
FINISHED = ("summary.json", "summary.txt")  # a finished run's; its logs are *.mcap


@dataclass(frozen=True)
class Need:
    """Bytes a run is expected to write into a folder, and how that figure was reached."""

    bytes: int
    how: str


def human_bytes(n: float) -> str:
    """``n`` bytes as B, KB, MB or GB (powers of 1000)."""
    for unit in ("B", "KB", "MB", "GB"):
        if abs(n) < 1000 or unit == "GB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1000
    return f"{n:.1f} GB"  # pragma: no cover - the loop always returns


class FolderLock:
    """The lock on a claimed folder (a context manager); :meth:`release` removes the lock
    file and lets the lock go."""

    def __init__(self, folder: Path, fd: int) -> None:
        self.folder = folder
        self.path = folder / LOCK_NAME
        self._fd: int | None = fd

    def release(self) -> None:
        """Remove the lock file (while still holding it) and close it; idempotent."""
        if self._fd is None:
            return
        with contextlib.suppress(OSError):
            self.path.unlink()
        os.close(self._fd)
        self._fd = None

    def __enter__(self) -> FolderLock:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


def finished_files(folder: Path) -> list[str]:
    """The files in ``folder`` that show a run finished in it (summary or bus log)."""
    found = [n for n in FINISHED if (folder / n).exists()]
    return found + sorted(p.name for p in folder.glob("*.mcap"))


def _holder(path: Path) -> str:
    """The pid written in a lock file, as text ('?' when unreadable)."""
    try:
        return path.read_text().strip() or "?"
    except OSError:
        return "?"


def _lock(folder: Path, option: str) -> FolderLock:
    """Take the folder's lock file, or InputError naming the pid that holds it."""
    path = folder / LOCK_NAME
    while True:
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as e:
            raise InputError(f"{option} {folder}: not writable ({e.strerror})") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise InputError(
                f"{option} {folder}: in use by another run (pid {_holder(path)} holds "
                f"{LOCK_NAME}); wait for it to end or choose another folder"
            ) from None
        try:  # the holder may have removed the file between our open and our lock
            same = os.fstat(fd).st_ino == os.stat(path).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    try:
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
    except OSError as e:
        os.close(fd)
        raise InputError(f"{option} {folder}: not writable ({e.strerror})") from None
    return FolderLock(folder, fd)


def make_folder(folder: Path, option: str) -> None:
    """Create ``folder`` (and its parents), or InputError blaming it."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise InputError(f"{option} {folder}: exists and is not a folder") from None
    except OSError as e:
        why = e.strerror or str(e)
        raise InputError(f"{option} {folder}: cannot create the folder ({why})") from None
    if not folder.is_dir():
        raise InputError(f"{option} {folder}: exists and is not a folder")


def check_room(folder: Path, needs: list[Need], option: str) -> None:
    """InputError when ``folder``'s file system has less free space than ``needs`` add up
    to, stating the estimate."""
    total = sum(n.bytes for n in needs)
    free = shutil.disk_usage(folder).free
    if total > free:
        how = "; ".join(n.how for n in needs)
        raise InputError(
            f"{option} {folder}: {human_bytes(free)} free, the run is expected to write about "
            f"{human_bytes(total)} there ({how}); free some space or choose another folder"
        )


def claim(folder: Path, *, force: bool, needs: list[Need], option: str = "--out") -> FolderLock:
    """Create ``folder`` if needed, lock it, refuse a finished run's folder (unless
    ``force``) and check it has room for ``needs``; InputError (one line naming the folder)
    otherwise. The caller holds the returned lock until the results are written."""
    make_folder(folder, option)
    lock = _lock(folder, option)
    try:
        done = finished_files(folder)
        if done and not force:
            raise InputError(
                f"{option} {folder}: holds a finished run ({', '.join(done)}); --force "
                "overwrites it, or choose another folder"
            )
        check_room(folder, needs, option)
    except BaseException:
        lock.release()
        raise
    return lock
