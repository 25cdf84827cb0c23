"""Scenario loader: the shipped files encode docs/scenario.md, bad input gives one exact message."""

from __future__ import annotations

import copy
import dataclasses
import importlib.util
import json
import math
import shutil
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from support.trees import paths

from archipel.shared.scenario import (
    Peak,
    Radar,
    Scenario,
    ScenarioError,
    dump_toml,
    load_scenario,
    scenario_from_dict,
    scenario_to_dict,
)

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"
PAPER = SCENARIOS / "paper.toml"
CONTESTED = SCENARIOS / "contested.toml"


def paper_dict() -> dict[str, Any]:
    return tomllib.loads(PAPER.read_text())


def contested_dict() -> dict[str, Any]:
    return tomllib.loads(CONTESTED.read_text())


def generator_module() -> Any:
    spec = importlib.util.spec_from_file_location(
        "make_contested", SCENARIOS.parent / "scripts" / "make_contested_terrain.py"
    )
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


# ---------------------------------------------------------------------------------------------
# The shipped scenarios


def test_paper_matches_scenario_md() -> None:
    s = load_scenario(PAPER)
    assert s.name == "paper"
    assert s.source == str(PAPER)
    assert (s.space.x, s.space.y, s.space.z) == ((0, 100), (0, 100), (0, 650))
    assert s.space.horizontal_scale == 10
    assert s.uavs.starts == ((1, 20, 160), (1, 35, 166), (1, 50, 160))
    assert s.uavs.target == (100, 80, 400)
    assert s.uavs.count == 3 and s.uavs.segments == 50
    assert s.uavs.altitude == (100, 600) and s.uavs.speed == 200
    assert s.uavs.speed_range is None
    assert (s.terrain.base, s.terrain.slope_x, s.terrain.slope_y) == (60, 2.2, 0)
    assert s.terrain.peaks == (
        Peak(20, 35, 200, 6),
        Peak(35, 60, 230, 8),
        Peak(55, 30, 220, 7),
        Peak(70, 70, 210, 8),
        Peak(85, 50, 160, 6),
    )
    assert s.terrain.raster is None and s.terrain.raster_path is None
    assert s.radars == tuple(
        Radar(c, 200.0) for c in ((26, 70, 480), (35, 20, 470), (60, 50, 500), (80, 40, 460))
    )
    assert s.weather is not None
    assert (s.weather.box_min, s.weather.box_max) == ((40, 0, 0), (60, 100, 650))
    assert s.weather.speed_factor == 1.0
    c = s.constraints
    assert (c.clearance, c.clearance_samples, c.max_length, c.safe_distance) == (30, 10, 3000, 20)
    assert c.time_window == (5, 15) and c.cv_scales == (30, 3000, 20, 15)
    a = s.algorithm
    assert (a.population, a.generations, a.partitions, a.eta_c, a.eta_m) == (100, 1100, 6, 30, 20)
    assert (a.mutation_probability, a.pc_initial, a.pc_bounds) == (0.1, 0.8, (0.1, 1.0))
    assert (a.pc_rule, a.pc_scope, a.threat_radius_factor, a.repair) == (
        "formula",
        "local",
        1.25,
        True,
    )
    assert (a.runs, a.rvea_alpha, a.rvea_fr, a.grea_div) == (20, 2, 0.1, 10)
    hash(s)  # frozen and hashable


def test_paper_indicator_box_bounds_the_problem() -> None:
    """ideal distance/time are true lower bounds; the coordination ideal is an upper bound."""
    s = load_scenario(PAPER)
    hs = s.space.horizontal_scale
    line = sum(
        math.hypot(
            hs * (s.uavs.target[0] - p[0]), hs * (s.uavs.target[1] - p[1]), s.uavs.target[2] - p[2]
        )
        for p in s.uavs.starts
    )
    assert line == pytest.approx(3356.54, abs=0.01)  # docs/scenario.md: 3357
    ideal, ref = s.indicators.ideal, s.indicators.reference
    assert ideal[0] <= line and ideal[1] <= line / s.uavs.speed and ideal[2] == 0
    corner = 1000 + 500 + math.hypot(1000, 500)  # 3 points in a 1000 x 500 m slice
    starts = np.array(s.uavs.starts) * [hs, hs, 1]
    start_pairs = sum(np.linalg.norm(starts[i] - starts[j]) for i, j in ((0, 1), (0, 2), (1, 2)))
    assert ideal[3] >= start_pairs + 49 * corner
    assert ref == (3 * 3000, 3 * 15, 3000, 0)


