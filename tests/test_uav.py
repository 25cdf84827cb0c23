"""The UAV problem (shared/problems/uav.py, terrain.py) and `archipel evaluate`.

Three kinds of checks: small cases whose numbers are worked out by hand in the comments, a
slow obviously-correct reference (plain loops over points, segments and samples, straight from
docs/scenario.md) that the vectorised evaluation must match to 1e-12 on random populations, and the
command line.
"""

from __future__ import annotations

import dataclasses
import json
import math
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from archipel.cli.evaluate import evaluate as evaluate_cmd
from archipel.shared.problems.terrain import TerrainModel
from archipel.shared.problems.uav import UAVProblem
from archipel.shared.scenario import dump_toml, load_scenario, scenario_to_dict
from archipel.shared.scenario.model import (
    Constraints,
    Indicators,
    Peak,
    Radar,
    Scenario,
    Space,
    Terrain,
    UAVs,
    Weather,
)

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "scenarios" / "paper.toml"
CONTESTED = ROOT / "scenarios" / "contested.toml"


@pytest.fixture(scope="module")
def paper_scenario() -> Scenario:
    return load_scenario(PAPER)


# ---------------------------------------------------------------------------------------------
# The reference: plain loops, math module, docs/scenario.md's formulas word for word.


def ref_height(sc: Scenario, x: float, y: float) -> float:
    """H(x, y): plane + Gaussian peaks + bilinear raster (weights written out)."""
    t = sc.terrain
    h = t.base + t.slope_x * x + t.slope_y * y
    for p in t.peaks:
        h += p.height * math.exp(-(((x - p.x) / p.spread) ** 2) - ((y - p.y) / p.spread) ** 2)
    if t.raster is not None:
        nx, ny = t.raster.shape
        (x0, x1), (y0, y1) = sc.space.x, sc.space.y
        ux = min(max((x - x0) / (x1 - x0) * (nx - 1), 0.0), nx - 1.0)
        uy = min(max((y - y0) / (y1 - y0) * (ny - 1), 0.0), ny - 1.0)
        i, j = min(int(ux), nx - 2), min(int(uy), ny - 2)
        fx, fy = ux - i, uy - j
        r = t.raster
        h += (
            (1 - fx) * (1 - fy) * r[i, j]
            + fx * (1 - fy) * r[i + 1, j]
            + (1 - fx) * fy * r[i, j + 1]
            + fx * fy * r[i + 1, j + 1]
        )
    return h


def ref_chord(a: tuple, b: tuple, c: tuple, r: float) -> float:
    """Length of segment a-b inside the sphere (c, r): solve |a + s (b - a) - c| = r."""
    d = [b[k] - a[k] for k in range(3)]
    w = [a[k] - c[k] for k in range(3)]
    qa = sum(v * v for v in d)
    qb = 2 * sum(d[k] * w[k] for k in range(3))
    qc = sum(v * v for v in w) - r * r
    disc = qb * qb - 4 * qa * qc
    if qa == 0 or disc <= 0:
        return 0.0
    s1 = (-qb - math.sqrt(disc)) / (2 * qa)
    s2 = (-qb + math.sqrt(disc)) / (2 * qa)
    return max(0.0, min(1.0, s2) - max(0.0, s1)) * math.sqrt(qa)


def ref_evaluate(sc: Scenario, pts: list, speeds: list | None = None) -> tuple[list, list, float]:
    """Reported objectives [distance, time, threat, coordination], violations, CV."""
    hs = sc.space.horizontal_scale
    c, w = sc.constraints, sc.weather
    q, n, K = len(pts), len(pts[0]) - 1, c.clearance_samples

    def metric(p: list) -> tuple:
        return (hs * p[0], hs * p[1], p[2])

    distance = time = threat = coordination = 0.0
    clearance = length = safety = window = 0.0
    for u in range(q):
        lu = tu = 0.0
        for l in range(1, n + 1):  # noqa: E741 - the paper's segment index
            a, b = pts[u][l - 1], pts[u][l]
            d = math.dist(metric(a), metric(b))
            v = speeds[u][l - 1] if speeds is not None else sc.uavs.speed
            mid = [(a[k] + b[k]) / 2 for k in range(3)]
            if w is not None and all(w.box_min[k] <= mid[k] <= w.box_max[k] for k in range(3)):
                v *= w.speed_factor
            lu += d
            tu += d / v
            for radar in sc.radars:
                threat += ref_chord(metric(a), metric(b), metric(radar.centre), radar.radius)
            for i in range(1, K + 1):
                p = [a[k] + (i / K) * (b[k] - a[k]) for k in range(3)]
                clearance += max(0.0, ref_height(sc, p[0], p[1]) + c.clearance - p[2])
        distance += lu
        time += tu
        length += max(0.0, lu - c.max_length)
        window += max(0.0, c.time_window[0] - tu) + max(0.0, tu - c.time_window[1])
    for j in range(n + 1):
        for u in range(q):
            for v2 in range(u + 1, q):
                dd = math.dist(metric(pts[u][j]), metric(pts[v2][j]))
                coordination += dd
                if 1 <= j <= n - 1:
                    safety += max(0.0, c.safe_distance - dd)
    V = [clearance, length, safety, window]
    return [distance, time, threat, coordination], V, sum(V[k] / c.cv_scales[k] for k in range(4))


# ---------------------------------------------------------------------------------------------
# Small scenarios


