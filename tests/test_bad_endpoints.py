"""Wrong endpoints and run names: every command that opens a bus session fails with one line
naming the endpoint (or the run), a non-zero exit code and no traceback, within a bounded
time; and the bounds do not break the commands when the endpoint is right.

The endpoints: bad syntax (`tcp/`), an unknown protocol, a loopback port nobody listens on,
an unroutable address (10.255.255.1, packets vanish), each in peer and in client mode; and a
live coordinator asked for a run it does not serve. Exit codes: 2 bad input (zenoh refuses
the endpoint), 3 nothing answered. Every process is a real `python -m archipel`; the
pytest process opens no zenoh session.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from support.processes import CLI, ROOT, finish
from support.recorded_log import build_log

from archipel.shared.bus.session import free_tcp_port, local_endpoint

pytestmark = pytest.mark.slow

TIMEOUT = 2.0  # the commands' --timeout / --connect-timeout
BOUND = TIMEOUT + 10.0  # wall time of one failing command (start-up and session close included)
REPUBLISH_BOUND = 5.0 + 10.0  # replay --republish waits a fixed 5 s for its endpoint


def dead_port() -> str:
    return local_endpoint(free_tcp_port())


# name -> (endpoint, exit code in peer mode, exit code in client mode)
ENDPOINTS = {
    "bad syntax": ("tcp/", 2, 2),
    "unknown protocol": ("foo/127.0.0.1:7447", 2, 3),
    "nobody listens": (None, 3, 3),  # a free loopback port, drawn per test
    "unroutable": ("tcp/10.255.255.1:7447", 3, 3),
}


@pytest.fixture(scope="module")
def mcap(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A small recorded run for `replay --republish`."""
    path = tmp_path_factory.mktemp("log") / "bus.mcap"
    build_log(path)
    return path


def command(which: str, endpoint: str, mode: str, tmp: Path, mcap: Path) -> list[str]:
    """The argv (after the CLI) of ``which`` pointed at ``endpoint``."""
    t = f"{TIMEOUT:g}"
    common = ["--mode", mode]
    if which == "island":
        return ["island", "--connect", endpoint, "--run", "r1", "--timeout", t, *common]
    if which == "ctl":
        return ["ctl", "--connect", endpoint, "--run", "r1", "--timeout", t, *common, "status"]
    if which == "record":
        out = ["-o", str(tmp / "never.mcap")]
        return ["record", "--connect", endpoint, "--run", "r1", "--timeout", t, *out, *common]
    if which == "coordinator":
        return ["coordinator", "--problem", "dtlz2", "--connect", endpoint, "--run", "r1",
                "--connect-timeout", t, "--out", str(tmp / "out"), "--quiet", *common]  # fmt: skip
    assert which == "replay"
    return ["replay", str(mcap), "--republish", endpoint, "--run", "r1", *common]


def run_cli(args: list[str], timeout: float = 120.0) -> tuple[subprocess.CompletedProcess, float]:
    t0 = time.monotonic()
    r = subprocess.run(
        [*CLI, *args], cwd=ROOT, capture_output=True, text=True, timeout=timeout,
        stdin=subprocess.DEVNULL, start_new_session=True,
    )  # fmt: skip
    return r, time.monotonic() - t0


def one_line_error(r: subprocess.CompletedProcess, *names: str) -> str:
    """The whole stderr is one `error: ...` line naming every one of ``names``."""
    assert "Traceback" not in r.stderr, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), r.stderr
    for name in names:
        assert name in lines[0], (name, lines[0])
    return lines[0]


