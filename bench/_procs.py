"""Child processes of the benchmark scripts and what /proc says about them: an ``archipel``
command in its own process group (:class:`Child`), killed and reaped by ``close``; its CPU
time, memory and children.

Not part of the archipel package; the scripts import it as ``_procs`` (see _common.py).
"""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

from _common import ROOT

CLI = [sys.executable, "-m", "archipel"]
CLK_TCK = os.sysconf("SC_CLK_TCK")
STATUS_KEYS = ("VmHWM", "VmRSS", "RssAnon", "RssFile", "RssShmem")


def archipel(*args: str) -> list[str]:
    """The argv of an ``archipel`` command run by this interpreter."""
    return [*CLI, *args]


class Child:
    """A command in its own session (process group), output to a log file. :meth:`close`
    ends the whole group -- SIGTERM, then SIGKILL -- and waits for the leader; use it in a
    ``finally`` (or as a context manager)."""

    def __init__(self, argv: list[str], log: Path, cpus: set[int] | None = None) -> None:
        self.argv = argv
        self.log_path = log
        self._log = open(log, "wb")  # noqa: SIM115 - closed in close()
        self.t0 = time.perf_counter()
        self.proc = subprocess.Popen(
            argv, cwd=ROOT, stdout=self._log, stderr=subprocess.STDOUT, start_new_session=True
        )
        if cpus:
            with contextlib.suppress(OSError):  # its children inherit the affinity
                os.sched_setaffinity(self.proc.pid, cpus)

    @property
    def pid(self) -> int:
        return self.proc.pid

    def poll(self) -> int | None:
        return self.proc.poll()

    def wait(self, timeout: float) -> int:
        """The exit code; TimeoutError after ``timeout`` seconds."""
        try:
            return self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            msg = f"{' '.join(self.argv[2:5])}: still running after {timeout:g} s"
            raise TimeoutError(msg) from None

    def tail(self, n: int = 15) -> str:
        """The last lines of the log."""
        with contextlib.suppress(OSError):
            return "\n".join(self.log_path.read_text(errors="replace").splitlines()[-n:])
        return ""

    def _group_alive(self) -> bool:
        try:
            os.killpg(self.proc.pid, 0)
        except (ProcessLookupError, PermissionError):
            return False
        return True

    def close(self) -> None:
        """End the process group (leader and any child left) and wait for the leader."""
        for sig, grace in ((signal.SIGTERM, 10.0), (signal.SIGKILL, 5.0)):
            if self.proc.poll() is not None and not self._group_alive():
                break
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(self.proc.pid, sig)
            deadline = time.monotonic() + grace
            with contextlib.suppress(subprocess.TimeoutExpired):
                self.proc.wait(grace)
            while self._group_alive() and time.monotonic() < deadline:
                time.sleep(0.05)
        with contextlib.suppress(subprocess.TimeoutExpired):
            self.proc.wait(5.0)
        self._log.close()

    def __enter__(self) -> Child:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def wait_listening(port: int, timeout: float = 30.0, proc: Child | None = None) -> None:
    """Wait until something accepts TCP connections on 127.0.0.1:port."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc is not None and proc.poll() is not None:
            raise RuntimeError(f"exited with {proc.poll()} before listening:\n{proc.tail()}")
        with socket.socket() as s:
            s.settimeout(0.2)
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.05)
    raise TimeoutError(f"nothing listens on port {port} after {timeout:g} s")


def proc_kib(pid: int) -> dict[str, int]:
    """VmHWM, VmRSS and its parts RssAnon (private), RssFile and RssShmem (shared memory:
    zenoh's /dev/shm segments) in kB from /proc/<pid>/status, and Pss from smaps_rollup
    ({} if the process is gone)."""
    out: dict[str, int] = {}
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                key, _, value = line.partition(":")
                if key in STATUS_KEYS:
                    out[key] = int(value.split()[0])
        with open(f"/proc/{pid}/smaps_rollup") as f:
            for line in f:
                if line.startswith("Pss:"):
                    out["Pss"] = int(line.split()[1])
    except (OSError, ValueError):
        return out
    return out


def children_of(pid: int) -> list[int]:
    """Direct children of a process (every thread's children file)."""
    kids: list[int] = []
    try:
        for task in os.listdir(f"/proc/{pid}/task"):
            with open(f"/proc/{pid}/task/{task}/children") as f:
                kids += [int(x) for x in f.read().split()]
    except OSError:
        pass
    return kids


def proc_cpu_s(pid: int) -> float | None:
    """User + system CPU seconds of a process from /proc/<pid>/stat (None if gone)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            rest = f.read().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None
    return (int(rest[11]) + int(rest[12])) / CLK_TCK
