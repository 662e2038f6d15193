"""WorldParams and the scenario registry: paper defaults, unknown settings, validation."""

from __future__ import annotations

import json

import pytest

from dsa.protocol import paper
from dsa.protocol.errors import SettingsError
from dsa.world.scenario import get_scenario, scenario_names
from dsa.world.world_params import WorldParams


def test_defaults_are_the_papers():
    p = WorldParams()
    assert (p.n_robots, p.arena, p.physics_hz) == (10, 5.0, 60.0)
    assert p.r_sense == paper.R_SENSE == 0.5
    assert p.sigma_velocity == 0.1 and p.sigma_position == 0.02
    assert p.robot_mass == 2.0 and p.robot_diameter == 0.25 and p.v_max == 1.0
    assert p.n_carriers == 0 and p.carrier_size == 0.35 and p.carrier_v_agg == 0.0
    assert p.r_link == pytest.approx(0.625)
    assert p.conv_threshold_m == pytest.approx(0.04)
    assert p.dt == pytest.approx(1 / 60)
    assert p.sample_every == 6


def test_from_dict_round_trip_and_unknown_key():
    p = WorldParams.from_dict({"n_robots": 20, "arena": 7.0})
    assert p.n_robots == 20 and p.arena == 7.0
    assert WorldParams.from_dict(json.loads(json.dumps(p.to_dict()))) == p
    with pytest.raises(SettingsError, match="unknown world setting 'robots'"):
        WorldParams.from_dict({"robots": 3})
    with pytest.raises(SettingsError, match="'bogus'"):
        p.replace(bogus=1)


@pytest.mark.parametrize("bad", [
    {"n_robots": 0}, {"n_robots": 2.5}, {"arena": 0.0}, {"arena": -1.0}, {"r_sense": float("nan")},
    {"sigma_position": -0.1}, {"n_carriers": -1}, {"metrics_hz": 120.0}, {"physics_hz": 0},
    {"n_carriers": 2, "carrier_v_agg": 0.1, "arena": 1.0},
])
def test_impossible_values_are_settings_errors(bad):
    with pytest.raises(SettingsError) as e:
        WorldParams.from_dict(bad)
    assert "\n" not in str(e.value)


def test_threshold_follows_sigma_position():
    assert WorldParams(sigma_position=0.01).conv_threshold_m == pytest.approx(0.02)
    assert WorldParams(conv_threshold=0.1).conv_threshold_m == 0.1


def test_scenarios():
    assert scenario_names() == ["convergence", "logistics", "shapes"]
    assert get_scenario("convergence").params().n_carriers == 0
    assert get_scenario("logistics").params().n_carriers == paper.DEFAULT_CARRIERS
    assert get_scenario("shapes").params() == get_scenario("convergence").params()
    assert get_scenario("logistics").params({"n_carriers": 2}).n_carriers == 2
    with pytest.raises(SettingsError) as e:
        get_scenario("x")
    assert str(e.value) == "unknown scenario 'x': choose from convergence, logistics, shapes"
