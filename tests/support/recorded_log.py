"""A recorded run with known content: the recorder fed fake zenoh samples (stats, migrants,
fronts, coordinator fronts, events and some bad payloads) writes an MCAP file whose every
message the tests can predict; the log reader's, the fuzzer's and the CLI's tests read it."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import msgpack
import numpy as np
import zenoh

from archipel.shared.bus import keys
from archipel.shared.bus.codec import encode
from archipel.shared.bus.fronts import full_front
from archipel.shared.bus.stats import StatsRows
from archipel.shared.log.recorder import Recorder
from support.fake_zenoh import FakeSample, FakeSession, FakeTimestamp

RUN = "log-test"
N_VAR, N_OBJ = 6, 3
CONFIG = {"problem": {"kind": "builtin", "name": "dtlz2", "n_obj": N_OBJ, "n_var": N_VAR}}
SCENARIO = "# a scenario\n[run]\nseed = 1\n"
T_SRC = 1_700_000_000_000_000_000  # fake source timestamps start here


# -- message bodies ----------------------------------------------------------------------------
def stats_body(island: str, gen: int, hv: float) -> dict[str, Any]:
    """A valid one-row stats body of ``island`` at ``gen``."""
    rows = StatsRows()
    rows.add({
        "gen": gen, "evaluations": 10 * gen, "means": np.full(N_OBJ, 0.5),
        "pc1": 0.8, "pc2": 0.7, "feasible_share": 1.0, "front_size": 4, "hv": hv,
        "population": 12, "immigrants": 0,
    }, [])  # fmt: skip
    return rows.body(island, False)


def rows(k: int, seed: int, cv: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """``k`` random solution rows (X, F, V, CV) drawn from ``seed``."""
    r = np.random.default_rng(seed)
    F = r.random((k, N_OBJ))
    return {
        "X": r.random((k, N_VAR)),
        "F": F,
        "V": np.zeros((k, 0)),
        "CV": np.zeros(k) if cv is None else cv,
    }


def build_log(path: Path, *, with_config: bool = True, with_coordinator: bool = True, **kw):
    """A recorded run with known content; returns (recorder stats, expectations)."""
    s = FakeSession()
    rec = Recorder(
        s,
        RUN,
        path,
        config=CONFIG if with_config else None,
        scenario_text=SCENARIO if with_config else None,
        scenario_name="tiny.toml" if with_config else None,
        **kw,
    )
    data = s.callbacks[keys.all(RUN)]
    alive = s.callbacks.get(keys.alive(RUN))
    sent: dict[str, int] = {}
    t = [T_SRC]

    def put(key: str, payload: bytes | Exception, ts: bool = True) -> None:
        t[0] += 1000
        data(FakeSample(key, payload, ts=FakeTimestamp(t[0]) if ts else None))
        if not isinstance(payload, Exception):
            sent[key] = sent.get(key, 0) + 1

    if alive is not None:
        alive(FakeSample(keys.alive_island(RUN, "2"), b""))
    seq = dict.fromkeys(("0", "1", "2", "coordinator"), 0)

    def msg(sender: str, kind: str, body: dict[str, Any]) -> bytes:
        seq[sender] += 1
        return encode(kind, sender, seq[sender], body)

    fronts = []
    for gen in range(20):
        for i, isl in enumerate(("0", "1", "2")):
            put(keys.stats(RUN, isl), msg(isl, "stats", stats_body(isl, gen, gen / 100 + i / 10)))
        if gen % 5 == 4:
            for src, dst in (("0", "1"), ("1", "2"), ("2", "0")):
                body = {"src": src, "dst": dst, "batch": gen, "gen": gen, **rows(3, gen)}
                put(keys.migrants(RUN, src, dst), msg(src, "migrants", body))
            if with_coordinator:
                cv = np.array([0.0, 0.0, 0.0, 0.5])
                r = rows(4, 100 + gen, cv)
                fronts.append(r)
                body = {"version": gen, **r, "contributors": ["0", "1"]}
                put(keys.coordinator_front(RUN), msg("coordinator", "coordinator_front", body))
        if gen % 10 == 9:
            for isl in ("0", "1"):
                body = full_front(isl, gen, rows(5, 7 * gen + int(isl)))
                put(keys.front(RUN, isl), msg(isl, "front", body))
    for src, dst in (("1", "0"), ("1", "0")):
        body = {"src": src, "dst": dst, "batch": 99, "gen": 19, **rows(2, 5)}
        put(keys.migrants(RUN, src, dst), msg(src, "migrants", body))
    put(keys.front(RUN, "1"), b"\xc1 not msgpack")  # recorded as-is, counted by the reader
    put(keys.events(RUN), msgpack.packb([1, 2, 3]), ts=False)  # not a map
    ev = {"event": "terminated", "reason": "all islands reached 19 generations", "details": {}}
    put(keys.events(RUN), msg("coordinator", "events", ev))
    data(FakeSample(keys.stats(RUN, "0"), b"", kind=zenoh.SampleKind.DELETE))  # not recorded
    data(FakeSample(keys.stats(RUN, "0"), RuntimeError("payload gone")))  # callback error
    if alive is not None:
        alive(FakeSample(keys.alive_island(RUN, "2"), b"", kind=zenoh.SampleKind.DELETE))
    st_ = rec.close()
    assert all(sub.undeclared for sub in s.subs)
    return st_, {"sent": sent, "fronts": fronts, "session": s}
