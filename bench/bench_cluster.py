"""Benchmark: archipel's bus across machines, on three network-namespace hosts
(deploy/netns/cluster.sh; needs root), through `archipel router` on host 1.

Three measurements, one subcommand each (``all`` runs them in turn):

* ``detect``: a client on host 3 holds an island's liveliness token, an
  :class:`shared.bus.session.AliveWatch` (what the coordinator uses) on host 1 watches it.
  Host 3's link is cut (``cluster.sh cut``); detection = the watcher's DELETE minus the cut.
  The coordinator calls the island failed ``fail_grace`` (1 s) after that DELETE. Then the
  link is healed; rejoin = the token's PUT again minus the heal.
* ``reconnect``: a client on host 2 publishes a sample every 10 ms, a client on host 3
  receives them; the router is killed (SIGKILL), started again ``--outage`` seconds later,
  and reconnect = the first sample received after the gap minus the moment the new
  router's TCP port accepts a connection (polled every 2 ms from host 1); outage = the same
  sample minus the kill.
* ``latency``: migrant batches (5 emigrants of the paper scenario, 294 variables, about
  12 KB, :class:`BusWriter`) from host 2 to an :class:`Inbox` on host 3, ``router``: both
  clients of host 1's router (two TCP hops), or ``direct``: peers, host 2 connected to host
  3. Latency = arrival in the receiver's subscriber callback minus the envelope's sender
  clock ``t`` (stamped at encode; the namespaces share one kernel clock).

``--profiles cluster default`` compares archipel's cluster settings
(:data:`shared.bus.session.CLUSTER`: 2 s lease, reconnection retried after 0.2 s, then at
most every 1 s) with zenoh's defaults (10 s lease, retries after 1 s, then up to 4 s) for
``detect`` and ``reconnect``. Every process runs in its own session and is killed, and the
namespaces are removed, in ``finally`` blocks.

Example: ``python bench/bench_cluster.py all --json results/bench/cluster.json``;
quick check: ``python bench/bench_cluster.py all --quick``.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import contextlib  # noqa: E402
import json  # noqa: E402
import queue  # noqa: E402
import signal  # noqa: E402
import socket  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import threading  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable, Iterator  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402
from _common import ROOT, Machine, Summary, table, write_json  # noqa: E402
from _procs import CLI  # noqa: E402

SCRIPT = ROOT / "deploy" / "netns" / "cluster.sh"
PORT = 7447
RUN = "bench"
PROBE_KEY = "archipel-bench/probe"  # outside archipel's key space: a plain sample stream


# -- the test bed (parent side) ----------------------------------------------------------------
class Child:
    """A process in a host namespace whose stdout JSON lines are read into a queue."""

    def __init__(self, argv: list[str]) -> None:
        self.p = subprocess.Popen(
            argv,
            cwd=ROOT,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            stdin=subprocess.DEVNULL,
            text=True,
            start_new_session=True,
        )
        self.lines: queue.Queue[dict[str, Any]] = queue.Queue()
        self.err: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()
        threading.Thread(target=self._read_err, daemon=True).start()

    def _read(self) -> None:
        assert self.p.stdout is not None
        for line in self.p.stdout:
            with contextlib.suppress(ValueError):
                self.lines.put(json.loads(line))

    def _read_err(self) -> None:
        assert self.p.stderr is not None
        for line in self.p.stderr:
            self.err.append(line)

    def wait_for(self, pred: Callable[[dict[str, Any]], bool], timeout: float) -> dict[str, Any]:
        """The first line (from now on) that satisfies ``pred``; RuntimeError on timeout."""
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise RuntimeError(f"timed out; stderr: {''.join(self.err)[-1500:]}")
            try:
                d = self.lines.get(timeout=min(left, 0.1))
            except queue.Empty:
                if self.p.poll() is not None and self.lines.empty():
                    raise RuntimeError(f"exited: {''.join(self.err)[-1500:]}") from None
                continue
            if pred(d):
                return d

    def stop(self, sig: int = signal.SIGTERM) -> None:
        """Signal the process group, then SIGKILL it if it lingers; reap it."""
        for s, wait in ((sig, 5.0), (signal.SIGKILL, 5.0)):
            if self.p.poll() is not None:
                break
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.p.pid, s)
            with contextlib.suppress(subprocess.TimeoutExpired):
                self.p.wait(timeout=wait)


class Bed:
    """Three namespace hosts (10.77.0.1-3) and the processes started in them."""

    def __init__(self) -> None:
        self.prefix = f"arb{os.getpid() % 100_000}"
        self.children: list[Child] = []

    def sh(self, *args: str) -> None:
        subprocess.run(
            ["bash", str(SCRIPT), *args, "--prefix", self.prefix],
            check=True,
            capture_output=True,
            timeout=60,
        )

    def __enter__(self) -> Bed:
        self.sh("up", "3")
        return self

    def __exit__(self, *exc: object) -> None:
        for c in self.children:
            c.stop()
        self.sh("down")

    def start(self, host: int, argv: list[str]) -> Child:
        c = Child(["ip", "netns", "exec", f"{self.prefix}-h{host}", *argv])
        self.children.append(c)
        return c

    def probe(self, host: int, *args: str) -> Child:
        """This script's ``probe`` subcommand inside ``host``."""
        return self.start(
            host, [sys.executable, str(ROOT / "bench" / "bench_cluster.py"), "probe", *args]
        )

    def router(self, profile: str) -> tuple[Child, float]:
        """`archipel router` on host 1; returns it and the time it said it listens (up to
        0.5 s after its port is open: zenoh's router start waits ``scouting/delay``)."""
        lease = ["--lease-ms", "10000"] if profile == "default" else []
        c = self.start(1, [*CLI, "router", "--listen", f"tcp/0.0.0.0:{PORT}", *lease])
        deadline = time.monotonic() + 30
        while not any("listening on" in line for line in c.err):
            if c.p.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"router did not start: {''.join(c.err)}")
            time.sleep(0.005)
        return c, time.time()


