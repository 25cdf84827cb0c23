"""Faults across machines: real archipel processes in network-namespace hosts, real TCP
between them through `archipel router` (tests/support/cluster.py, deploy/netns/cluster.sh).

Deployment: a router and the coordinator on host 1 (10.77.0.1), one island on each of
hosts 2 and 3; every session is a zenoh *client*, so all traffic really crosses the
router (peers would gossip and connect to each other directly). Test (c) adds a router on
each island host, meshed with host 1's, as deploy/README.md recommends. What the tests read:
the coordinator's run folder (summary.json, events.json, front.json) and its bus.mcap.
"""

from __future__ import annotations

import csv
import filecmp
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from support.cluster import Cluster
from support.processes import CLI, ROOT, finish
from support.runs import DTLZ, gens, load_front, logged, until_logged

from archipel.cli.router import RX_THREADS
from archipel.coordinator.archive import dominated_or_equal
from archipel.shared.bus import keys
from archipel.shared.bus.session import (
    BLOCK_WAIT_KEY,
    CLUSTER,
    free_tcp_port,
    is_cluster,
    local_endpoint,
    make_config,
    opened,
)
from archipel.shared.log.reader import Record, read_log
from archipel.shared.moea.population import Population

LEASE_S = CLUSTER["transport/link/tx/lease"] / 1000
FAIL_GRACE_S = 1.0  # CoordinatorOptions.fail_grace: a vanished island's time to say goodbye
SLACK_S = 1.5  # scheduling on a loaded 2-core machine
# A silent link is closed after one lease without traffic (keep-alives every lease/4), and a
# starved coordinator logs the DELETE later still: CI saw 4.0 s at load ~8. The test bounds
# detection well below zenoh's default 10 s lease; bench/bench_cluster.py measures it.
NOTICE_S = 2 * LEASE_S + SLACK_S


# -- the cluster settings, the router command, cluster.sh -------------------------------------
def _at(cfg: Any, path: str) -> Any:
    return json.loads(cfg.get_json(path))


def test_cluster_settings_go_to_routers_clients_and_sessions_off_loopback(tmp_path):
    lease, retry = "transport/link/tx/lease", "connect/retry"
    cases = {
        ("peer", "tcp/127.0.0.1:7447"): False,  # archipel run: zenoh's defaults
        ("peer", "tcp/[::1]:7447"): False,
        ("peer", "tcp/10.77.0.1:7447"): True,
        ("peer", "tcp/0.0.0.0:7447"): True,
        ("client", "tcp/127.0.0.1:7447"): True,  # a client of this host's router
        ("router", "tcp/127.0.0.1:7447"): True,
    }
    for (mode, endpoint), want in cases.items():
        assert is_cluster(mode, [endpoint]) is want, (mode, endpoint)
        cfg = make_config(mode, connect=[endpoint])
        assert _at(cfg, lease) == (2000 if want else 10000), (mode, endpoint)
        assert (_at(cfg, retry) is not None) is want
        # a blocked publication gives up within half a lease on clusters (zenoh: 5 s)
        assert _at(cfg, BLOCK_WAIT_KEY) == (1_000_000 if want else 5_000_000), (mode, endpoint)
    assert _at(make_config("client", connect=["tcp/h:1"], lease_ms=3000), lease) == 3000
    for ms, wait in ((3000, 1_000_000), (1000, 500_000)):  # never more than half the lease
        cfg = make_config("client", connect=["tcp/h:1"], lease_ms=ms)
        assert _at(cfg, BLOCK_WAIT_KEY) == wait, ms
    assert _at(make_config("peer", lease_ms=4000), BLOCK_WAIT_KEY) == 2_000_000
    assert _at(make_config("client", connect=["tcp/h:1"], cluster=False), lease) == 10000
    f = tmp_path / "z.json5"
    f.write_text("{transport: {link: {tx: {lease: 5000}}}}")
    cfg = make_config("client", connect=["tcp/h:1"], config_file=str(f))
    assert _at(cfg, lease) == 5000  # the file's own value wins
    assert _at(cfg, retry) == CLUSTER["connect/retry"]  # where it says nothing, CLUSTER


