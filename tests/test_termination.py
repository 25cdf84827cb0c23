"""Stopping rules: each fires with its reason, and not before."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from archipel.coordinator.termination import Termination, TerminationRules


def test_no_rules_never_stop():
    t = Termination(TerminationRules())
    for g in range(200):
        assert t.update(float(g), {"1": g, "2": g}, 10**9, 0.5) is None


def test_generations_waits_for_every_live_island():
    t = Termination(TerminationRules(generations=100))
    assert t.update(0.0, {}, 0, 0.0) is None  # nobody alive yet
    assert t.update(1.0, {"1": 100, "2": 99}, 0, 0.0) is None
    assert t.update(2.0, {"1": 120, "2": 100}, 0, 0.0) == "generations: every island reached 100"
    # island 2 died: only the live ones count
    t = Termination(TerminationRules(generations=100))
    assert t.update(0.0, {"1": 100, "2": 5}, 0, 0.0) is None
    assert t.update(1.0, {"1": 101}, 0, 0.0) == "generations: every island reached 100"


def test_evaluations():
    t = Termination(TerminationRules(evaluations=200_000))
    assert t.update(0.0, {"1": 1}, 199_999, 0.0) is None
    assert t.update(1.0, {"1": 2}, 200_000, 0.0) == "evaluations: 200000 >= 200000"


def test_wall_time_from_start_or_first_update():
    t = Termination(TerminationRules(wall_time=60.0))
    assert t.update(1000.0, {}, 0, 0.0) is None
    assert t.update(1059.9, {}, 0, 0.0) is None
    assert t.update(1060.0, {}, 0, 0.0) == "wall time: 60.0 s >= 60.0 s"
    t = Termination(TerminationRules(wall_time=60.0), start=900.0)
    assert t.update(961.0, {}, 0, 0.0) == "wall time: 61.0 s >= 60.0 s"


def test_first_rule_wins_and_reason_is_latched():
    t = Termination(TerminationRules(generations=10, evaluations=100, wall_time=5.0))
    reason = t.update(10.0, {"1": 10}, 100, 0.0)
    assert reason == "generations: every island reached 10"
    assert t.update(11.0, {"1": 0}, 0, 0.0) == reason
    assert t.reason == reason


def run_hv(t: Termination, hvs: list[float], start_gen: int = 0) -> int | None:
    """Feed one update per generation of the slowest island; the generation it stopped at."""
    for i, hv in enumerate(hvs):
        g = start_gen + i
        if t.update(float(g), {"a": g, "b": g + 3}, 0, hv) is not None:
            return g
    return None


def test_hv_stagnation_fires_exactly_when_the_window_is_full():
    t = Termination(TerminationRules(hv_window=50, hv_threshold=1e-4))
    assert run_hv(t, [0.5] * 50) is None  # generations 0..49: window not full
    assert t.update(50.0, {"a": 50, "b": 60}, 0, 0.5) == (
        "hypervolume stagnation: relative gain 0.0e+00 < 1e-04 over 50 generations"
    )


def test_hv_gain_keeps_the_run_going():
    # 1% per generation: far above the threshold
    t = Termination(TerminationRules(hv_window=10, hv_threshold=1e-4))
    assert run_hv(t, [0.1 * 1.01**g for g in range(300)]) is None
    # growth that slows down until the relative gain over 10 generations drops below 1e-3
    t = Termination(TerminationRules(hv_window=10, hv_threshold=1e-3))
    hv = [1.0 - 0.5 * 0.9**g for g in range(300)]
    stop = run_hv(t, hv)
    assert stop is not None
    assert hv[stop] / hv[stop - 10] - 1 < 1e-3 <= hv[stop - 1] / hv[stop - 11] - 1
    assert t.reason is not None and t.reason.startswith("hypervolume stagnation: relative gain")
    assert t.reason.endswith("< 1e-03 over 10 generations")


def test_hv_zero_never_stagnates():
    t = Termination(TerminationRules(hv_window=5))
    assert run_hv(t, [0.0] * 100) is None
    # first feasible at generation 100: the window counts from a positive hypervolume
    assert run_hv(t, [0.3] * 5, start_gen=100) is None
    assert t.update(105.0, {"a": 105}, 0, 0.3) is not None


def test_hv_clock_is_the_slowest_island_not_the_update_rate():
    t = Termination(TerminationRules(hv_window=10))
    for i in range(1000):  # many coordinator checks, slowest island stuck at generation 3
        assert t.update(float(i), {"a": 3, "b": 500}, 0, 0.7) is None
    assert t.update(1000.0, {"a": 12, "b": 500}, 0, 0.7) is None
    assert t.update(1001.0, {"a": 13, "b": 500}, 0, 0.7) is not None


def test_hv_window_restarts_when_a_late_island_joins():
    t = Termination(TerminationRules(hv_window=10))
    assert run_hv(t, [0.7] * 10, start_gen=40) is None  # generations 40..49
    assert t.update(0.0, {"a": 50, "new": 0}, 0, 0.7) is None  # slowest back to 0
    assert run_hv(t, [0.7] * 9, start_gen=1) is None  # generations 1..9 of the newcomer
    assert t.update(0.0, {"a": 61, "new": 10}, 0, 0.7) is not None  # window 0..10 full
    t2 = Termination(TerminationRules(hv_window=10))
    t2.update(0.0, {"a": 0}, 0, 0.7)
    assert t2.update(0.0, {"a": 10}, 0, 0.7) is not None  # a jump fills the window at once


@settings(max_examples=100, deadline=None)
@given(
    window=st.integers(1, 30),
    hvs=st.lists(st.floats(0.0, 1.0), min_size=1, max_size=80),
)
def test_hv_never_fires_before_the_window_is_full(window, hvs):
    t = Termination(TerminationRules(hv_window=window, hv_threshold=1.0))
    stop = run_hv(t, hvs)
    if stop is not None:
        assert stop >= window
        assert hvs[stop] > 0.0
        assert t.reason is not None and f"over {window} generations" in t.reason


def test_rules_validation():
    for kwargs, field in [
        ({"generations": 0}, "generations"),
        ({"evaluations": -5}, "evaluations"),
        ({"hv_window": 1.5}, "hv_window"),
        ({"wall_time": 0.0}, "wall_time"),
        ({"wall_time": float("inf")}, "wall_time"),
        ({"hv_threshold": -1.0}, "hv_threshold"),
        ({"hv_threshold": float("nan")}, "hv_threshold"),
    ]:
        with pytest.raises(ValueError, match=f"termination.{field}"):
            TerminationRules(**kwargs)
    TerminationRules(generations=1, evaluations=1, wall_time=0.5, hv_window=1, hv_threshold=0)
