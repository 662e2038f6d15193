"""The tag node: camera tag detections -> the firmware's sensed objects (dsa_msgs/Observations).

    ros2 run dsa_dots tag_node --ros-args -r __ns:=/robot_3

Subscribes each camera's ``camN_tags`` (dsa_msgs/TagDetections, the layout of ros2_aruco's
ArucoMarkers) and ``sensor/compass``; at ``rate`` it merges the detections of the last
``max_age`` seconds from every camera into one dsa_msgs/Observations on
``dsa/observations``: body frame from the camera extrinsics, tag face to object centre,
rotated by the compass, cut at r_sense, tag id to robot or carrier id (protocol/tags.py,
whose docstring states the mapping). Malformed detections are counted and dropped.
"""

from __future__ import annotations

import sys
from collections import Counter

from dsa.protocol import ros2
from dsa.protocol import tags as tg

from .node_params import msg_classes, resolve_robot_id

PARAMETERS = {
    "robot_id": -1,
    "cameras": 4,              # cameras around the body, cam0 forward (protocol/tags.default_cameras)
    "camera_radius": 0.1,      # [m] from the body centre
    "carrier_base": 100,       # tag carrier_base + k is carrier k
    "rate": 30.0,              # observations published [Hz]
    "max_age": 0.1,            # detections older than this are not merged [s]
    "compass_offset": 0.0,
}


class TagNode:
    def __init__(self, node, types: dict) -> None:
        self.node = node
        self.log = node.get_logger()
        p = {k: node.declare_parameter(k, v).value for k, v in PARAMETERS.items()}
        self.id = resolve_robot_id(node.get_namespace(), int(p["robot_id"]))
        if int(p["cameras"]) < 1 or not float(p["rate"]) > 0:
            raise ValueError("cameras must be >= 1 and rate > 0")
        self.params = tg.TagParams(cameras=tg.default_cameras(int(p["cameras"]), float(p["camera_radius"])),
                                   carrier_base=int(p["carrier_base"]))
        self.max_age_ns = int(float(p["max_age"]) * 1e9)
        self.offset = float(p["compass_offset"])
        self.heading: float | None = None
        self.latest: dict[str, tuple[int, float, tuple]] = {}
        """camera -> (arrival [ns], image stamp [s], tags)."""
        self.garbage: Counter = Counter()
        self.published = 0
        self.done = None
        for cam in self.params.cameras:
            node.create_subscription(types[ros2.TAG_DETECTIONS], cam.name,
                                     lambda d, c=cam: self._on_tags(c, d), 10, raw=True)
        node.create_subscription(types[ros2.COMPASS], "sensor/compass", self._on_compass, 10, raw=True)
        self.pub = node.create_publisher(types[ros2.OBSERVATIONS], "dsa/observations", 10)
        self._warned = False
        node.create_timer(1.0 / float(p["rate"]), self._publish)

    def now_ns(self) -> int:
        return self.node.get_clock().now().nanoseconds

    def _on_compass(self, data: bytes) -> None:
        try:
            self.heading = ros2.decode_compass(data) + self.offset
        except ros2.Ros2Error:
            self.garbage["compass"] += 1

    def _on_tags(self, cam: tg.Camera, data: bytes) -> None:
        try:
            stamp, _, tags = ros2.decode_tags(data)
        except ros2.Ros2Error:
            self.garbage[cam.name] += 1
            return
        self.latest[cam.name] = (self.now_ns(), stamp, tags)

    def _publish(self) -> None:
        if self.heading is None:
            return
        now = self.now_ns()
        fresh = [(name, stamp, tags) for name, (t, stamp, tags) in self.latest.items() if now - t <= self.max_age_ns]
        detections = []
        for name, _, tags in fresh:
            cam = self.params.camera(name)
            assert cam is not None  # latest is keyed by the names of our cameras
            detections.append((cam, tags))
        sightings = tg.sightings_from_tags(self.params, self.id, self.heading, detections)
        # stamped with the time of sensing: the newest image that saw something (else now)
        stamps = [stamp for _, stamp, tags in fresh if tags]
        stamp = max(stamps) if stamps else now * 1e-9
        self.pub.publish(ros2.encode_observations(stamp, self.node.get_namespace(), sightings))
        self.published += 1

    def stats(self) -> dict:
        return {"observations": self.published, "garbage": dict(self.garbage)}


def make(node) -> TagNode:
    return TagNode(node, msg_classes())


def main(argv: list[str] | None = None) -> int:
    from .runner import run_nodes

    return run_nodes(argv, {"dsa_tags": make})


if __name__ == "__main__":
    sys.exit(main())
