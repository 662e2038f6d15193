"""No false result: without a shared frame there is no r_error and no convergence; per-robot
figures divide by robot-seconds alive; the final row of the files is the final tick; the
summary says in words whether the swarm converged, and realtime lateness shows in the table."""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest

from dsa.agent.firmware import Firmware
from dsa.protocol.frames import Command, Telemetry
from dsa.report import summary_table
from dsa.runners.inprocess import run_inprocess
from dsa.settings import make_settings
from dsa.world.core import World
from dsa.world.world_params import WorldParams


def _tel(p, flops=0):
    return Telemetry(p_robot=tuple(map(float, p)), sigma=0.05, converged=False, n_met=0, t_met_half=None,
                     flops=flops, damping_ops=0, n_variables=1, n_factors=1, state="walk", carriers=())


def _exact(w: World, rids) -> dict[int, Command]:
    """Commands whose telemetry puts every robot exactly at its ground truth (r_error 0)."""
    gt = w.ground_truth()["positions"]
    return {r: Command(r, w.tick, (0.0, 0.0), telemetry=_tel(gt[r], flops=100 * w.tick)) for r in rids}


def test_a_swarm_whose_robots_all_died_has_no_r_error_and_no_t_conv():
    w = World(WorldParams(n_robots=4, arena=3.0), 1)
    for _ in range(30):  # robots report an r_error above threshold, then all die
        cmds = {r: Command(r, w.tick, (0.0, 0.0), telemetry=_tel((float(r), 0.0))) for r in range(4)}
        w.step(cmds)
    for r in range(4):
        w.mark_dead(r)
    for _ in range(200):  # long enough that the old r = 0.0 gave a t_conv one second later
        w.step({})
    res = w.results()
    assert res["t_conv_s"] is None and res["t_settle_s"] is None and res["converged"] is False
    assert res["r_error_m"] is None
    assert np.isnan(w.r_error_series()[-1]) and w.r_error_last() is None
    table = summary_table(res)
    assert "r_error final [m]              no robots" in table and "converged                      no" in table


def test_one_robot_is_no_shared_frame():
    w = World(WorldParams(n_robots=3, arena=3.0), 2)
    for _ in range(100):
        w.step(_exact(w, [0]))  # only robot 0 ever reports
    res = w.results()
    assert res["r_error_m"] is None and res["t_conv_s"] is None
    assert res["robot_seconds_alive"] == pytest.approx(100 / 60)  # never-joined robots do not count


def test_per_robot_rates_divide_by_robot_seconds_alive():
    s = make_settings(seed=3, duration=20.0, robots=10)
    w = World(s.world, s.seed, s.n_ticks)
    fws = {i: Firmware(i, s.seed, s.firmware) for i in w.robot_ids}
    half = s.n_ticks // 2
    for k in range(s.n_ticks):
        if k == half:
            for r in range(4):
                w.mark_dead(r)
        w.step({f.robot_id: fws[f.robot_id].step(f) for f in w.frames()})
    res = w.results()
    robot_s = (10 * half + 6 * (s.n_ticks - half)) / 60
    assert res["robot_seconds_alive"] == pytest.approx(robot_s)
    delivered = w._radio.totals()["delivered_bytes"].sum()
    assert res["bandwidth_bytes_per_s_per_robot"] == pytest.approx(delivered / robot_s, rel=1e-12)
    naive = delivered / (10 * 20.0)  # what dividing by every robot for the whole run says
    assert res["bandwidth_bytes_per_s_per_robot"] / naive == pytest.approx(200 / 160)  # 20 % low without the fix


def test_every_robot_alive_keeps_the_plain_rate():
    s = make_settings(seed=1, duration=5.0)
    r = run_inprocess(s).summary()
    delivered = r["packets_delivered"]
    assert r["robot_seconds_alive"] == pytest.approx(10 * 5.0) and delivered > 0


