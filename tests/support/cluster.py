"""A cluster of network-namespace "hosts" for tests (deploy/netns/cluster.sh), and real
archipel processes started inside them.

``with running_cluster(3, tmp_path) as c:`` (or the ``cluster`` fixture, 3 hosts) builds
hosts ``<prefix>-h1..h3`` with addresses 10.77.0.1..3 behind a bridge in its own namespace,
under a prefix unique to the test, so tests may run side by side. ``c.start(host, args)``
runs ``python -m archipel ARGS`` in a host's namespace as the leader of its own
process group; at the end every group is killed and reaped (``Procs.cleanup``), then the
namespaces are removed, also when the test failed. Without root or ``ip netns`` the tests
that use it are skipped, with the reason. The ``cluster`` fixture is in tests/conftest.py.
"""

from __future__ import annotations

import contextlib
import itertools
import os
import re
import shutil
import signal
import subprocess
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from support.processes import CLI, ROOT, WAIT, WATCH_ARGS, Procs, Watch

SCRIPT = ROOT / "deploy" / "netns" / "cluster.sh"
ROUTER_PORT = 7447
_ids = itertools.count(1)


def unavailable() -> str | None:
    """Why namespace clusters cannot be built here, or None when they can."""
    if os.geteuid() != 0:
        return "network-namespace clusters need root"
    if shutil.which("ip") is None:
        return "iproute2 (`ip`) is not installed"
    name = f"arprobe{os.getpid()}"
    r = subprocess.run(["ip", "netns", "add", name], capture_output=True, text=True)
    if r.returncode != 0:
        return f"`ip netns add` fails here: {r.stderr.strip()[:200]}"
    subprocess.run(["ip", "netns", "del", name], capture_output=True)
    return None


@dataclass(frozen=True)
class Host:
    """One namespace "host": its namespace name, number (1-based) and address."""

    ns: str
    index: int
    address: str

    def endpoint(self, port: int = ROUTER_PORT) -> str:
        """``tcp/<address>:<port>`` on this host."""
        return f"tcp/{self.address}:{port}"


class Cluster(Procs):
    """The hosts of one test and the processes started in them (a :class:`Procs`)."""

    def __init__(self, n: int, tmp: Path, prefix: str | None = None) -> None:
        super().__init__(tmp)
        self.prefix = prefix or f"ar{os.getpid()}x{next(_ids)}"
        self.hosts = [Host(f"{self.prefix}-h{i}", i, f"10.77.0.{i}") for i in range(1, n + 1)]

    def sh(self, *args: str) -> str:
        """Run cluster.sh with this cluster's prefix; its stdout (fails the test on error)."""
        r = subprocess.run(
            ["bash", str(SCRIPT), *args, "--prefix", self.prefix],
            capture_output=True,
            text=True,
            timeout=60,
        )
        if r.returncode != 0:
            pytest.fail(f"cluster.sh {' '.join(args)}: {r.stderr.strip()}")
        return r.stdout

    def host(self, i: int) -> Host:
        """Host number ``i`` (1-based)."""
        return self.hosts[i - 1]

    def cut(self, i: int) -> float:
        """Unplug host ``i`` from the bridge; returns the time.time() of the cut."""
        t = time.time()
        self.sh("cut", str(i))
        return t

    def heal(self, i: int) -> None:
        """Plug host ``i`` back in."""
        self.sh("heal", str(i))

    def command(self, i: int | None, args: list[str]) -> list[str]:
        """The argv that runs ``archipel ARGS`` inside host ``i`` (None: right here)."""
        return [*CLI, *args] if i is None else ["ip", "netns", "exec", self.host(i).ns, *CLI, *args]

    def start(self, args: list[str], name: str = "", host: int | None = 1) -> subprocess.Popen:
        """Start ``archipel ARGS`` in host ``host`` (None: outside the cluster) as its own
        process group."""
        return self.spawn(self.command(host, args), name)

    def run(self, i: int, args: list[str], timeout: float = WAIT) -> subprocess.CompletedProcess:
        """Run ``archipel ARGS`` in host ``i`` to the end (for `ctl`)."""
        return subprocess.run(
            self.command(i, args), cwd=ROOT, capture_output=True, text=True, timeout=timeout
        )

    def watch(self, i: int, endpoint: str, run: str, mode: str = "client") -> Watch:
        """A `ctl watch --json` in host ``i`` (the latest status, see :class:`Watch`)."""
        return HostWatch(self, i, endpoint, run, mode)

    def router(self, i: int = 1, *extra: str, name: str = "router") -> subprocess.Popen:
        """Start `archipel router` on host ``i`` (all addresses, port 7447) and wait until
        it listens."""
        p = self.start(["router", "--listen", f"tcp/0.0.0.0:{ROUTER_PORT}", *extra], name, i)
        deadline = time.monotonic() + WAIT
        while "listening on" not in self.output(p):
            if p.poll() is not None or time.monotonic() > deadline:
                pytest.fail(f"the router on host {i} did not start: {self.output(p)[-2000:]}")
            time.sleep(0.05)
        return p

    def __exit__(self, *exc: object) -> None:
        self.down()

    def down(self) -> None:
        """Kill and reap every process, then remove the namespaces."""
        try:
            self.cleanup()
        finally:
            subprocess.run(
                ["bash", str(SCRIPT), "down", "--prefix", self.prefix],
                capture_output=True,
                timeout=60,
            )


class HostWatch(Watch):
    """:class:`Watch` with its `ctl watch --json` inside a host."""

    def __init__(self, c: Cluster, i: int, endpoint: str, run: str, mode: str) -> None:
        args = ["ctl", "--connect", endpoint, "--mode", mode, "--run", run, "--timeout", "30"]
        self._start(c.command(i, args + WATCH_ARGS), c.tmp / f"watch{c.n}.err", c.procs)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def remove_stale() -> list[str]:
    """Remove the clusters of test runs that are gone without tearing down (a pytest
    killed by a signal runs no teardown): their processes are killed, their namespaces
    removed. Returns the prefixes removed."""
    listing = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
    stale = set()
    for name in (line.split()[0] for line in listing.splitlines() if line.strip()):
        m = re.fullmatch(r"(ar(\d+)x\d+)-(?:h\d+|br)", name)
        if m and not _alive(int(m.group(2))):
            stale.add(m.group(1))
            pids = subprocess.run(["ip", "netns", "pids", name], capture_output=True, text=True)
            for pid in pids.stdout.split():
                with contextlib.suppress(ProcessLookupError, ValueError):
                    os.kill(int(pid), signal.SIGKILL)
    for prefix in sorted(stale):
        subprocess.run(
            ["bash", str(SCRIPT), "down", "--prefix", prefix], capture_output=True, timeout=60
        )
    return sorted(stale)


@contextlib.contextmanager
def running_cluster(n: int, tmp: Path) -> Iterator[Cluster]:
    """A cluster of ``n`` hosts for the block (after removing those of test runs that died
    without tearing down); skips the test when none can be built."""
    why = unavailable()
    if why is not None:
        pytest.skip(why)
    remove_stale()
    with Cluster(n, tmp) as c:
        c.sh("up", str(n))
        yield c