def test_contested_loads_and_is_harder() -> None:
    s = load_scenario(CONTESTED)
    assert s.terrain.raster is not None and s.terrain.raster.shape == (101, 101)
    assert s.terrain.raster.dtype == np.float64 and not s.terrain.raster.flags.writeable
    assert s.terrain.raster_path == "contested_terrain.npy"
    assert s.uavs.count >= 5
    assert s.uavs.speed_range == (120, 260)
    assert s.weather is not None and s.weather.speed_factor == 0.5
    assert len(s.radars) >= 4
    lo, hi = s.uavs.altitude
    assert all(lo <= r.centre[2] <= hi for r in s.radars)  # radars at flight altitude


def test_contested_is_solvable_and_terrain_is_reproducible() -> None:
    gen = generator_module()
    np.testing.assert_allclose(
        gen.make_terrain(), np.load(SCENARIOS / "contested_terrain.npy"), rtol=1e-12
    )
    report = gen.check(CONTESTED)  # asserts an explicit witness meets every constraint
    s = load_scenario(CONTESTED)
    lo, hi = s.constraints.time_window
    assert all(lo <= t <= hi for t in report["witness_time"])
    assert report["min_start_gap"] >= s.constraints.safe_distance
    assert max(report["witness_length"]) <= s.constraints.max_length


@pytest.mark.parametrize("path", [PAPER, CONTESTED])
def test_round_trip_through_dict_and_toml(path: Path, tmp_path: Path) -> None:
    s = load_scenario(path)
    d = scenario_to_dict(s)
    assert json.loads(json.dumps(d)) == d  # plain, JSON-able
    again = scenario_from_dict(copy.deepcopy(d), "<bus>", base_dir=path.parent)
    assert dataclasses.replace(again, source=s.source) == s
    if s.terrain.raster_path:
        shutil.copy(path.parent / s.terrain.raster_path, tmp_path / s.terrain.raster_path)
    out = tmp_path / "written.toml"
    out.write_text(dump_toml(d))
    loaded = load_scenario(out)
    assert dataclasses.replace(loaded, source=s.source) == s
    if s.terrain.raster is not None:
        np.testing.assert_array_equal(loaded.terrain.raster, s.terrain.raster)


def test_optional_sections_take_model_defaults() -> None:
    d = paper_dict()
    for key in ("terrain", "radars", "weather", "constraints", "algorithm", "description"):
        del d[key]
    s = scenario_from_dict(d, "min.toml")
    assert s.radars == () and s.weather is None and s.description == ""
    assert s.constraints == type(s.constraints)() and s.algorithm == type(s.algorithm)()
    assert isinstance(s, Scenario)


def test_numpy_scalars_are_numbers() -> None:
    d = paper_dict()
    d["uavs"]["speed"] = np.float64(150.0)
    d["uavs"]["segments"] = np.int64(40)
    s = scenario_from_dict(d, "np")
    assert s.uavs.speed == 150.0 and s.uavs.segments == 40 and type(s.uavs.segments) is int


# ---------------------------------------------------------------------------------------------
# Bad input: one exact message each


def _set(d: dict[str, Any], path: tuple[Any, ...], value: Any) -> None:
    for key in path[:-1]:
        d = d[key]
    d[path[-1]] = value


def _del(d: dict[str, Any], path: tuple[Any, ...]) -> None:
    for key in path[:-1]:
        d = d[key]
    del d[path[-1]]


REPLACE = object()