def tiny(**changes) -> Scenario:
    """1 UAV from (0, 5, 100) to (10, 5, 100), 2 segments, flat ground at 0, speed 10.

    Grid scale 10: the whole path is 100 m long, the waypoint slice is x = 5 (metric 50).
    """
    sc = Scenario(
        name="tiny",
        space=Space(x=(0.0, 10.0), y=(0.0, 10.0), z=(0.0, 1000.0), horizontal_scale=10.0),
        uavs=UAVs(
            starts=((0.0, 5.0, 100.0),),
            target=(10.0, 5.0, 100.0),
            segments=2,
            altitude=(0.0, 1000.0),
            speed=10.0,
        ),
        terrain=Terrain(),
        radars=(),
        weather=None,
        constraints=Constraints(max_length=1000.0, time_window=(0.0, 100.0)),
        indicators=Indicators(ideal=(0.0, 0.0, 0.0, 1.0), reference=(1.0, 1.0, 1.0, 0.0)),
    )
    uav_changes = {k: changes.pop(k) for k in list(changes) if k in UAVs.__dataclass_fields__}
    con_changes = {
        k: changes.pop(k) for k in list(changes) if k in Constraints.__dataclass_fields__
    }
    if uav_changes:
        changes["uavs"] = dataclasses.replace(sc.uavs, **uav_changes)
    if con_changes:
        changes["constraints"] = dataclasses.replace(sc.constraints, **con_changes)
    return dataclasses.replace(sc, **changes)


def run(sc: Scenario, points: list, speeds: list | None = None) -> tuple[dict, dict, float]:
    """Evaluate one individual given as points per UAV; reported objectives by name."""
    pb = UAVProblem(sc)
    X = pb.encode(np.array(points, dtype=float), None if speeds is None else np.array(speeds))
    ev = pb.evaluate(X[None])
    F = ev.F[0] * pb.signs
    return (
        dict(zip(pb.objective_names, F, strict=True)),
        dict(zip(pb.constraint_names, ev.V[0], strict=True)),
        float(ev.CV[0]),
    )


STRAIGHT = [[[0, 5, 100], [5, 5, 100], [10, 5, 100]]]  # tiny's straight path


# ---------------------------------------------------------------------------------------------
# Threat: chord lengths


def test_threat_chord_through_the_centre():
    # Centre (2.5, 5, 100) grid = (25, 50, 100) m, r = 10: segment 1 runs (0,50,100) ->
    # (50,50,100) m straight through the centre, chord = 2 r = 20; segment 2 starts 25 m away.
    F, _, _ = run(tiny(radars=(Radar((2.5, 5.0, 100.0), 10.0),)), STRAIGHT)
    assert F["threat"] == pytest.approx(20.0, rel=1e-12)


def test_threat_chord_off_centre():
    # Centre 0.6 grid = 6 m to the side: chord = 2 sqrt(r^2 - d^2) = 2 sqrt(100 - 36) = 16.
    F, _, _ = run(tiny(radars=(Radar((2.5, 5.6, 100.0), 10.0),)), STRAIGHT)
    assert F["threat"] == pytest.approx(16.0, rel=1e-12)
    # 8 m above: 2 sqrt(100 - 64) = 12
    F, _, _ = run(tiny(radars=(Radar((2.5, 5.0, 108.0), 10.0),)), STRAIGHT)
    assert F["threat"] == pytest.approx(12.0, rel=1e-12)


def test_threat_touching_and_missing_spheres_give_zero():
    # 10 m to the side with r = 10: the segment is tangent, chord 0; 10.5 m: no contact.
    for offset in (1.0, 1.05, 3.0):
        F, _, _ = run(tiny(radars=(Radar((2.5, 5.0 + offset, 100.0), 10.0),)), STRAIGHT)
        assert F["threat"] == 0.0
    # Beyond the end of the path (centre at x = 12 grid = 120 m, 20 m past the target).
    F, _, _ = run(tiny(radars=(Radar((12.0, 5.0, 100.0), 10.0),)), STRAIGHT)
    assert F["threat"] == 0.0


def test_threat_split_across_segments_and_partial_chords():
    # Centre on the waypoint (50, 50, 100) m, r = 10: 10 m of each segment is inside.
    F, _, _ = run(tiny(radars=(Radar((5.0, 5.0, 100.0), 10.0),)), STRAIGHT)
    assert F["threat"] == pytest.approx(20.0, rel=1e-12)
    # Centre on the start, r = 10: only the first 10 m of segment 1.
    F, _, _ = run(tiny(radars=(Radar((0.0, 5.0, 100.0), 10.0),)), STRAIGHT)
    assert F["threat"] == pytest.approx(10.0, rel=1e-12)


def test_threat_whole_path_inside_and_overlapping_spheres_count_twice():
    # r = 1000 around the waypoint contains the whole 100 m path.
    F, _, _ = run(tiny(radars=(Radar((5.0, 5.0, 100.0), 1000.0),)), STRAIGHT)
    assert F["threat"] == pytest.approx(100.0, rel=1e-12)
    # Two identical spheres through the centre: 20 + 20.
    r = Radar((2.5, 5.0, 100.0), 10.0)
    F, _, _ = run(tiny(radars=(r, r)), STRAIGHT)
    assert F["threat"] == pytest.approx(40.0, rel=1e-12)


# ---------------------------------------------------------------------------------------------
# Clearance


def test_clearance_on_a_slope():
    # H = 10 x (grid x), clearance 30, z = 100: violation at x = 10 x + 30 - 100 = 10 x - 70,
    # positive for x > 7. Segment 1 samples x = 0.5 .. 5.0: none. Segment 2 samples x = 5.5,
    # 6.0, .., 10.0: x = 7.5, 8, 8.5, 9, 9.5, 10 give 5 + 10 + 15 + 20 + 25 + 30 = 105.
    _, V, _ = run(tiny(terrain=Terrain(slope_x=10.0)), STRAIGHT)
    assert V["clearance"] == pytest.approx(105.0, rel=1e-12)


def test_clearance_under_a_peak():
    # One peak h = 200, s = 1 on the waypoint (5, 5), flat ground, z = 100: along y = 5 the
    # violation is max(0, 200 exp(-(x - 5)^2) - 70). Samples x = 5 (the end of segment 1,
    # counted once): 130; x = 4.5 and 5.5: 200 e^-0.25 - 70 = 85.7601566 each; x = 4 and 6:
    # 200 e^-1 - 70 = 3.5758882 each; x = 3.5, 6.5: 200 e^-2.25 = 21.08 < 70, nothing.
    # Total 130 + 2 * 85.7601566 + 2 * 3.5758882 = 308.6720896.
    _, V, _ = run(tiny(terrain=Terrain(peaks=(Peak(5.0, 5.0, 200.0, 1.0),))), STRAIGHT)
    expected = 130 + 2 * (200 * math.exp(-0.25) - 70) + 2 * (200 * math.exp(-1.0) - 70)
    assert expected == pytest.approx(308.6720896, rel=1e-9)
    assert V["clearance"] == pytest.approx(expected, rel=1e-12)


