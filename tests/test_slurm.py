"""Slurm, really: Debian's slurmctld, slurmd and munge as a single-node cluster on this machine.

``deploy/slurm/single-node.sh up`` installs them (apt-get, when missing) and starts them by
hand; the test submits ``deploy/slurm/archipel.sbatch`` with sbatch, waits for the job and
checks its state, its log, the result folder and the bus log. The cluster is always brought
down again (also when the test fails), and the test checks that nothing of it, nor of the
job, is left running. Needs root.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from support.proc_scan import live_processes

from archipel.shared.bus.session import free_tcp_port
from archipel.shared.log.reader import read_log

ROOT = Path(__file__).resolve().parents[1]
SLURM = ROOT / "deploy" / "slurm"
SINGLE_NODE = SLURM / "single-node.sh"
GENERATIONS = 50
ISLANDS = 2


def _skip_reason() -> str | None:
    if os.geteuid() != 0:
        return "needs root (starts munged, slurmctld and slurmd)"
    if shutil.which("sbatch") is None and shutil.which("apt-get") is None:
        return "Slurm is not installed and there is no apt-get to install it"
    return None


pytestmark = [
    pytest.mark.slow,
    pytest.mark.timeout(600),
    pytest.mark.skipif(_skip_reason() is not None, reason=_skip_reason() or ""),
]


def _leftover(before: set[int], comms: tuple[str, ...], mark: str, wait: float = 15) -> set[int]:
    """Processes not in ``before`` whose name starts with one of ``comms`` or whose command
    line holds ``mark``, after waiting up to ``wait`` seconds for them to end."""
    deadline = time.monotonic() + wait
    while True:
        found = {
            pid
            for pid, p in live_processes().items()
            if pid not in before and (p.comm.startswith(comms) or mark in p.cmdline)
        }
        if not found or time.monotonic() > deadline:
            return found
        time.sleep(0.2)


class Cluster:
    """The single-node cluster in ``dir`` (a fresh directory under /tmp: munged wants every
    directory above its socket searchable by all, which pytest's tmp_path is not)."""

    def __init__(self) -> None:
        self.dir = Path(tempfile.mkdtemp(prefix="archipel-slurm-", dir="/tmp"))
        self.env = {**os.environ, "SLURM_CONF": str(self.dir / "slurm.conf")}
        self.up_output = ""

    def _script(self, action: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            ["bash", str(SINGLE_NODE), action, "--dir", str(self.dir)],
            capture_output=True,
            text=True,
            timeout=400,
        )

    def up(self) -> None:
        r = self._script("up")
        self.up_output = r.stdout + r.stderr
        assert r.returncode == 0, f"single-node.sh up failed:\n{self.up_output}"
        print(self.up_output, end="")

    def down(self) -> None:
        r = self._script("down")
        assert r.returncode == 0, f"single-node.sh down failed:\n{r.stdout}{r.stderr}"
        assert not self.dir.exists(), f"single-node.sh down left {self.dir}"

    def scontrol_job(self, job: str) -> dict[str, str]:
        r = subprocess.run(
            ["scontrol", "show", "job", "--oneliner", job],
            capture_output=True,
            text=True,
            env=self.env,
            timeout=30,
            check=True,
        )
        return dict(w.split("=", 1) for w in r.stdout.split() if "=" in w)


@pytest.fixture(scope="module")
def cluster() -> Iterator[Cluster]:
    before = set(live_processes())
    c = Cluster()
    try:
        c.up()
        yield c
    finally:
        c.down()  # a no-op when the test has brought it down already
    left = _leftover(before, ("slurm", "munged"), str(c.dir))
    assert not left, f"processes left running after down: {sorted(left)}"


def test_batch_script_runs_router_coordinator_and_islands(cluster: Cluster, tmp_path: Path):
    before = set(live_processes())
    run = f"slurm-test-{os.getpid()}"
    out = tmp_path / "result"
    job_log = tmp_path / "job.out"
    env = {
        **cluster.env,
        "SCENARIO": str(ROOT / "scenarios" / "paper.toml"),
        "RUN": run,
        "ISLANDS": str(ISLANDS),
        "GENERATIONS": str(GENERATIONS),
        "OUT": str(out),
        "PORT": str(free_tcp_port()),
        "ARCHIPEL": str(Path(sys.executable).with_name("archipel")),
    }
    submit = subprocess.run(
        [
            "sbatch",
            "--parsable",
            "--nodes=1",
            f"--ntasks={ISLANDS}",
            "--time=10",
            f"--output={job_log}",
            str(SLURM / "archipel.sbatch"),
        ],
        capture_output=True,
        text=True,
        env=env,
        cwd=tmp_path,
        timeout=30,
    )
    assert submit.returncode == 0, submit.stderr
    job = submit.stdout.strip().split(";")[0]

    deadline = time.monotonic() + 300
    info = cluster.scontrol_job(job)
    while info["JobState"] in ("PENDING", "CONFIGURING", "RUNNING", "COMPLETING"):
        assert time.monotonic() < deadline, f"job {job} still {info['JobState']} after 300 s"
        time.sleep(0.5)
        info = cluster.scontrol_job(job)
    log = job_log.read_text() if job_log.exists() else "(no job log)"
    assert (info["JobState"], info["ExitCode"]) == ("COMPLETED", "0:0"), log

    # The job's log: the router came up and closed cleanly, the coordinator ended on the
    # generation rule.
    assert f"run {run}, {ISLANDS} islands" in log
    assert "router stopped" in log
    assert f"stopped by generations: every island reached {GENERATIONS}" in log
    assert "coordinator exit 0" in log

    # The result folder.
    summary = json.loads((out / "summary.json").read_text())
    assert summary["run"] == run
    assert summary["generations_done"] == GENERATIONS
    assert summary["interrupted"] is False
    assert summary["termination"].startswith("generations")
    assert sorted(summary["islands"]) == [str(i) for i in range(ISLANDS)]
    for isl in summary["islands"].values():
        assert isl["state"] == "finished"
        assert isl["generations"] == GENERATIONS
    front = (out / "front.csv").read_text().splitlines()
    assert front[0].startswith("distance,time,threat,coordination,cv,feasible,x0")
    assert len(front) > 1
    joined = [e for e in json.loads((out / "events.json").read_text()) if e["event"] == "joined"]
    assert len({e["details"]["pid"] for e in joined}) == ISLANDS  # one process per task

    # The bus log: a finished MCAP file with every island's statistics in it.
    bus = read_log(out / "bus.mcap", strict=True)
    assert bus.complete
    assert summary["recorder"]["messages"] == bus.message_count > 0
    for i in range(ISLANDS):
        assert bus.counts[f"archipel/{run}/island/{i}/stats"][0] > 0

    # Nothing of the job is left (its step daemons included), nor of the cluster once down.
    left = _leftover(before, ("slurmstepd",), run)
    assert not left, f"job processes left running: {sorted(left)}"
    cluster.down()