def _threads(pid: int, prefix: str) -> int:
    """How many threads of process ``pid`` have a name starting with ``prefix``."""
    tasks = Path(f"/proc/{pid}/task").iterdir()
    return sum((t / "comm").read_text().startswith(prefix) for t in tasks)


@pytest.mark.timeout(60)
def test_router_listens_stops_cleanly_on_sigterm_and_refuses_a_busy_port(procs):  # noqa: F811
    endpoint = local_endpoint(free_tcp_port())
    p = procs.start(["router", "--listen", endpoint], "router")
    deadline = time.monotonic() + 30
    while "listening on" not in procs.output(p):
        assert p.poll() is None and time.monotonic() < deadline, procs.output(p)
        time.sleep(0.05)
    assert f"listening on {endpoint} (lease 2000 ms, multicast off)" in procs.output(p)
    # spare receive threads: a link to a host that stopped reading must not stall the rest
    with opened(make_config("client", connect=[endpoint])):  # zenoh starts rx threads lazily
        deadline = time.monotonic() + 10
        while (rx := _threads(p.pid, "rx-")) < RX_THREADS and time.monotonic() < deadline:
            time.sleep(0.05)
    assert rx == RX_THREADS
    busy = procs.start(["router", "--listen", endpoint], "busy")
    assert finish(procs, busy, timeout=30) == 2
    assert "error: cannot start the router:" in procs.output(busy)
    assert "Address already in use" in procs.output(busy)
    assert "Traceback" not in procs.output(busy)
    os.kill(p.pid, signal.SIGTERM)
    assert finish(procs, p, timeout=30) == 0
    assert procs.output(p).rstrip().endswith("router stopped")


def test_router_rx_threads_leave_a_zenoh_runtime_from_the_environment_alone():
    env = {**os.environ, "ZENOH_RUNTIME": "(rx: (worker_threads: 3))"}
    argv = [*CLI, "router", "--rx-threads", "4"]
    r = subprocess.run(argv, cwd=ROOT, env=env, capture_output=True, text=True, timeout=30)
    assert r.returncode == 2, r.stderr
    assert "--rx-threads: ZENOH_RUNTIME is set" in r.stderr and "Traceback" not in r.stderr


def test_cluster_sh_builds_isolated_hosts_and_cut_heal_down_are_idempotent(cluster):  # noqa: F811
    c = cluster
    c.sh("up", "3")  # again: nothing changes
    listing = c.sh("list").split("\n")
    assert [x.split()[:3] for x in listing if x] == [[h.ns, h.address, "UP"] for h in c.hosts]
    probe = "import socket; s = socket.socket(); s.settimeout(1); print(s.connect_ex(('{}', 9)))"

    def reach(src: int, dst: int) -> bool:  # refused (111) means the host answered
        r = subprocess.run(
            [
                "ip",
                "netns",
                "exec",
                c.host(src).ns,
                sys.executable,
                "-c",
                probe.format(c.host(dst).address),
            ],
            capture_output=True,
            text=True,
            timeout=30,
        )
        return r.stdout.strip() == "111"

    assert reach(2, 3) and reach(3, 1)
    c.cut(3)
    c.cut(3)
    assert not reach(2, 3) and reach(2, 1)
    c.heal(3)
    c.heal(3)
    assert reach(2, 3)
    assert not [
        n
        for n in subprocess.run(["ip", "link"], capture_output=True, text=True).stdout.split()
        if c.prefix in n
    ]
    c.sh("down")
    c.sh("down")
    names = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
    assert c.prefix not in names


def wait_output(c: Cluster, p: Any, text: str, timeout: float = 30.0) -> str:
    """Wait until a process has printed ``text``; its output so far."""
    deadline = time.monotonic() + timeout
    while text not in (out := c.output(p)):
        assert p.poll() is None and time.monotonic() < deadline, f"no {text!r} in {out}"
        time.sleep(0.05)
    return out


