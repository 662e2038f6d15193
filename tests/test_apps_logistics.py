"""Logistics end to end: carriers in the world, what robots sense of them, s_error, and the CLI."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from dsa.protocol.frames import ObjectKind
from dsa.runners.inprocess import run_inprocess
from dsa.settings import make_settings
from dsa.world.core import World
from tests.cli_helpers import run_cli

RUNNER = "dsa.runners.inprocess.run_inprocess"  # the arena and carrier checks are its first step


def _dsa(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "dsa.cli", *args], capture_output=True, text=True,
                          timeout=300, check=check)


def test_world_carriers_move_one_at_a_time_one_metre_at_v_agg_times_n():
    s = make_settings("logistics", carriers=4, v_agg=0.05)
    w = World(s.world, 5)
    speed, dt = 0.05 * 4, s.world.dt
    prev = w.ground_truth()["carriers"]
    legs: list[list[float]] = []  # path length and ticks of each straight leg
    last = None  # (carrier, unit direction) of the previous tick's motion
    for _ in range(int(42 / dt)):  # 8 whole legs of 5 s and part of a ninth
        w.frames()
        w.step({})
        now = w.ground_truth()["carriers"]
        moved = np.flatnonzero(np.any(now != prev, axis=1))
        assert len(moved) == 1  # always exactly one carrier on the move
        i = int(moved[0])
        step = now[i] - prev[i]
        d = float(np.hypot(*step))
        assert d <= speed * dt * (1 + 1e-9)
        u = step / d
        if last is None or last[0] != i or np.hypot(*(u - last[1])) > 1e-6:
            legs.append([0.0, 0])
        legs[-1][0] += d
        legs[-1][1] += 1
        last = (i, u)
        prev = now
    assert len(legs) >= 6 and w.results()["carrier_moves"] == len(legs) - 1
    for dist, ticks in legs[:-1]:  # the last leg is still under way
        assert dist == pytest.approx(1.0, abs=1e-9)
        assert ticks * dt == pytest.approx(1.0 / speed, abs=dt)


def test_robots_sense_carriers_by_id_within_r_sense_of_the_outline():
    s = make_settings("logistics", robots=3, carriers=1)
    w = World(s.world, 0)
    c = w.ground_truth()["carriers"][0]
    half = s.world.carrier_size / 2
    # robot 0 just inside r_sense of the outline, robot 1 just outside, robot 2 far away
    w.teleport([c + [half + 0.49, 0.0], c + [-(half + 0.52), 0.0], -np.sign(c) * 2.0 + 0 * c])
    frames = {f.robot_id: f for f in w.frames()}
    seen = {i: [x for x in f.sightings if x.kind == ObjectKind.CARRIER] for i, f in frames.items()}
    assert [x.id for x in seen[0]] == [0] and seen[1] == [] and seen[2] == []
    rel = np.array(seen[0][0].rel)
    assert np.allclose(rel, [-(half + 0.49), 0.0], atol=0.1)  # sigma_position 0.02 m


def test_small_logistics_run_with_static_carriers_reaches_a_low_s_error():
    """10 robots, 5 static carriers, DSA-KE: once the frame has converged, the carrier
    estimates, mapped through each robot's own frame, are a few centimetres off (paper:
    about 0.04 m). A sign error in the sighting, a wrong merge or a frame that does not
    converge gives tens of centimetres."""
    r = run_inprocess(make_settings("logistics", seed=3, duration=90))
    res = r.summary()
    ts = r.world.timeseries()
    assert res["t_conv_s"] is not None and res["t_conv_s"] < 75
    after = ts["t"] >= res["t_conv_s"]
    assert np.nanmean(ts["s_error"][after]) < 0.15
    assert np.nanmean(ts["s_error"][-100:]) < 0.08
    assert res["s_coverage"] == 1.0
    assert np.nanmean(ts["s_error"][ts["t"] < 30]) > 0.3  # before convergence it is bad: the bound means something
    assert res["bandwidth_by_type"]["knowledge_request"] > 0 and res["bandwidth_by_type"]["knowledge_response"] > 0


def test_sim_logistics_and_shapes_json_carry_the_scenario_metrics():
    obj = json.loads(_dsa("sim", "--scenario", "logistics", "--carriers", "3", "--v-agg", "0.01", "--behaviour", "rw",
                          "--duration", "15", "--json").stdout)
    assert obj["scenario"] == "logistics" and obj["behaviour"] == "rw" and obj["carriers"] == 3
    assert obj["carrier_v_agg_m_s"] == 0.01
    for k in ("s_error_m", "s_error_mean_m", "s_error_mean_all_m", "s_error_warmup_end_s", "s_coverage"):
        assert k in obj
    assert obj["s_error_mean_all_m"] > 0
    obj = json.loads(_dsa("sim", "--scenario", "shapes", "--shapes", "circle,cross", "--shape-interval", "5",
                          "--duration", "12", "--json").stdout)
    assert obj["shapes"] == ["circle", "cross"] and obj["shape_interval_s"] == 5
    assert [o["name"] for o in obj["shape_formation"]] == ["circle", "cross", "circle"]
    table = _dsa("sim", "--scenario", "shapes", "--shapes", "cross", "--duration", "3").stdout
    assert "shape formation" in table and "cross @ 0 s" in table


@pytest.mark.parametrize("args,needle", [
    (("--scenario", "logistic"), "unknown scenario 'logistic'"),
    (("--behaviour", "xx"), "unknown behaviour 'xx'"),
    (("--scenario", "logistics", "--carriers", "-1"), "n_carriers"),
    (("--scenario", "logistics", "--v-agg", "-0.1"), "carrier_v_agg"),
    (("--scenario", "logistics", "--carriers", "400"), "carriers"),
    (("--scenario", "shapes", "--shape-interval", "0"), "shape_interval"),
    (("--scenario", "shapes", "--shapes", "circle:r_in=x"), "not a number"),
    (("--scenario", "shapes", "--shapes", "circle:width=1"), "no parameter width"),
])
def test_bad_scenario_settings_fail_at_start_with_one_line(args, needle):
    code, out, err = run_cli(["sim", "--duration", "5", *args], real=(RUNNER,))
    assert code == 2, (code, err)
    assert needle in err and len(err.strip().splitlines()) == 1, err
    assert out == ""
