"""agent/dots_core.DotsCore: frames from topics (heading from the compass, never the odom yaw), garbage
counted and dropped, radio addressing."""

from __future__ import annotations

import math

import pytest

from dsa.agent.dots_core import DotsCore, DotsError, DotsOptions
from dsa.protocol import ros2, wire
from dsa.protocol.frames import ObjectKind, Packet, Sighting

S = 1_000_000_000
T0 = 1_800_000_000 * S  # a UNIX time [ns]
EPOCH = T0 - 100 * S


def core(**kw) -> DotsCore:
    opts = DotsOptions(robot_id=0, robots=3, telemetry_hz=0, **kw)
    return DotsCore(opts, EPOCH)


def odom(vx=0.0, vy=0.0, yaw=0.0) -> bytes:
    return ros2.encode_odometry(ros2.Odom(T0 * 1e-9, 0.0, 0.0, yaw, vx, vy, 0.0))


def compass(h=0.0) -> bytes:
    return ros2.encode_compass(h)


def feed(c, now, vx=0.0, vy=0.0, heading=0.0, yaw=0.0):
    c.on_odom(odom(vx, vy, yaw), ATT, now)
    c.on_compass(compass(heading), ATT, now)


def obs(*sightings) -> bytes:
    return ros2.encode_observations(T0 * 1e-9, "/robot_0", sightings)


ATT = ros2.encode_attachment(ros2.Attachment(1, T0, bytes(16)))