def test_the_zenohd_configs_carry_the_cluster_settings_and_form_a_mesh(cluster):  # noqa: F811
    import zenoh

    c, files = cluster, [ROOT / "deploy" / "zenohd" / f"router-{x}.json5" for x in "ab"]
    for f in files:
        cfg = zenoh.Config.from_file(str(f))
        for key, value in CLUSTER.items():
            assert _at(cfg, key) == value, (f.name, key)
        assert _at(cfg, "mode") == "router" and _at(cfg, "timestamping/enabled") is True
        assert _at(cfg, "scouting/multicast/enabled") is False
    assert _at(zenoh.Config.from_file(str(files[1])), "connect/endpoints") == [c.host(1).endpoint()]
    a = c.start(["router", "--zenoh-config", str(files[0]), "-v"], "router-a", 1)
    b = c.start(["router", "--zenoh-config", str(files[1]), "-v"], "router-b", 2)
    assert "listening on tcp/0.0.0.0:7447" in wait_output(c, a, "listening on")
    wait_output(c, a, "router: router ")  # B dialled A: each sees the other as a router
    wait_output(c, b, "router: router ")


# -- faults on the cluster ---------------------------------------------------------------------
def coordinator(c: Cluster, out: Path, run: str, *extra: str, connect: tuple[str, ...] = ()):
    """`archipel coordinator` on host 1, a client of the router(s), 2 islands expected."""
    ends = [a for e in (connect or (c.host(1).endpoint(),)) for a in ("--connect", e)]
    args = ["coordinator", *DTLZ, *ends, "--mode", "client", "--run", run, "--islands", "2"]
    return c.start([*args, "--out", str(out), "--quiet", *extra], "coordinator", 1)


def island(c: Cluster, host: int, run: str, endpoint: str | None = None):
    """One `archipel island` on ``host``, a client of ``endpoint`` (host 1's router)."""
    e = endpoint or c.host(1).endpoint()
    return c.start(["island", "--connect", e, "--mode", "client", "--run", run], f"i{host}", host)


def log_records(out: Path) -> list[Record]:
    """Every message of the coordinator's bus.mcap."""
    return list(read_log(out / "bus.mcap").records())


def t_s(r: Record) -> float:
    """A record's receive time (log_time) in seconds since the epoch."""
    return r.log_time / 1e9


def front_of(body: dict[str, Any]) -> Population:
    """A coordinator/front message body as a Population."""
    return Population(*(np.asarray(body[k]) for k in ("X", "F", "V", "CV")))


@pytest.mark.slow
@pytest.mark.timeout(400)
def test_islands_on_two_hosts_give_the_front_a_local_run_gives(cluster, tmp_path):  # noqa: F811
    """sync migration makes a run a function of its seed, so the cluster run (router and
    coordinator on host 1, islands on hosts 2 and 3) must write exactly the merged front of
    `archipel run` here: zero tolerance, no hypervolume band to justify."""
    c = cluster
    same = ["--population", "40", "--generations", "150", "--seed", "4"]
    same += ["--migration-mode", "sync", "--migration-interval", "5"]
    local_args = ["run", *DTLZ, "--islands", "2", *same, "--out", str(tmp_path / "local")]
    local = c.start(local_args, "local", host=None)
    c.router(1)
    out = tmp_path / "cluster"
    p = coordinator(c, out, "a", *same)
    islands = [island(c, 2, "a"), island(c, 3, "a")]
    assert finish(c, p, timeout=300) == 0, c.output(p)
    assert finish(c, local, timeout=300) == 0, c.output(local)
    for i in islands:
        assert finish(c, i) == 0, c.output(i)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["termination"].startswith("generations")
    assert sorted(summary["islands"]) == ["0", "1"]
    assert all(s["state"] == "finished" for s in summary["islands"].values())
    ref = json.loads((tmp_path / "local" / "summary.json").read_text())
    assert summary["archive"]["hv"] == ref["archive"]["hv"] > 0
    assert filecmp.cmp(out / "front.csv", tmp_path / "local" / "front.csv", shallow=False)
    crossed = [r for r in log_records(out) if r.kind == "migrants"]
    assert {(r.message.body["src"], r.message.body["dst"]) for r in crossed} == {
        ("0", "1"),
        ("1", "0"),
    }


