"""Scenarios, registered by name (CONTRIBUTING.md section 4.4): a world setup plus the behaviour it is run with.

Rule: an unknown name is a one-line SettingsError listing the known ones. A scenario only
sets world defaults; explicit settings passed to `Scenario.params` win.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

from dsa.protocol import paper
from dsa.protocol.errors import SettingsError
from dsa.world.world_params import WorldParams


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    behaviour: str
    """Name of the firmware behaviour this scenario is meant for (a hint for deploy/)."""
    defaults: Mapping[str, Any] = field(default_factory=dict)
    """WorldParams settings this scenario changes from the paper defaults."""

    def params(self, overrides: Mapping[str, Any] | None = None) -> WorldParams:
        """WorldParams of this scenario, with explicit overrides (unknown keys: SettingsError)."""
        return WorldParams.from_dict({**self.defaults, **(overrides or {})})


SCENARIOS: Mapping[str, Scenario] = MappingProxyType({
    s.name: s
    for s in (
        Scenario("convergence", "robots only, random walk: converge on a shared reference frame",
                 behaviour="rw", defaults=MappingProxyType({"n_carriers": 0})),
        Scenario("logistics", f"{paper.DEFAULT_CARRIERS} carriers to keep track of (DSA-KE)",
                 behaviour="ke", defaults=MappingProxyType({"n_carriers": paper.DEFAULT_CARRIERS})),
        Scenario("shapes", "the convergence world; robots form shapes in their shared frame (DSA-SF)",
                 behaviour="sf", defaults=MappingProxyType({"n_carriers": 0})),
    )
})


def scenario_names() -> list[str]:
    return list(SCENARIOS)


def get_scenario(name: str) -> Scenario:
    try:
        return SCENARIOS[name]
    except KeyError:
        raise SettingsError(f"unknown scenario '{name}': choose from {', '.join(SCENARIOS)}") from None
