"""Scenario files: TOML -> validated, frozen :class:`~shared.scenario.model.Scenario`.

Every field is checked (type, finiteness, range, shape, cross-field consistency) and every
problem is reported as one line ``<file>: <field>: <problem>``, e.g.
``scenarios/x.toml: radars[2].radius: must be > 0, got -5``; indices are 0-based and unknown
keys are rejected so that typos cannot pass silently. The same validation runs on a plain dict
(:func:`scenario_from_dict`) for configurations received over the network, and
:func:`scenario_to_dict` / :func:`dump_toml` write a scenario back in the same layout.

Layout (grid coordinates (x, y, z); metric point (hs*x, hs*y, z); lengths/speeds metric)::

    name = "paper"                       # required, non-empty string
    description = "..."                  # optional

    [space]                              # required
    x = [0, 100]                         # [low, high], low < high
    y = [0, 100]
    z = [0, 650]
    horizontal_scale = 10                # optional, > 0 (default 10)

    [uavs]                               # required
    starts = [[1, 20, 160], [1, 35, 166]]   # >= 1 points, each inside the space
    target = [100, 80, 400]              # inside the space
    segments = 50                        # integer >= 2 (points 0..segments)
    altitude = [100, 600]                # decision-variable z band, inside space.z
    speed = 200                          # > 0, constant speed
    speed_range = [120, 260]             # optional: per-segment speeds become variables

    [terrain]                            # optional; H = base + slope_x x + slope_y y
    base = 60                            #   + sum(peaks) [+ bilinear raster]
    slope_x = 2.2
    slope_y = 0
    peaks = [{x = 20, y = 35, height = 200, spread = 6}]   # height, spread > 0
    raster = "terrain.npy"               # optional, relative to this file's folder;
                                         # a 2-D (nx, ny) finite array, nx, ny >= 2

    [[radars]]                           # optional, repeatable
    centre = [26, 70, 480]               # grid coordinates
    radius = 200                         # metric, > 0

    [weather]                            # optional box; speed x speed_factor inside
    box_min = [40, 0, 0]                 # componentwise < box_max
    box_max = [60, 100, 650]
    speed_factor = 1.0                   # > 0

    [constraints]                        # optional (docs/scenario.md defaults)
    clearance = 30                       # >= 0
    clearance_samples = 10               # integer >= 1
    max_length = 3000                    # > 0, per UAV
    safe_distance = 20                   # >= 0
    time_window = [5, 15]                # 0 <= low < high, per UAV
    cv_scales = [30, 3000, 20, 15]       # 4 numbers > 0

    [indicators]                         # required: hypervolume box, reported values
    ideal = [3356.54, 16.7827, 0, 129000]  # distance, time, threat, coordination
    reference = [9000, 45, 3000, 0]      # ideal < reference except coordination (>)

    [algorithm]                          # optional (paper defaults)
    population = 100                     # even integer in [4, 100000]
    generations = 1100                   # integer >= 1
    partitions = 6                       # integer 1..100 (Das-Dennis p)
    eta_c = 30                           # >= 0
    eta_m = 20                           # >= 0
    mutation_probability = 0.1           # in [0, 1]
    mutation_scope = "individual"        # "individual" | "variable"
    pc_initial = 0.8                     # in (0, 1]
    pc_bounds = [0.1, 1.0]               # 0 < low <= high <= 1
    pc_rule = "formula"                  # "formula" | "prose"
    pc_means = "normalised"              # "normalised" | "raw" (formula (10)'s means)
    pc_scope = "local"                   # "local" | "global"
    segment_sbx = "block"                # "block" | "variable" (DSNSGA-III's SBX on a segment)
    segments = true                      # boolean (DSNSGA-III's threat / non-threat segments)
    variation = "own"                    # "own" | "dsnsga3" (the baselines' variation)
    threat_radius_factor = 1.25          # > 0
    repair = true                        # boolean
    runs = 20                            # integer >= 1
    rvea_alpha = 2                       # > 0
    rvea_fr = 0.1                        # in (0, 1]
    grea_div = 10                        # integer >= 1
    local_search = "off"                 # "off" | "shorten" (path shortening of elites)
    local_search_size = 10               # integer >= 1, < population: children it replaces

Beyond field checks, a scenario no path can satisfy is rejected: a UAV whose straight line to
the target is longer than ``max_length``, or whose time window cannot be met at any allowed
speed.
"""