@pytest.mark.slow
@pytest.mark.timeout(400)
def test_a_cut_host_is_noticed_within_the_lease_and_nothing_merged_is_lost(cluster, tmp_path):  # noqa: F811
    """Unplug island host 3 mid-run: its token goes within two leases (+ slack), the
    coordinator calls it failed fail_grace later, the run finishes on host 2's island, and
    the archive the coordinator had published before the cut is covered by the final one."""
    c = cluster
    c.router(1)
    out = tmp_path / "out"
    run = ["--population", "40", "--generations", "2500", "--front-every", "20"]
    p = coordinator(c, out, "b", *run, "--archive-size", "1000000")
    i2, i3 = island(c, 2, "b"), island(c, 3, "b")
    w = c.watch(1, c.host(1).endpoint(), "b")
    w.until(lambda s: len(gens(s)) == 2 and min(gens(s).values()) >= 100, "both islands running")
    victim = next(i for i, st in w.islands().items() if st["pid"] == i3.pid)
    cut = c.cut(3)
    assert finish(c, p, timeout=300) == 0, c.output(p)
    assert i2.poll() is not None or finish(c, i2) == 0

    recs = log_records(out)
    gone = [
        t_s(r)
        for r in recs
        if r.liveliness
        and not r.liveliness["alive"]
        and r.liveliness["key"].endswith(f"/island/{victim}")
    ]
    failed = [
        t_s(r)
        for r in recs
        if r.kind == "events"
        and r.message.body["event"] == "failed"
        and r.message.body["island"] == victim
    ]
    assert gone and failed, "no liveliness DELETE or failed event for the cut island"
    print(f"token gone {gone[0] - cut:.2f} s, failed {failed[0] - cut:.2f} s after the cut")
    assert gone[0] - cut <= NOTICE_S, f"token gone {gone[0] - cut:.2f} s after the cut"
    assert failed[0] - cut <= NOTICE_S + FAIL_GRACE_S, f"{failed[0] - cut:.2f} s"
    assert failed[0] - cut >= LEASE_S * 0.5, "noticed before any lease could expire?"

    summary = json.loads((out / "summary.json").read_text())
    assert summary["termination"].startswith("generations")
    assert summary["islands"][victim]["state"] == "failed"
    (other,) = set(summary["islands"]) - {victim}
    assert summary["islands"][other]["state"] == "finished"
    before = [r for r in recs if r.kind == "coordinator_front" and t_s(r) <= cut]
    assert before, "no merged front published before the cut"
    final = load_front(out / "front.json")
    assert dominated_or_equal(front_of(before[-1].message.body), final)
    hv = [float(r["hv"]) for r in csv.DictReader((out / "archive.csv").open())]
    assert all(b >= a - 1e-12 for a, b in zip(hv, hv[1:], strict=False))


