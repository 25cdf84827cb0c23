"""Slurm over several hosts, really: ``deploy/slurm/multi-node.sh`` builds network-namespace
hosts on this machine, slurmctld on the first and slurmd on four more, each host with its
own name and address, munge authenticating them; the test submits
``deploy/slurm/archipel.sbatch`` there, so the router, the coordinator and the islands run
as job steps spread over the four nodes.

It checks that every island joined from the node Slurm put it on, that migrants crossed
hosts and were consumed there, that the run ended on its generation limit and that its log
re-executes (``archipel replay --verify``). The cluster is always brought down (also when a
test fails) and nothing of it may be left running. The short form (16 islands) runs in CI;
the 64-island form only when selected with ``-m slurm64``. Needs root and ``ip netns``.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import time
from collections import Counter
from collections.abc import Iterator
from pathlib import Path

import pytest
from support.cluster import unavailable
from support.proc_scan import live_processes

from archipel.shared.log.reader import read_log

ROOT = Path(__file__).resolve().parents[1]
SLURM = ROOT / "deploy" / "slurm"
MULTI_NODE = SLURM / "multi-node.sh"
NODES = 4
CPUS = 16  # per node, as slurm.conf says (the nodes share this machine's two cores)
PREFIX = "asl"
POPULATION = 20


def _skip_reason() -> str | None:
    if shutil.which("sbatch") is None and shutil.which("apt-get") is None:
        return "Slurm is not installed and there is no apt-get to install it"
    return unavailable()


pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(_skip_reason() is not None, reason=_skip_reason() or ""),
]


def _leftover(
    nets: set[str], mark: str, keep: tuple[str, ...] = (), wait: float = 15
) -> dict[int, str]:
    """Processes in the network namespaces ``nets`` (``net:[inode]``), or whose command line
    holds ``mark``, except those whose name starts with one of ``keep``, after waiting up to
    ``wait`` seconds for them to end. Only this cluster's: other tests run Slurm too."""
    deadline = time.monotonic() + wait
    while True:
        found = {
            pid: cmd
            for pid, p in live_processes().items()
            for cmd in (f"{p.comm} {p.cmdline}",)
            if (p.net in nets or mark in cmd) and not cmd.startswith(keep)
        }
        if not found or time.monotonic() > deadline:
            return found
        time.sleep(0.2)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


def _remove_stale() -> None:
    """Bring down the clusters of test runs that died without tearing down (their prefix
    holds the pid of their pytest)."""
    listing = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
    for prefix in sorted(set(re.findall(rf"^({PREFIX}(\d+))-h\d+", listing, re.M))):
        if not _alive(int(prefix[1])):
            subprocess.run(["bash", str(MULTI_NODE), "down", "--prefix", prefix[0]], timeout=120)


class SlurmCluster:
    """The cluster of this test run: hosts ``<prefix>-h1`` (slurmctld) to ``-h5``."""

    def __init__(self) -> None:
        self.prefix = f"{PREFIX}{os.getpid()}"
        self.dir = Path(f"/tmp/archipel-slurm-{self.prefix}")
        self.nodes = [f"{self.prefix}-h{i}" for i in range(2, NODES + 2)]
        self.env = {**os.environ, "SLURM_CONF": str(self.dir / "slurm.conf")}
        self.nets: set[str] = set()  # its hosts' network namespaces, once up

    def script(self, *args: str, timeout: float = 400) -> subprocess.CompletedProcess[str]:
        """``multi-node.sh ARGS --prefix P`` (``exec`` puts the command last)."""
        argv = ["bash", str(MULTI_NODE), args[0], "--prefix", self.prefix, *args[1:]]
        return subprocess.run(argv, capture_output=True, text=True, env=self.env, timeout=timeout)

    def up(self) -> None:
        r = self.script("up", "--nodes", str(NODES), "--cpus", str(CPUS))
        assert r.returncode == 0, f"multi-node.sh up failed:\n{r.stdout}{r.stderr}"
        print(r.stdout, end="")
        names = [f"{self.prefix}-h{i}" for i in range(1, NODES + 2)] + [f"{self.prefix}-br"]
        self.nets = {f"net:[{os.stat(f'/run/netns/{n}').st_ino}]" for n in names}

    def down(self) -> None:
        r = self.script("down", timeout=180)
        assert r.returncode == 0, f"multi-node.sh down failed:\n{r.stdout}{r.stderr}"
        assert not self.dir.exists(), f"multi-node.sh down left {self.dir}"
        names = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
        assert f"{self.prefix}-" not in names, f"namespaces left: {names}"
        assert not list(Path("/etc/netns").glob(f"{self.prefix}-*")), "/etc/netns left"

    def job(self, job: str) -> dict[str, str]:
        """``scontrol show job`` as a dict (run on the controller host)."""
        r = self.script("exec", "scontrol", "show", "job", "--oneliner", job, timeout=30)
        assert r.returncode == 0, r.stderr
        return dict(w.split("=", 1) for w in r.stdout.split() if "=" in w)


