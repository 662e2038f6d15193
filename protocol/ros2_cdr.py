"""ROS 2 messages as CDR bytes: the port's message types, our own messages' definitions, and
the encoders and decoders of every payload the DOTS port reads or writes.

Sans-IO: no zenoh or rclpy import (protocol/ros2.py, which re-exports this module, says who
uses it and why one set of message code serves both the ROS 2 node and the direct-Zenoh
shell; tests/test_ros_cdr.py checks the bytes equal rclpy's own).

1. Payloads: CDR with the 4-byte encapsulation header (00 01 00 00 = little-endian CDR),
   encoded and decoded by rosbags' typestore for ROS 2 Iron, never by hand. Our own messages
   (``dsa_msgs/msg/...``) are registered in the same typestore from their ``.msg`` text
   (:data:`MSG_DEFINITIONS`, the very text of deploy/ros2/dsa_msgs/msg/*.msg).

Rule: decoding is strict. A payload that is not exactly one valid message of the expected
type (bad encapsulation, truncated, more than 3 trailing bytes, non-finite numbers, arrays
of different lengths, ids out of range) raises :class:`Ros2Error`, a
:class:`protocol.wire.ProtocolError`, and nothing else: receivers count and drop it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cache, lru_cache
from typing import Any

import numpy as np
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from dsa.protocol.frames import ObjectKind, Sighting
from dsa.protocol.wire import MAX_ID, ProtocolError

TWIST = "geometry_msgs/msg/Twist"
ODOMETRY = "nav_msgs/msg/Odometry"
COMPASS = "std_msgs/msg/Float32"
"""DOTS's ``sensor/compass``: the heading [rad], 0 = the arena's +x axis (east), counter-clockwise."""
EPOCH = "std_msgs/msg/Float64"
"""The run's epoch [s since the UNIX epoch] on ``/dsa/<swarm>/epoch`` (latched)."""
CLOCK = "rosgraph_msgs/msg/Clock"
"""``/clock``: the emulator's simulated time, for nodes with ``use_sim_time``."""
OBSERVATIONS = "dsa_msgs/msg/Observations"
TAG_DETECTIONS = "dsa_msgs/msg/TagDetections"
PACKET = "dsa_msgs/msg/Packet"
TELEMETRY = "dsa_msgs/msg/Telemetry"
PORT_TYPES = (TWIST, ODOMETRY, COMPASS, EPOCH, CLOCK, OBSERVATIONS, TAG_DETECTIONS, PACKET, TELEMETRY)
"""Every message type the port reads or writes."""

CDR_LE = b"\x00\x01\x00\x00"
"""Encapsulation header we write: CDR, little-endian, no options."""
_ACCEPTED_HEADERS = (b"\x00\x01", b"\x00\x00")  # CDR_LE, CDR_BE (options bytes ignored)
_MAX_TRAILING = 3
"""Alignment padding a writer may leave after the last field."""

MSG_DEFINITIONS: dict[str, str] = {
    TAG_DETECTIONS: """\
# Fiducial tags one camera detected in one image (the layout of ros2_aruco's ArucoMarkers).
# header.stamp: image time; header.frame_id: the camera's optical frame (x right, y down, z forward).
std_msgs/Header header
uint32[] ids                  # tag id of each detection
geometry_msgs/Pose[] poses    # tag pose in the optical frame [m]; the tag's z axis points out of its face
""",
    PACKET: """\
# One radio packet of the DSA naive wire protocol, robot to robot.
uint16 src      # sending robot id
uint16 dst      # destination robot id
uint8[] data    # the wire-protocol payload (protocol/wire.py), unchanged
""",
    OBSERVATIONS: """\
# Relative positions of the robots and carriers a robot senses now (DSA relative position sensor).
# Positions are in the world-aligned (compass) axes, from the observer's centre, in metres.
# header.stamp: time of the sensing (synchronised clock); header.frame_id: the observer's namespace.
std_msgs/Header header
uint16[] ids        # tag id of each sighted object (robot id or carrier id)
uint8[] kinds       # 0 = robot, 1 = carrier
float64[] x         # [m; world-aligned]
float64[] y         # [m; world-aligned]
""",
    TELEMETRY: """\
# DSA firmware telemetry (diagnostic, emulator-only: read by metrics and views, never by robots).
std_msgs/Header header
uint16 robot_id
float64 p_robot_x   # own position estimate in the swarm frame [m]
float64 p_robot_y
float32 sigma       # isotropic sd of the current variable's belief [m]
bool converged      # proxy convergence flag
uint16 n_met        # unique robots ever observed
float64 t_met_half  # [s], NaN when not yet
uint64 flops
uint64 damping_ops
uint16 n_variables
uint16 n_factors
uint32 protocol_errors
uint32 garbage      # samples the shell counted and dropped
string state
""",
}


