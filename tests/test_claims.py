"""The verdicts of claims C6 (track geometry) and C7 (Table 2 and generation 0) on crafted
data: each can come out held, partly and not held; and the paired signed-rank test."""

import math

import numpy as np
import pytest

from archipel.experiment.geometry import (
    TrackGeometry,
    proper_crossings,
    segment_distances,
    track_geometry,
)
from archipel.experiment.stats import signed_rank
from archipel.experiment.verdicts import Found, c6_verdict, c7_verdict


def one(a, b, c, d):
    return segment_distances(*(np.array([x], dtype=float) for x in (a, b, c, d)))[0]


def test_segment_distances_on_known_cases():
    assert one([0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]) == pytest.approx(1.0)  # parallel
    assert one([0, 0, 0], [2, 0, 0], [1, -1, 3], [1, 1, 3]) == pytest.approx(3.0)  # skew, above
    assert one([0, 0, 0], [1, 0, 0], [3, 0, 0], [4, 0, 0]) == pytest.approx(2.0)  # collinear
    assert one([0, 0, 0], [1, 0, 0], [2, 1, 0], [2, 1, 0]) == pytest.approx(math.sqrt(2))  # point
    assert one([0, 0, 0], [0, 0, 0], [1, 0, 0], [1, 0, 0]) == pytest.approx(1.0)  # two points
    rng = np.random.default_rng(0)  # against dense sampling of both segments
    p0, p1, q0, q1 = (rng.normal(size=(40, 3)) for _ in range(4))
    s = np.linspace(0, 1, 401)[:, None, None]
    a, b = p0 + s * (p1 - p0), q0 + s * (q1 - q0)
    brute = np.linalg.norm(a[:, None] - b[None, :], axis=-1).min(axis=(0, 1))
    got = segment_distances(p0, p1, q0, q1)
    assert (got <= brute + 1e-12).all() and got == pytest.approx(brute, abs=1e-2)


def test_crossings_count_interior_intersections_only():
    p = np.array([[0.0, 0.0], [0.0, 0.0], [0.0, 0.0]])
    q = np.array([[2.0, 2.0], [1.0, 0.0], [2.0, 0.0]])
    r0 = np.array([[0.0, 2.0], [1.0, 0.0], [3.0, 0.0]])
    r1 = np.array([[2.0, 0.0], [1.0, 1.0], [4.0, 0.0]])
    assert proper_crossings(p, q, r0, r1).tolist() == [True, False, False]


def tracks(dy: float, cross: bool, dz: float = 0.0) -> np.ndarray:
    """Two UAVs flying along x, dy apart (swapping sides halfway if ``cross``), dz higher,
    then both into a common target."""
    x = np.arange(6, dtype=float)
    a = np.stack([x, np.zeros(6), np.full(6, 100.0)], axis=1)
    yb = np.where(x < 2.5, dy, -dy) if cross else np.full(6, dy)
    b = np.stack([x, yb, np.full(6, 100.0 + dz)], axis=1)
    target = np.array([[9.0, 0.0, 100.0]])
    return np.stack([np.concatenate([a, target]), np.concatenate([b, target])])


def test_track_geometry_leaves_out_the_shared_target():
    g = track_geometry(tracks(30.0, cross=False))
    assert g.min_distance == pytest.approx(30.0) and g.crossings == 0
    g = track_geometry(tracks(30.0, cross=True, dz=50.0))
    assert g.crossings == 1 and g.min_distance == pytest.approx(50.0)


@pytest.mark.parametrize(
    ("plans", "verdict"),
    [
        ([("a", True, TrackGeometry(40.0, 0)), ("b", True, TrackGeometry(25.0, 0))], "held"),
        ([("a", True, TrackGeometry(40.0, 2)), ("b", True, TrackGeometry(25.0, 0))], "partly"),
        ([("a", True, TrackGeometry(40.0, 0)), ("b", True, TrackGeometry(12.0, 0))], "not held"),
        ([("a", False, TrackGeometry(40.0, 0))], "not held"),
    ],
)
def test_c6_verdicts(plans, verdict):
    measured, got = c6_verdict(plans, safe=20.0)
    assert got == verdict and "closest tracks" in measured


def test_c6_verdicts_from_geometry():
    # 30 m apart at every common point index (the safety constraint holds), yet the tracks
    # meet between two points: the geometry sees it
    meet = tracks(30.0, cross=True)
    pts = meet[:, 1:-1]
    assert np.linalg.norm(pts[0] - pts[1], axis=1).min() >= 20.0
    assert c6_verdict([("p", True, track_geometry(meet))], 20.0)[1] == "not held"
    over = track_geometry(tracks(30.0, cross=True, dz=50.0))
    assert c6_verdict([("p", True, over)], 20.0)[1] == "partly"
    apart = track_geometry(tracks(30.0, cross=False))
    assert c6_verdict([("p", True, apart)], 20.0)[1] == "held"


def found(name, best, paper, minimise, shift, n=10):
    """Per-run finals = initials - shift (minimised) or + shift (maximised), with noise."""
    rng = np.random.default_rng(len(name))
    ini = 1000.0 + rng.normal(0, 5, n)
    fin = ini - shift + rng.normal(0, 1, n) if minimise else ini + shift + rng.normal(0, 1, n)
    return Found(name, best, paper, minimise, fin, ini)


