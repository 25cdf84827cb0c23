"""Benchmark: the cost of message authentication per message, against the codec's.

For the island messages of the paper scenario (statistics, a 5-member migrant batch, a
100-member front, a checkpoint of the whole population) it measures, on one thread: the
HMAC-SHA256 tag a writer adds (``sign``), its check by a receiver (``verify``, with a
fresh BusAuth each time, so the sender key is derived too), the second check of the same
large payload (``again``: a byte comparison, as the coordinator's inboxes after its
recorder), and an inbox's whole drain of one message with and without authentication (tag
check, decode, sender and replay checks). Medians of ``--rounds`` rounds of ``--reps`` calls each.
Run pinned to one core, e.g. ``taskset -c 0 python bench/bench_auth.py``.
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Callable
from typing import Any

import numpy as np

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # one core (before numpy loads BLAS)

from _common import PAPER, Summary, table, write_json  # noqa: E402

from archipel.island.checkpoint import state_to_body  # noqa: E402
from archipel.island.identity import island_rng  # noqa: E402
from archipel.island.step import first_front, state_stats  # noqa: E402
from archipel.shared.bus import codec  # noqa: E402
from archipel.shared.bus import keys as bus_keys  # noqa: E402
from archipel.shared.bus.auth import BusAuth, Signer, new_secret  # noqa: E402
from archipel.shared.bus.fronts import full_front  # noqa: E402
from archipel.shared.bus.schema import Limits  # noqa: E402
from archipel.shared.bus.session import Inbox  # noqa: E402
from archipel.shared.bus.stats import StatsRows  # noqa: E402
from archipel.shared.moea.registry import make_algorithm  # noqa: E402
from archipel.shared.problems.uav import UAVProblem  # noqa: E402
from archipel.shared.scenario import load_scenario  # noqa: E402

RUN = "bench"


class _Bytes:
    def __init__(self, data: bytes) -> None:
        self.data = data

    def to_bytes(self) -> bytes:
        return self.data


class _Sample:
    """What an inbox's callback reads of a zenoh sample."""

    def __init__(self, key: str, payload: bytes, attachment: bytes | None) -> None:
        import zenoh

        self.key_expr, self.kind = key, zenoh.SampleKind.PUT
        self.payload = _Bytes(payload)
        self.attachment = _Bytes(attachment) if attachment is not None else None


def messages() -> tuple[dict[str, tuple[str, str, bytes]], Limits]:
    """(key, kind, payload) of each island message of a paper island after 20 generations."""
    sc = load_scenario(PAPER)
    problem = UAVProblem(sc)
    algo = make_algorithm("dsnsga3", problem, sc.algorithm, 100)
    state = algo.init(island_rng(1))
    for _ in range(20):
        state = algo.step(state)
    lim = Limits(n_var=problem.n_var, n_obj=problem.n_obj, n_con=len(problem.constraint_names))
    front = first_front(state)
    five = front.take(np.arange(min(5, len(front))))
    rows = StatsRows()
    rows.add(state_stats(problem, state), [])
    stats = rows.body("0", False, {})
    ckpt = {"island": "0", "gen": 20, "reason": "periodic", "state": state_to_body(state)}
    bodies = {
        "stats": (bus_keys.stats(RUN, "0"), "stats", stats),
        "migrants": (
            bus_keys.migrants(RUN, "0", "1"),
            "migrants",
            {"src": "0", "dst": "1", "batch": 0, "gen": 20, **_arrays(five)},
        ),
        "front": (bus_keys.front(RUN, "0"), "front", full_front("0", 20, _arrays(front))),
        "checkpoint": (bus_keys.checkpoint(RUN, "0"), "checkpoint", ckpt),
    }
    out = {
        n: (k, kind, codec.encode(kind, "0", 1, b, limits=lim))
        for n, (k, kind, b) in bodies.items()
    }
    return out, lim


def _arrays(p: Any) -> dict[str, np.ndarray]:
    return {k: np.ascontiguousarray(getattr(p, k), dtype=np.float64) for k in ("X", "F", "V", "CV")}


def cost(fn: Callable[[], Any], reps: int, rounds: int) -> Summary:
    """Microseconds per call of ``fn``: one value per round of ``reps`` calls."""
    out = []
    for _ in range(rounds):
        c = time.thread_time()
        for _ in range(reps):
            fn()
        out.append((time.thread_time() - c) / reps * 1e6)
    return Summary.of(out)


def drain_cost(
    key: str,
    payloads: list[tuple[bytes, bytes | None]],
    lim: Limits,
    secret: bytes | None,
    rounds: int,
) -> Summary:
    """Microseconds per message of an inbox's callback plus drain (with ``secret``: a fresh
    BusAuth each round, so no payload is checked from memory)."""
    out = []
    for _ in range(rounds):
        auth = BusAuth(RUN, secret) if secret is not None else None
        box = Inbox("bench", limits=lim, auth=auth, maxsize=len(payloads) + 1, check_keys=True)
        c = time.thread_time()
        for p, att in payloads:
            box.callback(_Sample(key, p, att))
        got = box.drain()
        out.append((time.thread_time() - c) / len(payloads) * 1e6)
        assert len(got) == len(payloads), box.dropped
    return Summary.of(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--reps", type=int, default=2000)
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--json", default=None, help="write the figures here")
    a = ap.parse_args()
    secret = new_secret()
    auth = BusAuth(RUN, secret)
    signer = Signer(auth, "0")
    msgs, lim = messages()
    rows, data = [], {}
    for name, (key, kind, payload) in msgs.items():
        reps = max(50, a.reps * 300 // max(300, len(payload)))
        att = signer.sign(key, payload)
        sign = cost(lambda k=key, p=payload: signer.sign(k, p), reps, a.rounds)
        verify = cost(
            lambda k=key, p=payload, t=att: BusAuth(RUN, secret).verify(k, p, t), reps, a.rounds
        )
        again = cost(lambda k=key, p=payload, t=att: auth.verify(k, p, t), reps, a.rounds)
        decode = cost(lambda p=payload: codec.decode(p, limits=lim), reps, a.rounds)
        n = max(20, reps // 4)
        signed = []
        for seq in range(n):
            p = codec.encode(kind, "0", seq, codec.decode(payload, limits=lim).body, validate=False)
            signed.append((p, signer.sign(key, p)))
        plain = drain_cost(key, [(p, None) for p, _ in signed], lim, None, a.rounds)
        authed = drain_cost(key, signed, lim, secret, a.rounds)
        data[name] = {
            "bytes": len(payload),
            "attachment_bytes": len(att),
            "sign_us": sign.as_dict(),
            "verify_us": verify.as_dict(),
            "verify_again_us": again.as_dict(),
            "decode_us": decode.as_dict(),
            "drain_us": plain.as_dict(),
            "drain_auth_us": authed.as_dict(),
        }
        rows.append(
            [
                name,
                len(payload),
                len(att),
                sign.median,
                verify.median,
                again.median,
                decode.median,
                plain.median,
                authed.median,
                f"{100 * (authed.median - plain.median) / plain.median:+.0f}%",
            ]
        )
    print(
        table(
            [
                "message",
                "bytes",
                "tag bytes",
                "sign us",
                "verify us",
                "again us",
                "decode us",
                "drain us",
                "drain+auth us",
                "auth share",
            ],
            rows,
            1,
        )
    )
    write_json(a.json, {"messages": data, "reps": a.reps, "rounds": a.rounds})


if __name__ == "__main__":
    main()
