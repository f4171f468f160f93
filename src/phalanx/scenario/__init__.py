"""Scenario files: schema (pydantic), loading with overrides, and building the engine objects."""

from .build import BuiltScenario, build
from .load import (
    ScenarioError,
    bundled_description,
    bundled_names,
    load_scenario,
    resolve,
    scenario_to_toml,
    validate_scenario,
)
from .schema import Scenario

__all__ = [
    "BuiltScenario",
    "Scenario",
    "ScenarioError",
    "build",
    "bundled_description",
    "bundled_names",
    "load_scenario",
    "resolve",
    "scenario_to_toml",
    "validate_scenario",
]
