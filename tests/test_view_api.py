"""`archipel view`'s JSON without a browser: `archipel run --view` serves the live status of
its own run (the same islands `ctl status --json` lists), control is refused when off, and
bad arguments are refused in one line."""

from __future__ import annotations

import json
import re
import time
import urllib.error
import urllib.request

import pytest
from support.processes import WAIT, archipel, ctl, finish
from support.runs import DTLZ

from archipel.shared.bus.session import free_tcp_port, local_endpoint

pytestmark = pytest.mark.slow
URL = re.compile(r"on (http://\S+/)")


def get(url: str) -> object:
    with urllib.request.urlopen(url, timeout=WAIT) as r:
        return json.loads(r.read())


@pytest.mark.timeout(240)
def test_run_view_serves_the_runs_status_and_refuses_control(procs, tmp_path):
    e, run = local_endpoint(free_tcp_port()), "rv"
    args = ["run", *DTLZ, "--islands", "2", "--generations", "1000000", "--population", "20"]
    args += ["--listen", e, "--run", run, "--out", str(tmp_path / "out"), "--no-record"]
    p = procs.start([*args, "--quiet", "--view", "--view-port", "0"], "run")
    deadline = time.monotonic() + WAIT
    while not (m := URL.search(procs.err(p))):
        assert time.monotonic() < deadline and p.poll() is None, procs.output(p)
        time.sleep(0.1)
    url = m.group(1)
    while True:  # until the page's server has a status with both islands running
        st = get(url + "api/status")
        if st and len([i for i in st["islands"] if i["gen"]]) == 2:
            break
        assert time.monotonic() < deadline, st
        time.sleep(0.2)
    mine = json.loads(ctl(e, run, "status", "--json").stdout)
    assert [i["id"] for i in st["islands"]] == [i["id"] for i in mine["islands"]] == ["0", "1"]
    assert set(st) == set(mine) and st["problem"] == mine["problem"] == "DTLZ2"
    front = get(url + "api/front")
    assert front["objectives"] == ["f1", "f2", "f3", "f4"]
    req = urllib.request.Request(url + "api/control", data=b'{"command": "stop"}', method="POST")
    with pytest.raises(urllib.error.HTTPError) as refused:
        urllib.request.urlopen(req, timeout=WAIT)
    assert refused.value.code == 403 and b"control is off" in refused.value.read()
    assert ctl(e, run, "stop").returncode == 0
    assert finish(procs, p) == 0, procs.output(p)


@pytest.mark.parametrize(
    "args, words",
    [
        (["view"], ["SOURCE", "--connect"]),
        (["view", "nowhere.mcap"], ["nowhere.mcap", "no such"]),
        (["view", "x.mcap", "--connect", "tcp/127.0.0.1:1", "--run", "r"], ["not both"]),
        (["view", "--connect", "127.0.0.1:1", "--run", "r"], ["tcp/HOST:PORT"]),
    ],
)
def test_bad_arguments_are_refused_in_one_line(args, words, tmp_path):
    r = archipel(*args)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    assert all(w in lines[0] for w in words), lines[0]