def test_clearance_excludes_the_segment_start():
    # Start at z = 10 (30 below the clearance floor: not a sample), waypoint z = 100: segment
    # 1's samples are z = 10 + 9 i: i = 1 -> 19 (violation 11), i = 2 -> 28 (2), then above 30.
    _, V, _ = run(tiny(starts=((0.0, 5.0, 10.0),)), [[[0, 5, 10], [5, 5, 100], [10, 5, 100]]])
    assert V["clearance"] == pytest.approx(13.0, rel=1e-12)


def test_clearance_with_a_raster():
    # A 2 x 2 raster [[0, 0], [100, 100]] over [0, 10]^2 is the plane H = 10 x: same as the
    # slope case, 105.
    raster = np.array([[0.0, 0.0], [100.0, 100.0]])
    _, V, _ = run(tiny(terrain=Terrain(raster=raster)), STRAIGHT)
    assert V["clearance"] == pytest.approx(105.0, rel=1e-12)


# ---------------------------------------------------------------------------------------------
# Safety, coordination, length, time, CV


def two_uavs(**changes) -> Scenario:
    return tiny(starts=((0.0, 4.0, 100.0), (0.0, 6.0, 100.0)), **changes)


def test_safety_and_coordination_of_two_close_uavs():
    # Starts 2 grid = 20 m apart; at the waypoint (5, 5, 100) and (5, 5.3, 104): 3 m in y
    # and 4 m in z, 5 m apart: safety violation 20 - 5 = 15. Coordination = 20 (starts) + 5
    # (waypoint) + 0 (the shared target) = 25, reported positive.
    pts = [
        [[0, 4, 100], [5, 5, 100], [10, 5, 100]],
        [[0, 6, 100], [5, 5.3, 104], [10, 5, 100]],
    ]
    F, V, _ = run(two_uavs(), pts)
    assert V["safety"] == pytest.approx(15.0, rel=1e-12)
    assert F["coordination"] == pytest.approx(25.0, rel=1e-12)
    # Apart by 20 or more at the waypoint: no violation (the starts and target do not count).
    pts[1][1] = [5, 7, 100]  # 20 m in y
    F, V, _ = run(two_uavs(), pts)
    assert V["safety"] == 0.0
    assert F["coordination"] == pytest.approx(40.0, rel=1e-12)


def test_length_violation():
    # Waypoint 37.5 m up: each segment sqrt(50^2 + 37.5^2) = 62.5, L = 125 > 90: 35.
    F, V, _ = run(tiny(max_length=90.0), [[[0, 5, 100], [5, 5, 137.5], [10, 5, 100]]])
    assert F["distance"] == pytest.approx(125.0, rel=1e-12)
    assert V["length"] == pytest.approx(35.0, rel=1e-12)


@pytest.mark.parametrize(("window", "violation"), [((5, 10), 2.5), ((15, 20), 2.5), ((10, 15), 0)])
def test_time_window(window, violation):
    # 125 m at 10 m/s: t = 12.5 s; [5, 10] -> 2.5 late, [15, 20] -> 2.5 early, [10, 15] -> 0.
    F, V, _ = run(tiny(time_window=window), [[[0, 5, 100], [5, 5, 137.5], [10, 5, 100]]])
    assert F["time"] == pytest.approx(12.5, rel=1e-12)
    assert V["time_window"] == pytest.approx(violation, rel=1e-12, abs=1e-12)


def test_weather_slows_a_segment_whose_midpoint_is_inside():
    # Segment midpoints x = 2.5 and 7.5. Box x in [0, 5], factor 0.5: segment 1 takes
    # 62.5 / (10 * 0.5) = 12.5 s, segment 2 62.5 / 10 = 6.25 s: 18.75.
    path = [[[0, 5, 100], [5, 5, 137.5], [10, 5, 100]]]
    box = Weather((0.0, 0.0, 0.0), (5.0, 10.0, 1000.0), 0.5)
    F, _, _ = run(tiny(weather=box), path)
    assert F["time"] == pytest.approx(18.75, rel=1e-12)
    # Crossed but the midpoints outside (box x in [4, 5]): no effect, 12.5 s.
    box = Weather((4.0, 0.0, 0.0), (5.0, 10.0, 1000.0), 0.5)
    assert run(tiny(weather=box), path)[0]["time"] == pytest.approx(12.5, rel=1e-12)
    # Midpoint z of segment 1 is 118.75, below a box at z in [200, 300]: no effect.
    box = Weather((0.0, 0.0, 200.0), (5.0, 10.0, 300.0), 0.5)
    assert run(tiny(weather=box), path)[0]["time"] == pytest.approx(12.5, rel=1e-12)


def test_speed_variables():
    # 62.5 m at 5 m/s + 62.5 m at 25 m/s = 12.5 + 2.5 = 15 s; with the 0.5 weather on
    # segment 1: 62.5 / 2.5 + 2.5 = 27.5 s.
    path = [[[0, 5, 100], [5, 5, 137.5], [10, 5, 100]]]
    sc = tiny(speed_range=(1.0, 100.0))
    assert run(sc, path, [[5.0, 25.0]])[0]["time"] == pytest.approx(15.0, rel=1e-12)
    box = Weather((0.0, 0.0, 0.0), (5.0, 10.0, 1000.0), 0.5)
    sc = tiny(speed_range=(1.0, 100.0), weather=box)
    assert run(sc, path, [[5.0, 25.0]])[0]["time"] == pytest.approx(27.5, rel=1e-12)


