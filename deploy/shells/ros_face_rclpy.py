"""The ROS 2 face as a real ROS 2 node (rclpy): raw CDR through rclpy's publishers.

Every simulated robot's topics under its namespace, the radio counted on
``/dsa/<swarm>/radio/robot_<id>``, the epoch latched on ``/dsa/<swarm>/epoch`` and, with the
sim clock, the world's time on ``/clock`` (deploy/shells/ros_face.py rules 1 and 3). rclpy is
imported when the node is made, so the rest of the face runs without it.
"""

from __future__ import annotations

import threading

from dsa.protocol import dots_radio as dk
from dsa.protocol import ros2
from dsa.protocol.wire import ProtocolError
from dsa.world.dots_face import FaceLink


class RclpyTransport:
    """A real ROS 2 node, ``/dsa_world``: raw CDR (protocol/ros2.py) through rclpy's publishers.

    Needs rclpy, the standard message packages and dsa_msgs (deploy/ros2/dsa_msgs), importable
    in this process (docs/dots.md, "From a fresh DOTS robot to a running swarm").
    """

    expects_attachments = False

    def __init__(self, face: FaceLink) -> None:
        try:
            import rclpy
            from rclpy.executors import SingleThreadedExecutor
            from rclpy.qos import DurabilityPolicy, QoSProfile
            from rclpy.signals import SignalHandlerOptions

            types = ros_message_classes()
        except ImportError as exc:
            raise RuntimeError(f"the ROS 2 face needs rclpy and dsa_msgs ({exc}): install '.[ros]', build "
                               "deploy/ros2/dsa_msgs and source its environment (docs/dots.md), or use "
                               "--transport zenoh") from None
        self.face = face
        o = face.o
        self.rclpy = rclpy
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, args=[], signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node("dsa_world", context=self.ctx)
        n = self.node
        self._pubs = {}
        for rid in face.ids:
            ns = face.ns(rid)
            for channel, (topic, msgtype) in face.channels.items():
                self._pubs[(rid, channel)] = n.create_publisher(types[msgtype], ros2.topic_name(ns, topic), 10)
            n.create_subscription(types[ros2.TWIST], ros2.topic_name(ns, o.cmd_topic),
                                  lambda data, r=rid: face.on_cmd(r, data), 10, raw=True)
            n.create_subscription(types[ros2.TELEMETRY], ros2.topic_name(ns, o.telemetry_topic),
                                  lambda data, r=rid: face.on_tel(r, data), 10, raw=True)
            n.create_subscription(types[ros2.PACKET], dk.ros_radio_topic(face.swarm, rid), self._on_packet, 50,
                                  raw=True)
        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self._epoch = n.create_publisher(types[ros2.EPOCH], dk.ros_epoch_topic(face.swarm), latched)
        self._epoch.publish(ros2.encode_epoch(face.epoch_ns * 1e-9))
        self._clock = n.create_publisher(types[ros2.CLOCK], "/clock", 10) if face.sim_clock else None
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(n)
        self.thread = threading.Thread(target=self._spin, name="ros-face-spin", daemon=True)
        self.thread.start()

    def _spin(self) -> None:
        try:
            self.executor.spin()
        except Exception:  # noqa: BLE001 -- shutdown races end the spin
            pass

    def _on_packet(self, data: bytes) -> None:
        try:
            src, _, payload = ros2.decode_packet(data)
        except ProtocolError:
            self.face.on_radio_foreign()
            return
        self.face.on_radio(src, payload, len(data))

    def publish_clock(self, now_ns: int) -> None:
        if self._clock is not None:
            self._clock.publish(ros2.encode_clock(now_ns))

    def publish(self, rid: int, channel: str, payload: bytes) -> None:
        self._pubs[(rid, channel)].publish(payload)

    def close(self) -> None:
        try:
            self.executor.shutdown(timeout_sec=2.0)
            self.node.destroy_node()
        finally:
            if self.ctx.ok():
                self.rclpy.shutdown(context=self.ctx)
            self.thread.join(timeout=5.0)


def ros_message_classes() -> dict:
    """rclpy's message classes of every type the port uses (raises ImportError if missing)."""
    import importlib

    out = {}
    for t in ros2.PORT_TYPES:
        pkg, _, name = t.split("/")
        out[t] = getattr(importlib.import_module(f"{pkg}.msg"), name)
    return out