BAD = [
    (("radars", 2, "radius"), -5, "radars[2].radius: must be > 0, got -5"),
    (("uavs", "target"), None, "uavs.target: missing (required field)"),
    (("name",), None, "name: missing (required field)"),
    (("space", "x"), "abc", 'space.x: must be a list of 2 numbers, got "abc"'),
    (("space", "x"), [0, 100, 5], "space.x: must be a list of 2 numbers, got 3 items"),
    (("space", "z"), [650, 0], "space.z: must have low < high, got [650, 0]"),
    (("space", "horizontal_scale"), 0, "space.horizontal_scale: must be > 0, got 0"),
    (("uavs", "speed"), True, "uavs.speed: must be a number, got true"),
    (("uavs", "speed"), "200", 'uavs.speed: must be a number, got "200"'),
    (("uavs", "starts", 0, 1), False, "uavs.starts[0][1]: must be a number, got false"),
    (("constraints", "max_length"), math.nan, "constraints.max_length: must be finite, got nan"),
    (("radars", 0, "centre", 1), math.inf, "radars[0].centre[1]: must be finite, got inf"),
    (("weather", "speed_factor"), -math.inf, "weather.speed_factor: must be finite, got -inf"),
    (
        ("uavs", "starts", 1),
        [120, 35, 166],
        "uavs.starts[1]: outside the space: x = 120 not in space.x [0, 100]",
    ),
    (
        ("uavs", "target"),
        [100, 80, 700],
        "uavs.target: outside the space: z = 700 not in space.z [0, 650]",
    ),
    (("uavs", "starts", 2), [1, 50], "uavs.starts[2]: must be a list of 3 numbers, got 2 items"),
    (("uavs", "starts"), [], "uavs.starts: must list at least 1 UAV, got []"),
    (("uavs", "starts"), 3, "uavs.starts: must be a list of [x, y, z] points, got 3"),
    (("uavs", "segments"), 1, "uavs.segments: must be >= 2, got 1"),
    (("uavs", "segments"), 50.0, "uavs.segments: must be an integer, got 50.0"),
    (
        ("uavs", "altitude"),
        [100, 700],
        "uavs.altitude: must lie inside space.z [0, 650], got [100, 700]",
    ),
    (("uavs", "altitude"), [600, 100], "uavs.altitude: must have low < high, got [600, 100]"),
    (("uavs", "speed_range"), [0, 100], "uavs.speed_range: must be > 0, got [0, 100]"),
    (("terrain", "peaks", 1, "spread"), 0, "terrain.peaks[1].spread: must be > 0, got 0"),
    (("terrain", "peaks", 4, "height"), -1.5, "terrain.peaks[4].height: must be > 0, got -1.5"),
    (
        ("terrain", "peaks", 0, "hieght"),
        3,
        "terrain.peaks[0].hieght: unknown field (did you mean 'height'?)",
    ),
    (("radars", 1, "raduis"), 200, "radars[1].raduis: unknown field (did you mean 'radius'?)"),
    (("algoritm",), {}, "algoritm: unknown field (did you mean 'algorithm'?)"),
    (
        ("radars",),
        {"centre": [1, 2, 3], "radius": 5},
        "radars: must be an array of tables ([[radars]]), got a single table",
    ),
    (
        ("weather", "box_max"),
        [30, 100, 650],
        "weather.box_max: must exceed box_min in x, got 30 <= 40",
    ),
    (("weather", "speed_factor"), 0, "weather.speed_factor: must be > 0, got 0"),
    (("constraints", "clearance_samples"), 0, "constraints.clearance_samples: must be >= 1, got 0"),
    (
        ("constraints", "time_window"),
        [15, 5],
        "constraints.time_window: must have low < high, got [15, 5]",
    ),
    (("constraints", "cv_scales", 2), 0, "constraints.cv_scales[2]: must be > 0, got 0"),
    (
        ("constraints", "cv_scales"),
        [1, 2, 3],
        "constraints.cv_scales: must be a list of 4 numbers, got 3 items",
    ),
    (
        ("constraints", "max_length"),
        1000,
        "constraints.max_length: 1000 is shorter than UAV 0's straight line to the target "
        "(1182.24): no path can satisfy it",
    ),
    (
        ("constraints", "time_window"),
        [1, 2],
        "constraints.time_window: high 2 s is unreachable for UAV 0: its straight line (1182.24) "
        "takes at least 5.91122 s",
    ),
    (
        ("indicators", "reference", 3),
        200000,
        "indicators.reference[3]: must be < ideal[3] (coordination is maximised), "
        "got 200000 >= 129000",
    ),
    (
        ("indicators", "reference", 0),
        100,
        "indicators.reference[0]: must be > ideal[0] (distance is minimised), got 100 <= 3356.54",
    ),
    (("algorithm", "population"), 101, "algorithm.population: must be even, got 101"),
    (("algorithm", "population"), 2, "algorithm.population: must be in [4, 100000], got 2"),
    (("algorithm", "partitions"), 0, "algorithm.partitions: must be in [1, 100], got 0"),
    (
        ("algorithm", "mutation_probability"),
        1.5,
        "algorithm.mutation_probability: must be in [0, 1], got 1.5",
    ),
    (("algorithm", "pc_bounds"), [0, 1], "algorithm.pc_bounds: must lie within (0, 1], got [0, 1]"),
    (
        ("algorithm", "pc_rule"),
        "foo",
        'algorithm.pc_rule: must be one of "formula", "prose"; got "foo"',
    ),
    (("algorithm", "pc_scope"), 1, "algorithm.pc_scope: must be a string, got 1"),
    (("algorithm", "repair"), 1, "algorithm.repair: must be true or false, got 1"),
    (("name",), "", 'name: must not be empty, got ""'),
    (("space",), [1], "space: must be a table, got [1]"),
]


