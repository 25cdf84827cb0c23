"""Forged objective values on a plain run: a real outsider process, with a zenoh session of
its own on loopback (zenoh-python directly, the project's codec for the payloads), puts
migrant batches and island fronts that claim objective values of -100 into a small real
run. Nothing is believed: the islands take batches only from their in-neighbours and
re-evaluate the rest, the coordinator re-evaluates what would enter its archive, so the
final front is the run's own, the forgeries are counted, and ``replay --verify`` re-executes
every island bit for bit, the refused rows included.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from support.processes import CLI, ROOT, WAIT, Watch, ctl, finish
from support.runs import DTLZ, gens, load_front, run_args

from archipel.shared.bus.session import free_tcp_port, local_endpoint
from archipel.shared.problems.dtlz import make_dtlz

pytestmark = pytest.mark.slow

RUN = "forged"
ROWS = 20  # rows of each forged front

OUTSIDER = textwrap.dedent(
    """
    import json, os, sys, time
    import numpy as np
    import zenoh
    from archipel.shared.bus import codec, keys
    from archipel.shared.bus.auth import BusAuth
    from archipel.shared.bus.fronts import full_front
    auth = BusAuth(sys.argv[2], bytes.fromhex(os.environ["ARCHIPEL_SECRET"]))  # a member with bugs
    endpoint, run, rows = sys.argv[1], sys.argv[2], int(sys.argv[3])
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps("peer"))
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("listen/endpoints", json.dumps([]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("timestamping/enabled", "true")
    rng = np.random.default_rng(7)
    def block(k):  # decision vectors inside DTLZ2's bounds, objective values -100
        return {"X": rng.random((k, 13)), "F": np.full((k, 4), -100.0),
                "V": np.zeros((k, 0)), "CV": np.zeros(k)}
    def mig(src):
        return {"src": src, "dst": "0", "batch": 10**6, "gen": 1, **block(5)}
    forged = {  # key: (kind, claimed sender, body)
        keys.migrants(run, "999", "0"): ("migrants", "999", mig("999")),  # no such island
        keys.migrants(run, "1", "0"): ("migrants", "1", mig("1")),  # island 0's in-neighbour
        keys.front(run, "0"): ("front", "0", full_front("0", 10**6, block(rows))),
        keys.front(run, "999"): ("front", "999", full_front("999", 1, block(rows))),
    }
    s = zenoh.open(conf)
    try:
        pubs = {k: s.declare_publisher(k) for k in forged}
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            if all(p.matching_status.matching for p in pubs.values()):
                break
            time.sleep(0.05)
        print("matching", sorted(k for k, p in pubs.items() if p.matching_status.matching))
        for seq in range(3):
            for key, (kind, sender, body) in forged.items():
                payload = codec.encode(kind, sender, seq, body)
                pubs[key].put(payload, attachment=auth.sign(sender, os.urandom(8), key, payload))
            time.sleep(0.2)
        print("sent", flush=True)
    finally:
        s.close()
    """
)


@pytest.mark.timeout(300)
def test_forged_migrants_and_fronts_change_nothing_and_are_counted(procs, tmp_path):
    e, out = local_endpoint(free_tcp_port()), tmp_path / "out"
    args = run_args(e, RUN, out, *DTLZ, "--islands", "2", "--population", "40")
    p = procs.start([*args, "--generations", "1000000", "--front-every", "5"], "run")
    w = Watch(procs, e, RUN)
    w.until(lambda s: min(gens(s).values(), default=0) >= 20, "the islands running")
    # paused islands still take in what arrives (and the coordinator merges), so the run
    # stays short while the outsider sends
    assert ctl(e, RUN, "pause").returncode == 0
    w.until(lambda s: all(i["paused"] for i in s["islands"]), "the islands paused")
    outsider = subprocess.run(
        [sys.executable, "-c", OUTSIDER, e, RUN, str(ROWS)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=WAIT,
        start_new_session=True,
    )
    assert outsider.returncode == 0 and "sent" in outsider.stdout, outsider.stderr
    assert "matching" in outsider.stdout and "[]" not in outsider.stdout, outsider.stdout

    def refused(s):
        archive, island0 = s["dropped"]["archive"], s["dropped"]["islands"].get("0", {})
        return (
            archive.get("0", {}).get("mismatch", 0) >= ROWS
            and s["dropped"]["coordinator"].get("non_member_front", 0) >= 1  # island 999
            and island0.get("not_a_neighbour", 0) >= 1
        )

    st = w.until(refused, "the forged fronts and the non-neighbour's batches refused")
    assert st["archive"]["rechecked"] > 0
    assert ctl(e, RUN, "resume").returncode == 0  # island 0 consumes the batch from "1"
    w.until(
        lambda s: s["dropped"]["islands"].get("0", {}).get("immigrant_mismatch", 0) >= 5,
        "the forged immigrants refused",
    )
    table = ctl(e, RUN, "status")
    assert "front rows refused by the archive: 0: mismatch=" in table.stdout, table.stdout
    assert "not_a_neighbour=" in table.stdout, table.stdout
    assert ctl(e, RUN, "stop").returncode == 0
    assert finish(procs, p, timeout=150) == 0, procs.output(p)

    summary = json.loads((out / "summary.json").read_text())
    hv = summary["archive"]["hv"]
    assert 0.0 < hv < 1.0, hv
    assert summary["archive"]["refused"]["0"]["mismatch"] >= ROWS
    assert "999" not in summary["islands"] and not (out / "islands" / "999").exists()
    assert summary["islands"]["0"]["dropped"]["immigrant_mismatch"] >= 5
    front = load_front(out / "front.json")
    assert len(front) > 0 and (front.F > -1.0).all()  # DTLZ2's objectives are >= 0
    # every member holds the run's own evaluation of its decision vector
    own = make_dtlz("dtlz2", 4).evaluate(front.X)
    np.testing.assert_allclose(front.F, own.F, rtol=1e-9, atol=1e-12)
    for island in ("0", "1"):
        f = load_front(out / "islands" / island / "front.json")
        assert len(f) > 0 and (f.F > -1.0).all()

    # the forged batch island 0 consumed is in the log; re-executing it refuses the same rows
    verify = subprocess.run(
        [*CLI, "replay", str(out / "bus.mcap"), "--verify"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=180,
    )
    assert verify.returncode == 0, verify.stdout + verify.stderr
    assert "every island re-executed bit for bit" in verify.stdout + verify.stderr
