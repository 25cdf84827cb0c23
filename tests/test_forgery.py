"""Senders are who they say: an outsider on a plain run, with its own zenoh session on
loopback and no run secret (or a wrong one), forges a migrant batch, island fronts,
checkpoints (periodic and final), statistics, a liveliness token and a stop; every one is
ignored and counted, and the run ends as it would have without it. And a plain run
without a secret is refused unless --insecure says so.
"""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
import textwrap
import time

import pytest
from support.processes import CLI, ROOT, WAIT, Watch, archipel, finish
from support.runs import DTLZ, events, gens, run_args

from archipel.shared.bus.session import free_tcp_port, local_endpoint

pytestmark = pytest.mark.slow

OUTSIDER = textwrap.dedent(
    """
    import secrets, sys, time
    import numpy as np
    from archipel.shared.bus import codec, keys
    from archipel.shared.bus.auth import BusAuth
    from archipel.shared.bus.fronts import full_front
    from archipel.shared.bus.session import MSGPACK, make_config, open_session
    from archipel.shared.bus.stats import StatsRows
    endpoint, run = sys.argv[1], sys.argv[2]
    wrong = BusAuth(run, secrets.token_bytes(32))  # a secret of its own
    s = open_session(make_config("peer", connect=[endpoint]))
    time.sleep(1.0)  # let the routes form
    n_var, n_obj, k = 13, 4, 5  # DTLZ2 with 4 objectives
    def block(n):
        return {"X": np.full((n, n_var), 0.5), "F": np.full((n, n_obj), -100.0),
                "V": np.zeros((n, 0)), "CV": np.zeros(n)}
    pop = {**block(40), "CV": np.zeros(40)}
    state = {"pop": pop, "gen": 1, "n_eval": 40,
             "memory": {"ideal": np.zeros(n_obj), "worst": np.ones(n_obj), "extremes": None,
                        "nadir": None},
             "means": np.full(n_obj, -100.0), "prev_means": None, "pc1": 0.8, "pc2": 0.8,
             "immigrants": 0, "rng": {"bit_generator": "PCG64",
                                      "state": {"state": 1, "inc": 1},
                                      "has_uint32": 0, "uinteger": 0}}
    rows = StatsRows()  # one row of generation 0 that would wipe island 0's history
    rows.add({"gen": 0, "evaluations": 0, "means": np.full(n_obj, -100.0), "pc1": 0.8,
              "pc2": 0.8, "feasible_share": 1.0, "front_size": 1, "hv": 1.0, "population": 40,
              "immigrants": 0}, [])
    stats = rows.body("0", False)
    forged = [  # (key, kind, sender, body)
        (keys.migrants(run, "999", "0"), "migrants", "999",
         {"src": "999", "dst": "0", "batch": 0, "gen": 1, **block(k)}),
        (keys.migrants(run, "1", "0"), "migrants", "1",
         {"src": "1", "dst": "0", "batch": 10**6, "gen": 1, **block(k)}),
        (keys.front(run, "0"), "front", "0", full_front("0", 10**6, block(k))),
        (keys.front(run, "999"), "front", "999", full_front("999", 1, block(k))),
        (keys.checkpoint(run, "0"), "checkpoint", "0",
         {"island": "0", "gen": 1, "reason": "periodic", "state": state}),
        (keys.checkpoint(run, "0"), "checkpoint", "0",
         {"island": "0", "gen": 1, "reason": "final", "state": state}),
        (keys.stats(run, "0"), "stats", "0", stats),
        (keys.control(run), "control", "coordinator",
         {"seq": 10**6, "command": "stop", "args": {"reason": "forged"}}),
    ]
    sent = 0
    for round in range(3):
        for key, kind, sender, body in forged:
            payload = codec.encode(kind, sender, 10**6 + round, body)
            s.put(key, payload, encoding=MSGPACK)  # no tag
            tag = wrong.sign(sender, bytes(8), key, payload)
            s.put(key, payload, encoding=MSGPACK, attachment=tag)  # a tag, the wrong secret
            sent += 2
        time.sleep(0.2)
    token = s.liveliness().declare_token(keys.alive_island(run, "999"))
    print("sent", sent, flush=True)
    time.sleep(600)  # holds the token until the test ends it
    """
)


