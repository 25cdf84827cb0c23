"""Real ``python -m archipel`` processes for the system tests: each the leader of its own
process group, killed and reaped at teardown (:class:`Procs`, the ``procs`` fixture), and
the status of a run as `archipel ctl watch --json` prints it (:class:`Watch`).
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[2]
CLI = [sys.executable, "-m", "archipel"]
WAIT = 180.0  # the longest any single step may take before a test gives up (a loaded machine
# starts a process in tens of seconds)


class Procs:
    """Child processes of one test, each the leader of its own process group; a context
    manager whose exit kills every group and reaps every child (also when a test fails)."""

    def __init__(self, tmp: Path) -> None:
        self.tmp = tmp
        self.procs: list[subprocess.Popen] = []
        self.n = 0

    def __enter__(self) -> Procs:
        return self

    def __exit__(self, *exc: object) -> None:
        self.cleanup()

    def spawn(self, argv: list[str], name: str = "") -> subprocess.Popen:
        """Start ``argv`` as its own process group, stdout and stderr to ``<name>.out`` and
        ``<name>.err`` in the test's folder, registered for cleanup."""
        self.n += 1
        tag = name or f"p{self.n}"
        out = open(self.tmp / f"{tag}.out", "w")  # noqa: SIM115 - closed with the process
        err = open(self.tmp / f"{tag}.err", "w")  # noqa: SIM115
        p = subprocess.Popen(
            argv,
            cwd=ROOT,
            stdout=out,
            stderr=err,
            stdin=subprocess.DEVNULL,
            start_new_session=True,
        )
        p.tag, p.files = tag, (out, err)  # type: ignore[attr-defined]
        self.procs.append(p)
        return p

    def start(self, args: list[str], name: str = "") -> subprocess.Popen:
        """Start ``archipel ARGS`` (see :meth:`spawn`)."""
        return self.spawn([*CLI, *args], name)

    def output(self, p: subprocess.Popen) -> str:
        """What ``p`` wrote so far, stdout then stderr."""
        for f in p.files:  # type: ignore[attr-defined]
            f.flush()
        tag = p.tag  # type: ignore[attr-defined]
        return (self.tmp / f"{tag}.out").read_text() + (self.tmp / f"{tag}.err").read_text()

    def out(self, p: subprocess.Popen) -> str:
        """What ``p`` wrote to stdout so far."""
        p.files[0].flush()  # type: ignore[attr-defined]
        return (self.tmp / f"{p.tag}.out").read_text()  # type: ignore[attr-defined]

    def err(self, p: subprocess.Popen) -> str:
        """What ``p`` wrote to stderr so far."""
        p.files[1].flush()  # type: ignore[attr-defined]
        return (self.tmp / f"{p.tag}.err").read_text()  # type: ignore[attr-defined]

    def cleanup(self) -> None:
        """SIGTERM, then SIGKILL, every group still alive; reap each leader, close its files."""
        for p in self.procs:
            for sig, wait in ((signal.SIGTERM, 5.0), (signal.SIGKILL, 5.0)):
                if not group_alive(p.pid):
                    break
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(p.pid, sig)
                deadline = time.monotonic() + wait
                while group_alive(p.pid) and time.monotonic() < deadline:
                    with contextlib.suppress(subprocess.TimeoutExpired):
                        p.wait(timeout=0.1)
            with contextlib.suppress(subprocess.TimeoutExpired):
                p.wait(timeout=5)
            for f in p.files:  # type: ignore[attr-defined]
                f.close()


def group_alive(pgid: int) -> bool:
    """True while any process of the group exists (a reaped leader's children included)."""
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # pragma: no cover
        return True
    # the leader may be a zombie we have not reaped yet: reap it if it is done
    return not _only_zombie_leader(pgid)


def _only_zombie_leader(pgid: int) -> bool:
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
        except OSError:
            continue
        fields = stat.rsplit(")", 1)[1].split()
        state, pgrp = fields[0], int(fields[2])
        if pgrp == pgid and not (int(d.name) == pgid and state == "Z"):
            return False
    return True


def finish(procs: Procs, p: subprocess.Popen, timeout: float = WAIT) -> int:
    """Wait for a command to exit; then its whole process group must be gone too."""
    try:
        code = p.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        pytest.fail(f"{p.args[3:6]} did not exit in {timeout} s:\n{procs.output(p)[-3000:]}")
    deadline = time.monotonic() + 10
    while group_alive(p.pid) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not group_alive(p.pid), f"{p.args[3]} left processes behind"
    return code


def archipel(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    """A short ``archipel ARGS``, run to its end; its output captured."""
    return subprocess.run([*CLI, *args], cwd=ROOT, capture_output=True, text=True, timeout=timeout)


def ctl(endpoint: str, run: str, *args: str) -> subprocess.CompletedProcess:
    """``archipel ctl --connect ENDPOINT --run RUN ARGS``, run to its end."""
    return archipel("ctl", "--connect", endpoint, "--run", run, *args, timeout=WAIT)


# -- status through `archipel ctl watch --json` --------------------------------------------------
WATCH_ARGS = ["watch", "--json", "--interval", "0.2"]


class Watch:
    """The latest coordinator status, read from a background `ctl watch --json`."""

    def __init__(self, procs: Procs, endpoint: str, run: str) -> None:
        args = CLI + ["ctl", "--connect", endpoint, "--run", run, "--timeout", "30"]
        self._start(args + WATCH_ARGS, procs.tmp / "watch.err", procs.procs)

    def _start(self, command: list[str], err: Path, registry: list[subprocess.Popen]) -> None:
        """Start ``command`` (a `ctl ... watch --json`), registered for cleanup."""
        self.latest: dict[str, Any] | None = None
        self.lines = 0
        self.err = err
        self.p = subprocess.Popen(
            command,
            cwd=ROOT,
            stdout=subprocess.PIPE,
            stderr=self.err.open("w"),
            stdin=subprocess.DEVNULL,
            text=True,
            start_new_session=True,
        )
        self.p.tag, self.p.files = "watch", ()  # type: ignore[attr-defined]
        registry.append(self.p)
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.p.stdout is not None
        for line in self.p.stdout:
            with contextlib.suppress(ValueError):
                self.latest = json.loads(line)
                self.lines += 1

    def until(self, pred: Callable[[dict[str, Any]], bool], what: str, timeout: float = WAIT):
        """The first fresh status that satisfies ``pred``; fails the test after ``timeout``."""
        deadline = time.monotonic() + timeout
        seen = self.lines
        while time.monotonic() < deadline:
            st = self.latest
            if st is not None and self.lines > seen and pred(st):
                return st
            if self.p.poll() is not None:
                time.sleep(0.3)  # the reader thread may still hold the last lines
                st = self.latest
                if st is not None and self.lines > seen and pred(st):
                    return st
                pytest.fail(
                    f"ctl watch ended while waiting for {what}: {self.err.read_text()[-3000:]}"
                    f"\nlast status: {json.dumps(st)[:2000]}"
                )
            time.sleep(0.05)
        pytest.fail(f"timed out waiting for {what}; last status: {json.dumps(self.latest)[:2000]}")

    def islands(self) -> dict[str, dict[str, Any]]:
        """The latest status's islands by id."""
        return {i["id"]: i for i in (self.latest or {}).get("islands", [])}