class Ros2Error(ProtocolError):
    """A payload, attachment, name or key expression is not valid ROS 2 over rmw_zenoh."""


# --- the typestore ----------------------------------------------------------------------


@lru_cache(maxsize=1)
def typestore():
    """rosbags' ROS 2 Iron typestore with our messages registered (one per process)."""
    ts = get_typestore(Stores.ROS2_IRON)
    for name, text in MSG_DEFINITIONS.items():
        ts.register(get_types_from_msg(text, name))
    return ts


def msg_class(msgtype: str) -> Any:
    try:
        return typestore().types[msgtype]
    except KeyError:
        raise Ros2Error(f"unknown message type {msgtype!r}") from None


@cache
def type_hash(msgtype: str) -> str:
    """The RIHS01 type hash of ``msgtype`` as rosbags computes it (``RIHS01_<64 hex>``)."""
    msg_class(msgtype)
    return typestore().hash_rihs01(msgtype)


def serialize(msg: Any, msgtype: str) -> bytes:
    """CDR with the little-endian encapsulation header (rosbags)."""
    try:
        return bytes(typestore().serialize_cdr(msg, msgtype))
    except Exception as exc:  # noqa: BLE001 -- rosbags raises several types
        raise Ros2Error(f"cannot encode {msgtype}: {exc}") from None


def deserialize(data: bytes, msgtype: str) -> Any:
    """Strict CDR decode of exactly one ``msgtype`` (see the module Rule)."""
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise Ros2Error(f"{msgtype}: payload must be bytes, not {type(data).__name__}")
    data = bytes(data)
    if len(data) < 4 or data[:2] not in _ACCEPTED_HEADERS:
        raise Ros2Error(f"{msgtype}: not CDR (encapsulation {data[:4].hex() or 'missing'})")
    ts = typestore()
    try:
        msg = ts.deserialize_cdr(data, msgtype)
        size = 4 + ts.get_msgdef(msgtype).getsize_cdr(0, msg, ts)
    except Exception as exc:  # noqa: BLE001 -- SerdeError, struct.error, ValueError, ...
        raise Ros2Error(f"{msgtype}: malformed CDR ({exc})") from None
    if not size <= len(data) <= size + _MAX_TRAILING:
        raise Ros2Error(f"{msgtype}: {len(data)} bytes, one message is {size}")
    return msg


# --- messages: our values <-> rosbags objects -------------------------------------------


