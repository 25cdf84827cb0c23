"""Scenario files: TOML -> frozen, validated model; errors name the file and field."""

from archipel.shared.scenario.load import (
    ScenarioError,
    dump_toml,
    load_scenario,
    scenario_from_dict,
    scenario_to_dict,
)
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
    "AlgorithmSettings",
    "Constraints",
    "Indicators",
    "Peak",
    "Radar",
    "Scenario",
    "ScenarioError",
    "Space",
    "Terrain",
    "UAVs",
    "Weather",
    "dump_toml",
    "load_scenario",
    "scenario_from_dict",
    "scenario_to_dict",
]