def test_c7_verdicts():
    good = [
        found("distance", 5000, 5786.12, True, 50),
        found("coordination", 24000, 23683.7, False, 50),
    ]
    assert c7_verdict(good, 0.05)[1] == "held"
    worse = [found("distance", 6000, 5786.12, True, 50), good[1]]
    assert c7_verdict(worse, 0.05)[1] == "partly"
    stuck = [found("distance", 5000, 5786.12, True, 0), good[1]]  # generation 0 had it already
    measured, verdict = c7_verdict(stuck, 0.05)
    assert verdict == "partly" and "not improved" in measured
    none = [
        found("distance", 6000, 5786.12, True, 50),
        found("coordination", 20000, 23683.7, False, 0),
    ]
    assert c7_verdict(none, 0.05)[1] == "not held"
    assert c7_verdict([], 0.05)[1] == "not run"


def test_signed_rank_known_case_and_scipy():
    # differences 1..5 all positive: W+ = 15, mu = 7.5, var = 13.75
    r = signed_rank(np.arange(2.0, 7.0), np.ones(5))
    assert r.w_plus == 15.0 and r.n == 5
    assert r.z == pytest.approx(7.0 / math.sqrt(13.75))
    assert signed_rank([1.0, 2.0], [1.0, 2.0]).p == 1.0
    assert signed_rank([np.inf, -np.inf, 3.0], [np.inf, 0.0, 1.0]).n == 2
    with pytest.raises(ValueError):
        signed_rank([1.0], [1.0, 2.0])
    stats = pytest.importorskip("scipy.stats")
    rng = np.random.default_rng(4)
    for _ in range(40):
        n = int(rng.integers(6, 30))
        x = rng.integers(0, 8, n).astype(float)
        y = rng.integers(0, 8, n).astype(float)
        if (x == y).sum() > n - 2:
            continue
        ref = stats.wilcoxon(x, y, zero_method="wilcox", correction=True, method="approx")
        r = signed_rank(x, y)
        assert min(r.w_plus, r.n * (r.n + 1) / 2 - r.w_plus) == ref.statistic
        assert r.p == pytest.approx(ref.pvalue, rel=1e-9)


def ablation_rows(drops: dict[str, np.ndarray]) -> list[dict]:
    """DSNSGA-III against variants whose hypervolume is DSNSGA-III's minus ``drops``, per seed."""
    from archipel.experiment.analysis import comparisons

    base = np.linspace(0.30, 0.40, 12)
    values = {"dsnsga3": {"hv": base}} | {k: {"hv": base - d} for k, d in drops.items()}
    seeds = {k: np.arange(1, 13) for k in values}
    return comparisons(values, "dsnsga3", list(drops), ["hv"], seeds)


def test_advantage_names_the_costliest_significant_component():
    from archipel.experiment.mechanism import advantage_component, advantage_summary

    wiggle = np.where(np.arange(12) % 2, 0.01, -0.01)  # half better, half worse: no difference
    rows = ablation_rows(
        {
            "dsnsga3-raw": wiggle,
            "dsnsga3-nosegments": np.full(12, 0.01) + np.arange(12) * 1e-4,
            "dsnsga3-fixed": np.full(12, 0.05) + np.arange(12) * 1e-4,
        }
    )
    assert [r["test"] for r in rows] == ["signed-rank"] * 3 and rows[0]["pairs"] == 12
    assert advantage_component(rows)["b"] == "dsnsga3-fixed"
    text = advantage_summary(rows)
    assert text.startswith("The dynamic probability produces DSNSGA-III's advantage")
    fixed = rows[2]
    assert f"A12 {fixed['a12']:.2f}, p_holm {fixed['p_holm']:.2g}, signed-rank, 12 pairs" in text
    assert "Also significantly worse: one segment per UAV" in text and "raw" not in text
    # the costliest loss wins whatever the order of the rows
    assert advantage_component(rows[::-1])["b"] == "dsnsga3-fixed"


def test_advantage_is_none_without_a_significant_loss():
    from archipel.experiment.mechanism import advantage_component, advantage_summary

    wiggle = np.where(np.arange(12) % 2, 0.02, -0.02)
    better = -np.full(12, 0.05) - np.arange(12) * 1e-4  # the variant is better: not a loss
    rows = ablation_rows({"dsnsga3-fixed": wiggle, "dsnsga3-norepair": better})
    assert rows[1]["better"] == "b" and advantage_component(rows) is None
    assert advantage_summary(rows).startswith("None: no single change significantly worsens")


def test_variation_findings_say_who_wins_each_way():
    from archipel.experiment.analysis import comparisons
    from archipel.experiment.mechanism import variation_findings

    base = np.linspace(0.30, 0.40, 12)
    values = {
        "rvea-dsvar": {"hv": base},
        "rvea": {"hv": base - 0.1 - np.arange(12) * 1e-4},
        "dsnsga3": {"hv": base + np.where(np.arange(12) % 2, 0.01, -0.01)},
    }
    seeds = {k: np.arange(1, 13) for k in values}
    rows = comparisons(values, "rvea-dsvar", ["rvea"], ["hv"], seeds)
    rows += comparisons(values, "dsnsga3", ["rvea-dsvar"], ["hv"], seeds)
    titles = {"rvea-dsvar": "RVEA + var", "rvea": "RVEA", "dsnsga3": "DSNSGA-III"}
    own, survival = variation_findings(rows, titles)
    own_median = f"{np.median(values['rvea']['hv']):.4g}"
    assert own.startswith(f"RVEA + var against RVEA: median hv 0.35 against {own_median}")
    assert "RVEA + var is significantly better" in own and "signed-rank, 12 pairs" in own
    assert "no significant difference" in survival
