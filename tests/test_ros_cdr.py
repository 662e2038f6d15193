"""protocol/ros2.py's CDR equals rclpy's for every message type the port uses, and the RIHS01
type hashes the port puts in rmw_zenoh keys equal those rosidl computed when it built the
message packages (the Kilted wheels' and our dsa_msgs). Needs real ROS 2 (tests/ros_helpers)."""

from __future__ import annotations

import json
import math
from pathlib import Path

from dsa.protocol import ros2
from dsa.protocol.frames import ObjectKind, Sighting
from tests.ros_helpers import run_ros_python

RCLPY = r"""
import json, math
from rclpy.serialization import serialize_message
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Twist, Vector3, Pose, Point, Quaternion
from nav_msgs.msg import Odometry
from std_msgs.msg import Float32, Float64, Header
from rosgraph_msgs.msg import Clock
from dsa_msgs.msg import Observations, TagDetections, Packet, Telemetry
out = {}
out["geometry_msgs/msg/Twist"] = Twist(linear=Vector3(x=0.5, y=-0.25), angular=Vector3(z=0.1))
o = Odometry()
o.header = Header(stamp=Time(sec=12, nanosec=345000000), frame_id="odom")
o.child_frame_id = "robot_1/base_link"
o.pose.pose = Pose(position=Point(x=1.0, y=2.0), orientation=Quaternion(z=math.sin(0.15), w=math.cos(0.15)))
o.twist.twist = Twist(linear=Vector3(x=0.1, y=0.2), angular=Vector3(z=0.05))
out["nav_msgs/msg/Odometry"] = o
out["std_msgs/msg/Float32"] = Float32(data=0.75)
out["std_msgs/msg/Float64"] = Float64(data=1797400000.25)
out["rosgraph_msgs/msg/Clock"] = Clock(clock=Time(sec=5, nanosec=6))
h = Header(stamp=Time(sec=1, nanosec=500000000), frame_id="/robot_1")
out["dsa_msgs/msg/Observations"] = Observations(header=h, ids=[2, 3], kinds=[0, 1], x=[0.1, -0.2], y=[0.3, 0.4])
out["dsa_msgs/msg/TagDetections"] = TagDetections(
    header=Header(stamp=Time(sec=1, nanosec=500000000), frame_id="robot_1/cam0_tags"), ids=[7],
    poses=[Pose(position=Point(x=0.1, y=0.0, z=0.4), orientation=Quaternion(y=0.2, w=0.98))])
out["dsa_msgs/msg/Packet"] = Packet(src=1, dst=2, data=bytes(range(20)))
out["dsa_msgs/msg/Telemetry"] = Telemetry(
    header=h, robot_id=1, p_robot_x=0.5, p_robot_y=-1.5, sigma=0.25, converged=True, n_met=3,
    t_met_half=12.5, flops=1000, damping_ops=200, n_variables=10, n_factors=14, protocol_errors=1,
    garbage=2, state="walk")
print(json.dumps({k: serialize_message(v).hex() for k, v in out.items()}))
"""


def ours() -> dict[str, bytes]:
    return {
        ros2.TWIST: ros2.encode_twist(0.5, -0.25, 0.1),
        ros2.ODOMETRY: ros2.encode_odometry(ros2.Odom(12.345, 1.0, 2.0, 0.3, 0.1, 0.2, 0.05), "odom",
                                            "robot_1/base_link"),
        ros2.COMPASS: ros2.encode_compass(0.75),
        ros2.EPOCH: ros2.encode_epoch(1797400000.25),
        ros2.CLOCK: ros2.encode_clock(5_000_000_006),
        ros2.OBSERVATIONS: ros2.encode_observations(1.5, "/robot_1", [
            Sighting(ObjectKind.ROBOT, 2, (0.1, 0.3)), Sighting(ObjectKind.CARRIER, 3, (-0.2, 0.4))]),
        ros2.TAG_DETECTIONS: ros2.encode_tags(1.5, "robot_1/cam0_tags", [
            ros2.TagPose(7, (0.1, 0.0, 0.4), (0.0, 0.2, 0.0, 0.98))]),
        ros2.PACKET: ros2.encode_packet(1, 2, bytes(range(20))),
        ros2.TELEMETRY: ros2.encode_telemetry(ros2.TelemetryMsg(1.5, 1, (0.5, -1.5), 0.25, True, 3, 12.5, 1000, 200,
                                                                10, 14, 1, 2, "walk"), "/robot_1"),
    }


def test_cdr_equals_rclpy_serialize_message_for_every_port_type(ros):
    r = run_ros_python(RCLPY, ros)
    assert r.returncode == 0, r.stderr
    theirs = {k: bytes.fromhex(v) for k, v in json.loads(r.stdout).items()}
    mine = ours()
    assert set(theirs) == set(mine) == set(ros2.PORT_TYPES)
    for t in ros2.PORT_TYPES:
        # equal byte for byte except alignment padding, which CDR leaves unspecified (Fast CDR
        # leaves whatever was in its buffer, rosbags writes zeros): same length, every byte
        # that differs is a zero of ours, and rosbags re-encodes rclpy's bytes into ours
        assert len(mine[t]) == len(theirs[t]), t
        diff = [i for i, (a, b) in enumerate(zip(mine[t], theirs[t])) if a != b]
        assert all(mine[t][i] == 0 for i in diff) and len(diff) <= 3 * 8, (t, diff)
        assert ros2.serialize(ros2.deserialize(theirs[t], t), t) == mine[t], t
    assert len(mine[ros2.TWIST]) == 52
    # and rclpy's bytes decode with ours
    assert ros2.decode_compass(theirs[ros2.COMPASS]) == 0.75
    assert ros2.decode_packet(theirs[ros2.PACKET]) == (1, 2, bytes(range(20)))
    assert math.isclose(ros2.decode_odometry(theirs[ros2.ODOMETRY]).yaw, 0.3)


def test_rihs01_hashes_equal_those_rosidl_built(ros):
    found = {}
    for prefix in ros["AMENT_PREFIX_PATH"].split(":"):
        for t in ros2.PORT_TYPES:
            pkg, _, name = t.split("/")
            f = Path(prefix) / "share" / pkg / "msg" / f"{name}.json"
            if f.exists() and t not in found:
                hashes = {h["type_name"]: h["hash_string"] for h in json.loads(f.read_text())["type_hashes"]}
                found[t] = hashes[t]
    assert set(found) == set(ros2.PORT_TYPES), sorted(set(ros2.PORT_TYPES) - set(found))
    for t, h in found.items():
        assert ros2.type_hash(t) == h, t
    # the shell's rmw_zenoh keys carry exactly these
    assert ros2.topic_key(0, "/robot_1/cmd_vel", ros2.TWIST).endswith("/" + found[ros2.TWIST])
