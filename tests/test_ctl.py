"""`archipel ctl` against a real coordinator: values and island ids the run cannot take are
refused in one line, and --timeout bounds the whole command, also when an island or the
coordinator is frozen.

Every command runs as ``python -m archipel ...`` in its own process group (the ``procs``
fixture kills and reaps them at teardown, also when a test fails).
"""

from __future__ import annotations

import os
import signal
import subprocess
import time

import pytest
from support.processes import Watch, ctl, finish
from support.runs import DTLZ, gens

from archipel.shared.bus.fronts import FULL_EVERY
from archipel.shared.bus.session import free_tcp_port, local_endpoint
from archipel.shared.log.reader import read_log

pytestmark = pytest.mark.slow


def refused(r: subprocess.CompletedProcess, *words: str) -> None:
    """Exit code 2 and one ``error:`` line naming every word; no traceback."""
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1 and lines[0].startswith("error:"), r.stderr
    assert "Traceback" not in r.stderr and all(w in lines[0] for w in words), lines[0]


@pytest.mark.timeout(120)
def test_set_values_and_island_ids_the_run_cannot_take_are_refused(procs, tmp_path):
    e, run = local_endpoint(free_tcp_port()), "sv"
    args = ["coordinator", *DTLZ, "--listen", e, "--run", run, "--islands", "1"]
    args += ["--generations", "1000000", "--population", "20"]
    c = procs.start([*args, "--no-record", "--quiet", "--out", str(tmp_path / "out")], "coord")
    island = procs.start(
        ["island", "--connect", e, "--run", run, "--id", "0", "--timeout", "60"], "island"
    )
    w = Watch(procs, e, run)
    w.until(lambda s: gens(s).get("0", 0) >= 1, "island 0 running")
    refused(ctl(e, run, "set", "migration_interval=²"), "migration_interval", "[1, 1000000]")
    refused(ctl(e, run, "set", f"migration_interval={10**29}"), "migration_interval", "1000000")
    refused(ctl(e, run, "set", "front_every=0"), "front_every", "[1, 1000000]")
    refused(ctl(e, run, "set", "k=99999"), "k", "[1, 4096]")
    refused(ctl(e, run, "pause", "--island", "nope"), "pause", "'nope'", "islands: 0")
    refused(ctl(e, run, "checkpoint", "--island", "0", "--island", "7"), "'7'")
    st = w.until(lambda s: True, "a fresh status")
    assert [i["id"] for i in st["islands"]] == ["0"]  # no record made for a refused id
    assert not st["islands"][0]["paused"]
    # the topology is still published: a valid set after the refused ones takes effect
    r = ctl(e, run, "set", "migration_interval=7", "topology=full")
    assert r.returncode == 0, r.stderr
    w.until(lambda s: s["migration"]["interval"] == 7, "the new migration interval")
    r = ctl(e, run, "pause", "--island", "0")
    assert r.returncode == 0, r.stderr
    w.until(lambda s: s["islands"][0]["paused"], "island 0 paused")
    assert ctl(e, run, "stop").returncode == 0
    assert finish(procs, c) == 0, procs.output(c)
    assert finish(procs, island) == 0, procs.output(island)


def timed_ctl(endpoint: str, run: str, *args: str) -> tuple[subprocess.CompletedProcess, float]:
    """A ctl command and the seconds it took, start to exit."""
    t = time.monotonic()
    r = ctl(endpoint, run, *args)
    return r, time.monotonic() - t


@pytest.mark.timeout(180)
def test_ctl_timeout_bounds_the_command_with_a_frozen_island_or_coordinator(procs, tmp_path):
    e, run = local_endpoint(free_tcp_port()), "to"
    args = ["coordinator", *DTLZ, "--listen", e, "--run", run, "--islands", "2"]
    args += ["--generations", "1000000", "--population", "20", "--no-record", "--quiet"]
    c = procs.start([*args, "--out", str(tmp_path / "out")], "coord")
    isl = [
        procs.start(["island", "--connect", e, "--run", run, "--id", i, "--timeout", "60"], i)
        for i in "01"
    ]
    w = Watch(procs, e, run)
    w.until(lambda s: len(gens(s)) == 2 and min(gens(s).values()) >= 1, "both islands running")
    # the bounds leave room for a loaded machine; a close that waits for the frozen peer's
    # handshake takes 10 s more
    r, base = timed_ctl(e, run, "--timeout", "3", "status")
    assert r.returncode == 0, r.stderr
    # a frozen island: the coordinator answers, and ctl is not held up by the island
    os.killpg(isl[1].pid, signal.SIGSTOP)
    r, frozen_island = timed_ctl(e, run, "--timeout", "3", "status")
    assert r.returncode == 0 and "island" in r.stdout, r.stderr
    assert frozen_island < base + 6.0, (base, frozen_island)
    os.killpg(isl[1].pid, signal.SIGCONT)
    # a frozen coordinator: nothing answers within --timeout, exit 3 soon after
    os.killpg(c.pid, signal.SIGSTOP)
    r, frozen_coordinator = timed_ctl(e, run, "--timeout", "1", "status")
    os.killpg(c.pid, signal.SIGCONT)
    assert r.returncode == 3 and "within 1 s" in r.stderr, r.stderr
    assert frozen_coordinator < base + 6.0, (base, frozen_coordinator)
    print(
        f"ctl status: {base:.2f} s, island frozen {frozen_island:.2f} s (--timeout 3), "
        f"coordinator frozen {frozen_coordinator:.2f} s (--timeout 1)"
    )


@pytest.mark.timeout(300)
def test_ctl_front_makes_the_island_send_a_full_front(procs, tmp_path):
    """`ctl front --island 0` reaches island 0 as a control command and its next front
    carries every member (full), off the periodic full fronts."""
    e, run, out = local_endpoint(free_tcp_port()), "fr", tmp_path / "out"
    args = ["coordinator", *DTLZ, "--listen", e, "--run", run, "--islands", "1"]
    args += ["--generations", "1000000", "--population", "16", "--front-every", "2"]
    c = procs.start([*args, "--quiet", "--out", str(out)], "coord")
    island = procs.start(["island", "--connect", e, "--run", run, "--id", "0"], "island")
    w = Watch(procs, e, run)
    g = w.until(lambda s: gens(s).get("0", 0) >= 20, "island 0 running")["islands"][0]["gen"]
    for _ in range(2):  # twice: one answer may fall on a periodic full front by chance
        r = ctl(e, run, "front", "--island", "0")
        assert r.returncode == 0, r.stderr
        g = w.until(lambda s, g=g: gens(s).get("0", 0) >= g + 40, "40 generations more")
        g = g["islands"][0]["gen"]
    assert ctl(e, run, "stop").returncode == 0
    assert finish(procs, c) == 0, procs.output(c)
    assert finish(procs, island) == 0, procs.output(island)

    order = [
        (r.message.kind, r.message.body)
        for r in read_log(out / "bus.mcap").records()
        if r.message is not None and r.message.kind in ("control", "front")
    ]
    asked = [i for i, (k, b) in enumerate(order) if k == "control" and b["command"] == "front"]
    assert len(asked) == 2 and all(order[i][1]["target"] == ["0"] for i in asked), asked
    extra = [
        i for i, (k, b) in enumerate(order) if k == "front" and b["full"] and b["seq"] % FULL_EVERY
    ]
    assert extra and all(i > asked[0] for i in extra), (asked, extra)
