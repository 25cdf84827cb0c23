"""Hypervolume, normalised hypervolume, IGD and IGD+ on cases computed by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from archipel.shared.moea.indicators import hypervolume, igd, igd_plus, normalised_hypervolume
from archipel.shared.moea.refpoints import das_dennis


def test_hv_single_point() -> None:
    assert hypervolume(np.array([[0.5, 0.5, 0.5, 0.5]]), np.ones(4)) == pytest.approx(0.0625)
    assert hypervolume(np.array([1.0, 2.0]), np.array([3.0, 3.0])) == pytest.approx(2.0)


def test_hv_2d_staircase_by_hand() -> None:
    # boxes to (4, 4): x in [1,2) height 1, [2,3) height 2, [3,4) height 3 -> 6
    F = np.array([[1.0, 3.0], [2.0, 2.0], [3.0, 1.0]])
    assert hypervolume(F, np.array([4.0, 4.0])) == pytest.approx(6.0)
    # a dominated point and a duplicate add nothing
    F2 = np.vstack([F, [[3.0, 3.0], [2.0, 2.0]]])
    assert hypervolume(F2, np.array([4.0, 4.0])) == pytest.approx(6.0)


def test_hv_only_strictly_dominating_points_count() -> None:
    ref = np.array([4.0, 4.0])
    assert hypervolume(np.array([[4.0, 0.0], [0.0, 4.0], [5.0, 5.0]]), ref) == 0.0
    assert hypervolume(np.array([[4.0, 0.0], [3.0, 3.0]]), ref) == pytest.approx(1.0)
    assert hypervolume(np.zeros((0, 2)), ref) == 0.0


def test_normalised_hv() -> None:
    ideal = np.array([10.0, 100.0, 0.0, -5.0])
    ref = np.array([20.0, 300.0, 1.0, 5.0])
    mid = ideal + 0.5 * (ref - ideal)
    assert normalised_hypervolume(mid[None, :], ideal, ref) == pytest.approx(0.0625)
    # beyond the reference in one coordinate: dropped
    worse = mid.copy()
    worse[1] = ref[1]
    assert normalised_hypervolume(np.vstack([worse]), ideal, ref) == 0.0
    assert normalised_hypervolume(np.vstack([mid, worse]), ideal, ref) == pytest.approx(0.0625)
    # better than ideal: clipped, the whole box at most
    assert normalised_hypervolume((ideal - 1.0)[None, :], ideal, ref) == pytest.approx(1.0)
    F = np.random.default_rng(0).random((50, 4)) * (ref - ideal) * 1.2 + ideal - 0.1
    assert 0.0 <= normalised_hypervolume(F, ideal, ref) <= 1.0
    assert normalised_hypervolume(np.zeros((0, 4)), ideal, ref) == 0.0
    with pytest.raises(ValueError):
        normalised_hypervolume(mid[None, :], ideal, ideal)


def test_igd_known_cases() -> None:
    Z = das_dennis(3, 5)
    assert igd(Z, Z) == 0.0
    assert igd_plus(Z, Z) == 0.0
    Z2 = np.array([[0.0, 1.0], [1.0, 0.0]])
    assert igd(np.array([[0.5, 0.5]]), Z2) == pytest.approx(math.sqrt(0.5))
    # d+ only counts where a is worse than z: (1,1) vs (0,1) -> 1, vs (1,0) -> 1
    assert igd_plus(np.array([[1.0, 1.0]]), Z2) == pytest.approx(1.0)
    assert igd_plus(np.array([[0.5, 0.5]]), Z2) == pytest.approx(0.5)
    # a point dominating Z has IGD+ 0 but IGD > 0
    assert igd_plus(np.array([[0.0, 0.0]]), Z2) == 0.0
    assert igd(np.array([[0.0, 0.0]]), Z2) == pytest.approx(1.0)
    assert igd(np.zeros((0, 2)), Z2) == math.inf
    assert igd_plus(np.zeros((0, 2)), Z2) == math.inf
    with pytest.raises(ValueError):
        igd(Z2, np.zeros((0, 2)))


def test_hv_matches_pymoo() -> None:
    hv_mod = pytest.importorskip("pymoo.indicators.hv")
    F = np.abs(np.random.default_rng(3).normal(size=(100, 4)))
    F /= np.linalg.norm(F, axis=1)[:, None]
    ref = np.full(4, 1.1)
    assert hypervolume(F, ref) == pytest.approx(hv_mod.HV(ref_point=ref)(F), rel=1e-12)