@pytest.fixture(scope="module")
def slurm() -> Iterator[SlurmCluster]:
    """Five namespace hosts running Slurm, brought down at the end whatever happened; then
    no daemon, job step or namespace of it may be left."""
    _remove_stale()
    c = SlurmCluster()
    try:
        c.up()
        yield c
    finally:
        c.down()
    left = _leftover(c.nets, str(c.dir))
    assert not left, f"processes left running after down: {left}"


def _hosts(status: subprocess.CompletedProcess[str], islands: int) -> dict[str, str]:
    """Island id -> host from a `ctl --json status` answer; empty until it lists all
    ``islands`` islands, each with its host."""
    if status.returncode != 0:
        return {}
    hosts = {i["id"]: i["host"] for i in json.loads(status.stdout)["islands"] if i.get("host")}
    return hosts if len(hosts) == islands else {}


def _archipelago(slurm: SlurmCluster, tmp_path: Path, islands: int, generations: int) -> None:
    """Submit archipel.sbatch for ``islands`` islands, ``islands / NODES`` on each node, and
    check the job, the run it did and the log it wrote."""
    run = f"{slurm.prefix}-{islands}"
    out = tmp_path / "result"
    job_log = tmp_path / "job.out"
    env = {
        "SCENARIO": "dtlz2",
        "RUN": run,
        "GENERATIONS": str(generations),
        "OUT": str(out),
        "PORT": "7447",  # every host has its own network: no other job shares the port
        "ARCHIPEL": str(Path(sys.executable).with_name("archipel")),
        "COORDINATOR_ARGS": f"--population {POPULATION} --seed 5",
    }
    sbatch = ["sbatch", "--parsable", f"--nodes={NODES}", f"--ntasks={islands}"]
    sbatch += [f"--ntasks-per-node={islands // NODES}", "--time=20", f"--output={job_log}"]
    # the job's environment is the submitting shell's, as on a login node
    env_args = ["env", *(f"{k}={v}" for k, v in env.items())]
    load0, t0 = os.getloadavg()[0], time.monotonic()
    submit = slurm.script("exec", *env_args, *sbatch, str(SLURM / "archipel.sbatch"), timeout=30)
    assert submit.returncode == 0, submit.stderr
    job = submit.stdout.strip().split(";")[0]

    # While the job runs, ask the coordinator from the controller host (a login node) where
    # each island runs, until every one of them is there with its host.
    status = ["archipel", "ctl", "--mode", "client", "--connect", f"tcp/{slurm.nodes[0]}:7447"]
    status = [env["ARCHIPEL"], *status[1:], "--run", run, "--timeout", "5", "--json", "status"]
    host_of: dict[str, str] = {}
    deadline = time.monotonic() + 900
    info = slurm.job(job)
    while info["JobState"] in ("PENDING", "CONFIGURING", "RUNNING", "COMPLETING"):
        assert time.monotonic() < deadline, f"job {job} still {info['JobState']} after 900 s"
        if len(host_of) < islands and info["JobState"] == "RUNNING":
            host_of = _hosts(slurm.script("exec", *status, timeout=60), islands)
        else:
            time.sleep(0.5)
        info = slurm.job(job)
    wall = time.monotonic() - t0
    log = job_log.read_text() if job_log.exists() else "(no job log)"
    assert (info["JobState"], info["ExitCode"]) == ("COMPLETED", "0:0"), log
    assert info["NodeList"] == f"{slurm.prefix}-h[2-{NODES + 1}]"
    assert f"run {run}, {islands} islands on {' '.join(slurm.nodes)}" in log
    assert f"router tcp/{slurm.nodes[0]}:7447" in log
    assert f"stopped by generations: every island reached {generations}" in log
    assert "coordinator exit 0" in log and "router stopped" in log

    summary = json.loads((out / "summary.json").read_text())
    assert summary["run"] == run and summary["interrupted"] is False
    assert summary["termination"].startswith("generations")
    assert sorted(summary["islands"], key=int) == [str(i) for i in range(islands)]
    assert {s["generations"] for s in summary["islands"].values()} == {generations}

    # Every island joined from the node Slurm started it on: each node's own name (its UTS
    # namespace), islands / NODES of them per node; the joined events that name a host name
    # the same. A starved coordinator on a loaded machine may miss a lease: the island then
    # joins again, and one whose last checkpoint it did not confirm is called failed, but
    # only at the generation limit.
    assert len(host_of) == islands, f"the status never showed all {islands} islands' hosts"
    assert Counter(host_of.values()) == dict.fromkeys(slurm.nodes, islands // NODES)
    events = json.loads((out / "events.json").read_text())
    joined = [e for e in events if e["event"] == "joined"]
    assert {e["island"] for e in joined} == set(host_of)
    named = {(e["island"], e["details"]["host"]) for e in joined if e["details"]["host"]}
    assert named <= set(host_of.items()), named - set(host_of.items())
    failed = [e for e in events if e["event"] == "failed"]
    assert {e["details"]["generation"] for e in failed} <= {generations}, failed
    assert {s["state"] for s in summary["islands"].values()} <= {"finished", "failed"}

    # Migrants crossed hosts: every node sent batches to islands on other nodes and took
    # in batches from them (the ring over the ids passes through every node).
    bus = read_log(out / "bus.mcap", strict=True)
    assert bus.complete
    records = list(bus.records())
    sent = {
        (r.message.body["src"], r.message.body["batch"]): r.message.body["dst"]
        for r in records
        if r.kind == "migrants"
    }
    crossing = {k: d for k, d in sent.items() if host_of[k[0]] != host_of[d]}
    assert {host_of[s] for s, _ in crossing} == set(slurm.nodes)
    assert {host_of[d] for d in crossing.values()} == set(slurm.nodes)
    consumed = {
        (src, batch)
        for r in records
        if r.kind == "stats"
        for src, batch in r.message.body["consumed"]
    }
    taken = [k for k in crossing if k in consumed]
    assert {host_of[crossing[k]] for k in taken} == set(slurm.nodes), "no host used migrants"

    # The log re-executes bit for bit.
    t1 = time.monotonic()
    replay = subprocess.run(
        [sys.executable, "-m", "archipel", "replay", str(out / "bus.mcap"), "--verify"],
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert replay.returncode == 0, replay.stdout[-3000:] + replay.stderr[-3000:]
    assert f"re-executed {islands} islands" in replay.stdout
    assert "every island re-executed bit for bit" in replay.stdout

    left = _leftover(slurm.nets, run, keep=("slurmd ", "slurmctld ", "slurmscriptd ", "munged "))
    assert not left, f"job processes left running: {left}"
    print(
        f"{islands} islands x {generations} generations on {NODES} nodes: job RunTime"
        f" {info['RunTime']}, submit to done {wall:.1f} s, replay --verify"
        f" {time.monotonic() - t1:.1f} s, load {load0:.1f} -> {os.getloadavg()[0]:.1f};"
        f" {len(crossing)} of {len(sent)} batches crossed hosts, {len(taken)} consumed;"
        f" {len(joined) - islands} rejoins, {len(failed)} failed at the limit"
    )


@pytest.mark.timeout(600)
def test_sixteen_islands_over_four_slurm_nodes(slurm: SlurmCluster, tmp_path: Path):
    _archipelago(slurm, tmp_path, islands=16, generations=60)


@pytest.mark.slurm64
@pytest.mark.timeout(1800)
def test_sixty_four_islands_over_four_slurm_nodes(
    slurm: SlurmCluster, tmp_path: Path, request: pytest.FixtureRequest
):
    if "slurm64" not in (request.config.getoption("markexpr") or ""):
        pytest.skip("the 64-island run takes minutes: select it with -m slurm64")
    _archipelago(slurm, tmp_path, islands=64, generations=50)