ROUTER = f"tcp/10.77.0.1:{PORT}"


def is_alive(alive: bool) -> Callable[[dict[str, Any]], bool]:
    return lambda d: d.get("event") == "alive" and d["alive"] is alive


def summarise(out: dict[str, dict[str, list[float]]]) -> dict[str, Any]:
    """Per profile and figure: median, min, max, n and the raw repeats."""
    return {
        p: {k: Summary.of(v).as_dict() | {"raw": v} for k, v in d.items()} for p, d in out.items()
    }


# -- measurements ------------------------------------------------------------------------------
def measure_detect(a: argparse.Namespace) -> dict[str, Any]:
    """Cut and heal host 3 ``--repeats`` times per profile, interleaved."""
    out: dict[str, Any] = {p: {"detect_s": [], "rejoin_s": []} for p in a.profiles}
    with Bed() as bed:
        for r in range(a.repeats):
            for profile in a.profiles if r % 2 == 0 else a.profiles[::-1]:
                router, _ = bed.router(profile)
                watch = bed.probe(1, "watch", "--connect", ROUTER, "--profile", profile)
                token = bed.probe(3, "token", "--connect", ROUTER, "--profile", profile)
                try:
                    watch.wait_for(is_alive(True), 30)
                    time.sleep(0.5)
                    cut = time.time()
                    bed.sh("cut", "3")
                    gone = watch.wait_for(is_alive(False), 60)["t"]
                    time.sleep(0.5)
                    healed = time.time()
                    bed.sh("heal", "3")
                    back = watch.wait_for(is_alive(True), 60)["t"]
                    out[profile]["detect_s"].append(gone - cut)
                    out[profile]["rejoin_s"].append(back - healed)
                    print(
                        f"  detect {profile} #{r}: {gone - cut:.2f} s, rejoin {back - healed:.2f} s"
                    )
                finally:
                    for c in (token, watch, router):
                        c.stop()
                    bed.sh("heal", "3")
    return summarise(out)


