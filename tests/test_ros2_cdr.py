"""protocol/ros2.py payloads: CDR round trips against rosbags, golden bytes, strict decoding."""

from __future__ import annotations

import math
import struct
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from rosbags.typesys import Stores, get_typestore

from dsa.protocol import ros2
from dsa.protocol.frames import ObjectKind, Sighting
from dsa.protocol.ros2 import Ros2Error
from dsa.protocol.wire import ProtocolError

FIXTURES = Path(__file__).parent / "fixtures"
finite = st.floats(-1e6, 1e6, allow_nan=False)


def golden() -> dict[str, bytes]:
    out = {}
    for line in (FIXTURES / "ros2_golden.hex").read_text().splitlines():
        if line and not line.startswith("#"):
            name, hexs = line.split()
            out[name] = bytes.fromhex(hexs)
    return out


# --- Twist -----------------------------------------------------------------------------------


def test_twist_is_52_bytes_with_the_cdr_le_header():
    b = ros2.encode_twist(0.5, -0.25, 0.1)
    assert len(b) == 52 and b[:4] == b"\x00\x01\x00\x00"
    assert b == b"\x00\x01\x00\x00" + struct.pack("<6d", 0.5, -0.25, 0.0, 0.0, 0.0, 0.1)
    assert b == golden()["twist_0.5_-0.25_0.1"]


def test_twist_matches_a_fresh_rosbags_typestore():
    ts = get_typestore(Stores.ROS2_IRON)  # independent of ours (no custom types registered)
    T, V = ts.types["geometry_msgs/msg/Twist"], ts.types["geometry_msgs/msg/Vector3"]
    ref = bytes(ts.serialize_cdr(T(V(1.5, -2.0, 0.0), V(0.0, 0.0, 0.25)), "geometry_msgs/msg/Twist"))
    assert ros2.encode_twist(1.5, -2.0, 0.25) == ref
    m = ts.deserialize_cdr(ros2.encode_twist(1.5, -2.0, 0.25), "geometry_msgs/msg/Twist")
    assert (m.linear.x, m.linear.y, m.angular.z) == (1.5, -2.0, 0.25)


@given(finite, finite, finite)
@settings(max_examples=50, deadline=None)
def test_twist_round_trip(vx, vy, wz):
    assert ros2.decode_twist(ros2.encode_twist(vx, vy, wz)) == (vx, vy, wz)


def test_twist_type_hash_is_rosidl_s():
    # The hash rmw_zenoh publishes geometry_msgs/Twist under on Iron and later.
    assert ros2.type_hash(ros2.TWIST) == \
        "RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a"


# --- Odometry --------------------------------------------------------------------------------


def test_odometry_round_trip_against_rosbags():
    o = ros2.Odom(1234.5, 0.25, -1.0, 0.75, 0.3, -0.1, 0.2)
    b = ros2.encode_odometry(o, "odom", "robot_3/base_link")
    assert b[:4] == ros2.CDR_LE
    ts = get_typestore(Stores.ROS2_IRON)
    m = ts.deserialize_cdr(b, ros2.ODOMETRY)
    assert m.child_frame_id == "robot_3/base_link" and m.header.frame_id == "odom"
    assert (m.header.stamp.sec, m.header.stamp.nanosec) == (1234, 500_000_000)
    assert (m.twist.twist.linear.x, m.twist.twist.linear.y) == (0.3, -0.1)
    assert bytes(ts.serialize_cdr(m, ros2.ODOMETRY)) == b
    back = ros2.decode_odometry(b)
    assert back.x == 0.25 and back.y == -1.0 and back.vx == 0.3 and back.vy == -0.1
    assert math.isclose(back.yaw, 0.75, abs_tol=1e-12) and math.isclose(back.stamp, 1234.5)


def test_odometry_written_by_rosbags_decodes():
    ts = get_typestore(Stores.ROS2_IRON)
    t = ts.types
    H, Tm = t["std_msgs/msg/Header"], t["builtin_interfaces/msg/Time"]
    P, Pt, Q = t["geometry_msgs/msg/Pose"], t["geometry_msgs/msg/Point"], t["geometry_msgs/msg/Quaternion"]
    PC, TC = t["geometry_msgs/msg/PoseWithCovariance"], t["geometry_msgs/msg/TwistWithCovariance"]
    T, V = t["geometry_msgs/msg/Twist"], t["geometry_msgs/msg/Vector3"]
    yaw = -2.0
    m = t[ros2.ODOMETRY](H(Tm(7, 5), "odom"), "base_link",
                         PC(P(Pt(1.0, 2.0, 0.0), Q(0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))), np.eye(6).ravel()),
                         TC(T(V(0.1, 0.2, 0.0), V(0.0, 0.0, 0.0)), np.zeros(36)))
    o = ros2.decode_odometry(bytes(ts.serialize_cdr(m, ros2.ODOMETRY)))
    assert math.isclose(o.yaw, yaw) and (o.vx, o.vy) == (0.1, 0.2) and o.stamp == 7 + 5e-9


# --- Observations and telemetry ----------------------------------------------------------------


