"""Metrics: r_error, t_conv, t_settle, beta check, s_error, rates; on synthetic inputs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dsa.protocol.frames import CarrierEstimate, Command, Telemetry
from dsa.world.convergence import proxy_after_conv_fraction, r_error_of, t_conv_of, t_settle_of
from dsa.world.core import World
from dsa.world.world_params import WorldParams


def tel(p_robot, *, converged=False, t_met_half=None, flops=0, damping=0, carriers=()):
    return Telemetry(p_robot=tuple(map(float, p_robot)), sigma=0.05, converged=converged, n_met=0,
                     t_met_half=t_met_half, flops=flops, damping_ops=damping, n_variables=1,
                     n_factors=1, state="walk", carriers=tuple(carriers))


def test_r_error_zero_for_a_common_offset():
    gt = np.random.default_rng(0).uniform(-2, 2, (10, 2))
    assert r_error_of(gt, gt - [1.5, -0.7]) == pytest.approx(0.0, abs=1e-12)
    est = gt.copy()
    est[0] += [0.9, 0.0]  # one robot's frame is 0.9 m off: o_0 off by -0.9
    assert r_error_of(gt, est) == pytest.approx((0.9 * 9 / 10 + 9 * 0.9 / 10) / 10)


def test_t_conv_counts_ticks_in_total_not_consecutive():
    dt = 1 / 60
    series = [1.0, 0.01] * 100  # below on every other tick
    assert t_conv_of(series, dt, 0.04, 60) == pytest.approx(119 * dt)  # the 60th below-tick
    assert t_conv_of([0.05] * 1000, dt, 0.04, 60) is None
    assert t_conv_of([0.04] * 1000, dt, 0.04, 60) is None  # strictly below


def test_t_settle_is_start_of_first_full_stretch():
    dt = 1 / 60
    s = [1.0] * 100 + [0.0] * 599 + [1.0] + [0.0] * 600 + [1.0] * 5
    assert t_settle_of(s, dt, 0.04, 10.0) == pytest.approx(700 * dt)
    assert t_settle_of([0.0] * 599, dt, 0.04, 10.0) is None


def test_proxy_fraction():
    assert proxy_after_conv_fraction([10.0, 20.0, None, 1.0], 3.0, 25.0) == 0.75
    assert proxy_after_conv_fraction([10.0], 3.0, None) is None


def drive_world(w: World, ticks: int, est_of, kw) -> None:
    for _ in range(ticks):
        gt = w.ground_truth()["positions"]
        w.frames()
        w.step({i: Command(i, w.tick, (0.2, 0.0), (), tel(est_of(i, gt[i], w.tick), **kw(i, w.tick)))
                for i in w.alive_ids})


def test_world_metrics_on_a_scripted_run():
    p = WorldParams(n_robots=5, arena=5.0)
    w = World(p, 1)
    # frames converge at tick 100 exactly (est = GT + common offset), noisy before
    rng = np.random.default_rng(0)

    def est(i, gt, k):
        off = np.array([0.3, -0.2]) + (0 if k >= 100 else rng.normal(0, 0.5, 2))
        return gt - off

    drive_world(w, 800, est, kw=lambda i, k: {"flops": 10 * (k + 1), "damping": k + 1,
                                                "t_met_half": 1.0 + i, "converged": k > 300})
    r = w.results()
    dt = p.dt
    assert r["t_conv_s"] == pytest.approx(159 * dt)
    assert r["t_settle_s"] == pytest.approx(100 * dt)
    assert r["r_error_m"] == pytest.approx(0.0, abs=1e-9)
    assert r["flops_per_s_per_robot"] == pytest.approx(10 / dt)
    assert r["damping_ops_per_s_per_robot"] == pytest.approx(1 / dt)
    # beta * t_met_half = 3, 6, 9, 12, 15 s vs t_conv = 2.65 s
    assert r["proxy_after_conv_fraction"] == 1.0
    ts = w.timeseries()
    assert len(ts["t"]) == 800 // 6 + 1 and ts["t"][1] == pytest.approx(6 * dt)
    assert ts["converged_fraction"][-1] == 1.0 and ts["converged_fraction"][0] == 0.0
    rows = w.robot_rows()
    assert len(rows["id"]) == 5 * len(ts["t"])
    last = slice(-5, None)
    assert np.allclose(rows["gt_x"][last] - rows["est_x"][last], 0.3)
    json_ok = __import__("json").dumps(r)
    assert "NaN" not in json_ok


def test_dead_robot_leaves_r_error():
    p = WorldParams(n_robots=4, arena=5.0)
    w = World(p, 1)
    bad = {3}

    def est(i, gt, k):
        return gt - ([5.0, 5.0] if i in bad else [0.1, 0.1])

    drive_world(w, 10, est, kw=lambda i, k: {})
    assert w.r_error_series()[-1] > 1.0
    t_dead = w.t
    w.mark_dead(3)
    drive_world(w, 10, est, kw=lambda i, k: {})
    assert w.r_error_series()[-1] == pytest.approx(0.0, abs=1e-9)
    # the samples before the death list every robot, those after only the live ones
    rows, ts = w.robot_rows(), w.timeseries()
    before, after = rows["t"] < t_dead, rows["t"] > t_dead
    assert set(rows["id"][before]) == {0, 1, 2, 3} and set(rows["id"][after]) == {0, 1, 2}
    assert after.any() and set(ts["n_alive"][ts["t"] > t_dead]) == {3.0}
    # each row's estimate is that robot's own (est = gt - 0.1 for the live ones)
    np.testing.assert_allclose(rows["est_x"][after], rows["gt_x"][after] - 0.1, atol=1e-9)


def test_s_error_and_coverage():
    p = WorldParams(n_robots=3, arena=6.0, n_carriers=2)
    w = World(p, 0)
    w.teleport([[-2.0, -2.0], [0.0, 0.0], [2.0, 2.0]])
    car = w.ground_truth()["carriers"]
    off = np.array([1.0, 2.0])  # every robot's frame origin at -off... est = GT - off

    def carriers_of(i):
        if i == 0:  # exact estimates of both carriers, in its own frame
            return [CarrierEstimate(c, tuple(car[c] - off), 0.02, 0.0) for c in range(2)]
        if i == 1:  # carrier 0 only, 0.1 m off in x
            return [CarrierEstimate(0, (car[0, 0] - off[0] + 0.1, car[0, 1] - off[1]), 0.02, 0.0)]
        return []

    gt = w.ground_truth()["positions"]
    w.frames()
    w.step({i: Command(i, 0, (0.0, 0.0), (), tel(gt[i] - off, carriers=carriers_of(i))) for i in range(3)})
    r = w.results()
    assert r["s_error_m"] == pytest.approx(0.1 / 3)
    assert r["s_coverage"] == pytest.approx(3 / 6)
    ts = w.timeseries()
    assert ts["s_error"][0] == pytest.approx(0.1 / 3)


def test_results_without_any_telemetry():
    w = World(WorldParams(), 0)
    for _ in range(5):
        w.frames()
        w.step({})
    r = w.results()
    assert r["t_conv_s"] is None and r["r_error_m"] is None and r["s_error_m"] is None
    assert r["proxy_after_conv_fraction"] is None
    assert math.isnan(w.timeseries()["s_error"][0])