def measure_reconnect(a: argparse.Namespace) -> dict[str, Any]:
    """Kill and restart the router ``--repeats`` times per profile."""
    out: dict[str, Any] = {p: {"reconnect_s": [], "outage_s": []} for p in a.profiles}
    with Bed() as bed:
        for profile in a.profiles:
            router, _ = bed.router(profile)
            sub = bed.probe(3, "sub", "--connect", ROUTER, "--profile", profile)
            pub = bed.probe(2, "pub", "--connect", ROUTER, "--profile", profile)
            try:
                sub.wait_for(lambda d: d.get("event") == "flowing", 30)
                for r in range(a.repeats):
                    time.sleep(1.0)
                    killed = time.time()
                    router.stop(signal.SIGKILL)
                    port = bed.probe(1, "port", "--connect", ROUTER)  # starts meanwhile
                    time.sleep(a.outage)
                    port.wait_for(lambda d: d.get("event") == "polling", 30)
                    router, _ = bed.router(profile)
                    back = port.wait_for(lambda d: d.get("event") == "open", 30)["t"]
                    port.stop()
                    gap = sub.wait_for(
                        lambda d, t=killed: d.get("event") == "gap" and d["to"] > t, 60
                    )
                    out[profile]["reconnect_s"].append(gap["to"] - back)
                    out[profile]["outage_s"].append(gap["to"] - killed)
                    print(
                        f"  reconnect {profile} #{r}: {gap['to'] - back:.2f} s after the "
                        f"restart, outage {gap['to'] - killed:.2f} s"
                    )
            finally:
                for c in (pub, sub, router):
                    c.stop()
    return summarise(out)


