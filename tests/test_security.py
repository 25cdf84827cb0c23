"""A run behind a secured router: zenoh TLS with user/password or mutual TLS, and the
access control of deploy/acl/make-acl.py. Real processes, nothing mocked.

The credentials come from deploy/tls/make-certs.sh, the router configs from its templates
and from make-acl.py, exactly as deploy/README.md tells a user. Where a network-namespace
cluster can be built (tests/support/cluster.py: root and `ip netns`), `archipel router` runs on host
1, the coordinator and `archipel ctl` on host 2, the islands and the forger on host 3; else
everything runs on loopback. For each of usrpwd and mtls, the first test checks that

* a coordinator and two islands that hold credentials finish the run;
* clients with a wrong password, no credentials, no client certificate, a certificate of
  another CA, or plain tcp are refused at once: `archipel island` exits non-zero, naming
  the endpoint it could not connect to;
* island 1's credentials can neither steer the run (`ctl stop` finds nothing that answers)
  nor publish on island 0's keys, `control`, `topology`, `events` or `coordinator/**`, nor
  declare another island's liveliness token: none of that reaches the coordinator's
  recorder (bus.mcap), while what it sends on its own keys does;

and the second that a mesh of two routers under the same rules (router B on host 2 dials
router A on host 1) carries island 1's own messages from B to a subscriber on A, and
nothing it forges.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import textwrap
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from support.cluster import Cluster, running_cluster, unavailable
from support.processes import CLI, ROOT, WAIT, Procs, finish

from archipel.shared.bus.session import free_tcp_port
from archipel.shared.log.reader import read_log

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(shutil.which("openssl") is None, reason="openssl is not installed"),
]

RUN = "sec"
MAKE_CERTS = ROOT / "deploy" / "tls" / "make-certs.sh"
MAKE_ACL = ROOT / "deploy" / "acl" / "make-acl.py"
ROUTER_HOST, COORDINATOR_HOST, ISLAND_HOST = 1, 2, 3
ROUTERS = ["router", "router-b"]  # router-b: the second router of a mesh, on host 2
MARKER = b"forged-by-island-1"
OWN = ["island/1/stats", "migrants/1/0"]  # island 1 may publish these
FORGED = [  # and none of these
    "island/0/stats",
    "island/0/front",
    "island/0/checkpoint",
    "migrants/0/1",
    "control",
    "topology",
    "events",
    "coordinator/front",
]
FORGED_TOKEN = "alive/island/7"


# -- credentials -------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def creds(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """make-certs.sh's output (two router certificates, valid for the cluster's hosts 1 and 2
    and for loopback) plus the router configs with the run's access control."""
    d = tmp_path_factory.mktemp("tls") / "creds"
    sans = [a for h in ("IP:10.77.0.1", "IP:10.77.0.2", "IP:127.0.0.1") for a in ("--san", h)]
    routers = [a for r in ROUTERS for a in ("--router", r)]
    subprocess.run(["bash", str(MAKE_CERTS), *sans, *routers, str(d)], check=True,
                   capture_output=True)  # fmt: skip
    for auth in ("usrpwd", "mtls"):
        for r in ROUTERS:
            subprocess.run(
                [sys.executable, str(MAKE_ACL), "--run", RUN, "--islands", "2", "--auth", auth,
                 *routers, "--router-config", str(d / f"{r}-{auth}.json5"),
                 "-o", str(d / f"{r}-{auth}-acl.json5")],
                check=True,
            )  # fmt: skip
    return d


