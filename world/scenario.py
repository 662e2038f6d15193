"""Scenarios, registered by name (CONTRIBUTING.md section 4.4): a world setup plus the behaviour it is run with.

Rule: an unknown name is a one-line SettingsError listing the known ones. A scenario only
sets world defaults; explicit settings passed to `Scenario.params` win.

Scenarios are plugins (protocol/plugins.py, entry-point group ``dsa.scenarios``): the three
below register in dsa-swarm's pyproject.toml like any other. The contract is the
:class:`Scenario` record an entry point names (its ``name`` is the entry point's):

- the arena: ``defaults["arena"]`` [m, side of the square] for Scenario.params; `dsa sim`
  and `dsa run` always give --arena and --robots, which win;
- placement: robots start at random non-overlapping positions drawn from the world's own
  seeded generator (world/arena.py), ruled by ``placement_gap`` and ``packing_fraction``;
  a scenario sets those, not positions, so that every seed is a different start;
- objects: the carriers (``n_carriers``, ``carrier_size``, ``carrier_v_agg``,
  ``carrier_move_distance``), and any other WorldParams setting: the radio (``radio``: a
  mapping of RadioParams settings, ``{"model": NAME}`` for a radio-model plugin), per-tick
  metrics (``metrics``), a shape schedule (``shapes``);
- ``behaviour``: the behaviour it is meant for when the run names none (any registered one).

``defaults`` holds WorldParams field names only (an unknown one is a SettingsError when the
scenario is used); the explicit settings of a run win over them. A scenario is data: it
does no I/O and draws no random number.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

from dsa.protocol import paper
from dsa.protocol.errors import SettingsError
from dsa.protocol.plugins import Registry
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


CONVERGENCE = Scenario("convergence", "robots only, random walk: converge on a shared reference frame",
                       behaviour="rw", defaults=MappingProxyType({"n_carriers": 0}))
LOGISTICS = Scenario("logistics", f"{paper.DEFAULT_CARRIERS} carriers to keep track of (DSA-KE)",
                     behaviour="ke", defaults=MappingProxyType({"n_carriers": paper.DEFAULT_CARRIERS}))
SHAPE_FORMATION = Scenario("shapes", "the convergence world; robots form shapes in their shared frame (DSA-SF)",
                           behaviour="sf", defaults=MappingProxyType({"n_carriers": 0}))


def _check_scenario(obj: Any) -> str | None:
    return None if isinstance(obj, Scenario) else "is not a scenario: it must be a dsa.world.scenario.Scenario"


SCENARIOS: Registry[Scenario] = Registry("scenario", _check_scenario)
"""Scenarios by name: the ``dsa.scenarios`` entry points (the three above and every installed
plugin's). ``name in SCENARIOS`` reads names only; ``SCENARIOS[name]`` imports."""


def scenario_names() -> list[str]:
    return SCENARIOS.names()


def get_scenario(name: str) -> Scenario:
    if name not in SCENARIOS:
        raise SettingsError(SCENARIOS.unknown(name))
    return SCENARIOS.load(name)
