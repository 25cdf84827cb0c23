"""Benchmark: the coordinator's CPU per island-generation of statistics, in this process.

Encodes the statistics of ``--islands`` x ``--generations`` DTLZ2 island-generations as the
islands send them (schema 2: the rows of ``--rows`` generations per message; schema 1: one
message per generation), then times, in thread CPU, what the coordinator does with them:
the inbox's callback and drain (envelope, decode, validation) and ``RunState.on_stats``
(history, status). Prints microseconds per island-generation, median of ``--repeats``,
and the coordinator's history memory per island at the end.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
import zenoh  # noqa: E402

from archipel.coordinator.options import CoordinatorOptions  # noqa: E402
from archipel.coordinator.state import RunState  # noqa: E402
from archipel.shared.bus import keys as bus_keys  # noqa: E402
from archipel.shared.bus.codec import encode  # noqa: E402
from archipel.shared.bus.messages import SCHEMA_VERSION  # noqa: E402
from archipel.shared.bus.session import Inbox  # noqa: E402
from archipel.shared.runconfig import RunConfig  # noqa: E402

N_OBJ = 4


class _Bytes(bytes):
    def to_bytes(self) -> bytes:
        return bytes(self)


class _Sample:
    """The attributes of a zenoh sample an inbox's callback reads."""

    kind = zenoh.SampleKind.PUT

    def __init__(self, key: str, payload: bytes) -> None:
        self.key_expr, self.payload, self.attachment = key, _Bytes(payload), None


def payloads(islands: int, gens: int, rows: int) -> list[tuple[str, bytes]]:
    """The stats messages of ``islands`` x ``gens`` generations, in arrival order."""
    out = []
    for g0 in range(0, gens, rows if SCHEMA_VERSION >= 2 else 1):
        for i in range(islands):
            isl = str(i)
            span = range(g0, min(gens, g0 + rows)) if SCHEMA_VERSION >= 2 else [g0]
            row = [
                {"gen": g, "evaluations": 20 * (g + 1), "means": np.full(N_OBJ, 0.5 + g / gens),
                 "pc1": 0.8, "pc2": 0.8, "feasible_share": 1.0, "front_size": 20,
                 "hv": 0.4 + g / gens / 10, "population": 20, "immigrants": 0}
                for g in span
            ]  # fmt: skip
            if SCHEMA_VERSION >= 2:
                from archipel.shared.bus.stats import StatsRows

                buf = StatsRows()
                for r in row:
                    buf.add(r, [["1", g0]] if r["gen"] % 10 == 0 else [])
                body = buf.body(isl, False, {})
            else:
                body = {"island": isl, **row[0], "paused": False, "dropped": {},
                        "consumed": [["1", g0]] if g0 % 10 == 0 else []}  # fmt: skip
            out.append((bus_keys.stats("b", isl), encode("stats", isl, len(out), body)))
    return out


def once(islands: int, gens: int, rows: int) -> tuple[float, float]:
    """(us of thread CPU per island-generation, history KiB per island) of one pass."""
    cfg = RunConfig(problem={"kind": "builtin", "name": "dtlz2", "n_obj": N_OBJ, "n_var": 13},
                    population=20)  # fmt: skip
    state = RunState(CoordinatorOptions("b", cfg), 0.0)
    msgs = payloads(islands, gens, rows)
    box = Inbox("bench", expect="stats", maxsize=len(msgs) + 1)
    t0 = time.thread_time()
    for i, (key, payload) in enumerate(msgs):
        box.callback(_Sample(key, payload))
        if i % 64 == 63 or i == len(msgs) - 1:
            for m in box.drain():
                state.on_stats(1.0, m.body)
    dt = time.thread_time() - t0
    hist = state.islands["0"].history
    kib = (hist._data.nbytes + 8 * len(hist._text)) / 1024 if hasattr(hist, "_data") else 0.0
    return 1e6 * dt / (islands * gens), kib


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--islands", type=int, default=16)
    ap.add_argument("--generations", type=int, default=2000)
    ap.add_argument("--rows", type=int, default=10, help="generations per message (schema 2)")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    runs = [once(a.islands, a.generations, a.rows) for _ in range(a.repeats)]
    us = [r[0] for r in runs]
    res = {"schema": SCHEMA_VERSION, "islands": a.islands, "generations": a.generations,
           "rows": a.rows if SCHEMA_VERSION >= 2 else 1, "us_per_island_gen": us,
           "median_us": statistics.median(us), "min_us": min(us), "history_kib": runs[-1][1],
           "load": os.getloadavg()}  # fmt: skip
    print(f"schema {SCHEMA_VERSION}, {res['rows']} rows/message, {a.islands} islands x "
          f"{a.generations} generations: {res['median_us']:.1f} us per island-generation "
          f"(min {res['min_us']:.1f}), history {res['history_kib']:.0f} KiB per island; "
          f"load average {res['load'][0]:.1f}")  # fmt: skip
    if a.json:
        with open(a.json, "w") as f:
            json.dump(res, f, indent=1)


if __name__ == "__main__":
    main()