def bad_clients(creds: Path, auth: str) -> dict[str, Path]:
    """Client configs that must be refused by the router of ``auth``."""
    bad = creds.parent / f"bad-{auth}"
    bad.mkdir(exist_ok=True)
    good = (creds / f"island-0-{auth}.json5").read_text()
    out: dict[str, Path] = {}
    if auth == "usrpwd":
        password = (creds / "passwords.txt").read_text().split("island-0:")[1].split()[0]
        out["wrong password"] = bad / "wrong-password.json5"
        out["wrong password"].write_text(good.replace(password, "0" * len(password)))
        out["no credentials"] = bad / "no-credentials.json5"
        out["no credentials"].write_text(
            "\n".join(line for line in good.splitlines() if "usrpwd:" not in line)
        )
    else:
        out["no client certificate"] = creds / "island-0-usrpwd.json5"  # a password instead
        other = creds.parent / "other-ca"  # a certificate the router's CA never signed
        subprocess.run(["bash", str(MAKE_CERTS), str(other), "island-0"], check=True,
                       capture_output=True)  # fmt: skip
        text = (other / "island-0-mtls.json5").read_text()
        out["certificate of another CA"] = bad / "other-ca.json5"
        out["certificate of another CA"].write_text(
            text.replace(str(other / "ca.pem"), str(creds / "ca.pem"))
        )
    return out


# -- where the processes run -------------------------------------------------------------------
class Net:
    """The hosts of a namespace cluster, or this machine's loopback when none can be built:
    ``start``/``run`` take a host number and a full argv; a router of host ``i`` listens on
    ``endpoint(i)``."""

    def __init__(self, procs: Procs, cluster: Cluster | None) -> None:
        self.procs, self.cluster = procs, cluster
        self.ports: dict[int, int] = {}

    def port(self, host: int = ROUTER_HOST) -> int:
        """The port a router on ``host`` listens on (on loopback, one free port per host)."""
        if host not in self.ports:
            self.ports[host] = 7447 if self.cluster is not None else free_tcp_port()
        return self.ports[host]

    def endpoint(self, host: int = ROUTER_HOST, proto: str = "tls") -> str:
        """Where clients reach the router on ``host``."""
        address = self.cluster.host(host).address if self.cluster is not None else "127.0.0.1"
        return f"{proto}/{address}:{self.port(host)}"

    def argv(self, host: int, argv: list[str]) -> list[str]:
        if self.cluster is None:
            return argv
        return ["ip", "netns", "exec", self.cluster.host(host).ns, *argv]

    def start(self, host: int, argv: list[str], name: str) -> subprocess.Popen:
        """Start ``argv`` on ``host`` as its own process group, cleaned up by ``procs``."""
        return self.procs.spawn(self.argv(host, argv), name)

    def run(self, host: int, argv: list[str], timeout: float = WAIT) -> subprocess.CompletedProcess:
        return subprocess.run(
            self.argv(host, argv), cwd=ROOT, capture_output=True, text=True, timeout=timeout
        )


@pytest.fixture
def net(tmp_path: Path) -> Iterator[Net]:
    if unavailable() is None:
        with running_cluster(3, tmp_path) as c:
            yield Net(c, c)
    else:
        with Procs(tmp_path) as pr:
            yield Net(pr, None)


# -- the forger ----------------------------------------------------------------------------------
FORGER = textwrap.dedent(
    """
    import json, sys, time
    from archipel.shared.bus.session import close_session, make_config, open_session
    cfg, endpoint, run, marker = sys.argv[1], sys.argv[2], sys.argv[3], sys.argv[4].encode()
    keys = json.loads(sys.argv[5])
    s = open_session(make_config("client", connect=[endpoint], config_file=cfg))
    try:
        pubs = {k: s.declare_publisher(f"archipel/{run}/{k}") for k in keys}
        deadline = time.monotonic() + 10
        while not all(p.matching_status for p in pubs.values()) and time.monotonic() < deadline:
            time.sleep(0.05)
        print("matching", sorted(k for k, p in pubs.items() if p.matching_status), flush=True)
        for _ in range(3):
            for p in pubs.values():
                p.put(marker)
            time.sleep(0.1)
        token = s.liveliness().declare_token(f"archipel/{run}/{sys.argv[6]}")
        time.sleep(1.0)
        token.undeclare()
        print("sent", flush=True)
    finally:
        close_session(s)
    """
)