def test_observations_round_trip():
    s = (Sighting(ObjectKind.ROBOT, 4, (0.3, -0.2)), Sighting(ObjectKind.CARRIER, 1, (-0.1, 0.05)))
    b = ros2.encode_observations(99.25, "/robot_2", s)
    stamp, back = ros2.decode_observations(b)
    assert stamp == 99.25 and back == s
    m = ros2.typestore().deserialize_cdr(b, ros2.OBSERVATIONS)
    assert m.header.frame_id == "/robot_2" and m.ids.tolist() == [4, 1] and m.kinds.tolist() == [0, 1]
    assert ros2.decode_observations(ros2.encode_observations(1.0, "", ()))[1] == ()


def test_observation_message_is_registered_from_its_msg_definition():
    from rosbags.typesys import get_types_from_msg

    ts = get_typestore(Stores.ROS2_IRON)
    ts.register(get_types_from_msg(ros2.MSG_DEFINITIONS[ros2.OBSERVATIONS], ros2.OBSERVATIONS))
    s = (Sighting(ObjectKind.ROBOT, 7, (0.5, 0.5)),)
    b = ros2.encode_observations(3.0, "/r", s)
    m = ts.deserialize_cdr(b, ros2.OBSERVATIONS)
    assert bytes(ts.serialize_cdr(m, ros2.OBSERVATIONS)) == b
    assert ts.hash_rihs01(ros2.OBSERVATIONS) == ros2.type_hash(ros2.OBSERVATIONS)


def test_telemetry_round_trip():
    t = ros2.TelemetryMsg(12.5, 3, (0.1, -0.2), 0.5, True, 4, 6.5, 1000, 200, 10, 12, 1, 2, "walk")
    assert ros2.decode_telemetry(ros2.encode_telemetry(t, "/robot_3")) == t
    t2 = ros2.TelemetryMsg(1.0, 0, (0.0, 0.0), 1.0, False, 0, None, 0, 0, 1, 0, 0, 0, "")
    assert ros2.decode_telemetry(ros2.encode_telemetry(t2)) == t2


# --- strict decoding -------------------------------------------------------------------------


def _obs_raw(ids, kinds, xs, ys) -> bytes:
    M = ros2.msg_class(ros2.OBSERVATIONS)
    H, T = ros2.msg_class("std_msgs/msg/Header"), ros2.msg_class("builtin_interfaces/msg/Time")
    m = M(H(T(1, 0), ""), np.array(ids, dtype=np.uint16), np.array(kinds, dtype=np.uint8),
          np.array(xs, dtype=np.float64), np.array(ys, dtype=np.float64))
    return ros2.serialize(m, ros2.OBSERVATIONS)


@pytest.mark.parametrize("bad", [
    b"", b"\x00\x01", b"\x00\x01\x00\x00", b"\x00\x07\x00\x00" + bytes(48),  # no / XCDR2 header
    ros2.encode_twist(1, 2)[:-1],                                             # truncated
    ros2.encode_twist(1, 2) + bytes(4),                                        # trailing
    b"\x00\x01\x00\x00" + struct.pack("<6d", math.nan, 0, 0, 0, 0, 0),        # NaN
    b"\x00\x01\x00\x00" + struct.pack("<6d", 0, 0, 0, math.inf, 0, 0),
])
def test_twist_garbage_raises_protocol_error(bad):
    with pytest.raises(ProtocolError):
        ros2.decode_twist(bad)


def test_up_to_three_padding_bytes_are_tolerated():
    b = ros2.encode_twist(1, 2)
    assert ros2.decode_twist(b + bytes(3)) == (1.0, 2.0, 0.0)


@pytest.mark.parametrize("raw", [
    _obs_raw([1, 2], [0], [0.1, 0.2], [0.1, 0.2]),      # ragged
    _obs_raw([1], [0], [0.1], []),
    _obs_raw([1], [2], [0.1], [0.1]),                   # unknown kind
    _obs_raw([1], [0], [math.nan], [0.1]),              # NaN
])
def test_observation_garbage_raises(raw):
    with pytest.raises(Ros2Error):
        ros2.decode_observations(raw)


def test_wrong_type_and_random_bytes_raise():
    rng = np.random.default_rng(0)
    odom = ros2.encode_odometry(ros2.Odom(1.0, 0, 0, 0, 0, 0, 0))
    with pytest.raises(ProtocolError):
        ros2.decode_odometry(ros2.encode_twist(1, 2))
    with pytest.raises(ProtocolError):
        ros2.decode_observations(odom)
    for _ in range(300):
        n = int(rng.integers(0, 200))
        junk = b"\x00\x01\x00\x00" + rng.bytes(n)
        for dec in (ros2.decode_odometry, ros2.decode_observations, ros2.decode_telemetry, ros2.decode_twist):
            try:
                dec(junk)
            except ProtocolError:
                pass


def test_encode_refuses_bad_values():
    with pytest.raises(Ros2Error):
        ros2.encode_twist(math.nan, 0)
    with pytest.raises(Ros2Error):
        ros2.encode_observations(1.0, "", [Sighting(ObjectKind.ROBOT, 70000, (0, 0))])
    with pytest.raises(Ros2Error):
        ros2.encode_odometry(ros2.Odom(-1.0, 0, 0, 0, 0, 0, 0))
