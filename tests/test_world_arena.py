"""Physics: commanded speed reached, stop, clamp, walls, collisions, placement."""

from __future__ import annotations

import numpy as np
import pymunk
import pytest

from dsa.protocol.errors import SettingsError
from dsa.protocol.frames import Command
from dsa.world.arena import Arena, BodyIO, place_robots
from dsa.world.core import World
from dsa.world.world_params import WorldParams


def drive(world: World, cmd: dict[int, tuple[float, float]], ticks: int) -> None:
    for _ in range(ticks):
        world.frames()
        world.step({i: Command(i, world.tick, v) for i, v in cmd.items()})


def one_robot(arena: float = 20.0) -> World:
    w = World(WorldParams(n_robots=1, arena=arena), 0)
    w.teleport([[-8.0, 0.0]])
    return w


@pytest.mark.parametrize("v", [(0.5, 0.0), (0.05, 0.0), (0.3, -0.4), (0.0, 1.0)])
def test_reaches_commanded_velocity(v):
    w = one_robot()
    drive(w, {0: v}, 60)  # 1 s: the controller's time constant is 0.1 s
    vel = w.ground_truth()["velocities"][0]
    assert vel == pytest.approx(v, rel=0.02, abs=1e-3)
    drive(w, {0: v}, 60)
    assert w.ground_truth()["velocities"][0] == pytest.approx(v, rel=1e-3, abs=1e-4)


def test_stops_when_commanded_zero():
    w = one_robot()
    drive(w, {0: (1.0, 0.0)}, 60)
    drive(w, {0: (0.0, 0.0)}, 30)  # friction 4.9 m/s^2 plus the controller: < 0.2 s from 1 m/s
    gt = w.ground_truth()
    assert np.abs(gt["velocities"][0]).max() < 1e-9
    x = gt["positions"][0, 0]
    drive(w, {0: (0.0, 0.0)}, 60)
    assert w.ground_truth()["positions"][0, 0] == x


def test_missing_command_keeps_last_cmd_vel():
    w = one_robot()
    drive(w, {0: (0.4, 0.0)}, 60)
    for _ in range(30):
        w.frames()
        w.step({})
    assert w.ground_truth()["velocities"][0] == pytest.approx((0.4, 0.0), rel=1e-3)


@pytest.mark.parametrize("v", [(2.0, 0.0), (3.0, 4.0), (1e200, -1e200), (float("inf"), 0.0), (float("nan"), 0.1)])
def test_speed_is_clamped_to_v_max(v):
    w = one_robot()
    drive(w, {0: v}, 90)
    speed = float(np.hypot(*w.ground_truth()["velocities"][0]))
    if np.isfinite(v).all():
        assert speed == pytest.approx(1.0, rel=1e-3)
        direction = np.array(v) / np.hypot(*v)
        assert w.ground_truth()["velocities"][0] / speed == pytest.approx(direction, abs=1e-6)
    else:
        assert speed == 0.0  # a non-finite command is treated as 0


def test_walls_contain_robots():
    p = WorldParams(n_robots=30, arena=3.0)
    w = World(p, 5)
    rng = np.random.default_rng(0)
    r = p.robot_radius
    lim = p.arena / 2 - r + 0.03  # a crowd pushing at full force presses in a little, never through
    for _leg in range(8):  # full speed in random directions, long enough to pile into walls
        v = rng.uniform(-1, 1, (p.n_robots, 2))
        v /= np.linalg.norm(v, axis=1, keepdims=True)
        drive(w, {i: tuple(v[i]) for i in range(p.n_robots)}, 90)
        pos = w.ground_truth()["positions"]
        assert np.abs(pos).max() <= lim


def test_robots_collide_and_do_not_overlap():
    p = WorldParams(n_robots=2, arena=6.0)
    w = World(p, 0)
    w.teleport([[-1.0, 0.0], [1.0, 0.0]])
    min_d = np.inf
    for _ in range(240):
        w.frames()
        w.step({0: Command(0, w.tick, (1.0, 0.0)), 1: Command(1, w.tick, (-1.0, 0.0))})
        pos = w.ground_truth()["positions"]
        min_d = min(min_d, float(np.hypot(*(pos[0] - pos[1]))))
    assert min_d >= p.robot_diameter - 0.02  # slop of a few mm, a little penetration at 1 m/s
    assert min_d < p.robot_diameter + 0.01  # they did meet