def test_cv_formula():
    # Start at z = 10: clearance 13 (see above). Waypoint (5, 5, 100): segment 1 is
    # sqrt(50^2 + 90^2) = 102.9563, segment 2 is 50: L = 152.9563; max_length 90 -> 62.9563;
    # at 10 m/s t = 15.29563 s, window [0, 10] -> 5.29563. CV = 13/30 + 62.9563/3000 + 0/20
    # + 5.29563/15 = 0.43333 + 0.020985 + 0.353042 = 0.807361.
    sc = tiny(starts=((0.0, 5.0, 10.0),), max_length=90.0, time_window=(0.0, 10.0))
    F, V, cv = run(sc, [[[0, 5, 10], [5, 5, 100], [10, 5, 100]]])
    L = math.hypot(50, 90) + 50
    assert V["clearance"] == pytest.approx(13.0, rel=1e-12)
    assert V["length"] == pytest.approx(L - 90, rel=1e-12)
    assert V["safety"] == 0.0
    assert V["time_window"] == pytest.approx(L / 10 - 10, rel=1e-12)
    assert cv == pytest.approx(13 / 30 + (L - 90) / 3000 + (L / 10 - 10) / 15, rel=1e-12)
    assert cv == pytest.approx(0.807361, rel=1e-6)


def test_paper_straight_lines(paper_scenario):
    # Metric starts (10, 200, 160), (10, 350, 166), (10, 500, 160); target (1000, 800, 400).
    # Lengths: sqrt(990^2 + 600^2 + 240^2) = sqrt(1397700) = 1182.2436,
    # sqrt(990^2 + 450^2 + 234^2) = sqrt(1237356) = 1112.3651,
    # sqrt(990^2 + 300^2 + 240^2) = sqrt(1127700) = 1061.9322; distance = 3356.5409,
    # time = distance / 200 = 16.7827 (per UAV 5.91, 5.56, 5.31 s: inside [5, 15]).
    # Points j of two UAVs differ by (1 - j/50)(S_a - S_b); sum over j = 0..50 of (1 - j/50)
    # is 25.5, so coordination = 25.5 (150.11995 + 300 + 150.11995) = 15306.1176.
    # Safety: pair distance (50 - j)/50 D_ab < 20 for 50 - j <= 6 (D = 150.12: 120 - 21/50 D =
    # 56.9496 per pair) and for 50 - j <= 3 (D = 300: 60 - 6/50 300 = 24): 137.8992.
    # The straight lines pass 205 m or more from every radar centre: threat 0.
    sc = paper_scenario
    f = np.linspace(0.0, 1.0, 51)[:, None]
    pts = [
        (np.array(s) + (np.array(sc.uavs.target) - np.array(s)) * f).tolist()
        for s in sc.uavs.starts
    ]
    F, V, _ = run(sc, pts)
    lengths = [math.sqrt(1397700), math.sqrt(1237356), math.sqrt(1127700)]
    assert F["distance"] == pytest.approx(sum(lengths), rel=1e-12)
    assert F["distance"] == pytest.approx(3356.5409, rel=1e-8)
    assert F["time"] == pytest.approx(sum(lengths) / 200, rel=1e-12)
    assert F["threat"] == 0.0
    d12 = math.hypot(150, 6)
    assert F["coordination"] == pytest.approx(25.5 * (2 * d12 + 300), rel=1e-12)
    assert F["coordination"] == pytest.approx(15306.1176, rel=1e-8)
    safety = 2 * (120 - 21 / 50 * d12) + (60 - 6 / 50 * 300)
    assert V["safety"] == pytest.approx(safety, rel=1e-12)
    assert V["length"] == 0.0 and V["time_window"] == 0.0
    # The lines cut under the peaks; the clearance sum is the reference's.
    _, ref_V, _ = ref_evaluate(sc, pts)
    assert V["clearance"] == pytest.approx(ref_V[0], rel=1e-12)
    assert V["clearance"] > 0


# ---------------------------------------------------------------------------------------------
# Fast == reference on random populations


def _custom() -> Scenario:
    """Everything at once: 2 UAVs starting on different slices, slope_y, a negative peak,
    a 5 x 7 raster, slowing weather, 2 radars, speed variables, K = 4, scale 5."""
    rng = np.random.default_rng(7)
    return Scenario(
        name="custom",
        space=Space(x=(0.0, 20.0), y=(0.0, 10.0), z=(0.0, 500.0), horizontal_scale=5.0),
        uavs=UAVs(
            starts=((0.0, 2.0, 120.0), (3.0, 8.0, 140.0)),
            target=(20.0, 5.0, 200.0),
            segments=6,
            altitude=(50.0, 450.0),
            speed=20.0,
            speed_range=(10.0, 40.0),
        ),
        terrain=Terrain(
            base=20.0,
            slope_x=3.0,
            slope_y=-4.0,
            peaks=(Peak(8.0, 4.0, 150.0, 2.5), Peak(14.0, 7.0, -40.0, 3.0), Peak(3, 9, 90, 1.5)),
            raster=rng.uniform(0.0, 120.0, (5, 7)),
        ),
        radars=(Radar((6.0, 3.0, 150.0), 40.0), Radar((15.0, 6.0, 200.0), 25.0)),
        weather=Weather((9.0, 0.0, 0.0), (13.0, 10.0, 300.0), 0.5),
        constraints=Constraints(
            clearance=25.0,
            clearance_samples=4,
            max_length=160.0,
            safe_distance=15.0,
            time_window=(3.0, 8.0),
            cv_scales=(25.0, 160.0, 15.0, 8.0),
        ),
        indicators=Indicators(ideal=(0.0, 0.0, 0.0, 1.0), reference=(1.0, 1.0, 1.0, 0.0)),
    )


def _narrow() -> Scenario:
    """1 UAV (no pairs), very narrow tall peaks: exponents far below -700 (the clamped path)."""
    peaks = tuple(Peak(float(x), float(y), 300.0, 0.7) for x, y in ((20, 30), (50, 60), (80, 40)))
    return tiny(
        space=Space(x=(0.0, 100.0), y=(0.0, 100.0), z=(0.0, 800.0), horizontal_scale=10.0),
        starts=((1.0, 30.0, 150.0),),
        target=(99.0, 50.0, 300.0),
        segments=20,
        altitude=(50.0, 700.0),
        terrain=Terrain(base=10.0, peaks=peaks),
        radars=(Radar((50.0, 50.0, 300.0), 150.0),),
    )


