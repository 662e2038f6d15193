"""The world: physics, sensors, radio gating, byte accounting, metrics. Imports protocol/ only."""

from dsa.world.core import World
from dsa.world.metrics import ROBOT_COLUMNS, TIMESERIES_COLUMNS, write_csv
from dsa.world.radio import TYPE_NAMES
from dsa.world.scenario import SCENARIOS, Scenario, get_scenario, scenario_names
from dsa.world.world_params import WorldParams

__all__ = [
    "ROBOT_COLUMNS",
    "SCENARIOS",
    "TIMESERIES_COLUMNS",
    "TYPE_NAMES",
    "Scenario",
    "World",
    "WorldParams",
    "get_scenario",
    "scenario_names",
    "write_csv",
]
