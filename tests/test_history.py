"""The coordinator's per-island history store: rows come back as they went in."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from archipel.coordinator.history import History


def row(gen: int, hv: float = 0.25, consumed: str = "") -> dict:
    return {
        "gen": gen,
        "evaluations": 100 * gen,
        "mean_distance": 4000.0 + gen / 3,
        "pc1": 0.8,
        "hv": hv,
        "population": 100,
        "consumed": consumed,
        "time_s": 0.0123 * gen,
    }


@given(st.lists(st.floats(allow_nan=False, allow_infinity=False), min_size=1, max_size=200))
def test_rows_read_back_equal_with_their_types_and_key_order(hvs):
    h = History()
    rows = [row(g, hv, f"0:{g}" if g % 3 else "") for g, hv in enumerate(hvs)]
    for r in rows:
        h.append(r)
    back = list(h)
    assert back == rows and len(h) == len(rows) == h.appended
    assert all(list(b) == list(r) for b, r in zip(back, rows, strict=True))
    assert all(type(b["gen"]) is int and type(b["hv"]) is float for b in back)
    assert h[-1] == rows[-1] and h[0] == rows[0]
    assert h.column("hv").tolist() == [r["hv"] for r in rows]  # bit for bit


def test_drop_from_forgets_a_restarted_islands_later_rows():
    h = History()
    for g in range(10):
        h.append(row(g, consumed=f"1:{g}"))
    h.drop_from(4)
    assert [r["gen"] for r in h] == [0, 1, 2, 3] and h[-1]["consumed"] == "1:3"
    h.append(row(4, hv=0.5))
    assert len(h) == 5 and h[-1]["hv"] == 0.5 and h.appended == 11
    with pytest.raises(IndexError):
        h[5]


def test_rows_must_keep_the_first_rows_keys_and_empty_history_has_empty_columns():
    h = History()
    assert len(h) == 0 and not h and h.column("hv").size == 0 and list(h) == []
    h.append(row(0))
    with pytest.raises(ValueError, match="differ"):
        h.append({"gen": 1, "hv": 0.1})


def test_a_full_history_keeps_every_second_generation_and_the_latest_row():
    h = History(capacity=8)
    for g in range(20):
        h.append(row(g))
    gens = [r["gen"] for r in h]
    assert len(h) <= 8 and h.appended == 20 and gens[-1] == 19
    assert gens[:-1] == list(range(0, 19, h.stride)) and h.stride == 4


def test_memory_stays_bounded_however_long_the_run():
    h = History(capacity=64)
    for start in range(0, 100_000, 1000):  # blocks of a thousand generations
        block = np.array([[g, 100 * g, 0.5] for g in range(start, start + 1000)], dtype=float)
        h.extend(("gen", "evaluations", "hv"), block, [""] * 1000)
    assert len(h) <= 64 and h[-1]["gen"] == 99_999 and h.appended == 100_000
    assert h._data.shape[0] == 64  # the buffer never grew past the capacity
    gens = h.column("gen")
    assert (np.diff(gens) > 0).all() and gens[0] == 0