@pytest.mark.slow
@pytest.mark.timeout(400)
def test_a_restarted_core_router_is_rejoined_and_migration_resumes(cluster, tmp_path):  # noqa: F811
    """Routers on all three hosts, 2 and 3 meshed with 1; each island is a client of its
    own host's router, the coordinator of host 1's with host 2's as a second endpoint. Kill
    host 1's router and start it again: the coordinator fails over to host 2's router, the
    routers of hosts 2 and 3 reconnect to the new one, and migrants and stats from host 3
    reach the coordinator again; the run finishes with both islands."""
    c = cluster
    r1 = c.router(1)
    r2 = c.router(2, "--connect", c.host(1).endpoint(), "-v", name="router2")
    c.router(3, "--connect", c.host(1).endpoint(), name="router3")
    out = tmp_path / "out"
    run = ["--population", "40", "--generations", "1000000", "--wall-time", "20"]
    p = coordinator(
        c,
        out,
        "c",
        *run,
        "--migration-interval",
        "5",
        connect=("tcp/127.0.0.1:7447", c.host(2).endpoint()),
    )
    i2 = island(c, 2, "c", "tcp/127.0.0.1:7447")
    i3 = island(c, 3, "c", "tcp/127.0.0.1:7447")
    w = c.watch(1, "tcp/127.0.0.1:7447", "c")
    w.until(lambda s: len(gens(s)) == 2 and min(gens(s).values()) >= 100, "both islands running")
    ids = {st["pid"]: i for i, st in w.islands().items()}
    far, near = ids[i3.pid], ids[i2.pid]  # host 3's island reaches host 1 only via router 1
    killed = time.time()
    os.killpg(r1.pid, signal.SIGKILL)
    r1.wait(10)
    time.sleep(2.0)  # an outage longer than the lease
    back = time.time()
    c.router(1, name="router1b")
    # from host 3 the coordinator's queryables are reachable again only through the new
    # router 1 and router 2, where the coordinator declared them again after failing over
    ask = ["ctl", "--connect", "tcp/127.0.0.1:7447", "--mode", "client", "--run", "c"]
    st = c.run(3, [*ask, "--timeout", "15", "--json", "status"])
    assert st.returncode == 0, st.stderr
    assert len(json.loads(st.stdout)["islands"]) == 2
    assert finish(c, p, timeout=300) == 0, c.output(p)

    recs = log_records(out)

    def from_far(kind: str, after: float) -> list[Record]:
        return [
            r
            for r in recs
            if r.kind == kind
            and t_s(r) > after
            and (r.message.body.get("src") if kind == "migrants" else r.message.body["island"])
            == far
        ]

    assert not [r for r in from_far("stats", killed + 0.5) if t_s(r) < back], "no outage seen?"
    again = from_far("stats", back)
    assert again, "nothing from host 3's island after the router came back"
    migrants = from_far("migrants", back)
    assert migrants and all(r.message.body["dst"] == near for r in migrants)
    # host 2's island consumed batches host 3's island sent after the restart
    late = {r.message.body["batch"] for r in migrants}
    consumed = {
        b
        for r in recs
        if r.kind == "stats" and r.message.body["island"] == near
        for src, b in r.message.body["consumed"]
        if src == far
    }
    assert late & consumed, "no batch sent after the restart was consumed"
    lines = c.output(r2).splitlines()
    clients = [x for x in lines if "client" in x and "connected" in x]  # island, coordinator
    assert len(clients) >= 2, f"the coordinator never reached router 2: {lines}"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["termination"].startswith("wall")
    assert {s["state"] for s in summary["islands"].values()} == {"finished"}
    print(f"reconnected {t_s(again[0]) - back:.2f} s after the router was started again")


def finished_without_failures(
    c: Cluster, p: subprocess.Popen, islands: list[subprocess.Popen], out: Path
) -> tuple[dict, list[dict]]:
    """Wait for the coordinator and the islands to exit 0; the run ended on the generations
    rule with every island finished and none ever failed. Its summary and events."""
    assert finish(c, p, timeout=300) == 0, c.output(p)  # generous: loaded cores run slower
    for i in islands:
        assert finish(c, i) == 0, c.output(i)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["termination"].startswith("generations"), summary["termination"]
    assert {s["state"] for s in summary["islands"].values()} == {"finished"}
    events = json.loads((out / "events.json").read_text())
    assert not [e for e in events if e["event"] == "failed"], events
    return summary, events


@pytest.mark.slow
@pytest.mark.timeout(800)
def test_the_only_router_down_for_longer_than_the_lease_fails_no_island(cluster, tmp_path):  # noqa: F811
    """One router, every session its client: while it is down the coordinator loses every
    token, but the outage is its own, so it defers the verdicts; when the router is back the
    tokens return and the run finishes on the generations rule with both islands."""
    c = cluster
    r1 = c.router(1)
    out = tmp_path / "out"
    # enough generations that no island finishes during the outage (a few seconds; an
    # island does ~50-150 generations a second here), not so many that the rest of the run
    # outlasts the bound when both cores are loaded
    p = coordinator(c, out, "d", "--population", "40", "--generations", "4000")
    islands = [island(c, 2, "d"), island(c, 3, "d")]
    w = c.watch(2, c.host(1).endpoint(), "d")
    w.until(lambda s: len(gens(s)) == 2 and min(gens(s).values()) >= 100, "both islands running")
    os.killpg(r1.pid, signal.SIGKILL)
    r1.wait(10)
    time.sleep(LEASE_S + FAIL_GRACE_S + 1.0)  # longer than the lease plus the fail grace
    c.router(1, "-v", name="router1b")
    _, events = finished_without_failures(c, p, islands, out)
    assert any("verdicts deferred" in e["reason"] for e in events)


