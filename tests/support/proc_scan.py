"""The live processes of this machine, read from /proc: for the tests that check a cluster
or a job left nothing running."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class LiveProcess:
    """A process that is not a zombie: its name (``comm``), its command line (arguments
    joined by spaces) and its network namespace (``net:[inode]``; None when unreadable)."""

    comm: str
    cmdline: str
    net: str | None


def live_processes() -> dict[int, LiveProcess]:
    """pid -> :class:`LiveProcess` of every process that is not a zombie (one that ends
    while it is read is left out)."""
    found = {}
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            state = (proc / "stat").read_text().rsplit(")", 1)[1].split()[0]
            comm = (proc / "comm").read_text().strip()
            cmdline = (proc / "cmdline").read_bytes().replace(b"\0", b" ").decode()
        except OSError:  # gone meanwhile
            continue
        try:
            net: str | None = os.readlink(proc / "ns" / "net")
        except OSError:
            net = None
        if state != "Z":
            found[int(proc.name)] = LiveProcess(comm, cmdline, net)
    return found
