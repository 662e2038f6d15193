"""World core: tick semantics, determinism (in and across processes), dead robots, outputs."""

from __future__ import annotations

import hashlib
import json
import pickle
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from dsa.protocol.frames import Command, ObjectKind, Packet, Telemetry
from dsa.protocol.wire import GbpRequest, encode
from dsa.world.core import World
from dsa.world.world_params import WorldParams

REQ = encode(GbpRequest(0, 0, 0, (1, 2)))


def scripted_run(seed: int, ticks: int = 400, n_carriers: int = 3, v_agg: float = 0.05) -> tuple[str, dict]:
    """Deterministic stand-in robots: RW-like commands, requests to sensed robots, telemetry."""
    p = WorldParams(n_robots=8, arena=3.0, n_carriers=n_carriers, carrier_v_agg=v_agg)
    w = World(p, seed)
    h = hashlib.sha256()
    for k in range(ticks):
        frames = w.frames()
        h.update(pickle.dumps(frames))
        gt = w.ground_truth()["positions"]
        cmds = {}
        for f in frames:
            i = f.robot_id
            a = (k // 90 + 1) * (i + 1) * 0.7
            near = [s.id for s in f.sightings if s.kind == ObjectKind.ROBOT]
            tx = (Packet(i, near[k % len(near)], REQ),) if near and k % 6 == i % 6 else ()
            t = Telemetry((float(gt[i, 0]) + 0.01 * i, float(gt[i, 1])), 0.1, k > 200, 3, 1.0, k, k, 1, 1, "walk")
            cmds[i] = Command(i, f.tick, (0.5 * np.cos(a), 0.5 * np.sin(a)), tx, t)
        w.step(cmds)
    res = w.results()
    h.update(json.dumps(res, sort_keys=True).encode())
    for col in (w.timeseries(), w.robot_rows()):
        for name, arr in col.items():
            h.update(name.encode() + np.ascontiguousarray(arr).tobytes())
    return h.hexdigest(), res


def test_tick_zero_frames():
    w = World(WorldParams(), 3)
    assert w.robot_ids == list(range(10)) and w.tick == 0 and w.t == 0.0
    frames = w.frames()
    assert [f.robot_id for f in frames] == list(range(10))
    assert all(f.tick == 0 and f.t == 0.0 and f.dt == pytest.approx(1 / 60) and f.rx == () for f in frames)
    assert all(f.v_sense == (0.0, 0.0) for f in frames)  # at rest: exactly zero
    assert w.frames() == frames  # cached for the tick
    w.step({})
    assert w.tick == 1 and w.t == pytest.approx(1 / 60) and w.frames()[0].tick == 1


def test_same_seed_bit_identical_twice_different_seed_differs():
    a, ra = scripted_run(5)
    b, rb = scripted_run(5)
    c, _ = scripted_run(6)
    assert a == b and ra == rb
    assert a != c
    assert ra["packets_sent"] > 0 and ra["carrier_moves"] >= 1


def test_bit_identical_across_processes():
    here, _ = scripted_run(9, ticks=200)
    code = textwrap.dedent("""
        import sys
        sys.path[:0] = [{root!r}, {tests!r}]
        from test_world_core import scripted_run
        print(scripted_run(9, ticks=200)[0])
    """).format(root=str(__import__("pathlib").Path(__file__).resolve().parents[1]),
                tests=str(__import__("pathlib").Path(__file__).resolve().parent))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True)
    assert out.stdout.strip() == here


def test_command_checks():
    w = World(WorldParams(n_robots=2), 0)
    w.frames()
    with pytest.raises(ValueError, match="tick"):
        w.step({0: Command(0, 5, (0.0, 0.0))})
    with pytest.raises(ValueError, match="unknown robot"):
        w.step({7: Command(7, 0, (0.0, 0.0))})


def test_mark_dead_stops_robot_and_keeps_obstacle():
    w = World(WorldParams(n_robots=2, arena=6.0), 0)
    w.teleport([[0.0, 0.0], [2.0, 0.0]])
    for _ in range(60):
        w.frames()
        w.step({0: Command(0, w.tick, (0.5, 0.0)), 1: Command(1, w.tick, (-0.5, 0.0))})
    w.mark_dead(1)
    w.mark_dead(1)  # idempotent
    for _ in range(120):
        assert [f.robot_id for f in w.frames()] == [0]
        w.step({0: Command(0, w.tick, (0.5, 0.0)), 1: Command(1, w.tick, (-0.5, 0.0))})
    gt = w.ground_truth()
    assert not gt["alive"][1]
    assert gt["positions"][0, 0] < gt["positions"][1, 0]  # 0 is blocked by the dead body
    assert np.hypot(*(gt["positions"][1] - gt["positions"][0])) == pytest.approx(0.25, abs=0.02)
    assert w.results()["dead"] == [{"id": 1, "tick": 60, "t_s": pytest.approx(1.0)}]


def test_outputs_are_json_and_columnar():
    _, res = scripted_run(2, ticks=120)
    json.dumps(res, allow_nan=False)
    for key in ("t_conv_s", "t_settle_s", "r_error_m", "bandwidth_bytes_per_s_per_robot", "bandwidth_by_type",
                "flops_per_s_per_robot", "damping_ops_per_s_per_robot", "proxy_after_conv_fraction",
                "s_error_m", "s_error_mean_m", "s_coverage", "packets_dropped", "dead", "params"):
        assert key in res
    w = World(WorldParams(), 0)
    for _ in range(13):
        w.frames()
        w.step({})
    ts, rows = w.timeseries(), w.robot_rows()
    assert len({len(v) for v in ts.values()}) == 1 and len(ts["t"]) == 3
    assert list(rows) == ["t", "id", "gt_x", "gt_y", "est_x", "est_y", "converged"]
    assert len(rows["t"]) == 30 and np.isnan(rows["est_x"]).all()