def _time(t_s: float) -> Any:
    T = msg_class("builtin_interfaces/msg/Time")
    if not math.isfinite(t_s) or t_s < 0:
        raise Ros2Error(f"stamp {t_s!r} must be finite and >= 0")
    ns = round(float(t_s) * 1e9)  # a Python int whatever float type the stamp is
    return T(ns // 1_000_000_000, ns % 1_000_000_000)


def _header(t_s: float, frame_id: str) -> Any:
    return msg_class("std_msgs/msg/Header")(_time(t_s), frame_id)


def stamp_of(msg: Any) -> float:
    """header.stamp [s]."""
    st = msg.header.stamp
    return st.sec + st.nanosec * 1e-9


def _finite(*vals: float, what: str) -> None:
    for v in vals:
        if not math.isfinite(v):
            raise Ros2Error(f"{what}: non-finite number")


# Twist


def encode_twist(vx: float, vy: float, wz: float = 0.0) -> bytes:
    """geometry_msgs/Twist with linear (vx, vy, 0) [m/s] and angular (0, 0, wz) [rad/s]."""
    _finite(vx, vy, wz, what="twist")
    V = msg_class("geometry_msgs/msg/Vector3")
    return serialize(msg_class(TWIST)(V(float(vx), float(vy), 0.0), V(0.0, 0.0, float(wz))), TWIST)


def decode_twist(data: bytes) -> tuple[float, float, float]:
    """(linear.x, linear.y, angular.z) of a Twist; non-finite components are an error."""
    m = deserialize(data, TWIST)
    vals = (m.linear.x, m.linear.y, m.linear.z, m.angular.x, m.angular.y, m.angular.z)
    _finite(*vals, what="twist")
    return float(m.linear.x), float(m.linear.y), float(m.angular.z)


# Odometry


@dataclass(frozen=True, slots=True)
class Odom:
    """The part of nav_msgs/Odometry the shell uses."""

    stamp: float
    """header.stamp [s since the UNIX epoch]."""
    x: float
    y: float
    """pose.position [m; odom frame]."""
    yaw: float
    """Heading from pose.orientation [rad]."""
    vx: float
    vy: float
    """twist.linear [m/s; child_frame_id frame, normally the body]."""
    wz: float
    """twist.angular.z [rad/s]."""


def yaw_of_quaternion(x: float, y: float, z: float, w: float) -> float:
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def encode_odometry(o: Odom, frame_id: str = "odom", child_frame_id: str = "base_link") -> bytes:
    _finite(o.stamp, o.x, o.y, o.yaw, o.vx, o.vy, o.wz, what="odometry")
    ts = typestore().types
    P, Pt, Q = ts["geometry_msgs/msg/Pose"], ts["geometry_msgs/msg/Point"], ts["geometry_msgs/msg/Quaternion"]
    PC, TC = ts["geometry_msgs/msg/PoseWithCovariance"], ts["geometry_msgs/msg/TwistWithCovariance"]
    T, V = ts[TWIST], ts["geometry_msgs/msg/Vector3"]
    half = 0.5 * o.yaw
    pose = P(Pt(float(o.x), float(o.y), 0.0), Q(0.0, 0.0, math.sin(half), math.cos(half)))
    twist = T(V(float(o.vx), float(o.vy), 0.0), V(0.0, 0.0, float(o.wz)))
    msg = ts[ODOMETRY](_header(o.stamp, frame_id), child_frame_id,
                       PC(pose, np.zeros(36, dtype=np.float64)), TC(twist, np.zeros(36, dtype=np.float64)))
    return serialize(msg, ODOMETRY)


def decode_odometry(data: bytes) -> Odom:
    m = deserialize(data, ODOMETRY)
    p, q, tw = m.pose.pose.position, m.pose.pose.orientation, m.twist.twist
    _finite(p.x, p.y, q.x, q.y, q.z, q.w, tw.linear.x, tw.linear.y, tw.angular.z, what="odometry")
    if q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w < 1e-12:
        raise Ros2Error("odometry: zero quaternion")
    return Odom(stamp_of(m), float(p.x), float(p.y), yaw_of_quaternion(q.x, q.y, q.z, q.w),
                float(tw.linear.x), float(tw.linear.y), float(tw.angular.z))


# Observations


def encode_observations(stamp: float, frame_id: str, sightings: tuple[Sighting, ...] | list[Sighting]) -> bytes:
    n = len(sightings)
    ids = np.empty(n, dtype=np.uint16)
    kinds = np.empty(n, dtype=np.uint8)
    xs = np.empty(n, dtype=np.float64)
    ys = np.empty(n, dtype=np.float64)
    for i, s in enumerate(sightings):
        if not 0 <= s.id <= MAX_ID:
            raise Ros2Error(f"observation id {s.id} out of range 0..{MAX_ID}")
        _finite(*s.rel, what="observation")
        ids[i], kinds[i], xs[i], ys[i] = s.id, int(s.kind), s.rel[0], s.rel[1]
    return serialize(msg_class(OBSERVATIONS)(_header(stamp, frame_id), ids, kinds, xs, ys), OBSERVATIONS)


def decode_observations(data: bytes) -> tuple[float, tuple[Sighting, ...]]:
    """(stamp [s], sightings) of a dsa_msgs/Observations; ragged arrays or bad kinds are errors."""
    m = deserialize(data, OBSERVATIONS)
    n = len(m.ids)
    if not len(m.kinds) == len(m.x) == len(m.y) == n:
        raise Ros2Error(f"observations: arrays of lengths {n}, {len(m.kinds)}, {len(m.x)}, {len(m.y)}")
    if n and not (np.isfinite(m.x).all() and np.isfinite(m.y).all()):
        raise Ros2Error("observations: non-finite position")
    kinds = {int(k.value): k for k in ObjectKind}
    out = []
    for i, k, x, y in zip(m.ids.tolist(), m.kinds.tolist(), m.x.tolist(), m.y.tolist()):
        if k not in kinds:
            raise Ros2Error(f"observations: unknown kind {k}")
        out.append(Sighting(kinds[k], i, (x, y)))
    return stamp_of(m), tuple(out)


# Telemetry


@dataclass(frozen=True, slots=True)
class TelemetryMsg:
    """dsa_msgs/Telemetry: a shell's diagnostic report (emulator metrics, views)."""

    stamp: float
    robot_id: int
    p_robot: tuple[float, float]
    sigma: float
    converged: bool
    n_met: int
    t_met_half: float | None
    flops: int
    damping_ops: int
    n_variables: int
    n_factors: int
    protocol_errors: int
    garbage: int
    state: str


def encode_telemetry(t: TelemetryMsg, frame_id: str = "") -> bytes:
    M = msg_class(TELEMETRY)
    th = math.nan if t.t_met_half is None else float(t.t_met_half)
    clip16 = lambda v: min(max(int(v), 0), 0xFFFF)  # noqa: E731
    clip32 = lambda v: min(max(int(v), 0), 0xFFFF_FFFF)  # noqa: E731
    msg = M(_header(t.stamp, frame_id), clip16(t.robot_id), float(t.p_robot[0]), float(t.p_robot[1]),
            float(t.sigma), bool(t.converged), clip16(t.n_met), th, max(int(t.flops), 0),
            max(int(t.damping_ops), 0), clip16(t.n_variables), clip16(t.n_factors),
            clip32(t.protocol_errors), clip32(t.garbage), str(t.state))
    return serialize(msg, TELEMETRY)


def decode_telemetry(data: bytes) -> TelemetryMsg:
    m = deserialize(data, TELEMETRY)
    _finite(m.p_robot_x, m.p_robot_y, what="telemetry")
    th = None if math.isnan(m.t_met_half) else float(m.t_met_half)
    return TelemetryMsg(stamp_of(m), int(m.robot_id), (float(m.p_robot_x), float(m.p_robot_y)),
                        float(m.sigma), bool(m.converged), int(m.n_met), th, int(m.flops),
                        int(m.damping_ops), int(m.n_variables), int(m.n_factors),
                        int(m.protocol_errors), int(m.garbage), str(m.state))


# Compass and epoch (std_msgs)


def encode_compass(heading: float) -> bytes:
    """std_msgs/Float32: heading [rad], 0 = +x (east), counter-clockwise."""
    _finite(heading, what="compass")
    return serialize(msg_class(COMPASS)(float(heading)), COMPASS)


def decode_compass(data: bytes) -> float:
    """The heading [rad] wrapped to (-pi, pi]; non-finite is an error."""
    h = float(deserialize(data, COMPASS).data)
    _finite(h, what="compass")
    return math.atan2(math.sin(h), math.cos(h))


def encode_clock(t_ns: int) -> bytes:
    """rosgraph_msgs/Clock at ``t_ns`` [ns]."""
    if t_ns < 0:
        raise Ros2Error(f"clock {t_ns!r} must be >= 0")
    T = msg_class("builtin_interfaces/msg/Time")
    return serialize(msg_class(CLOCK)(T(int(t_ns) // 1_000_000_000, int(t_ns) % 1_000_000_000)), CLOCK)


def encode_epoch(epoch_s: float) -> bytes:
    if not math.isfinite(epoch_s) or epoch_s <= 0:
        raise Ros2Error(f"epoch {epoch_s!r} must be a positive UNIX time")
    return serialize(msg_class(EPOCH)(float(epoch_s)), EPOCH)


def decode_epoch(data: bytes) -> float:
    e = float(deserialize(data, EPOCH).data)
    if not math.isfinite(e) or e <= 0:
        raise Ros2Error(f"epoch {e!r} must be a positive UNIX time")
    return e


# Radio packets (dsa_msgs/Packet)


def encode_packet(src: int, dst: int, payload: bytes) -> bytes:
    for v in (src, dst):
        if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v <= MAX_ID:
            raise Ros2Error(f"packet robot id {v!r} out of range 0..{MAX_ID}")
    data = np.frombuffer(bytes(payload), dtype=np.uint8)
    return serialize(msg_class(PACKET)(src, dst, data), PACKET)


def decode_packet(data: bytes) -> tuple[int, int, bytes]:
    """(src, dst, wire payload) of a dsa_msgs/Packet."""
    m = deserialize(data, PACKET)
    if m.src > MAX_ID or m.dst > MAX_ID:
        raise Ros2Error(f"packet ids {m.src}, {m.dst} out of range 0..{MAX_ID}")
    return int(m.src), int(m.dst), bytes(m.data)


# Tag detections (dsa_msgs/TagDetections)


@dataclass(frozen=True, slots=True)
class TagPose:
    """One detected tag in a camera's optical frame (x right, y down, z forward)."""

    id: int
    position: tuple[float, float, float]
    """Tag centre [m; optical frame]."""
    orientation: tuple[float, float, float, float]
    """Tag orientation (x, y, z, w) in the optical frame; its z axis points out of the face."""


def encode_tags(stamp: float, frame_id: str, tags: tuple[TagPose, ...] | list[TagPose]) -> bytes:
    ts = typestore().types
    P, Pt, Q = ts["geometry_msgs/msg/Pose"], ts["geometry_msgs/msg/Point"], ts["geometry_msgs/msg/Quaternion"]
    ids = np.empty(len(tags), dtype=np.uint32)
    poses = []
    for i, t in enumerate(tags):
        if not 0 <= t.id < (1 << 32):
            raise Ros2Error(f"tag id {t.id} out of range")
        _finite(*t.position, *t.orientation, what="tag pose")
        ids[i] = t.id
        poses.append(P(Pt(*map(float, t.position)), Q(*map(float, t.orientation))))
    return serialize(ts[TAG_DETECTIONS](_header(stamp, frame_id), ids, poses), TAG_DETECTIONS)


def decode_tags(data: bytes) -> tuple[float, str, tuple[TagPose, ...]]:
    """(stamp [s], camera frame id, tags); ragged arrays, non-finite or zero quaternions are errors."""
    m = deserialize(data, TAG_DETECTIONS)
    if len(m.ids) != len(m.poses):
        raise Ros2Error(f"tags: {len(m.ids)} ids but {len(m.poses)} poses")
    out = []
    for i, p in zip(m.ids.tolist(), m.poses):
        pos = (p.position.x, p.position.y, p.position.z)
        q = (p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w)
        _finite(*pos, *q, what="tag pose")
        if sum(c * c for c in q) < 1e-12:
            raise Ros2Error("tags: zero quaternion")
        out.append(TagPose(int(i), pos, q))
    return stamp_of(m), str(m.header.frame_id), tuple(out)
