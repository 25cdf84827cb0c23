"""The MCAP recorder's sustained rate without loss, on loopback.

A recorder process (its own zenoh session listening on 127.0.0.1, multicast off, the
``Recorder`` with its defaults) and a publisher process that connects to it and floods N
pre-encoded messages as fast as it can through a publisher with congestion control BLOCK
(each sample stamped with a session timestamp, as ``BusWriter`` does), for two realistic
sizes: island stats (~300 B) and migrant batches (~15 KB). Reported per size and repeat:

* publisher rate (messages/s the BLOCK publisher got out),
* recorder rate: messages / (last - first receive time) from the file's log times,
* whether every message arrived (file count == N, recorder drops == 0),
* file bytes per message and the payload bytes per message,
* the recorder process's CPU time per message (user + system, including zenoh's threads):
  the figure least disturbed by other load; 1e6 / it is the rate one free core sustains.

Target: >= 50,000 msg/s for small messages with nothing lost.

    python bench/bench_recorder.py [--small 200000] [--large 20000] [--repeats 3] [--json P]
"""

from __future__ import annotations

import argparse
import os
import signal
import tempfile
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from _common import Machine, Summary, rotated, table, write_json  # noqa: E402

RUN = "bench"
N_OBJ, N_VAR, N_CON = 4, 150, 4  # migrants of the paper's UAV problem are about this wide


MARK = 0xC0FFEE11  # the envelope seq of the template; patched per message (unique payloads)


def small_payload(seq: int) -> bytes:
    """A realistic stats message (~300 bytes)."""
    from archipel.shared.bus.codec import encode
    from archipel.shared.bus.stats import StatsRows

    rows = StatsRows()
    rows.add({
        "gen": 100 + seq, "evaluations": 10_000 + 100 * seq,
        "means": np.array([12.5, 0.031, 4.2, 310.0]), "pc1": 0.83, "pc2": 0.61,
        "feasible_share": 0.97, "front_size": 41, "hv": 0.4312, "population": 100,
        "immigrants": 5,
    }, [["2", 17]])  # fmt: skip
    body = rows.body("3", False, {"queue_full": 0})
    return encode("stats", "3", seq, body)


def large_payload(seq: int) -> bytes:
    """A realistic migrant batch (~15 KB: 12 individuals of 150 variables)."""
    from archipel.shared.bus.codec import encode

    r = np.random.default_rng(seq)
    k = 12
    body = {
        "src": "3", "dst": "4", "batch": seq, "gen": 100, "X": r.random((k, N_VAR)),
        "F": r.random((k, N_OBJ)), "V": np.zeros((k, N_CON)), "CV": np.zeros(k),
    }  # fmt: skip
    return encode("migrants", "3", seq, body)


def recorder_main(port: int, path: str, out: Any) -> None:
    """Record until SIGTERM, then report the recorder's counts."""
    from archipel.shared.bus.session import close_session, local_endpoint, make_config, open_session
    from archipel.shared.log.recorder import Recorder, stop_on_signals

    s = open_session(make_config("peer", listen=[local_endpoint(port)]))
    try:
        with stop_on_signals() as stop:
            rec = Recorder(s, RUN, path, overwrite=True)
            cpu0 = time.process_time()
            out.put(("ready", None))

            def progress(st: Any) -> None:
                out.put(("progress", st.messages))

            final = rec.run_until(stop, None, progress, progress_every=0.2)
        out.put(("closed", {**final.as_dict(), "cpu_s": time.process_time() - cpu0}))
    finally:
        close_session(s)


def numbered(template: bytes) -> tuple[bytes, int]:
    """The template and the offset of its 4-byte big-endian envelope seq (msgpack uint32):
    patching it numbers each message without re-encoding (cheap, and still valid)."""
    at = template.index(b"\xce" + MARK.to_bytes(4, "big")) + 1
    return template, at


def publisher_main(
    port: int, key: str, templates: list[bytes], n: int, out: Any, done: Any
) -> None:
    """Flood ``n`` messages -- the ``templates`` in turn (so chunks do not repeat one payload),
    numbered 0..n-1 in their envelope seq -- with congestion control BLOCK, each stamped
    with a session timestamp; keep the session open until ``done`` (closing it at once can
    drop what is still queued for sending)."""
    import zenoh

    from archipel.shared.bus.session import (
        MSGPACK,
        close_session,
        local_endpoint,
        make_config,
        open_session,
    )

    s = open_session(make_config("peer", connect=[local_endpoint(port)]))
    try:
        pub = s.declare_publisher(
            key, encoding=MSGPACK, congestion_control=zenoh.CongestionControl.BLOCK
        )
        deadline = time.monotonic() + 30
        while not pub.matching_status and time.monotonic() < deadline:
            time.sleep(0.01)
        time.sleep(0.3)  # routes settle (see the notes: first samples may be lost)
        _, at = numbered(templates[0])
        bufs = [bytearray(t) for t in templates]
        m = len(bufs)
        t0 = time.perf_counter()
        for i in range(n):
            buf = bufs[i % m]
            buf[at : at + 4] = i.to_bytes(4, "big")
            pub.put(bytes(buf), timestamp=s.new_timestamp())
        dt = time.perf_counter() - t0
        out.put(("published", dt))
        done.wait(300)
    finally:
        close_session(s)