def test_the_files_end_at_the_final_tick_and_metrics_say_which():
    s = make_settings(seed=2, duration=4.0)
    result = run_inprocess(s)
    summary = result.summary()
    rows, ts = result.world.robot_rows(), result.world.timeseries()
    assert summary["final_tick"] == 239 and summary["final_t_s"] == pytest.approx(239 / 60)
    assert rows["t"][-1] == pytest.approx(239 / 60) and ts["t"][-1] == pytest.approx(239 / 60)
    assert ts["r_error"][-1] == summary["r_error_m"]
    last = rows["t"] == rows["t"][-1]
    gt = np.c_[rows["gt_x"][last], rows["gt_y"][last]]
    est = np.c_[rows["est_x"][last], rows["est_y"][last]]
    o = gt - est
    assert float(np.linalg.norm(o - o.mean(axis=0), axis=1).mean()) == pytest.approx(summary["r_error_m"], rel=1e-9)


def test_summary_says_converged_in_words_and_shows_realtime_lateness():
    base = {"t_conv_s": 31.8, "r_error_m": 0.019, "conv_threshold_m": 0.04}
    assert "converged                      yes, at 31.80 s" in summary_table(base)
    no = summary_table({"t_conv_s": None, "r_error_m": 1.16, "conv_threshold_m": 0.04})
    assert "converged                      no" in no
    rt = {**base, "rtf": 1.0, "zenoh": {"clock": "realtime", "robot_ticks_due": 1000, "late_commands": 400,
                                        "missed_commands": 210, "overrun_ticks": 3}}
    assert "robot-ticks late or missed     61.0 % (400 late, 210 missed of 1000" in summary_table(rt)


TICKS = 2_400
"""40 simulated seconds: the rows kept in memory (over 400 kB) stand well clear of the
streamed world's bound (about 220 kB)."""


def test_streamed_rows_keep_memory_flat():
    """Item 7: with --out the rows stream to disk; what stays is 8 bytes per tick of r_error."""
    class Sink:
        rows = 0

        def write(self, block):
            Sink.rows += len(block)

    p = WorldParams(n_robots=20, arena=7.0)
    kept = World(p, 1)
    streamed = World(p, 1)
    streamed.stream(Sink(), Sink())
    growth = {}
    for name, w in (("kept", kept), ("streamed", streamed)):
        for _ in range(300):
            w.step(_exact(w, range(20)))
        tracemalloc.start()
        a = tracemalloc.get_traced_memory()[0]
        for _ in range(TICKS):
            w.step(_exact(w, range(20)))
        growth[name] = tracemalloc.get_traced_memory()[0] - a
        tracemalloc.stop()
    samples = TICKS // 6
    assert Sink.rows > samples * 20
    # r_error at 8 B/tick (array growth), plus the sensors' noise blocks that come and go (2 x 64 KiB)
    assert growth["streamed"] < 1.2 * 8 * TICKS + 200_000, growth
    assert growth["kept"] > samples * 20 * 7 * 8, growth  # the bound stated without --out: rows in memory
    print(f"growth over {TICKS / 60:g} simulated s, 20 robots: {growth}")


def test_a_world_no_agent_joined_has_no_result_and_exits_1():
    import json
    import subprocess
    import sys

    from dsa.shells import session as zs
    from tests.zenoh_helpers import ROOT

    ep = zs.endpoint(port=zs.free_port())
    p = subprocess.run([sys.executable, "-m", "dsa.cli", "world", "--zenoh-listen", ep, "--duration", "2",
                        "--join-timeout", "1", "--json"], capture_output=True, text=True, timeout=240, cwd=ROOT,
                       stdin=subprocess.DEVNULL)
    assert p.returncode == 1, p.stderr
    r = json.loads(p.stdout)  # still one JSON object, and it claims nothing
    assert r["r_error_m"] is None and r["t_conv_s"] is None and r["converged"] is False
    assert r["robot_seconds_alive"] == 0 and r["faults"]["never_joined"] == list(range(10))
    assert "no robot ever reported" in p.stderr