def measure_latency(a: argparse.Namespace) -> dict[str, Any]:
    """``--count`` batches per route and repeat (the first 10% are a warm-up)."""
    routes = {
        "router": (
            ["--connect", ROUTER, "--mode", "client"],
            ["--connect", ROUTER, "--mode", "client"],
        ),
        "direct": (
            ["--listen", f"tcp/10.77.0.3:{PORT + 1}", "--mode", "peer"],
            ["--connect", f"tcp/10.77.0.3:{PORT + 1}", "--mode", "peer"],
        ),
    }
    out: dict[str, Any] = {
        k: {"median_ms": [], "p95_ms": [], "raw_ms": [], "missing": []} for k in routes
    }
    n = a.count
    with Bed() as bed:
        router, _ = bed.router("cluster")
        try:
            for r in range(a.repeats):
                for name in list(routes) if r % 2 == 0 else list(routes)[::-1]:
                    recv_args, send_args = routes[name]
                    recv = bed.probe(3, "recv", *recv_args, "--count", str(n))
                    recv.wait_for(lambda d: d.get("event") == "ready", 60)
                    send = bed.probe(
                        2, "send", *send_args, "--count", str(n), "--period", str(a.period)
                    )
                    try:
                        res = recv.wait_for(
                            lambda d: d.get("event") == "latency", 90 + n * a.period
                        )
                    finally:
                        send.stop()
                        recv.stop()
                    ms = res["ms"][max(1, n // 10) :]
                    out[name]["median_ms"].append(float(np.median(ms)))
                    out[name]["p95_ms"].append(float(np.percentile(ms, 95)))
                    out[name]["raw_ms"].append(ms)
                    out[name]["missing"].append(res["missing"])
                    print(
                        f"  latency {name} #{r}: median {np.median(ms):.2f} ms of {len(ms)}, "
                        f"{len(res['missing'])} lost {res['missing'][:3]}"
                    )
        finally:
            router.stop()
    return {
        k: {m: Summary.of(v[m]).as_dict() for m in ("median_ms", "p95_ms")}
        | {"raw_ms": v["raw_ms"], "missing": v["missing"]}
        for k, v in out.items()
    }


# -- probes (child side, inside a namespace) ---------------------------------------------------
def emit(**d: Any) -> None:
    print(json.dumps(d), flush=True)


@contextlib.contextmanager
def probe_session(a: argparse.Namespace) -> Iterator[Any]:
    """The probe's zenoh session: archipel's config factory, with or without CLUSTER."""
    from archipel.shared.bus.session import make_config, opened

    cfg = make_config(a.mode, listen=a.listen, connect=a.connect, cluster=a.profile == "cluster")
    with opened(cfg) as s:
        yield s


def until_signal() -> threading.Event:
    stop = threading.Event()
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, lambda *_: stop.set())
    return stop


def probe(a: argparse.Namespace) -> None:
    """One role of the bed: token, watch, pub, sub, send, recv or port."""
    if a.role == "port":  # no session: the time the router's TCP port accepts
        host, port = a.connect[0].split("/", 1)[1].rsplit(":", 1)
        emit(event="polling")
        while True:
            with socket.socket() as sock:
                sock.settimeout(0.2)
                if sock.connect_ex((host, int(port))) == 0:
                    emit(event="open", t=time.time())
                    return
            time.sleep(0.002)
    from archipel.shared.bus import keys as bus_keys
    from archipel.shared.bus.schema import Limits
    from archipel.shared.bus.session import AliveWatch, BusWriter, Inbox

    stop = until_signal()
    with probe_session(a) as s:
        if a.role == "token":
            tok = s.liveliness().declare_token(bus_keys.alive_island(RUN, "3"))
            emit(event="ready")
            stop.wait()
            tok.undeclare()
        elif a.role == "watch":
            w = AliveWatch(s, RUN)
            while not stop.wait(0.002):
                for ch in w.drain():
                    emit(event="alive", key=ch.key, alive=ch.alive, t=ch.received_ns / 1e9)
            w.close()
        elif a.role == "pub":
            pub = s.declare_publisher(PROBE_KEY)
            i = 0
            while not stop.wait(0.01):
                pub.put(str(i).encode())
                i += 1
        elif a.role == "sub":
            last = [0.0]
            seen = threading.Event()

            def on_sample(_: Any) -> None:
                now = time.time()
                if last[0] and now - last[0] > 0.1:
                    emit(event="gap", **{"from": last[0], "to": now})
                last[0] = now
                if not seen.is_set():
                    seen.set()
                    emit(event="flowing", t=now)

            sub = s.declare_subscriber(PROBE_KEY, on_sample)
            stop.wait()
            sub.undeclare()
        elif a.role in ("send", "recv"):
            from _samples import emigrant_arrays

            arrays, dims = emigrant_arrays(str(ROOT / "scenarios" / "paper.toml"), 5)
            limits = Limits(n_var=dims[0], n_obj=dims[1], n_con=dims[2])
            key = bus_keys.migrants(RUN, "0", "1")
            if a.role == "send":
                writer = BusWriter(s, "0", limits=limits)
                if not writer.wait_matching(key, 30.0):
                    return
                time.sleep(0.2)
                nxt = time.perf_counter()
                for b in range(a.count):
                    if stop.is_set():
                        break
                    writer.put(
                        key, "migrants", {"src": "0", "dst": "1", "batch": b, "gen": b, **arrays}
                    )
                    nxt += a.period
                    time.sleep(max(0.0, nxt - time.perf_counter()))
                stop.wait(5.0)  # the last batches drain before the session closes
                writer.close()
            else:
                inbox = Inbox("bench receiver", expect="migrants", limits=limits)
                arrivals: list[int] = []

                def on_migrants(sample: Any) -> None:
                    arrivals.append(time.time_ns())
                    inbox.callback(sample)

                sub = s.declare_subscriber(key, on_migrants)
                emit(event="ready")
                ms: list[float] = []
                batches: set[int] = set()
                deadline = time.monotonic() + 60  # the first batch; then 3 s after the last
                while len(ms) < a.count and time.monotonic() < deadline and not stop.is_set():
                    time.sleep(0.005)
                    for i, m in enumerate(inbox.drain(), start=len(ms)):
                        ms.append((arrivals[i] - m.t) / 1e6)
                        batches.add(int(m.body["batch"]))
                        deadline = time.monotonic() + 3.0
                missing = sorted(set(range(a.count)) - batches)
                emit(event="latency", ms=ms, missing=missing, dropped=dict(inbox.dropped))
                sub.undeclare()


# -- output ------------------------------------------------------------------------------------
def fmt_s(s: dict[str, Any]) -> list[Any]:
    return [s["median"], s["min"], s["max"], s["n"]]


def report(res: dict[str, Any]) -> None:
    rows = []
    for what, key in (
        ("detect", "detect_s"),
        ("detect", "rejoin_s"),
        ("reconnect", "reconnect_s"),
        ("reconnect", "outage_s"),
    ):
        for profile, d in res.get(what, {}).items():
            rows.append([f"{key[:-2]} ({profile})", *fmt_s(d[key])])
    if rows:
        print(table(["seconds", "median", "min", "max", "n"], rows, 2))
    if "latency" in res:
        rows = [
            [
                route,
                d["median_ms"]["median"],
                d["median_ms"]["min"],
                d["p95_ms"]["median"],
                d["median_ms"]["n"],
            ]
            for route, d in res["latency"].items()
        ]
        print(table(["migrants, ms", "median", "min", "p95", "repeats"], rows, 2))


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    sub = p.add_subparsers(dest="command", required=True)
    for name in ("detect", "reconnect", "latency", "all"):
        c = sub.add_parser(name, help=f"measure {name}" if name != "all" else "all three")
        c.add_argument("--repeats", type=int, default=5)
        c.add_argument("--profiles", nargs="+", choices=["cluster", "default"], default=["cluster"])
        c.add_argument("--outage", type=float, default=1.0, help="seconds the router is down")
        c.add_argument("--count", type=int, default=200, help="batches per latency repeat")
        c.add_argument("--period", type=float, default=0.02, help="seconds between batches")
        c.add_argument("--quick", action="store_true", help="2 repeats, 60 batches")
        c.add_argument("--json", metavar="PATH", default=None)
    pr = sub.add_parser("probe", help=argparse.SUPPRESS)
    pr.add_argument("role", choices=["token", "watch", "pub", "sub", "send", "recv", "port"])
    pr.add_argument("--connect", action="append", default=[])
    pr.add_argument("--listen", action="append", default=[])
    pr.add_argument("--mode", default="client")
    pr.add_argument("--profile", choices=["cluster", "default"], default="cluster")
    pr.add_argument("--count", type=int, default=200)
    pr.add_argument("--period", type=float, default=0.02)
    return p


def main() -> None:
    a = build_parser().parse_args()
    if a.command == "probe":
        probe(a)
        return
    if os.geteuid() != 0:
        sys.exit("bench_cluster.py: needs root (network namespaces)")
    if a.quick:
        a.repeats, a.count = 2, 60
    machine = Machine()
    res: dict[str, Any] = {}
    steps = {"detect": measure_detect, "reconnect": measure_reconnect, "latency": measure_latency}
    for name, fn in steps.items():
        if a.command in (name, "all"):
            print(f"{name}:")
            res[name] = fn(a)
    report(res)
    print(machine.line())
    res["settings"] = {k: v for k, v in vars(a).items() if k != "json"}
    res["machine"] = machine.report()
    write_json(a.json, res)


if __name__ == "__main__":
    main()
