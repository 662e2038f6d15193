"""Sensor models: range rules, sorting, noise statistics, dense and KD-tree paths agree."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dsa.protocol.frames import Command, ObjectKind
from dsa.world.core import World
from dsa.world.sensors import NormalPool, Sensors, carrier_distance, robot_links
from dsa.world.world_params import WorldParams


def test_robot_range_is_r_sense_plus_body_radius():
    w = World(WorldParams(n_robots=3, arena=6.0, sigma_position=0.0), 0)
    w.teleport([[0.0, 0.0], [0.624, 0.0], [0.0, -0.626]])
    f0 = w.frames()[0]
    assert [(s.kind, s.id) for s in f0.sightings] == [(ObjectKind.ROBOT, 1)]
    assert f0.sightings[0].rel == pytest.approx((0.624, 0.0), abs=1e-12)
    links = w.ground_truth()["links"]
    assert links[0, 1] and links[1, 0] and not links[0, 2] and not links[1, 2]


def test_carrier_range_is_to_the_outline():
    p = WorldParams(n_robots=4, arena=8.0, n_carriers=1, sigma_position=0.0)
    w = World(p, 0)
    w._carriers.pos[0] = (0.0, 0.0)
    h = p.carrier_size / 2
    # robot 0: 0.49 m from the right edge; 1: 0.51 m from it; 2: 0.49 m from a corner
    # diagonally (0.49/sqrt2 along each axis); 3: inside the square region's far side.
    c = 0.49 / np.sqrt(2)
    w.teleport([[h + 0.49, 0.0], [-(h + 0.51), 0.0], [h + c, h + c], [3.0, 3.0]])
    seen = {f.robot_id: [(s.kind, s.id) for s in f.sightings if s.kind == ObjectKind.CARRIER] for f in w.frames()}
    assert seen == {0: [(ObjectKind.CARRIER, 0)], 1: [], 2: [(ObjectKind.CARRIER, 0)], 3: []}
    d = carrier_distance(np.array([[0.0, 0.0], [h + 0.3, 0.0]]), np.zeros((1, 2)), h)
    assert d[:, 0] == pytest.approx([0.0, 0.3])


def test_sightings_sorted_by_kind_then_id():
    p = WorldParams(n_robots=6, arena=6.0, n_carriers=3)
    w = World(p, 2)
    w._carriers.pos[:] = [[0.1, 0.1], [-0.1, 0.0], [0.0, -0.2]]
    w.teleport([[0.0, 0.0], [0.3, 0.0], [-0.3, 0.0], [0.0, 0.3], [0.0, -0.3], [2.0, 2.0]])
    f0 = w.frames()[0]
    keys = [(int(s.kind), s.id) for s in f0.sightings]
    assert keys == sorted(keys)
    assert keys == [(0, 1), (0, 2), (0, 3), (0, 4), (1, 0), (1, 1), (1, 2)]


@settings(max_examples=40, deadline=None)
@given(st.integers(2, 120), st.floats(1.0, 8.0), st.integers(0, 2**32 - 1))
def test_dense_and_kdtree_links_agree(n, side, seed):
    pos = np.random.default_rng(seed).uniform(-side / 2, side / 2, (n, 2))
    a = robot_links(pos, 0.625, dense=True)
    b = robot_links(pos, 0.625, dense=False)
    d = np.hypot(*(pos[:, None, :] - pos[None, :, :]).transpose(2, 0, 1))
    expect = d <= 0.625
    np.fill_diagonal(expect, False)
    assert np.array_equal(a, b)
    assert np.array_equal(a, a.T)
    off = np.abs(d - 0.625) > 1e-12  # away from the exact boundary, the plain formula agrees
    assert np.array_equal(a[off], expect[off])


def test_normal_pool_is_the_generators_stream():
    pool = NormalPool(np.random.default_rng(7), 0.0, 1.0, block=5)
    got = np.concatenate([pool.take(k).copy() for k in (3, 4, 0, 9, 1, 6)])
    assert np.array_equal(got, np.random.default_rng(7).standard_normal(23))


def test_velocity_noise_is_multiplicative_per_component():
    p = WorldParams(n_robots=2, arena=5.0)
    s = Sensors(p, np.random.SeedSequence(11))
    pos = np.array([[-1.0, 0.0], [1.0, 0.0]])
    vel = np.array([[0.5, -0.25], [0.0, 0.0]])
    v = np.array([s.sense(pos, vel, np.zeros((0, 2))).v_sense.reshape(2, 2) for _ in range(20000)])
    ratio = v[:, 0, :] / vel[0]  # factor N(1, sigma_velocity^2) per component
    assert ratio.mean(axis=0) == pytest.approx([1.0, 1.0], abs=0.005)
    assert ratio.std(axis=0) == pytest.approx([0.1, 0.1], rel=0.05)
    assert abs(np.corrcoef(ratio[:, 0], ratio[:, 1])[0, 1]) < 0.05  # independent components
    assert np.all(v[:, 1, :] == 0.0)  # at rest, exactly zero


def test_position_noise_is_additive_gaussian():
    p = WorldParams(n_robots=2, arena=5.0)
    s = Sensors(p, np.random.SeedSequence(12))
    pos = np.array([[0.0, 0.0], [0.3, -0.2]])
    rel = []
    for _ in range(10000):
        r = s.sense(pos, np.zeros((2, 2)), np.zeros((0, 2)))
        assert list(r.r_obs) == [0, 1] and list(r.r_tgt) == [1, 0]
        rel.append([r.r_rel[0].real, r.r_rel[0].imag, r.r_rel[1].real, r.r_rel[1].imag])
    e = np.array(rel) - [0.3, -0.2, -0.3, 0.2]
    assert e.mean(axis=0) == pytest.approx([0, 0, 0, 0], abs=0.001)
    assert e.std(axis=0) == pytest.approx([0.02] * 4, rel=0.05)
    c = np.corrcoef(e.T)
    assert np.abs(c - np.eye(4)).max() < 0.05  # i->j and j->i are independent draws


def test_noise_does_not_depend_on_calling_frames():
    def run(call_frames: bool) -> list:
        w = World(WorldParams(), 4)
        out = []
        for k in range(30):
            if call_frames or k % 10 == 9:
                out.append(w.frames()) if k % 10 == 9 else w.frames()
            w.step({i: Command(i, w.tick, (0.3, 0.1)) for i in w.robot_ids})
        return out
    assert run(True) == run(False)


def _motion_vs_sense(mode: str) -> tuple[float, float]:
    """rms |dx(k-1 -> k) - v_sense(k) dt| and rms |dx(k -> k+1) - v_sense(k) dt| [m], noise off,
    10 robots walking randomly (collisions included) for 30 s."""
    w = World(WorldParams(sigma_velocity=0.0, velocity_sensor=mode), 3)
    rng = np.random.default_rng(5)
    cmd = {}
    pos, sensed = [], []
    for k in range(1800):
        if k % 60 == 0:
            a = rng.uniform(-np.pi, np.pi, 10)
            cmd = {i: (0.5 * np.cos(a[i]), 0.5 * np.sin(a[i])) for i in range(10)}
        frames = w.frames()
        pos.append(w.ground_truth()["positions"])
        sensed.append(np.array([f.v_sense for f in frames]))
        w.step({i: Command(i, w.tick, cmd[i]) for i in range(10)})
    dt = w.params.dt
    dx = np.diff(np.array(pos), axis=0)  # dx[k] = pos[k+1] - pos[k]
    v = np.array(sensed)

    def rms(e):
        return float(np.sqrt(np.mean(np.sum(e**2, axis=-1))))

    return rms(dx[:-1] - v[1:-1] * dt), rms(dx[1:] - v[1:-1] * dt)


def test_velocity_sensor_reads_the_velocity_that_moved_the_robot():
    """The paper's v_sense is the velocity that moved the robot over the last tick (Box2D
    integrates velocities first). pymunk's velocity after a step is the next step's: read
    there, odometry runs a tick ahead. Only the collision solver's position correction is left."""
    behind, ahead = _motion_vs_sense("moved")
    assert behind < 1e-4 < 3e-4 < ahead
    behind_post, ahead_post = _motion_vs_sense("post_step")
    assert ahead_post < 1e-4 < 3e-4 < behind_post  # the earlier reading, one tick ahead