@pytest.mark.parametrize(("path", "value", "message"), BAD, ids=[m.split(":")[0] for *_, m in BAD])
def test_bad_field_gives_exact_message(
    path: tuple[Any, ...], value: Any, message: str, tmp_path: Path
) -> None:
    d = paper_dict()
    if value is None:
        _del(d, path)
    else:
        _set(d, path, value)
    f = tmp_path / "x.toml"
    f.write_text(dump_toml(d))
    with pytest.raises(ScenarioError) as info:
        load_scenario(f)
    assert str(info.value) == f"{f}: {message}"
    # the same dict received over the network gives the same field and problem
    with pytest.raises(ScenarioError) as again:
        scenario_from_dict(d, "<bus>")
    assert str(again.value) == f"<bus>: {message}"


def test_message_uses_the_path_as_given(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    d = paper_dict()
    d["radars"][2]["radius"] = -5
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "x.toml").write_text(dump_toml(d))
    monkeypatch.chdir(tmp_path)
    with pytest.raises(
        ScenarioError, match=r"^sub/x\.toml: radars\[2\]\.radius: must be > 0, got -5$"
    ):
        load_scenario("sub/x.toml")


def test_missing_file(tmp_path: Path) -> None:
    f = tmp_path / "nope.toml"
    with pytest.raises(ScenarioError) as info:
        load_scenario(f)
    assert str(info.value) == f"{f}: file not found"
    with pytest.raises(ScenarioError, match="is a folder"):
        load_scenario(tmp_path)


def test_bad_toml_syntax_reports_line_and_column(tmp_path: Path) -> None:
    f = tmp_path / "x.toml"
    text = 'name = "x"\n[space]\nx = = [0, 100]\n'
    f.write_text(text)
    with pytest.raises(tomllib.TOMLDecodeError) as parse:
        tomllib.loads(text)
    with pytest.raises(ScenarioError) as info:
        load_scenario(f)
    assert str(info.value) == f"{f}: not valid TOML: {parse.value}"
    assert str(info.value).endswith("(at line 3, column 5)")
    f.write_bytes(b'name = "\xff"\n')
    with pytest.raises(ScenarioError, match="not valid TOML: not UTF-8"):
        load_scenario(f)