_SCENARIOS: dict[str, Scenario] = {}


def scenario_named(name: str) -> Scenario:
    if name not in _SCENARIOS:
        _SCENARIOS[name] = {
            "paper": lambda: load_scenario(PAPER),
            "contested": lambda: load_scenario(CONTESTED),
            "custom": _custom,
            "narrow": _narrow,
        }[name]()
    return _SCENARIOS[name]


def population(pb: UAVProblem, kind: str, n: int, rng: np.random.Generator) -> np.ndarray:
    """'uniform' in the bounds, 'low' (just around the clearance floor), or 'lines'."""
    X = rng.uniform(pb.xl, pb.xu, (n, pb.n_var))
    if kind == "uniform":
        return X
    W = pb.waypoints(X)
    sc = pb.scenario
    if kind == "lines":
        f = np.arange(1, pb.n) / pb.n
        W[..., 0] = pb.starts[:, 1:2] + (pb.target[1] - pb.starts[:, 1:2]) * f
        W[..., 0] += rng.normal(0.0, 2.0, W[..., 0].shape)
    W[..., 0] = np.clip(W[..., 0], *sc.space.y)
    floor = pb.terrain(pb.slice_x[:, 1 : pb.n], W[..., 0]) + sc.constraints.clearance
    W[..., 1] = np.clip(floor + rng.normal(0.0, 20.0, floor.shape), *sc.uavs.altitude)
    return X


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    name=st.sampled_from(["paper", "custom", "narrow", "contested"]),
    kind=st.sampled_from(["uniform", "low", "lines"]),
    n=st.integers(1, 3),
    seed=st.integers(0, 2**32 - 1),
)
def test_fast_evaluation_matches_the_reference(name, kind, n, seed):
    sc = scenario_named(name)
    pb = UAVProblem(sc)
    X = population(pb, kind, n, np.random.default_rng(seed))
    ev = pb.evaluate(X)
    pts, S = pb.points(X), pb.speeds(X)
    for i in range(n):
        F, V, cv = ref_evaluate(sc, pts[i].tolist(), None if S is None else S[i].tolist())
        np.testing.assert_allclose(ev.F[i] * pb.signs, F, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(ev.V[i], V, rtol=1e-12, atol=1e-9)
        assert ev.CV[i] == pytest.approx(cv, rel=1e-12, abs=1e-9)


@pytest.mark.parametrize("name", ["paper", "custom", "narrow", "contested"])
def test_skipping_is_exact(name):
    # With the skip disabled every segment is computed; the skipped ones give exactly 0, so
    # the results are bit-identical.
    sc = scenario_named(name)
    fast, full = UAVProblem(sc), UAVProblem(sc)
    full.skip_tol = math.inf
    rng = np.random.default_rng(3)
    for kind in ("uniform", "low", "lines"):
        X = population(fast, kind, 64, rng)
        a, b = fast.evaluate(X), full.evaluate(X)
        assert not fast._workspace(64).active.all()  # something was skipped
        np.testing.assert_array_equal(a.V, b.V)
        np.testing.assert_array_equal(a.F, b.F)


def test_population_sizes_and_repeat_calls(paper_scenario):
    # Workspaces per N: results do not depend on the batch or on earlier calls.
    pb = UAVProblem(paper_scenario)
    X = population(pb, "low", 7, np.random.default_rng(5))
    whole = pb.evaluate(X)
    for i in range(7):
        one = pb.evaluate(X[i : i + 1])
        np.testing.assert_allclose(one.F[0], whole.F[i], rtol=1e-14)
        np.testing.assert_allclose(one.V[0], whole.V[i], rtol=1e-14, atol=1e-12)
    again = pb.evaluate(X)
    np.testing.assert_array_equal(again.F, whole.F)
    empty = pb.evaluate(np.empty((0, pb.n_var)))
    assert empty.F.shape == (0, 4) and empty.CV.shape == (0,)
    with pytest.raises(ValueError, match="shape"):
        pb.evaluate(np.zeros((2, pb.n_var + 1)))


# ---------------------------------------------------------------------------------------------
# Layout, bounds, blocks


def test_layout_bounds_and_blocks(paper_scenario):
    pb = UAVProblem(paper_scenario)
    assert pb.n_var == 3 * 49 * 2 == 294
    assert pb.objective_names == ("distance", "time", "threat", "coordination")
    assert pb.constraint_names == ("clearance", "length", "safety", "time_window")
    np.testing.assert_array_equal(pb.signs, [1, 1, 1, -1])
    assert pb.pc_objectives == ((2, 1), (0, 3))
    # the scenario's hypervolume box, minimised space: coordination's ideal is -129000
    np.testing.assert_array_equal(pb.hv_ideal, [3356.54, 16.7827, 0, -129000])
    np.testing.assert_array_equal(pb.hv_reference, [9000, 45, 3000, 0])
    assert (pb.hv_ideal < pb.hv_reference).all()
    ideal, reference = pb.hv_box()
    np.testing.assert_array_equal(ideal, pb.hv_ideal)
    np.testing.assert_array_equal(reference, pb.hv_reference)
    assert (pb.xl[0::2] == 0).all() and (pb.xu[0::2] == 100).all()
    assert (pb.xl[1::2] == 100).all() and (pb.xu[1::2] == 600).all()
    np.testing.assert_array_equal(pb.blocks, np.repeat([0, 1, 2], 98))
    # slices: x = 1 + 99 j / 50
    np.testing.assert_allclose(pb.slice_x[0], 1 + 99 * np.arange(51) / 50, rtol=1e-15)

    sp = UAVProblem(load_scenario(CONTESTED))
    assert sp.has_speeds and sp.n_var == 6 * 49 * 2 + 6 * 50
    np.testing.assert_array_equal(sp.blocks[588:], np.repeat(np.arange(6), 50))
    assert (sp.xl[588:] == 120).all() and (sp.xu[588:] == 260).all()


def test_points_and_encode_round_trip():
    sc = _custom()
    pb = UAVProblem(sc)
    X = population(pb, "uniform", 4, np.random.default_rng(1))
    P = pb.points(X)
    assert P.shape == (4, 2, 7, 3)
    np.testing.assert_array_equal(P[:, :, 0], np.broadcast_to(pb.starts, (4, 2, 3)))
    np.testing.assert_array_equal(P[:, :, -1], np.broadcast_to(pb.target, (4, 2, 3)))
    np.testing.assert_array_equal(P[..., 0], np.broadcast_to(pb.slice_x, (4, 2, 7)))
    np.testing.assert_array_equal(pb.encode(P, pb.speeds(X)), X)
    np.testing.assert_array_equal(pb.encode(P[1], pb.speeds(X)[1]), X[1])
    with pytest.raises(ValueError, match="speeds are required"):
        pb.encode(P)
    with pytest.raises(ValueError, match="no speed variables"):
        UAVProblem(tiny()).encode(np.zeros((1, 3, 3)), np.zeros((1, 2)))


# ---------------------------------------------------------------------------------------------
# Threat mask and repair


def test_threat_mask():
    # Weather box x in [4, 6] holds the waypoint slice x = 5 (when 0 <= y <= 10, z <= 200);
    # a radar at (2.5, 5, 100) r = 8: 1.25 r = 10 m. Two UAVs (4 waypoints: n = 4 -> slices
    # x = 2.5, 5, 7.5).
    sc = tiny(
        starts=((0.0, 2.0, 100.0), (0.0, 8.0, 100.0)),
        segments=4,
        speed_range=(5.0, 20.0),
        radars=(Radar((2.5, 5.0, 100.0), 8.0),),
        weather=Weather((4.0, 0.0, 0.0), (6.0, 10.0, 200.0), 1.0),
    )
    pb = UAVProblem(sc)
    pts = np.array(
        [
            # x = 0, 2.5, 5, 7.5, 10
            [[0, 2, 100], [2.5, 5.0, 109.9], [5, 5, 100], [7.5, 5, 100], [10, 5, 100]],
            [[0, 8, 100], [2.5, 5.8, 106], [5, 5, 250], [7.5, 5, 100], [10, 5, 100]],
        ]
    )
    # UAV 0: (2.5, 5, 109.9) is 9.9 m from the centre: threat; (5, 5, 100) in the box.
    # UAV 1: (2.5, 5.8, 106) is sqrt(8^2 + 6^2) = 10 m: threat (bound included); (5, 5, 250)
    # above the box: no. The points at x = 7.5 are neither.
    X = pb.encode(pts, np.full((2, 4), 10.0))[None]
    m = pb.threat_mask(X)[0]
    wp = m[: 2 * 3 * 2].reshape(2, 3, 2)
    np.testing.assert_array_equal(wp[..., 0], wp[..., 1])  # y and z together
    np.testing.assert_array_equal(wp[..., 0], [[True, True, False], [True, False, False]])
    # speed of segment l follows its end point P_l: l = 1..3 the waypoints, l = 4 the target
    # (10, 5, 100): outside the box and 75 m from the radar -> False.
    np.testing.assert_array_equal(
        m[12:].reshape(2, 4), [[True, True, False, False], [True, False, False, False]]
    )
    assert m.shape == (pb.n_var,) and pb.threat_mask(np.repeat(X, 3, axis=0)).shape == (3, pb.n_var)


def test_repair_redraws_only_low_waypoints():
    sc = _custom()
    pb = UAVProblem(sc)
    rng = np.random.default_rng(11)
    X = population(pb, "low", 50, rng)
    Xr = pb.repair(X, np.random.default_rng(2))
    assert Xr is not X and not np.shares_memory(Xr, X)
    W, Wr = pb.waypoints(X), pb.waypoints(Xr)
    floor = pb.terrain(pb.slice_x[:, 1 : pb.n], W[..., 0]) + sc.constraints.clearance
    zlo, zhi = sc.uavs.altitude
    low = W[..., 1] < floor
    assert low.any() and (~low).any()
    np.testing.assert_array_equal(Wr[..., 0], W[..., 0])  # y untouched
    np.testing.assert_array_equal(Wr[..., 1][~low], W[..., 1][~low])
    lo = np.clip(floor, zlo, zhi)
    assert (Wr[..., 1][low] >= lo[low]).all() and (Wr[..., 1][low] <= zhi).all()
    np.testing.assert_array_equal(Xr[:, pb.n_waypoint_vars :], X[:, pb.n_waypoint_vars :])
    # deterministic in the rng
    np.testing.assert_array_equal(pb.repair(X, np.random.default_rng(2)), Xr)
    # repaired waypoints satisfy z >= H + clearance (when the band allows)
    ok = floor <= zhi
    assert (Wr[..., 1][ok] >= floor[ok]).all()


def test_sample_gives_smooth_in_bounds_paths(paper_scenario):
    pb = UAVProblem(paper_scenario)
    X = pb.sample(50, np.random.default_rng(0))
    assert X.shape == (50, pb.n_var)
    assert np.all(pb.xl <= X) and np.all(pb.xu >= X)
    np.testing.assert_array_equal(X, pb.sample(50, np.random.default_rng(0)))
    # far shorter than uniform waypoints (about 16 km per UAV)
    assert (
        pb.evaluate(X).F[:, 0].mean()
        < 0.5 * pb.evaluate(population(pb, "uniform", 50, np.random.default_rng(0))).F[:, 0].mean()
    )


def test_repair_clips_to_the_band_when_the_terrain_is_too_high():
    # Ground at 990 + clearance 30 > h_max 1000: the waypoint goes to h_max.
    pb = UAVProblem(tiny(terrain=Terrain(base=990.0), starts=((0.0, 5.0, 1000.0),)))
    X = pb.encode(np.array([[[0, 5, 1000], [5, 5, 500], [10, 5, 100]]]))
    Xr = pb.repair(X[None], np.random.default_rng(0))
    assert Xr[0, 1] == 1000.0


# ---------------------------------------------------------------------------------------------
# Terrain


def test_terrain_model_matches_the_reference_everywhere():
    for sc in (_custom(), load_scenario(PAPER), load_scenario(CONTESTED)):
        tm = TerrainModel(sc.terrain, sc.space)
        rng = np.random.default_rng(0)
        x = rng.uniform(sc.space.x[0] - 1, sc.space.x[1] + 1, 200)
        y = rng.uniform(sc.space.y[0] - 1, sc.space.y[1] + 1, 200)
        got = tm(x, y)
        ref = [ref_height(sc, a, b) for a, b in zip(x, y, strict=True)]
        np.testing.assert_allclose(got, ref, rtol=1e-13, atol=1e-10)
        # broadcasting: (4, 1) x (1, 5) -> (4, 5)
        assert tm(x[:4, None], y[None, :5]).shape == (4, 5)
        assert tm(x[0], y[0]).shape == ()


def test_terrain_raster_nodes_and_paper_ground():
    raster = np.arange(12.0).reshape(3, 4) ** 2
    sc = tiny(terrain=Terrain(base=1.0, raster=raster))
    tm = TerrainModel(sc.terrain, sc.space)
    xs, ys = np.linspace(0, 10, 3), np.linspace(0, 10, 4)
    np.testing.assert_allclose(tm(xs[:, None], ys[None, :]), raster + 1.0, rtol=1e-15)
    # paper: ground ~62 under the starts (60 + 2.2 x, peaks far away), ~280 under the target
    tp = TerrainModel(load_scenario(PAPER).terrain, load_scenario(PAPER).space)
    assert tp(1.0, 20.0) == pytest.approx(62.2, abs=0.5)
    assert tp(100.0, 80.0) == pytest.approx(280.0, abs=0.5)


# ---------------------------------------------------------------------------------------------
# archipel evaluate


def paper_lines() -> list:
    sc = load_scenario(PAPER)
    f = np.linspace(0.0, 1.0, 51)[:, None]
    return [
        (np.array(s) + (np.array(sc.uavs.target) - np.array(s)) * f).tolist()
        for s in sc.uavs.starts
    ]


def write(tmp_path: Path, data, name: str = "traj.json") -> Path:
    p = tmp_path / name
    p.write_text(data if isinstance(data, str) else json.dumps(data))
    return p


def cli(*args) -> tuple[int, str, str]:
    res = CliRunner().invoke(evaluate_cmd, [str(a) for a in args])
    return res.exit_code, res.stdout, res.stderr


def test_cli_single_object_matches_the_reference(tmp_path):
    trajs = paper_lines()
    trajs[1][20][2] += 150.0  # lift one waypoint: the paths differ from straight lines
    code, out, err = cli(PAPER, write(tmp_path, {"trajectories": trajs}))
    assert code == 0, err
    res = json.loads(out)
    assert set(res) == {"objectives", "violations", "cv", "feasible"}
    F, V, cv = ref_evaluate(load_scenario(PAPER), trajs)
    got = [res["objectives"][k] for k in ("distance", "time", "threat", "coordination")]
    np.testing.assert_allclose(got, F, rtol=1e-12)
    assert res["objectives"]["coordination"] > 0
    gotv = [res["violations"][k] for k in ("clearance", "length", "safety", "time_window")]
    np.testing.assert_allclose(gotv, V, rtol=1e-12, atol=1e-9)
    assert res["cv"] == pytest.approx(cv, rel=1e-12)
    assert res["feasible"] is False


def test_cli_list_of_objects(tmp_path):
    # A list gives a list: one result per object, in order.
    a = {"trajectories": paper_lines()}
    b = {"trajectories": paper_lines()}
    b["trajectories"][0][10][1] = 40.0
    code, out, err = cli(PAPER, write(tmp_path, [a, b, a]))
    assert code == 0, err
    res = json.loads(out)
    assert isinstance(res, list) and len(res) == 3
    assert res[0] == res[2] and res[0] != res[1]


def test_cli_speeds(tmp_path):
    sc = load_scenario(CONTESTED)
    pb = UAVProblem(sc)
    X = population(pb, "lines", 1, np.random.default_rng(4))
    trajs = pb.points(X)[0].tolist()
    speeds = pb.speeds(X)[0].tolist()
    code, out, err = cli(CONTESTED, write(tmp_path, {"trajectories": trajs, "speeds": speeds}))
    assert code == 0, err
    F, V, _ = ref_evaluate(sc, trajs, speeds)
    res = json.loads(out)
    np.testing.assert_allclose(list(res["objectives"].values()), F, rtol=1e-12)
    np.testing.assert_allclose(list(res["violations"].values()), V, rtol=1e-12, atol=1e-9)
    # missing, wrong shape, out of range
    code, _, err = cli(CONTESTED, write(tmp_path, {"trajectories": trajs}))
    assert code == 2 and "traj.json: speeds: required" in err
    code, _, err = cli(CONTESTED, write(tmp_path, {"trajectories": trajs, "speeds": speeds[:5]}))
    assert code == 2 and "traj.json: speeds: expected 6 lists (one per UAV), got 5" in err
    bad = [row[:] for row in speeds]
    bad[2] = bad[2][:-1]
    code, _, err = cli(CONTESTED, write(tmp_path, {"trajectories": trajs, "speeds": bad}))
    assert code == 2 and "traj.json: speeds[2]: expected 50 speeds (one per segment), got 49" in err
    bad = [row[:] for row in speeds]
    bad[1][3] = 300
    code, _, err = cli(CONTESTED, write(tmp_path, {"trajectories": trajs, "speeds": bad}))
    assert code == 2 and "speeds[1][3]: 300 outside uavs.speed_range [120, 260]" in err


def _bad(tmp_path, data) -> str:
    code, out, err = cli(PAPER, write(tmp_path, data))
    assert code == 2, (out, err)
    assert "Traceback" not in err and err.startswith("error: ")
    return err.strip()


def test_cli_bad_json_and_shapes(tmp_path):
    t = paper_lines()
    assert "traj.json: not valid JSON: Expecting" in _bad(tmp_path, '{"trajectories": [1')
    assert _bad(tmp_path, {"trajectories": t[:2]}).endswith(
        "traj.json: trajectories: expected 3 trajectories (one per UAV of the scenario), got 2"
    )
    short = [t[0], t[1][:-1], t[2]]
    assert _bad(tmp_path, {"trajectories": short}).endswith(
        "traj.json: trajectories[1]: expected 51 points, got 50"
    )
    assert "traj.json: [1].trajectories[1]: expected 51 points, got 50" in _bad(
        tmp_path, [{"trajectories": t}, {"trajectories": short}]
    )
    pt = [t[0], t[1], [*t[2][:7], [15.0, 3.0], *t[2][8:]]]
    assert (
        "traj.json: trajectories[2][7]: expected a point [x, y, z] of 3 numbers, got [15.0, 3.0]"
        in _bad(tmp_path, {"trajectories": pt})
    )
    pt[2][7] = [t[2][7][0], "a", 3]
    assert "trajectories[2][7]: expected a point [x, y, z] of 3 numbers" in _bad(
        tmp_path, {"trajectories": pt}
    )
    assert 'missing key "trajectories"' in _bad(tmp_path, {})
    assert "unknown key 'trajectory' (allowed: trajectories, speeds; best.json's" in _bad(
        tmp_path, {"trajectory": t}
    )
    assert "unknown key 'speed'" in _bad(tmp_path, {"trajectories": t, "speed": []})
    assert "expected an object" in _bad(tmp_path, [1, 2])
    assert "an empty list" in _bad(tmp_path, [])
    assert "no speed variables" in _bad(tmp_path, {"trajectories": t, "speeds": [[200] * 50] * 3})


def test_cli_bad_values(tmp_path):
    t = paper_lines()
    nan = json.loads(json.dumps(t))
    nan[0][5][1] = math.nan  # json.dumps writes the NaN / Infinity literals json.loads accepts
    assert "trajectories[0][5]: y is not a finite number (nan)" in _bad(
        tmp_path, {"trajectories": nan}
    )
    inf = json.loads(json.dumps(t))
    inf[1][9][2] = math.inf
    assert "trajectories[1][9]: z is not a finite number (inf)" in _bad(
        tmp_path, {"trajectories": inf}
    )
    off = json.loads(json.dumps(t))
    off[0][7][0] += 0.01
    assert (
        "trajectories[0][7]: x = 14.87 is off its slice: point 7 of UAV 0 lies at x = 14.86"
        in _bad(tmp_path, {"trajectories": off})
    )
    near = json.loads(json.dumps(t))
    near[0][7][0] += 5e-7  # within 1e-6: accepted
    code, _, err = cli(PAPER, write(tmp_path, {"trajectories": near}))
    assert code == 0, err
    start = json.loads(json.dumps(t))
    start[2][0] = [1, 50, 170]
    assert "trajectories[2][0]: must be the start of UAV 2 [1, 50, 160], got [1, 50, 170]" in _bad(
        tmp_path, {"trajectories": start}
    )
    end = json.loads(json.dumps(t))
    end[1][50] = [100, 81, 400]
    assert "trajectories[1][50]: must be the target [100, 80, 400], got [100, 81, 400]" in _bad(
        tmp_path, {"trajectories": end}
    )
    high = json.loads(json.dumps(t))
    high[0][3][1] = 120.0
    assert "trajectories[0][3]: y = 120 outside space.y [0, 100]" in _bad(
        tmp_path, {"trajectories": high}
    )
    low = json.loads(json.dumps(t))
    low[2][30][2] = 90.0
    assert "trajectories[2][30]: z = 90 outside the altitude band uavs.altitude [100, 600]" in _bad(
        tmp_path, {"trajectories": low}
    )


def test_cli_bad_files(tmp_path):
    code, _, err = cli(tmp_path / "nope.toml", write(tmp_path, {"trajectories": paper_lines()}))
    assert code == 2 and "nope.toml: file not found" in err
    code, _, err = cli(PAPER, tmp_path / "missing.json")
    assert code == 2 and "missing.json: file not found" in err
    code, _, err = cli(PAPER, tmp_path)
    assert code == 2 and "is a folder" in err
    # a scenario error is reported as the loader words it
    data = scenario_to_dict(load_scenario(PAPER))
    data["uavs"]["segments"] = 1
    bad = tmp_path / "bad.toml"
    bad.write_text(dump_toml(data))
    code, _, err = cli(bad, write(tmp_path, {"trajectories": paper_lines()}))
    assert code == 2 and "bad.toml: uavs.segments" in err and "Traceback" not in err


def test_cli_help_shows_the_format():
    res = CliRunner().invoke(evaluate_cmd, ["--help"])
    assert res.exit_code == 0
    assert '{"trajectories": [[[x, y, z]' in res.output and '"speeds"' in res.output
    assert '"objectives"' in res.output and '"feasible"' in res.output


@pytest.mark.skipif(shutil.which("archipel") is None, reason="console script not installed")
def test_archipel_evaluate_subprocess(tmp_path):
    traj = write(tmp_path, {"trajectories": paper_lines()})
    res = subprocess.run(
        ["archipel", "evaluate", str(PAPER), str(traj)], capture_output=True, text=True, timeout=60
    )
    if res.returncode != 0 and "ModuleNotFoundError" in res.stderr:
        pytest.skip(f"archipel's CLI does not import yet: {res.stderr.strip().splitlines()[-1]}")
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert out["objectives"]["distance"] == pytest.approx(3356.5409, rel=1e-8)
    bad = write(tmp_path, {"trajectories": paper_lines()[:1]}, "one.json")
    res = subprocess.run(
        ["archipel", "evaluate", str(PAPER), str(bad)], capture_output=True, text=True, timeout=60
    )
    assert res.returncode == 2
    assert "one.json: trajectories: expected 3 trajectories" in res.stderr
    assert "Traceback" not in res.stderr