def test_time_and_dt_from_the_clock():
    c = core()
    feed(c, T0)
    a = c.tick(T0)
    b = c.tick(T0 + S // 60)
    assert a.frame.t == pytest.approx(100.0) and a.frame.dt == pytest.approx(1 / 60)
    assert b.frame.t == pytest.approx(100.0 + 1 / 60) and b.frame.dt == pytest.approx(1 / 60)
    assert (a.frame.tick, b.frame.tick) == (0, 1)
    back = c.tick(T0)  # the clock stepped back: no step, counted
    assert back.frame is None and c.stats.garbage["clock"] == 1


def test_body_twist_is_rotated_by_the_compass_never_by_the_odom_yaw():
    c = core()
    # driving "forward" while the compass says +y; the encoder yaw (drifted to 1 rad) is ignored
    feed(c, T0, vx=1.0, heading=math.pi / 2, yaw=1.0)
    out = c.tick(T0)
    assert out.frame.v_sense == pytest.approx((0.0, 1.0), abs=1e-6)
    wx, wy = out.command.cmd_vel
    bx, by = out.cmd_vel
    assert (bx, by) == pytest.approx((wy, -wx), abs=1e-6)  # world -> body: rotate by -heading
    # the same robot with the encoder yaw anywhere else senses the same velocity
    for yaw in (-2.0, 0.0, 3.0):
        c2 = core()
        feed(c2, T0, vx=1.0, heading=math.pi / 2, yaw=yaw)
        assert c2.tick(T0).frame.v_sense == pytest.approx((0.0, 1.0), abs=1e-6)
    # compass_offset: the compass heading of the arena's +x axis is -offset
    c3 = core(compass_offset=-math.pi / 2)
    feed(c3, T0, vx=1.0, heading=math.pi / 2)
    assert c3.tick(T0).frame.v_sense == pytest.approx((1.0, 0.0), abs=1e-6)
    w = core(twist_frame="world")
    w.on_odom(odom(vx=1.0, yaw=math.pi / 2), ATT, T0)  # no compass needed in the world frame
    out = w.tick(T0)
    assert out.frame.v_sense == (1.0, 0.0) and out.cmd_vel == out.command.cmd_vel


def test_no_odom_stale_odom_and_stale_compass_stop_the_robot():
    warnings = []
    c = DotsCore(DotsOptions(robot_id=0, robots=3, telemetry_hz=0), EPOCH, warnings.append)
    out = c.tick(T0)
    assert out.cmd_vel == (0.0, 0.0) and out.frame.v_sense == (0.0, 0.0) and c.stats.stale_ticks == 1
    c.on_odom(odom(vx=0.3), ATT, T0)
    assert c.tick(T0 + S // 60).frame.v_sense == (0.0, 0.0)  # no compass yet
    c.on_compass(compass(0.0), ATT, T0)
    assert c.tick(T0 + 2 * S // 60).frame.v_sense == (0.3, 0.0)
    out = c.tick(T0 + 2 * S)  # odom and compass 2 s old
    assert out.cmd_vel == (0.0, 0.0) and out.frame.v_sense == (0.0, 0.0)
    c.on_odom(odom(vx=0.3), ATT, T0 + 3 * S)
    out = c.tick(T0 + 3 * S)  # odom back, compass still stale
    assert out.frame.v_sense == (0.0, 0.0)
    assert warnings == ["odom and compass stale: robot stopped until it comes back", "inputs are back",
                        "odom and compass stale: robot stopped until it comes back"]


def test_garbage_on_every_topic_is_counted_and_dropped():
    c = core()
    good = odom(vx=0.2)
    assert c.on_odom(good, ATT, T0)
    assert not c.on_odom(b"\x00\x01\x00\x00garbage", ATT, T0)
    assert not c.on_odom(ros2.encode_twist(1, 2), ATT, T0)       # wrong type
    assert not c.on_odom(good, b"not an attachment", T0)          # bad attachment
    assert c.on_odom(good, None, T0)                              # none: accepted, counted apart
    assert not c.on_observations(b"junk", ATT, T0)
    assert not c.on_compass(ros2.encode_twist(1, 2), ATT, T0)     # wrong type
    assert not c.on_compass(b"\x00\x01\x00\x00\x00\x00\xc0\x7f", ATT, T0)  # NaN heading
    assert not c.on_packet(b"junk", T0)                           # ROS 2 radio topic
    assert not c.on_radio("dsa/default/radio/0", b"x", T0)        # bad key
    assert not c.on_radio("dsa/default/radio/1/2", b"x", T0)      # not for us
    assert not c.on_radio("dsa/default/radio/0/0", b"x", T0)      # from ourselves
    assert not c.on_radio("dsa/other/radio/0/2", b"x", T0)        # another swarm
    assert c.stats.garbage == {"odom": 3, "observations": 1, "compass": 2, "radio": 5}
    assert c.stats.no_attachment == {"odom": 1}
    assert c.odom.vx == 0.2
    # a malformed payload on a valid key reaches the firmware, which counts and drops it
    assert c.on_radio("dsa/default/radio/0/2", b"\x07" * 20, T0)
    out = c.tick(T0)
    assert out.frame.rx[0].src == 2 and out.command.telemetry.protocol_errors == 1
    assert c.stats.total_garbage() == 11
    # a packet on the ROS 2 radio topic: src and dst from the message
    assert c.on_packet(ros2.encode_packet(2, 0, b"\x07" * 20), T0)
    assert not c.on_packet(ros2.encode_packet(2, 1, b"\x07" * 20), T0)  # not for us


def test_own_sightings_are_ignored_and_old_observations_expire():
    c = core()
    feed(c, T0)
    c.on_observations(obs(Sighting(ObjectKind.ROBOT, 0, (0.1, 0.0)), Sighting(ObjectKind.ROBOT, 1, (0.3, 0.0)),
                          Sighting(ObjectKind.CARRIER, 0, (0.2, 0.2))), ATT, T0)
    f = c.tick(T0).frame
    assert [(s.kind, s.id) for s in f.sightings] == [(ObjectKind.ROBOT, 1), (ObjectKind.CARRIER, 0)]
    assert c.tick(T0 + S // 2).frame.sightings == ()  # 0.5 s later: stale (obs_max_age 0.1 s)


def test_radio_only_to_robots_seen_or_heard_recently():
    c = core()
    feed(c, T0)
    sent = []
    now = T0
    for k in range(60):  # robot 1 in view for 1 s: the firmware requests from it
        now = T0 + k * S // 60
        feed(c, now)
        c.on_observations(obs(Sighting(ObjectKind.ROBOT, 1, (0.3, 0.0))), ATT, now)
        sent += c.tick(now).tx
    assert sent and all((p.src, p.dst) == (0, 1) for p in sent)
    assert wire.decode(sent[0].payload).dst == 1

    # robot 2 asks us something: heard now, so the answer goes out
    req = wire.encode(wire.GbpRequest(2, 0, 5, ()))
    c.on_radio("dsa/default/radio/0/2", req, now)
    out = c.tick(now + S // 60)
    assert Packet(0, 2, wire.encode(wire.GbpResponse(0, 2, 5, (), ()))) in out.tx

    # robot 2 asks again, but the packet is handled 2 s after we last heard it: not addressed
    c.on_radio("dsa/default/radio/0/2", req, now)
    before = c.stats.tx_unaddressed
    out = c.tick(now + 2 * S)
    assert not [p for p in out.tx if p.dst == 2] and c.stats.tx_unaddressed == before + 1


def test_telemetry_rate():
    c = DotsCore(DotsOptions(robot_id=0, robots=3, telemetry_hz=10), EPOCH)
    feed(c, T0)
    tels = [c.tick(T0 + k * S // 60).telemetry for k in range(60)]
    got = [t for t in tels if t is not None]
    assert 9 <= len(got) <= 11 and got[0].robot_id == 0 and got[0].stamp == pytest.approx(T0 * 1e-9)
    b = ros2.encode_telemetry(got[0])
    assert ros2.decode_telemetry(b).p_robot == got[0].p_robot


def test_bad_options_are_one_line_errors():
    with pytest.raises(DotsError):
        core(twist_frame="sideways")
    with pytest.raises(ValueError):
        DotsOptions(robot_id=0, firmware={"no_such_setting": 1}).firmware_params()


def test_the_core_runs_the_firmware_with_numpy_2_promotion():
    # float32 op python float stays float32 (NEP 50), the arithmetic dsa sim's firmware does;
    # on numpy 1.24-1.26 DotsCore switches the process to it (ensure_nep50)
    import numpy as np

    core()
    assert type(np.float32(1.5) * 0.1) is np.float32
    assert np.float32(0.1) + 0.2 == np.float32(np.float32(0.1) + np.float32(0.2))
