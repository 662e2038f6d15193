"""The world: physics, sensors, radio gating, byte accounting, metrics. Imports protocol/ only."""

from world.core import World
from world.metrics import ROBOT_COLUMNS, TIMESERIES_COLUMNS, write_csv
from world.params import WorldParams
from world.radio import TYPE_NAMES
from world.scenario import SCENARIOS, Scenario, get_scenario, scenario_names

__all__ = [
    "World", "WorldParams", "Scenario", "SCENARIOS", "get_scenario", "scenario_names",
    "TYPE_NAMES", "TIMESERIES_COLUMNS", "ROBOT_COLUMNS", "write_csv",
]
