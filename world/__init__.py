"""The world: physics, sensors, radio gating, byte accounting, metrics. Imports protocol/ only.

The names below are imported on first use (PEP 562), so that a module of the world that needs
no physics (world/dots_face.py, world/world_params.py) imports without pymunk: the DOTS
command line builds its parsers on a robot's slim install.
"""

from __future__ import annotations

import importlib
from typing import Any

_WHERE = {
    "World": "dsa.world.core",
    "ROBOT_COLUMNS": "dsa.world.metrics",
    "TIMESERIES_COLUMNS": "dsa.world.metrics",
    "write_csv": "dsa.world.metrics",
    "TYPE_NAMES": "dsa.world.radio",
    "SCENARIOS": "dsa.world.scenario",
    "Scenario": "dsa.world.scenario",
    "get_scenario": "dsa.world.scenario",
    "scenario_names": "dsa.world.scenario",
    "WorldParams": "dsa.world.world_params",
}

__all__ = sorted(_WHERE)


def __getattr__(name: str) -> Any:
    if name in _WHERE:
        return getattr(importlib.import_module(_WHERE[name]), name)
    raise AttributeError(f"module 'dsa.world' has no attribute {name!r}")