SPY = textwrap.dedent(
    """
    import json, os, sys, time
    from archipel.shared.bus.session import close_session, make_config, open_session
    cfg, endpoint, run, marker, stop = sys.argv[1:6]
    keys, tokens = set(), set()
    def on_sample(s):
        if s.payload.to_bytes() == marker.encode():
            keys.add(str(s.key_expr).removeprefix(f"archipel/{run}/"))
    def on_token(s):
        tokens.add(str(s.key_expr).removeprefix(f"archipel/{run}/"))
    s = open_session(make_config("client", connect=[endpoint], config_file=cfg))
    try:
        s.declare_subscriber(f"archipel/{run}/**", on_sample)
        s.liveliness().declare_subscriber(f"archipel/{run}/alive/**", on_token)
        print("subscribed", flush=True)
        deadline = time.monotonic() + 120
        while not os.path.exists(stop) and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(0.5)
        print(json.dumps({"keys": sorted(keys), "tokens": sorted(tokens)}), flush=True)
    finally:
        close_session(s)
    """
)


def wait_output(procs: Procs, p: subprocess.Popen, text: str, what: str) -> None:
    deadline = time.monotonic() + WAIT
    while text not in procs.output(p):
        if p.poll() is not None or time.monotonic() > deadline:
            pytest.fail(f"{what}: {procs.output(p)[-2000:]}")
        time.sleep(0.05)


def start_router(net: Net, host: int, config: Path, *extra: str) -> subprocess.Popen:
    """`archipel router` on ``host`` with ``config`` (TLS only), once it listens."""
    argv = [*CLI, "router", "--listen", f"tls/0.0.0.0:{net.port(host)}"]
    p = net.start(host, [*argv, "--zenoh-config", str(config), *extra], f"router{host}")
    wait_output(net.procs, p, "listening on", f"the router on host {host} did not start")
    return p


# -- the test ------------------------------------------------------------------------------------
@pytest.mark.timeout(300)
@pytest.mark.parametrize("auth", ["usrpwd", "mtls"])
def test_secured_run_admits_only_credentials_and_islands_write_only_their_keys(
    net: Net, creds: Path, auth: str, tmp_path: Path
) -> None:
    def client(name: str) -> str:
        return str(creds / f"{name}-{auth}.json5")

    procs, e, out = net.procs, net.endpoint(), tmp_path / "out"
    start_router(net, ROUTER_HOST, creds / f"router-{auth}-acl.json5")
    coordinator = net.start(
        COORDINATOR_HOST,
        [*CLI, "coordinator", "--problem", "dtlz2", "--population", "20",
         "--generations", "150", "--islands", "2", "--run", RUN, "--out", str(out),
         "--quiet", "--mode", "client", "--connect", e, "--zenoh-config", client("coordinator")],
        "coordinator",
    )  # fmt: skip

    def ctl(who: str, *args: str, timeout: str = "3") -> subprocess.CompletedProcess:
        argv = [*CLI, "ctl", "--connect", e, "--run", RUN, "--mode", "client"]
        argv += ["--zenoh-config", client(who), "--timeout", timeout, *args]
        return net.run(COORDINATOR_HOST, argv)

    st = ctl("ctl", "status", "--json", timeout="30")  # an observer sees the waiting run
    assert st.returncode == 0, st.stderr + procs.output(coordinator)
    assert json.loads(st.stdout)["islands"] == []

    def island(i: int, endpoint: str, *extra: str) -> list[str]:
        argv = [*CLI, "island", "--connect", endpoint, "--run", RUN, "--id", str(i)]
        return [*argv, "--mode", "client", *extra]

    # refused at the door, at once
    bad = {name: ["--zenoh-config", str(f)] for name, f in bad_clients(creds, auth).items()}
    bad["plain tcp"] = []
    for name, extra in bad.items():
        endpoint = net.endpoint(proto="tcp") if name == "plain tcp" else e
        t0 = time.monotonic()
        r = net.run(ISLAND_HOST, island(0, endpoint, *extra, "--timeout", "3"))
        assert r.returncode != 0, f"{name}: {r.stdout}{r.stderr}"
        assert time.monotonic() - t0 < 30, name
        assert f"Unable to connect to any of [Single({endpoint})]" in r.stderr, (name, r.stderr)

    # island 1's credentials: no commands, no other island's keys
    r = ctl("island-1", "stop")
    assert r.returncode == 3 and "no coordinator answered" in r.stderr, r.stdout + r.stderr
    forger = net.start(
        ISLAND_HOST,
        [sys.executable, "-c", FORGER, client("island-1"), e, RUN, MARKER.decode(),
         json.dumps(OWN + FORGED), FORGED_TOKEN],
        "forger",
    )  # fmt: skip
    assert finish(procs, forger) == 0, procs.output(forger)
    assert f"matching {sorted(OWN + FORGED)}" in procs.output(forger)  # routes were there

    islands = [
        net.start(ISLAND_HOST, island(i, e, "--zenoh-config", client(f"island-{i}")), f"i{i}")
        for i in (0, 1)
    ]
    assert finish(procs, coordinator, timeout=180) == 0, procs.output(coordinator)
    for p in islands:
        assert finish(procs, p) == 0, procs.output(p)

    summary = json.loads((out / "summary.json").read_text())
    assert summary["termination"].startswith("generations"), summary["termination"]
    joined = sorted(ev["island"] for ev in json.loads((out / "events.json").read_text())
                    if ev["event"] == "joined")  # fmt: skip
    assert joined == ["0", "1"]

    log = read_log(out / "bus.mcap")
    assert log.complete, log.note
    forged_seen, own_seen, senders, tokens = set(), set(), {}, set()
    for rec in log.records():
        key = rec.topic.removeprefix(f"archipel/{RUN}/")
        if rec.liveliness is not None:
            tokens.add(rec.liveliness["key"].removeprefix(f"archipel/{RUN}/"))
        elif MARKER in rec.data:
            (own_seen if key in OWN else forged_seen).add(key)
        elif rec.message is not None:
            senders.setdefault(key, set()).add(rec.message.sender)
    # the router lets island 1's unsigned markers through on its own keys only, 3 rounds
    # each; the recorder checks their tags and writes none of them
    assert own_seen == set() and forged_seen == set(), (own_seen, forged_seen)
    unsigned = summary["recorder"]["unauthenticated"]
    assert len(OWN) <= unsigned <= 3 * len(OWN), (unsigned, OWN)
    assert FORGED_TOKEN not in tokens and "alive/island/0" in tokens
    assert senders["island/0/stats"] == {"0"} and senders["control"] == {"coordinator"}