@pytest.mark.slow
@pytest.mark.timeout(800)
def test_islands_that_finish_while_the_only_router_is_down_send_their_final_front_again(
    cluster,  # noqa: F811
    tmp_path,
):
    """The only router dies shortly before the islands reach their limit: their final
    front, statistics and checkpoint go nowhere. They wait for the coordinator's token to
    come back and send them again, so the run ends with both islands finished, at their
    limit, and nothing marked failed."""
    c = cluster
    r1 = c.router(1)
    out = tmp_path / "out"
    limit = 1500
    p = coordinator(c, out, "f", "--population", "40", "--generations", str(limit))
    islands = [island(c, 2, "f"), island(c, 3, "f")]
    w = c.watch(2, c.host(1).endpoint(), "f")
    # well before the limit: the status a watch shows lags the islands (seconds when the
    # cores are loaded), and an island that reaches its limit before the router is gone
    # confirms its final and leaves, which is not the case under test
    w.until(lambda s: len(gens(s)) == 2 and min(gens(s).values()) >= limit - 700, "islands near")
    os.killpg(r1.pid, signal.SIGKILL)
    r1.wait(10)
    waiting = "no coordinator in sight"
    deadline = time.monotonic() + 180
    while not all(waiting in c.output(i) for i in islands):
        assert time.monotonic() < deadline, [c.output(i)[-1500:] for i in islands]
        assert all(i.poll() is None for i in islands), [c.output(i)[-1500:] for i in islands]
        time.sleep(0.2)
    c.router(1, name="router1b")
    summary, _ = finished_without_failures(c, p, islands, out)
    assert {s["generations"] for s in summary["islands"].values()} == {limit}
    # every island's final checkpoint reached the log (twice when the first one got through
    # just before the router died: the coordinator takes a repeated final as the same)
    final = {
        r.message.body["island"]
        for r in log_records(out)
        if r.kind == "checkpoint" and r.message.body["reason"] == "final"
    }
    assert final == set(summary["islands"])


@pytest.mark.slow
@pytest.mark.timeout(1500)
def test_a_killed_coordinator_resumed_from_its_log_completes_the_run(cluster, tmp_path):  # noqa: F811
    """(d) Kill the coordinator (host 1) mid-run; the islands on hosts 2 and 3 evolve on;
    `archipel coordinator --resume` from its log, on host 1 again, takes them back and the
    run completes, with nothing merged before the kill lost and a new log beside the old."""
    c = cluster
    c.router(1)
    out = tmp_path / "out"
    limit = 6000
    grow = ["--archive-size", "1000000"]  # unbounded: nothing merged may be trimmed either
    p = coordinator(c, out, "e", "--population", "40", "--generations", str(limit), *grow)
    e = c.host(1).endpoint()
    islands = [
        c.start(["island", "--connect", e, "--mode", "client", "--run", "e", "--id", i], f"i{i}", h)
        for i, h in (("0", 2), ("1", 3))
    ]
    w = c.watch(1, e, "e")
    w.until(lambda s: len(gens(s)) == 2 and min(gens(s).values()) >= 300, "both islands running")
    log = out / "bus.mcap"
    until_logged(log, logged(keys.coordinator_front("e")), "a merged front in a flushed chunk")
    os.killpg(p.pid, signal.SIGKILL)
    p.wait(10)
    before = [r for r in read_log(log).records() if r.kind == "coordinator_front"]
    assert before, "nothing merged before the kill"
    resume = ["coordinator", "--resume", str(log), "--connect", e, "--mode", "client"]
    p2 = c.start([*resume, "--rejoin-wait", "30", "--quiet"], "resumed", 1)
    # the islands still have most of their 6000 generations to go: about a minute on a
    # quiet machine, over two when both cores are loaded and
    # over seven at a load of 80
    assert finish(c, p2, timeout=1200) == 0, c.output(p2)
    for i in islands:
        assert finish(c, i) == 0, c.output(i)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["termination"].startswith("generations"), summary["termination"]
    for i in ("0", "1"):
        assert summary["islands"][i]["state"] == "finished"
        assert summary["islands"][i]["generations"] == limit
    assert read_log(out / "bus.1.mcap", strict=True).complete
    events = [(x["event"], x["island"]) for x in json.loads((out / "events.json").read_text())]
    assert ("joined", "0") in events and ("joined", "1") in events
    assert dominated_or_equal(front_of(before[-1].message.body), load_front(out / "front.json"))