def test_placement_has_gaps_and_is_seeded():
    p = WorldParams(n_robots=150, arena=7.5)
    a = place_robots(p, np.random.default_rng(1))
    b = place_robots(p, np.random.default_rng(1))
    c = place_robots(p, np.random.default_rng(2))
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    d = np.hypot(*(a[:, None, :] - a[None, :, :]).transpose(2, 0, 1))
    np.fill_diagonal(d, np.inf)
    assert d.min() >= p.robot_diameter + p.placement_gap
    assert np.abs(a).max() <= p.arena / 2 - p.robot_radius - p.placement_gap


def test_placement_memory_does_not_grow_with_the_arena():
    """A dense grid of cells sized to the arena allocated 24 GiB for `--arena 93918657`
    (found by the CLI property test); the occupied cells alone are a few kB."""
    import tracemalloc

    tracemalloc.start()
    a = place_robots(WorldParams(n_robots=10, arena=9000.0), np.random.default_rng(1))
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert a.shape == (10, 2) and peak < 1_000_000
    with pytest.raises(SettingsError, match="arena"):
        WorldParams(arena=93918657.0)


def test_too_small_arena_is_one_line_settings_error():
    with pytest.raises(SettingsError) as e:
        World(WorldParams(n_robots=150, arena=2.0), 0)
    msg = str(e.value)
    assert "\n" not in msg
    assert msg.startswith("150 robots do not fit a 2 m arena: use --arena ")
    assert msg.endswith(" or more, or fewer --robots")
    suggested = float(msg.split("--arena ")[1].split()[0])
    World(WorldParams(n_robots=150, arena=suggested), 0)  # the suggestion works


def test_arena_batch_state_matches_bodies():
    p = WorldParams(n_robots=12, arena=5.0)
    a = Arena(p, np.random.default_rng(3))
    a.set_command(4, 0.5, 0.0)
    for _ in range(10):
        a.step()
    for i, b in enumerate(a.bodies):
        assert tuple(a.pos[i]) == tuple(b.position)
        assert tuple(a.vel[i]) == tuple(b.velocity)


def test_fast_body_io_matches_the_public_batch_api():
    """BodyIO's direct buffers (pymunk internals) give the numbers of pymunk.batch, bit for bit."""
    p = WorldParams(n_robots=12, arena=4.0)
    fast, public = Arena(p, np.random.default_rng(5)), Arena(p, np.random.default_rng(5))
    assert fast._io.fast
    public._io = BodyIO(public.space, public._force_native.reshape(-1), public._pv_native.reshape(-1),
                        use_internals=False)
    rng = np.random.default_rng(1)
    for k in range(240):  # 4 s with collisions in a crowded arena
        if k % 30 == 0:
            for i, (vx, vy) in enumerate(rng.uniform(-1.0, 1.0, size=(12, 2)).tolist()):
                fast.set_command(i, vx, vy)
                public.set_command(i, vx, vy)
        fast.step()
        public.step()
        assert np.array_equal(fast._pv, public._pv)
    for i, b in enumerate(fast.bodies):
        assert tuple(fast.pos[i]) == tuple(b.position)


def test_fast_body_io_refuses_a_changed_space():
    """BodyIO reads into a fixed numpy buffer: a body added behind its back is an error, not a
    silent overrun."""
    a = Arena(WorldParams(n_robots=3, arena=4.0), np.random.default_rng(0))
    extra = pymunk.Body(1.0, 1.0)
    a.space.add(extra, pymunk.Circle(extra, 0.1))
    with pytest.raises(RuntimeError, match="bodies were added"):
        a.step()


# --- the contact sense (TickFrame.contact) ------------------------------------------------