@pytest.mark.timeout(600)
@pytest.mark.parametrize("mode", ["peer", "client"])
@pytest.mark.parametrize("which", ["island", "ctl", "record", "coordinator", "replay"])
def test_a_wrong_endpoint_fails_clearly_and_quickly(tmp_path, mcap, which, mode):
    """Each wrong endpoint: exit code 2 (zenoh refuses it) or 3 (nothing answers), one line
    naming the endpoint, no traceback, within the bound; nothing written."""
    for name, (endpoint, peer_code, client_code) in ENDPOINTS.items():
        endpoint = endpoint or dead_port()
        r, took = run_cli(command(which, endpoint, mode, tmp_path, mcap))
        want = peer_code if mode == "peer" else client_code
        if which == "replay":  # republish.py reports every session failure as unreachable
            want = 3
        assert r.returncode == want, (name, r.returncode, r.stderr)
        one_line_error(r, endpoint)
        assert took < (REPUBLISH_BOUND if which == "replay" else BOUND), (name, took)
        assert r.stdout == "", (name, r.stdout)
        assert not (tmp_path / "never.mcap").exists()


@pytest.mark.timeout(180)
def test_a_run_nobody_serves(procs, tmp_path):  # noqa: F811
    """Next to a live coordinator of run `real`: island and ctl for run `other` exit 3 and
    say the endpoint is up but serves no such run; record for it keeps recording (it may
    start before the run) and says no coordinator answered; a coordinator connecting to the
    live one as a peer runs on past --connect-timeout, and `--connect-timeout 0` waits for a
    dead endpoint (both until Ctrl-C)."""
    e = local_endpoint(free_tcp_port())
    live = procs.start(
        ["coordinator", "--problem", "dtlz2", "--listen", e, "--run", "real", "--quiet",
         "--no-record", "--out", str(tmp_path / "real")], "real",
    )  # fmt: skip
    r, _ = run_cli(["ctl", "--connect", e, "--run", "real", "--timeout", "30", "status"])
    assert r.returncode == 0, r.stderr  # it is up
    for args in (
        ["island", "--connect", e, "--run", "other", "--timeout", f"{TIMEOUT:g}"],
        ["ctl", "--connect", e, "--run", "other", "--timeout", f"{TIMEOUT:g}", "status"],
    ):
        r, took = run_cli(args)
        assert r.returncode == 3, r.stderr
        line = one_line_error(r, e, "'other'")
        assert "no coordinator serves run 'other'" in line
        assert took < BOUND
    out = tmp_path / "other.mcap"
    r, took = run_cli(
        ["record", "--connect", e, "--run", "other", "-o", str(out), "--duration", "2"]
    )
    assert r.returncode == 0 and out.exists(), r.stderr
    assert "no coordinator answered the config query" in r.stderr and took < BOUND + 2

    peer = procs.start(
        ["coordinator", "--problem", "dtlz2", "--connect", e, "--run", "peer", "--quiet",
         "--no-record", "--connect-timeout", f"{TIMEOUT:g}", "--out", str(tmp_path / "peer")],
        "peer",
    )  # fmt: skip
    waiting = procs.start(
        ["coordinator", "--problem", "dtlz2", "--connect", dead_port(), "--run", "wait",
         "--quiet", "--no-record", "--connect-timeout", "0", "--out", str(tmp_path / "w")],
        "waiting",
    )  # fmt: skip
    time.sleep(TIMEOUT + 4)
    assert peer.poll() is None, procs.output(peer)  # connected: still serving
    assert waiting.poll() is None, procs.output(waiting)  # told to wait: still waiting
    for p in (peer, waiting):  # Ctrl-C: results written, exit code 130
        p.send_signal(signal.SIGINT)
        assert finish(procs, p) == 130, procs.output(p)
    r, _ = run_cli(["ctl", "--connect", e, "--run", "real", "--timeout", "30", "stop"])
    assert r.returncode == 0 and finish(procs, live) == 0, procs.output(live)


HELP = {"island": "3 no coordinator", "ctl": "3 nothing", "coordinator": "3 nothing answered"}


def test_the_commands_document_their_exit_codes():
    """`--help` of each command names the exit code 3 the tests above rely on."""
    for which, codes in HELP.items():
        r = subprocess.run(
            [sys.executable, "-m", "archipel", which, "--help"],
            cwd=ROOT, capture_output=True, text=True, timeout=60,
        )  # fmt: skip
        assert r.returncode == 0 and codes in " ".join(r.stdout.split()), (which, r.stdout)
