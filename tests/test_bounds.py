"""Bytes bounded on the bus: an outsider's huge payloads and over-long fronts are refused by
every receiver of a real run before they are copied, and the log does not take them in."""

from __future__ import annotations

import json
import sys
import textwrap
from pathlib import Path

import pytest
from support.processes import Procs, Watch, archipel, finish
from support.runs import DTLZ, run_args

from archipel.shared.bus.session import free_tcp_port, local_endpoint
from archipel.shared.log.reader import read_log

PAYLOAD_MB = 60
FLOOD = 10
POPULATION = 20

# An outsider with its own zenoh session: ten large random payloads on island/0/stats, then
# a well-formed front of one row more than the run's receivers accept (2 x population).
OUTSIDER = textwrap.dedent(
    """
    import os, sys, time
    import numpy as np
    import zenoh
    from archipel.shared.bus import keys
    from archipel.shared.bus.auth import BusAuth
    from archipel.shared.bus.codec import encode
    from archipel.shared.bus.fronts import full_front
    from archipel.shared.bus.session import make_config, open_session, wait_connected

    endpoint, run, mb, count, rows = sys.argv[1], sys.argv[2], *map(int, sys.argv[3:6])
    s = open_session(make_config("peer", connect=[endpoint]))
    assert wait_connected(s, 30), "no peer"
    block = zenoh.CongestionControl.BLOCK
    noise = bytearray(os.urandom(mb * 2**20))
    time.sleep(1.0)  # routes to the subscribers
    for i in range(count):
        noise[:8] = i.to_bytes(8, "little")
        s.put(keys.stats(run, "0"), bytes(noise), congestion_control=block)
    r = np.random.default_rng(0)
    body = full_front("0", 1, {"X": r.random((rows, 13)), "F": r.random((rows, 4)),
                               "V": np.zeros((rows, 0)), "CV": np.zeros(rows)})
    key, payload = keys.front(run, "0"), encode("front", "0", 0, body)
    auth = BusAuth(run, bytes.fromhex(os.environ["ARCHIPEL_SECRET"]))  # a member with bugs
    tag = auth.sign("0", os.urandom(8), key, payload)
    s.put(key, payload, congestion_control=block, attachment=tag)
    print("sent", flush=True)
    time.sleep(600)
    """
)


def _peak_rss_mb(pid: int) -> float:
    """The peak resident set of a process so far (VmHWM), in MiB."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    raise AssertionError(f"no VmHWM for {pid}")


@pytest.mark.timeout(400)
def test_an_outsiders_huge_payloads_and_long_front_are_refused_without_copying(
    procs: Procs, tmp_path: Path
) -> None:
    e, out, run = local_endpoint(free_tcp_port()), tmp_path / "out", "flood"
    args = [*DTLZ, "--islands", "2", "--population", str(POPULATION), "--pc-scope", "global"]
    args += ["--generations", "10000000", "--front-every", "50", "--checkpoint-every", "0"]
    p = procs.start(run_args(e, run, out, *args), "run")
    w = Watch(procs, e, run)
    w.until(lambda s: s["state"] == "running", "the run to start", timeout=120)
    before = _peak_rss_mb(p.pid)
    outsider = procs.spawn(
        [
            sys.executable,
            "-c",
            OUTSIDER,
            e,
            run,
            str(PAYLOAD_MB),
            str(FLOOD),
            str(2 * POPULATION + 1),
        ],
        "outsider",
    )

    # the front goes last on the outsider's link: once it is refused, the flood is through
    # (zenoh may lose some of it on a loaded machine: the counts are compared, not assumed)
    st = w.until(
        lambda s: s["dropped"]["coordinator"].get("too_many_rows", 0) >= 1,
        "the coordinator to refuse the front",
        timeout=300,
    )
    peak = _peak_rss_mb(p.pid)
    assert "sent" in procs.out(outsider)
    refused = st["dropped"]["coordinator"].get("too_large", 0)
    assert refused >= 1 and st["dropped"]["coordinator"]["too_many_rows"] == 1
    # the islands (pc_scope = global: they hear every stats) refused the flood too
    w.until(
        lambda s: all(s["dropped"]["islands"].get(i, {}).get("too_large", 0) >= 1 for i in "01"),
        "both islands to refuse the flood",
        timeout=120,
    )
    # a copied payload alone would add 60 MiB per message held; zenoh reassembles one at a time
    assert peak - before < 3 * PAYLOAD_MB, (before, peak, refused)
    assert archipel("ctl", "--connect", e, "--run", run, "stop").returncode == 0
    assert finish(procs, p, timeout=120) == 0, procs.output(p)[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    log = summary["recorder"]
    # the recorder shares the coordinator's session: it saw the same payloads, copied none
    too_large = summary["dropped_by_coordinator"]["too_large"]
    assert too_large >= refused
    assert log["invalid_dropped_by_key"] == {f"archipel/{run}/island/0/stats": too_large}
    assert log["invalid_dropped_bytes"] == too_large * PAYLOAD_MB * 2**20
    lg = read_log(out / "bus.mcap", strict=True)
    assert lg.metadata["archipel.recorder"]["invalid_dropped"] == str(too_large)
    assert (out / "bus.mcap").stat().st_size < 50 * 2**20
    print(f"coordinator peak RSS {before:.0f} -> {peak:.0f} MiB; {too_large} refused; {log}")