def _contacts(world: World, cmd: dict[int, tuple[float, float]], ticks: int) -> list[tuple[int, dict]]:
    """(tick, {robot: contact}) of every tick whose frames carry a contact."""
    out = []
    for _ in range(ticks):
        frames = world.frames()
        seen = {f.robot_id: f.contact for f in frames if f.contact is not None}
        if seen:
            out.append((world.tick, seen))
        world.step({i: Command(i, world.tick, v) for i, v in cmd.items()})
    return out


def test_contact_sense_gives_the_normal_once_when_two_robots_meet():
    """Head-on: both robots get the unit normal from the other towards themselves, in the one
    tick after the contact began, not while it lasts."""
    w = World(WorldParams(n_robots=2, arena=5.0), 0)
    w.teleport([[-0.5, 0.2], [0.5, 0.2]])
    got = _contacts(w, {0: (0.5, 0.0), 1: (-0.5, 0.0)}, 120)
    assert len(got) == 1
    tick, seen = got[0]
    assert seen[0] == pytest.approx((-1.0, 0.0), abs=1e-6)
    assert seen[1] == pytest.approx((1.0, 0.0), abs=1e-6)
    gap = np.diff(w.ground_truth()["positions"][:, 0])[0]
    assert gap == pytest.approx(0.25, abs=0.01)  # still pressed together: contact lasted, sensed once
    assert 50 < tick < 70  # 0.75 m to close at 1 m/s, after the drive's 0.1 s rise


def test_contact_sense_at_a_wall_and_a_glancing_angle():
    w = World(WorldParams(n_robots=1, arena=4.0), 0)
    w.teleport([[1.0, 0.0]])
    got = _contacts(w, {0: (0.4, 0.3)}, 180)  # into the +x wall at a slant
    assert len(got) == 1
    assert got[0][1][0] == pytest.approx((-1.0, 0.0), abs=1e-6)  # the wall's inward normal
    w = World(WorldParams(n_robots=2, arena=5.0), 0)
    w.teleport([[-0.5, 0.0], [0.5, 0.2]])  # off-centre: the normal is along the line of centres
    got = _contacts(w, {0: (0.5, 0.0), 1: (0.0, 0.0)}, 180)
    n0 = np.array(got[0][1][0])
    assert np.linalg.norm(n0) == pytest.approx(1.0)
    # from robot 1 (ahead, 0.2 m above) towards robot 0, at centre distance 0.25 m: (-0.15, -0.2) / 0.25
    assert n0 == pytest.approx((-0.6, -0.8), abs=2e-3)


def test_contact_frames_survive_the_zenoh_codec():
    from dsa.protocol.framecodec import decode_tick, encode_tick

    w = World(WorldParams(n_robots=2, arena=5.0), 0)
    w.teleport([[-0.5, 0.2], [0.5, 0.2]])
    for _ in range(120):
        frames = w.frames()
        for f in frames:
            assert decode_tick(encode_tick(f)) == f
        if any(f.contact is not None for f in frames):
            break
        w.step({0: Command(0, w.tick, (0.5, 0.0)), 1: Command(1, w.tick, (-0.5, 0.0))})
    else:
        raise AssertionError("no contact")


def test_authors_physics_preset_is_a_light_disk_without_floor_friction():
    """`--physics authors` (comparison only): 0.049 kg, no friction; the drive alone reaches the
    commanded velocity, and a robot commanded 0 slows exponentially instead of stopping dead."""
    from dsa.settings import make_settings, physics_name

    s = make_settings(physics="authors")
    assert (s.world.robot_mass, s.world.friction) == (0.049, 0.0)
    assert physics_name(s.world) == "authors" and physics_name(make_settings().world) == "paper"
    w = World(s.world.replace(n_robots=1, arena=20.0), 0)
    w.teleport([[-8.0, 0.0]])
    drive(w, {0: (0.5, 0.0)}, 120)
    assert w.ground_truth()["velocities"][0] == pytest.approx((0.5, 0.0), rel=1e-3, abs=1e-4)
    drive(w, {0: (0.0, 0.0)}, 12)  # 0.2 s = two time constants of the drive (k_velocity 10 /s)
    v = w.ground_truth()["velocities"][0, 0]
    assert 0.05 < v < 0.09  # 0.5 e^-2 = 0.068: no friction to stop it