@pytest.mark.timeout(180)
@pytest.mark.parametrize("auth", ["usrpwd", "mtls"])
def test_a_router_mesh_routes_only_what_an_island_may_send(
    net: Net, creds: Path, auth: str, tmp_path: Path
) -> None:
    """Router B dials router A; a subscriber with observer credentials on A sees what
    island 1, a client of B, publishes on its own keys, and nothing it forges."""
    procs = net.procs
    start_router(net, 1, creds / f"router-{auth}-acl.json5")
    start_router(net, 2, creds / f"router-b-{auth}-acl.json5", "--connect", net.endpoint(1))
    stop = tmp_path / "stop"
    spy = net.start(
        COORDINATOR_HOST,
        [sys.executable, "-c", SPY, str(creds / f"ctl-{auth}.json5"), net.endpoint(1), RUN,
         MARKER.decode(), str(stop)],
        "spy",
    )  # fmt: skip
    wait_output(procs, spy, "subscribed", "the subscriber did not start")
    forger = net.start(
        ISLAND_HOST,
        [sys.executable, "-c", FORGER, str(creds / f"island-1-{auth}.json5"), net.endpoint(2),
         RUN, MARKER.decode(), json.dumps(OWN + FORGED), FORGED_TOKEN],
        "forger",
    )  # fmt: skip
    assert finish(procs, forger) == 0, procs.output(forger)
    assert f"matching {sorted(OWN + FORGED)}" in procs.output(forger)  # the mesh routes
    stop.touch()
    assert finish(procs, spy) == 0, procs.output(spy)
    seen = json.loads(procs.output(spy).strip().splitlines()[-1])
    assert seen == {"keys": sorted(OWN), "tokens": []}, seen