def _contested_in(tmp_path: Path, raster: Any) -> Path:
    d = contested_dict()
    d["terrain"]["raster"] = raster
    f = tmp_path / "c.toml"
    f.write_text(dump_toml(d))
    return f


@pytest.mark.parametrize(
    ("raster", "content", "problem"),
    [
        ("nope.npy", None, "file not found: {dir}/nope.npy"),
        ("t.csv", None, 'must name a .npy file, got "t.csv"'),
        (3, None, "must be a string, got 3"),
        ("t.npy", np.zeros(5), "{dir}/t.npy must hold a 2-D array, got shape (5,)"),
        (
            "t.npy",
            np.zeros((1, 5)),
            "{dir}/t.npy must be at least 2 x 2 (bilinear), got shape (1, 5)",
        ),
        (
            "t.npy",
            np.zeros((4, 4), dtype=bool),
            "{dir}/t.npy must hold real numbers, got dtype bool",
        ),
        (
            "t.npy",
            np.full((4, 4), 1 + 2j),
            "{dir}/t.npy must hold real numbers, got dtype complex128",
        ),
        (
            "t.npy",
            np.array([[1.0, np.nan], [np.inf, 2.0]]),
            "{dir}/t.npy must be finite everywhere, got 2 non-finite values",
        ),
        ("t.npy", b"not a numpy file", "cannot read {dir}/t.npy as a .npy array"),
    ],
)
def test_bad_raster(tmp_path: Path, raster: Any, content: Any, problem: str) -> None:
    if isinstance(content, np.ndarray):
        np.save(tmp_path / "t.npy", content)
    elif isinstance(content, bytes):
        (tmp_path / "t.npy").write_bytes(content)
    f = _contested_in(tmp_path, raster)
    with pytest.raises(ScenarioError) as info:
        load_scenario(f)
    expected = f"{f}: terrain.raster: {problem.format(dir=tmp_path)}"
    assert str(info.value).startswith(expected)


def test_integer_raster_is_accepted_as_float(tmp_path: Path) -> None:
    np.save(tmp_path / "t.npy", np.arange(16).reshape(4, 4))
    s = load_scenario(_contested_in(tmp_path, "t.npy"))
    assert s.terrain.raster is not None and s.terrain.raster.dtype == np.float64


# ---------------------------------------------------------------------------------------------
# Property: any mutation loads or raises ScenarioError, never anything else

_scalars = (
    st.none()
    | st.booleans()
    | st.integers(min_value=-(2**70), max_value=2**70)
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(alphabet=st.characters(exclude_categories=("Cs",)), max_size=8)
)
_junk = st.recursive(
    _scalars,
    lambda inner: (
        st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner, max_size=3)
    ),
    max_leaves=10,
)


_PAPER_PATHS = paths(paper_dict())
_CONTESTED_PATHS = paths(contested_dict())


@settings(max_examples=300, deadline=None)
@given(
    which=st.sampled_from(["paper", "contested"]),
    data=st.data(),
    op=st.sampled_from(["replace", "replace", "replace", "delete", "add"]),
    junk=_junk,
)
def test_random_mutations_load_or_raise_scenario_error(
    which: str, data: st.DataObject, op: str, junk: Any
) -> None:
    d = paper_dict() if which == "paper" else contested_dict()
    path = data.draw(st.sampled_from(_PAPER_PATHS if which == "paper" else _CONTESTED_PATHS))
    parent: Any = d
    for key in path[:-1]:
        parent = parent[key]
    if op == "replace":
        parent[path[-1]] = junk
    elif op == "delete":
        del parent[path[-1]]
    else:
        target = parent[path[-1]] if isinstance(parent[path[-1]], dict) else parent
        if isinstance(target, dict):
            target[data.draw(st.text(min_size=1, max_size=6))] = junk
        else:
            target.append(junk)
    try:
        s = scenario_from_dict(d, "fuzz.toml", base_dir=SCENARIOS)
    except ScenarioError as e:
        assert str(e).startswith("fuzz.toml: ")
    else:
        assert isinstance(s, Scenario)
        hash(s)