def _ctl(e: str, run: str, *args: str, env: dict[str, str] | None = None):
    return subprocess.run(
        [*CLI, "ctl", "--connect", e, "--run", run, "--timeout", "3", *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=WAIT,
        env=env,
    )


def _history(path):
    return [int(r["gen"]) for r in csv.DictReader(path.open())]


@pytest.mark.timeout(240)
def test_forged_messages_of_an_outsider_are_ignored_counted_and_change_nothing(procs, tmp_path):
    e, out, limit = local_endpoint(free_tcp_port()), tmp_path / "out", 3000
    args = run_args(e, "f1", out, *DTLZ, "--islands", "2", "--population", "20")
    p = procs.start([*args, "--generations", str(limit), "--front-every", "50"], "run")
    w = Watch(procs, e, "f1")
    w.until(lambda s: min(gens(s).values(), default=0) >= 20, "the islands running")
    outsider = procs.spawn([sys.executable, "-c", OUTSIDER, e, "f1"], "outsider")
    deadline = time.monotonic() + WAIT
    while "sent" not in procs.out(outsider):
        assert outsider.poll() is None, procs.output(outsider)
        assert time.monotonic() < deadline, "the outsider did not send in time"
        time.sleep(0.1)
    sent = int(procs.out(outsider).split()[1])
    st = w.until(lambda s: "non_member_token" in s["dropped"]["coordinator"], "the token seen")
    assert st["state"] == "running" and max(gens(st).values()) < limit, "the run was too quick"
    assert {i["id"]: i["state"] for i in st["islands"]} == {"0": "running", "1": "running"}
    # the run ends by its generation limit, the forged token of island 999 still held
    assert finish(procs, p, timeout=180) == 0, procs.output(p)
    assert outsider.poll() is None, "the outsider's token was not held to the end"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["termination"].startswith("generations"), summary["termination"]
    drops = summary["dropped_by_coordinator"]
    # the coordinator hears 7 of the 8 forgeries (not the control), twice, 3 times: 42;
    # some may be lost on the way, as the outsider publishes with congestion control DROP
    assert drops.get("unauthenticated", 0) >= 21, drops
    assert drops.get("non_member_token", 0) >= 1, drops
    assert summary["recorder"]["unauthenticated"] >= sent, summary["recorder"]
    assert sorted(p.name for p in (out / "islands").iterdir()) == ["0", "1"]
    front = json.loads((out / "front.json").read_text())
    objectives = front["objectives"]
    assert front["solutions"] and all(
        sol[n] >= 0 for sol in front["solutions"] for n in objectives
    ), "a forged objective value reached the merged front"
    for i in ("0", "1"):
        g = _history(out / "islands" / i / "history.csv")
        assert g == sorted(g) and g[-1] == limit and g[0] == 0, f"island {i}'s history"
        assert summary["islands"][i]["state"] == "finished"
    left = [x for x in events(out) if x["event"] == "left"]
    assert sorted(x["island"] for x in left) == ["0", "1"]
    assert all(x["details"]["generation"] == limit for x in left)
    st = w.latest or {}
    island_drops = (st.get("dropped") or {}).get("islands", {})
    # island 0 hears two migrant batches and the stop (x2, x3): 18
    assert island_drops.get("0", {}).get("unauthenticated", 0) >= 9, island_drops


@pytest.mark.timeout(120)
def test_a_ctl_stop_records_its_sender_and_one_without_the_secret_is_refused(procs, tmp_path):
    e, out = local_endpoint(free_tcp_port()), tmp_path / "out"
    args = run_args(e, "f2", out, *DTLZ, "--islands", "2", "--population", "20")
    p = procs.start([*args, "--generations", "1000000"], "run")
    w = Watch(procs, e, "f2")
    w.until(lambda s: min(gens(s).values(), default=0) >= 5, "the islands running")
    plain = {k: v for k, v in os.environ.items() if k != "ARCHIPEL_SECRET"}
    r = _ctl(e, "f2", "stop", env=plain)  # no secret: refused before it is sent
    assert r.returncode == 2 and "run secret" in r.stderr and "--insecure" in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    r = _ctl(e, "f2", "--insecure", "stop", env=plain)  # sent unsigned: the coordinator refuses
    assert r.returncode != 0 and "unauthenticated" in r.stderr, r.stdout + r.stderr
    other = {**plain, "ARCHIPEL_SECRET": "ab" * 32}  # the wrong secret
    r = _ctl(e, "f2", "stop", env=other)
    assert r.returncode != 0 and "unauthenticated" in r.stderr, r.stdout + r.stderr
    st = w.until(lambda s: min(gens(s).values(), default=0) >= 10, "the run going on")
    assert st["state"] == "running"
    r = _ctl(e, "f2", "stop")
    assert r.returncode == 0, r.stderr
    assert finish(procs, p) == 0, procs.output(p)
    (term,) = [x for x in events(out) if x["event"] == "terminated"]
    assert term["details"]["sender"].startswith("ctl-"), term


def test_a_plain_run_without_a_secret_is_refused_unless_insecure(tmp_path):
    plain = {k: v for k, v in os.environ.items() if k != "ARCHIPEL_SECRET"}
    e = local_endpoint(free_tcp_port())
    commands = {
        "coordinator": ["coordinator", *DTLZ, "--listen", e, "--run", "x"],
        "island": ["island", "--connect", e, "--run", "x", "--timeout", "1"],
        "ctl": ["ctl", "--connect", e, "--run", "x", "--timeout", "1", "pause"],
    }
    for name, argv in commands.items():
        r = subprocess.run(
            [*CLI, *argv], cwd=ROOT, capture_output=True, text=True, timeout=WAIT, env=plain
        )
        assert r.returncode == 2, (name, r.stderr)
        assert r.stderr.startswith("error: a plain (non-TLS) run needs its run secret"), r.stderr
        assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    # --insecure goes on to the bus: nothing answers there (exit 3), no refusal
    for name in ("island", "ctl"):
        argv = [*commands[name][:5], "--insecure", *commands[name][5:]]
        r = subprocess.run(
            [*CLI, *argv], cwd=ROOT, capture_output=True, text=True, timeout=WAIT, env=plain
        )
        assert r.returncode == 3, (name, r.stderr)
    # a missing --secret-file is created by a coordinator only
    secret = tmp_path / "run.secret"
    r = archipel("ctl", "--connect", e, "--run", "x", "--secret-file", str(secret), "pause")
    assert r.returncode == 2 and "no such file" in r.stderr, r.stderr
    assert not secret.exists()