def one(ctx: Any, size: str, n: int, workdir: Path) -> dict[str, Any]:
    """One repeat: record n messages of one size; the figures."""
    from archipel.shared.bus import keys
    from archipel.shared.bus.session import free_tcp_port
    from archipel.shared.log.reader import read_log

    port = free_tcp_port()
    path = workdir / f"{size}.mcap"
    make = small_payload if size == "small" else large_payload
    templates = [make(MARK + i) for i in range(64)]  # varied content, one layout
    template = templates[0]
    _, at = numbered(template)  # the same offset in every template
    assert all(len(t) == len(template) for t in templates)
    key = keys.stats(RUN, "3") if size == "small" else keys.migrants(RUN, "3", "4")
    out, done = ctx.Queue(), ctx.Event()
    rec = ctx.Process(target=recorder_main, args=(port, str(path), out), daemon=True)
    rec.start()
    pub = None
    try:
        assert out.get(timeout=60)[0] == "ready"
        pub = ctx.Process(
            target=publisher_main, args=(port, key, templates, n, out, done), daemon=True
        )
        pub.start()
        published = None
        got = 0
        last_change = time.monotonic()
        while True:  # until all arrived, or nothing new for 5 s after the publisher finished
            tag, value = out.get(timeout=120)
            if tag == "published":
                published = value
            elif tag == "progress" and value != got:
                got, last_change = value, time.monotonic()
            if got >= n or (published is not None and time.monotonic() - last_change > 5):
                break
        done.set()
        os.kill(rec.pid, signal.SIGTERM)
        while True:
            tag, value = out.get(timeout=120)
            if tag == "published":
                published = value
            if tag == "closed":
                closed = value
                break
        if published is None:
            tag, published = out.get(timeout=60)
    finally:
        for p in (pub, rec):
            if p is None:
                continue
            p.join(10)
            if p.is_alive():
                p.kill()
                p.join(5)
    lg = read_log(path, strict=True)
    first = last = None
    seen = np.zeros(n, bool)
    for r in lg.records(decode=False):
        first = r.log_time if first is None else first
        last = r.log_time
        i = int.from_bytes(r.data[at : at + 4], "big")
        if i < n:
            seen[i] = True
    missing = np.flatnonzero(~seen)
    span = (last - first) / 1e9 if first is not None and last is not None else float("nan")
    arrived = lg.counts.get(key, (0, 0))[0]
    return {
        "size": size,
        "n": n,
        "payload_bytes": len(template),
        "publisher_msg_s": n / published,
        "recorder_msg_s": (arrived - 1) / span if span > 0 else float("nan"),
        "arrived": arrived,
        "all_arrived": arrived == n and closed["dropped"] == 0,
        "dropped": closed["dropped"],
        "file_bytes": path.stat().st_size,
        "file_bytes_per_msg": path.stat().st_size / max(arrived, 1),
        "payload_mb_s": arrived * len(template) / span / 1e6 if span > 0 else float("nan"),
        "recorder_cpu_us_per_msg": 1e6 * closed["cpu_s"] / max(arrived, 1),
        "missing": int(missing.size),
        "missing_first": int(missing[0]) if missing.size else None,
        "missing_last": int(missing[-1]) if missing.size else None,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--small", type=int, default=200_000, help="stats messages per repeat")
    ap.add_argument("--large", type=int, default=20_000, help="migrant batches per repeat")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json", default=None, help="write the figures here")
    args = ap.parse_args()

    from archipel.shared.bus.session import mp_context

    machine = Machine()
    ctx = mp_context()
    runs: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory(prefix="bench-recorder-") as tmp:
        for r in range(args.repeats):
            for size in rotated(["small", "large"], r):
                n = args.small if size == "small" else args.large
                res = one(ctx, size, n, Path(tmp))
                runs.append(res)
                print(
                    f"repeat {r} {size}: recorder {res['recorder_msg_s']:.0f} msg/s, "
                    f"publisher {res['publisher_msg_s']:.0f} msg/s, recorder CPU "
                    f"{res['recorder_cpu_us_per_msg']:.1f} us/msg, "
                    f"{res['arrived']}/{n} arrived, {res['file_bytes_per_msg']:.1f} B/msg"
                    + (
                        f", missing {res['missing']} (#{res['missing_first']}.."
                        f"#{res['missing_last']}), recorder dropped {res['dropped']}"
                        if res["missing"]
                        else ""
                    ),
                    flush=True,
                )
    rows = []
    summary: dict[str, Any] = {}
    for size in ("small", "large"):
        rs = [x for x in runs if x["size"] == size]
        rec = Summary.of(x["recorder_msg_s"] for x in rs)
        pub = Summary.of(x["publisher_msg_s"] for x in rs)
        ok = all(x["all_arrived"] for x in rs)
        per = Summary.of(x["file_bytes_per_msg"] for x in rs)
        cpu = Summary.of(x["recorder_cpu_us_per_msg"] for x in rs)
        summary[size] = {
            "payload_bytes": rs[0]["payload_bytes"],
            "recorder_msg_s": rec.as_dict(),
            "publisher_msg_s": pub.as_dict(),
            "all_arrived": ok,
            "file_bytes_per_msg": per.as_dict(),
            "recorder_cpu_us_per_msg": cpu.as_dict(),
        }
        rows.append(
            [size, rs[0]["payload_bytes"], rec.median, rec.min, pub.median,
             "yes" if ok else "NO", per.median, cpu.median, 1e6 / cpu.median]
        )  # fmt: skip
    print()
    print(
        table(
            ["size", "payload B", "recorder msg/s", "min", "publisher msg/s", "all arrived",
             "file B/msg", "rec CPU us/msg", "msg/s per CPU s"],
            rows,
            digits=0,
        )
    )  # fmt: skip
    print(machine.line())
    write_json(args.json, {"summary": summary, "runs": runs, "machine": machine.report()})


if __name__ == "__main__":
    main()