from __future__ import annotations

import difflib
import math
import numbers
import os
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any, NoReturn

import numpy as np

from archipel.shared.memory import available_memory, over_memory
from archipel.shared.moea.dynamic_pc import PC_MEANS
from archipel.shared.scenario.footprint import uav_fields, uav_footprint
from archipel.shared.scenario.model import (
    AlgorithmSettings,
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

__all__ = [
    "ScenarioError",
    "dump_toml",
    "load_scenario",
    "scenario_from_dict",
    "scenario_to_dict",
]

OBJECTIVES = ("distance", "time", "threat", "coordination")
MAX_POPULATION = 100_000  # as --population
_MISSING: Any = object()


class ScenarioError(ValueError):
    """A bad scenario: ``str(e)`` is ``<source>: <field>: <problem>`` (field may be empty)."""

    def __init__(self, source: str, field: str, problem: str) -> None:
        self.source = source
        self.field = field
        self.problem = problem
        text = f"{source}: {field}: {problem}" if field else f"{source}: {problem}"
        super().__init__(text)


# ---------------------------------------------------------------------------------------------
# Rendering values in messages


def _show(value: Any, limit: int = 60) -> str:
    """A short, TOML-like rendering of a user's value for an error message."""
    text = _render(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _render(value: Any) -> str:
    if isinstance(value, bool | np.bool_):
        return "true" if value else "false"
    if isinstance(value, numbers.Integral):
        return str(int(value))
    if isinstance(value, numbers.Real):
        return _num(float(value), exact=True)
    if isinstance(value, str):
        return _toml_string(value)
    if isinstance(value, list | tuple):
        inner = ", ".join(_render(v) for v in value[:8])
        return "[" + inner + (", ..." if len(value) > 8 else "") + "]"
    if isinstance(value, Mapping):
        return "a table"
    if value is None:
        return "nothing (null)"
    return f"a {type(value).__name__}"


def _num(value: float, exact: bool = False) -> str:
    """A float for humans: ``100`` rather than ``100.0``; nan/inf as TOML spells them."""
    if math.isnan(value):
        return "nan"
    if math.isinf(value):
        return "inf" if value > 0 else "-inf"
    if value.is_integer() and abs(value) < 1e15:
        return str(int(value)) if not exact else repr(value)
    return repr(value) if exact else f"{value:.6g}"


# ---------------------------------------------------------------------------------------------
# Typed readers


class _Checker:
    """Reads typed values and raises :class:`ScenarioError` naming the source and field."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, field: str, problem: str) -> NoReturn:
        raise ScenarioError(self.source, field, problem)

    def number(
        self,
        value: Any,
        field: str,
        *,
        gt: float | None = None,
        ge: float | None = None,
        lt: float | None = None,
        le: float | None = None,
    ) -> float:
        """A finite real (bool and strings rejected), optionally bounded."""
        if isinstance(value, bool | np.bool_) or not isinstance(value, numbers.Real):
            self.fail(field, f"must be a number, got {_show(value)}")
        try:
            x = float(value)
        except (OverflowError, ValueError, TypeError):
            self.fail(field, f"must be a finite number, got {_show(value)}")
        if not math.isfinite(x):
            self.fail(field, f"must be finite, got {_show(value)}")
        self._bounds(x, value, field, gt=gt, ge=ge, lt=lt, le=le)
        return x

    def integer(
        self, value: Any, field: str, *, ge: int | None = None, le: int | None = None
    ) -> int:
        """An integer (bool and floats rejected), optionally bounded."""
        if isinstance(value, bool | np.bool_) or not isinstance(value, numbers.Integral):
            self.fail(field, f"must be an integer, got {_show(value)}")
        n = int(value)
        self._bounds(n, value, field, ge=ge, le=le)
        return n

    def _bounds(
        self,
        x: float,
        original: Any,
        field: str,
        *,
        gt: float | None = None,
        ge: float | None = None,
        lt: float | None = None,
        le: float | None = None,
    ) -> None:
        low = (gt, "(") if gt is not None else (ge, "[") if ge is not None else None
        high = (lt, ")") if lt is not None else (le, "]") if le is not None else None
        bad = (
            (gt is not None and not x > gt)
            or (ge is not None and not x >= ge)
            or (lt is not None and not x < lt)
            or (le is not None and not x <= le)
        )
        if not bad:
            return
        got = _show(original)
        if low is not None and high is not None:
            span = f"{low[1]}{_num(float(low[0]))}, {_num(float(high[0]))}{high[1]}"
            self.fail(field, f"must be in {span}, got {got}")
        if low is not None:
            op = ">" if gt is not None else ">="
            self.fail(field, f"must be {op} {_num(float(low[0]))}, got {got}")
        assert high is not None
        op = "<" if lt is not None else "<="
        self.fail(field, f"must be {op} {_num(float(high[0]))}, got {got}")

    def string(self, value: Any, field: str, *, choices: tuple[str, ...] = ()) -> str:
        """A string, optionally one of ``choices``."""
        if not isinstance(value, str):
            self.fail(field, f"must be a string, got {_show(value)}")
        if choices and value not in choices:
            options = ", ".join(f'"{c}"' for c in choices)
            self.fail(field, f"must be one of {options}; got {_show(value)}")
        return value

    def boolean(self, value: Any, field: str) -> bool:
        """``true`` or ``false`` (numbers rejected)."""
        if not isinstance(value, bool | np.bool_):
            self.fail(field, f"must be true or false, got {_show(value)}")
        return bool(value)

    def vector(self, value: Any, field: str, n: int, what: str = "numbers") -> tuple[float, ...]:
        """A list of exactly ``n`` finite numbers."""
        if not isinstance(value, list | tuple):
            self.fail(field, f"must be a list of {n} {what}, got {_show(value)}")
        if len(value) != n:
            self.fail(field, f"must be a list of {n} {what}, got {len(value)} items")
        return tuple(self.number(v, f"{field}[{i}]") for i, v in enumerate(value))

    def interval(self, value: Any, field: str, *, strict: bool = True) -> tuple[float, float]:
        """``[low, high]`` with low < high (or <= when not strict)."""
        lo, hi = self.vector(value, field, 2)
        if (strict and not lo < hi) or (not strict and not lo <= hi):
            op = "<" if strict else "<="
            self.fail(field, f"must have low {op} high, got {_show(value)}")
        return lo, hi

    def table(self, value: Any, field: str, allowed: tuple[str, ...]) -> _Table:
        """A mapping whose keys are all in ``allowed`` (unknown keys are typos)."""
        if not isinstance(value, Mapping):
            self.fail(field, f"must be a table, got {_show(value)}")
        for key in value:
            if not isinstance(key, str) or key not in allowed:
                shown = isinstance(key, str) and key.isprintable() and key.strip() == key != ""
                name = key if shown else _show(key)
                where = f"{field}.{name}" if field else name
                close = (
                    difflib.get_close_matches(name, allowed, n=1) if isinstance(key, str) else []
                )
                hint = f" (did you mean {close[0]!r}?)" if close else ""
                self.fail(where, f"unknown field{hint}")
        return _Table(self, value, field)

    def tables(self, value: Any, field: str, allowed: tuple[str, ...]) -> list[_Table]:
        """An array of tables (``[[radars]]`` or a list of inline tables)."""
        if isinstance(value, Mapping):
            self.fail(field, f"must be an array of tables ([[{field}]]), got a single table")
        if not isinstance(value, list | tuple):
            self.fail(field, f"must be an array of tables, got {_show(value)}")
        return [self.table(v, f"{field}[{i}]", allowed) for i, v in enumerate(value)]


class _Table:
    """One validated mapping: typed getters that name ``<prefix>.<key>`` in messages."""

    def __init__(self, ck: _Checker, data: Mapping[str, Any], prefix: str) -> None:
        self.ck = ck
        self.data = data
        self.prefix = prefix

    def name(self, key: str) -> str:
        return f"{self.prefix}.{key}" if self.prefix else key

    def has(self, key: str) -> bool:
        return key in self.data

    def raw(self, key: str, default: Any = _MISSING) -> Any:
        if key in self.data:
            return self.data[key]
        if default is _MISSING:
            self.ck.fail(self.name(key), "missing (required field)")
        return default

    def number(self, key: str, default: Any = _MISSING, **bounds: float) -> float:
        if key not in self.data and default is not _MISSING:
            return default
        return self.ck.number(self.raw(key), self.name(key), **bounds)

    def integer(self, key: str, default: Any = _MISSING, **bounds: int) -> int:
        if key not in self.data and default is not _MISSING:
            return default
        return self.ck.integer(self.raw(key), self.name(key), **bounds)

    def string(self, key: str, default: Any = _MISSING, **kw: Any) -> str:
        if key not in self.data and default is not _MISSING:
            return default
        return self.ck.string(self.raw(key), self.name(key), **kw)

    def boolean(self, key: str, default: Any = _MISSING) -> bool:
        if key not in self.data and default is not _MISSING:
            return default
        return self.ck.boolean(self.raw(key), self.name(key))

    def vector(self, key: str, n: int, default: Any = _MISSING) -> tuple[float, ...]:
        if key not in self.data and default is not _MISSING:
            return default
        return self.ck.vector(self.raw(key), self.name(key), n)

    def interval(
        self, key: str, default: Any = _MISSING, strict: bool = True
    ) -> tuple[float, float]:
        if key not in self.data and default is not _MISSING:
            return default
        return self.ck.interval(self.raw(key), self.name(key), strict=strict)


# ---------------------------------------------------------------------------------------------
# Sections


def _space(ck: _Checker, top: _Table) -> Space:
    t = ck.table(top.raw("space"), "space", ("x", "y", "z", "horizontal_scale"))
    return Space(
        x=t.interval("x"),
        y=t.interval("y"),
        z=t.interval("z"),
        horizontal_scale=t.number("horizontal_scale", Space.horizontal_scale, gt=0),
    )


def _inside(ck: _Checker, field: str, point: tuple[float, ...], space: Space) -> None:
    for axis, value, (lo, hi) in zip("xyz", point, (space.x, space.y, space.z), strict=True):
        if not lo <= value <= hi:
            ck.fail(
                field,
                f"outside the space: {axis} = {_num(value)} not in space.{axis} "
                f"[{_num(lo)}, {_num(hi)}]",
            )


def _uavs(ck: _Checker, top: _Table, space: Space) -> UAVs:
    allowed = ("starts", "target", "segments", "altitude", "speed", "speed_range")
    t = ck.table(top.raw("uavs"), "uavs", allowed)
    raw_starts = t.raw("starts")
    if not isinstance(raw_starts, list | tuple):
        ck.fail("uavs.starts", f"must be a list of [x, y, z] points, got {_show(raw_starts)}")
    if not raw_starts:
        ck.fail("uavs.starts", "must list at least 1 UAV, got []")
    starts = []
    for i, p in enumerate(raw_starts):
        start = ck.vector(p, f"uavs.starts[{i}]", 3)
        _inside(ck, f"uavs.starts[{i}]", start, space)
        starts.append(start)
    target = t.vector("target", 3)
    _inside(ck, "uavs.target", target, space)
    segments = t.integer("segments", UAVs.segments, ge=2)
    altitude = t.interval("altitude", UAVs.altitude)
    zlo, zhi = space.z
    if not (zlo <= altitude[0] and altitude[1] <= zhi):
        ck.fail(
            "uavs.altitude",
            f"must lie inside space.z [{_num(zlo)}, {_num(zhi)}], "
            f"got [{_num(altitude[0])}, {_num(altitude[1])}]",
        )
    speed = t.number("speed", UAVs.speed, gt=0)
    speed_range = None
    if t.has("speed_range"):
        speed_range = t.interval("speed_range")
        if not speed_range[0] > 0:
            ck.fail("uavs.speed_range", f"must be > 0, got {_show(t.raw('speed_range'))}")
    return UAVs(
        starts=tuple(starts),  # type: ignore[arg-type]
        target=target,  # type: ignore[arg-type]
        segments=segments,
        altitude=altitude,
        speed=speed,
        speed_range=speed_range,
    )


def _raster(ck: _Checker, value: Any, base_dir: Path) -> tuple[np.ndarray, str]:
    field = "terrain.raster"
    rel = ck.string(value, field)
    if not rel.endswith(".npy"):
        ck.fail(field, f"must name a .npy file, got {_show(rel)}")
    path = base_dir / rel
    try:
        exists = path.is_file()
    except (OSError, ValueError):
        exists = False
    if not exists:
        ck.fail(field, f"file not found: {path}")
    try:
        array = np.load(path, allow_pickle=False)
    except Exception as e:  # noqa: BLE001 - any unreadable file is the user's input error
        ck.fail(field, f"cannot read {path} as a .npy array: {e}")
    if not isinstance(array, np.ndarray):
        ck.fail(field, f"{path} does not hold a single array")
    if array.ndim != 2:
        ck.fail(field, f"{path} must hold a 2-D array, got shape {array.shape}")
    if array.shape[0] < 2 or array.shape[1] < 2:
        ck.fail(field, f"{path} must be at least 2 x 2 (bilinear), got shape {array.shape}")
    if array.dtype == np.bool_ or array.dtype.kind not in "iuf":
        ck.fail(field, f"{path} must hold real numbers, got dtype {array.dtype}")
    grid = np.array(array, dtype=np.float64)
    bad = int(np.count_nonzero(~np.isfinite(grid)))
    if bad:
        ck.fail(field, f"{path} must be finite everywhere, got {bad} non-finite values")
    grid.setflags(write=False)
    return grid, rel


def _terrain(ck: _Checker, top: _Table, base_dir: Path) -> Terrain:
    if not top.has("terrain"):
        return Terrain()
    allowed = ("base", "slope_x", "slope_y", "peaks", "raster")
    t = ck.table(top.raw("terrain"), "terrain", allowed)
    peaks = []
    if t.has("peaks"):
        for p in ck.tables(t.raw("peaks"), "terrain.peaks", ("x", "y", "height", "spread")):
            peaks.append(
                Peak(
                    x=p.number("x"),
                    y=p.number("y"),
                    height=p.number("height", gt=0),
                    spread=p.number("spread", gt=0),
                )
            )
    raster, raster_path = None, None
    if t.has("raster"):
        raster, raster_path = _raster(ck, t.raw("raster"), base_dir)
    return Terrain(
        base=t.number("base", Terrain.base),
        slope_x=t.number("slope_x", Terrain.slope_x),
        slope_y=t.number("slope_y", Terrain.slope_y),
        peaks=tuple(peaks),
        raster=raster,
        raster_path=raster_path,
    )


def _radars(ck: _Checker, top: _Table) -> tuple[Radar, ...]:
    if not top.has("radars"):
        return ()
    return tuple(
        Radar(centre=r.vector("centre", 3), radius=r.number("radius", gt=0))  # type: ignore[arg-type]
        for r in ck.tables(top.raw("radars"), "radars", ("centre", "radius"))
    )


def _weather(ck: _Checker, top: _Table) -> Weather | None:
    if not top.has("weather"):
        return None
    t = ck.table(top.raw("weather"), "weather", ("box_min", "box_max", "speed_factor"))
    lo, hi = t.vector("box_min", 3), t.vector("box_max", 3)
    for axis, a, b in zip("xyz", lo, hi, strict=True):
        if not a < b:
            ck.fail("weather.box_max", f"must exceed box_min in {axis}, got {_num(b)} <= {_num(a)}")
    return Weather(
        box_min=lo,  # type: ignore[arg-type]
        box_max=hi,  # type: ignore[arg-type]
        speed_factor=t.number("speed_factor", Weather.speed_factor, gt=0),
    )


def _constraints(ck: _Checker, top: _Table) -> Constraints:
    if not top.has("constraints"):
        return Constraints()
    allowed = (
        "clearance",
        "clearance_samples",
        "max_length",
        "safe_distance",
        "time_window",
        "cv_scales",
    )
    t = ck.table(top.raw("constraints"), "constraints", allowed)
    d = Constraints()
    window = t.interval("time_window", d.time_window)
    if not window[0] >= 0:
        ck.fail("constraints.time_window", f"must be >= 0, got {_show(t.raw('time_window'))}")
    scales = t.vector("cv_scales", 4, d.cv_scales)
    for i, s in enumerate(scales):
        if not s > 0:
            ck.fail(f"constraints.cv_scales[{i}]", f"must be > 0, got {_num(s)}")
    return Constraints(
        clearance=t.number("clearance", d.clearance, ge=0),
        clearance_samples=t.integer("clearance_samples", d.clearance_samples, ge=1),
        max_length=t.number("max_length", d.max_length, gt=0),
        safe_distance=t.number("safe_distance", d.safe_distance, ge=0),
        time_window=window,
        cv_scales=scales,  # type: ignore[arg-type]
    )


def _indicators(ck: _Checker, top: _Table) -> Indicators:
    t = ck.table(top.raw("indicators"), "indicators", ("ideal", "reference"))
    ideal, ref = t.vector("ideal", 4), t.vector("reference", 4)
    for k, name in enumerate(OBJECTIVES):
        if name == "coordination":
            if not ref[k] < ideal[k]:
                ck.fail(
                    f"indicators.reference[{k}]",
                    f"must be < ideal[{k}] ({name} is maximised), "
                    f"got {_num(ref[k])} >= {_num(ideal[k])}",
                )
        elif not ref[k] > ideal[k]:
            ck.fail(
                f"indicators.reference[{k}]",
                f"must be > ideal[{k}] ({name} is minimised), "
                f"got {_num(ref[k])} <= {_num(ideal[k])}",
            )
    return Indicators(ideal=ideal, reference=ref)  # type: ignore[arg-type]


def _algorithm(ck: _Checker, top: _Table) -> AlgorithmSettings:
    if not top.has("algorithm"):
        return AlgorithmSettings()
    d = AlgorithmSettings()
    allowed = tuple(d.__dataclass_fields__)
    t = ck.table(top.raw("algorithm"), "algorithm", allowed)
    population = t.integer("population", d.population, ge=4, le=MAX_POPULATION)
    if population % 2:
        ck.fail("algorithm.population", f"must be even, got {population}")
    pc_bounds = t.interval("pc_bounds", d.pc_bounds, strict=False)
    if not (pc_bounds[0] > 0 and pc_bounds[1] <= 1):
        ck.fail("algorithm.pc_bounds", f"must lie within (0, 1], got {_show(t.raw('pc_bounds'))}")
    return AlgorithmSettings(
        population=population,
        generations=t.integer("generations", d.generations, ge=1),
        partitions=t.integer("partitions", d.partitions, ge=1, le=100),
        eta_c=t.number("eta_c", d.eta_c, ge=0),
        eta_m=t.number("eta_m", d.eta_m, ge=0),
        mutation_probability=t.number("mutation_probability", d.mutation_probability, ge=0, le=1),
        pc_initial=t.number("pc_initial", d.pc_initial, gt=0, le=1),
        pc_bounds=pc_bounds,
        pc_rule=t.string("pc_rule", d.pc_rule, choices=("formula", "prose")),
        pc_means=t.string("pc_means", d.pc_means, choices=PC_MEANS),
        pc_scope=t.string("pc_scope", d.pc_scope, choices=("local", "global")),
        mutation_scope=t.string(
            "mutation_scope", d.mutation_scope, choices=("individual", "variable")
        ),
        segment_sbx=t.string("segment_sbx", d.segment_sbx, choices=("block", "variable")),
        segments=t.boolean("segments", d.segments),
        variation=t.string("variation", d.variation, choices=("own", "dsnsga3")),
        threat_radius_factor=t.number("threat_radius_factor", d.threat_radius_factor, gt=0),
        repair=t.boolean("repair", d.repair),
        runs=t.integer("runs", d.runs, ge=1),
        rvea_alpha=t.number("rvea_alpha", d.rvea_alpha, gt=0),
        rvea_fr=t.number("rvea_fr", d.rvea_fr, gt=0, le=1),
        grea_div=t.integer("grea_div", d.grea_div, ge=1),
        local_search=t.string("local_search", d.local_search, choices=("off", "shorten")),
        local_search_size=t.integer(
            "local_search_size", d.local_search_size, ge=1, le=population - 1
        ),
    )


def _metric_length(a: tuple[float, ...], b: tuple[float, ...], hs: float) -> float:
    return math.hypot(hs * (b[0] - a[0]), hs * (b[1] - a[1]), b[2] - a[2])


def _check_solvable(ck: _Checker, sc: Scenario) -> None:
    """Reject scenarios that no path can satisfy (necessary conditions only)."""
    u, c = sc.uavs, sc.constraints
    vmin, vmax = u.speed_range if u.speed_range is not None else (u.speed, u.speed)
    factor = sc.weather.speed_factor if sc.weather is not None else 1.0
    fastest, slowest = vmax * max(1.0, factor), vmin * min(1.0, factor)
    lo, hi = c.time_window
    if c.max_length / slowest < lo:
        ck.fail(
            "constraints.time_window",
            f"low {_num(lo)} s is unreachable: the slowest flight of max_length "
            f"{_num(c.max_length)} takes {_num(c.max_length / slowest)} s",
        )
    for i, start in enumerate(u.starts):
        line = _metric_length(start, u.target, sc.space.horizontal_scale)
        if line > c.max_length:
            ck.fail(
                "constraints.max_length",
                f"{_num(c.max_length)} is shorter than UAV {i}'s straight line to the target "
                f"({_num(line)}): no path can satisfy it",
            )
        if line / fastest > hi:
            ck.fail(
                "constraints.time_window",
                f"high {_num(hi)} s is unreachable for UAV {i}: its straight line "
                f"({_num(line)}) takes at least {_num(line / fastest)} s",
            )


def _check_memory(ck: _Checker, sc: Scenario) -> None:
    """Reject a scenario one island of this machine cannot hold (before any allocation)."""
    n = sc.algorithm.population
    over = over_memory(uav_footprint(sc, n), available_memory(), uav_fields(sc, n))
    if over is not None:
        ck.fail(*over)


# ---------------------------------------------------------------------------------------------
# Public API

_TOP = (
    "name",
    "description",
    "space",
    "uavs",
    "terrain",
    "radars",
    "weather",
    "constraints",
    "indicators",
    "algorithm",
)


def scenario_from_dict(
    data: Any, source: str = "<scenario>", base_dir: str | os.PathLike[str] | None = None
) -> Scenario:
    """Validate a TOML-layout dict into a :class:`Scenario`.

    ``source`` names the origin in messages (a file path, or e.g. ``"<bus config>"``);
    ``base_dir`` is where relative raster paths are looked up (default: current folder).
    """
    ck = _Checker(source)
    top = ck.table(data, "", _TOP)
    name = top.string("name")
    if not name.strip():
        ck.fail("name", 'must not be empty, got ""')
    description = top.string("description", "")
    space = _space(ck, top)
    scenario = Scenario(
        name=name,
        space=space,
        uavs=_uavs(ck, top, space),
        terrain=_terrain(ck, top, Path(base_dir) if base_dir is not None else Path()),
        radars=_radars(ck, top),
        weather=_weather(ck, top),
        constraints=_constraints(ck, top),
        indicators=_indicators(ck, top),
        algorithm=_algorithm(ck, top),
        description=description,
        source=source,
    )
    _check_solvable(ck, scenario)
    _check_memory(ck, scenario)
    return scenario


def load_scenario(path: str | os.PathLike[str]) -> Scenario:
    """Read and validate a scenario TOML file; raster paths are relative to its folder."""
    source = os.fspath(path)
    p = Path(source)
    try:
        raw = p.read_bytes()
    except FileNotFoundError:
        raise ScenarioError(source, "", "file not found") from None
    except IsADirectoryError:
        raise ScenarioError(source, "", "is a folder, not a scenario file") from None
    except (OSError, ValueError) as e:
        raise ScenarioError(source, "", f"cannot read: {e}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise ScenarioError(source, "", f"not valid TOML: not UTF-8 text ({e})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(source, "", f"not valid TOML: {e}") from None
    return scenario_from_dict(data, source, p.parent)


def _pair(v: tuple[float, ...]) -> list[float]:
    return [float(x) for x in v]


def scenario_to_dict(scenario: Scenario) -> dict[str, Any]:
    """The scenario as a plain dict in the file layout (JSON/TOML-able; raster by path).

    ``scenario_from_dict(scenario_to_dict(s), ..., base_dir)`` gives back an equal scenario.
    """
    s = scenario
    uavs: dict[str, Any] = {
        "starts": [_pair(p) for p in s.uavs.starts],
        "target": _pair(s.uavs.target),
        "segments": s.uavs.segments,
        "altitude": _pair(s.uavs.altitude),
        "speed": s.uavs.speed,
    }
    if s.uavs.speed_range is not None:
        uavs["speed_range"] = _pair(s.uavs.speed_range)
    terrain: dict[str, Any] = {
        "base": s.terrain.base,
        "slope_x": s.terrain.slope_x,
        "slope_y": s.terrain.slope_y,
        "peaks": [
            {"x": p.x, "y": p.y, "height": p.height, "spread": p.spread} for p in s.terrain.peaks
        ],
    }
    if s.terrain.raster_path is not None:
        terrain["raster"] = s.terrain.raster_path
    out: dict[str, Any] = {
        "name": s.name,
        "description": s.description,
        "space": {
            "x": _pair(s.space.x),
            "y": _pair(s.space.y),
            "z": _pair(s.space.z),
            "horizontal_scale": s.space.horizontal_scale,
        },
        "uavs": uavs,
        "terrain": terrain,
        "radars": [{"centre": _pair(r.centre), "radius": r.radius} for r in s.radars],
    }
    if s.weather is not None:
        out["weather"] = {
            "box_min": _pair(s.weather.box_min),
            "box_max": _pair(s.weather.box_max),
            "speed_factor": s.weather.speed_factor,
        }
    c = s.constraints
    out["constraints"] = {
        "clearance": c.clearance,
        "clearance_samples": c.clearance_samples,
        "max_length": c.max_length,
        "safe_distance": c.safe_distance,
        "time_window": _pair(c.time_window),
        "cv_scales": _pair(c.cv_scales),
    }
    out["indicators"] = {
        "ideal": _pair(s.indicators.ideal),
        "reference": _pair(s.indicators.reference),
    }
    out["algorithm"] = {
        name: (_pair(v) if isinstance(v, tuple) else v)
        for name, v in ((f, getattr(s.algorithm, f)) for f in s.algorithm.__dataclass_fields__)
    }
    return out


# ---------------------------------------------------------------------------------------------
# A tiny TOML writer (the stdlib reads TOML but cannot write it)


def dump_toml(data: Mapping[str, Any]) -> str:
    """Write a dict of str keys, tables, arrays and scalars as TOML (None values are omitted).

    Lists of tables become ``[[arrays of tables]]``; tables inside arrays become inline tables.
    """
    lines: list[str] = []
    _emit(lines, data, ())
    return "\n".join(lines).lstrip("\n") + "\n"


def _is_table_array(v: Any) -> bool:
    return isinstance(v, list | tuple) and bool(v) and all(isinstance(x, Mapping) for x in v)


def _emit(lines: list[str], table: Mapping[str, Any], prefix: tuple[str, ...]) -> None:
    nested = []
    for key, value in table.items():
        if value is None:
            continue
        if isinstance(value, Mapping) or _is_table_array(value):
            nested.append((key, value))
        else:
            lines.append(f"{_toml_key(key)} = {_toml_value(value)}")
    for key, value in nested:
        path = ".".join(_toml_key(k) for k in (*prefix, key))
        if isinstance(value, Mapping):
            lines += ["", f"[{path}]"]
            _emit(lines, value, (*prefix, key))
        else:
            for item in value:
                lines += ["", f"[[{path}]]"]
                _emit(lines, item, (*prefix, key))


def _toml_key(key: str) -> str:
    bare = key and all(ch.isascii() and (ch.isalnum() or ch in "_-") for ch in key)
    return key if bare else _toml_string(key)


def _toml_string(text: str) -> str:
    out = ['"']
    for ch in text:
        if ch == '"':
            out.append('\\"')
        elif ch == "\\":
            out.append("\\\\")
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04x}")
        else:
            out.append(ch)
    out.append('"')
    return "".join(out)


def _toml_value(value: Any) -> str:
    if isinstance(value, bool | np.bool_):
        return "true" if value else "false"
    if isinstance(value, numbers.Integral):
        return str(int(value))
    if isinstance(value, numbers.Real):
        x = float(value)
        if math.isnan(x):
            return "nan"
        if math.isinf(x):
            return "inf" if x > 0 else "-inf"
        return repr(x)
    if isinstance(value, str):
        return _toml_string(value)
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml_value(v) for v in value if v is not None) + "]"
    if isinstance(value, Mapping):
        items = (f"{_toml_key(k)} = {_toml_value(v)}" for k, v in value.items() if v is not None)
        return "{" + ", ".join(items) + "}"
    raise TypeError(f"cannot write {type(value).__name__} as TOML")
