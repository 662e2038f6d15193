"""The firmware node: agent/firmware.py's unchanged Firmware behind rclpy.

    ros2 run dsa_dots firmware_node --ros-args -r __ns:=/robot_3 -p robots:=5

It is agent/dots_core.DotsCore with rclpy as its transport: subscriptions deliver the raw CDR of
``odom``, ``sensor/compass``, ``dsa/observations`` and the radio inbox, which the core decodes
(protocol/ros2.py); a timer at ``rate`` steps the firmware and publishes ``cmd_vel`` (body
frame), ``dsa/telemetry`` and the radio packets (dsa_msgs/Packet on
``/dsa/<swarm>/radio/robot_<dst>``) as raw CDR. So it runs under whatever rmw the robot uses
(rmw_zenoh, or DDS with zenoh-bridge-ros2dds) and is in ``ros2 node list``.

The behaviour is a plugin picked by name (parameter and launch argument ``behaviour``: rw, sf,
ke or any installed distribution's, `dsa plugins`; docs/plugins.md): it is loaded at start, so
an unknown name is exit 2 and one that does not import exit 1, each with one line. A plugin
that fails while running (raises, a non-finite or over-speed velocity, or a control tick
longer than ``plugin_timeout`` seconds) is one error line naming it, a zero cmd_vel, exit 1.

Start-up, in order: the robot id (parameter ``robot_id``, else the namespace's digits; a
mismatch is an error), the epoch (parameter ``epoch``, else the arena's latched
``/dsa/<swarm>/epoch`` within ``epoch_timeout``, else UTC midnight with a warning), then odom
and compass within ``odom_timeout`` or exit 1 with one line. Exit codes: 0 (done, or
SIGINT/SIGTERM: a zero cmd_vel is published first), 1 (an input never came, or a plugin
failed), 2 (bad setting).
"""

from __future__ import annotations

import sys
import time

from dsa.agent.behaviours import BEHAVIOURS
from dsa.agent.dots_core import DotsCore, DotsOptions, choose_epoch, no_input_message
from dsa.protocol import dots_radio as dk
from dsa.protocol import ros2
from dsa.protocol.errors import PluginError

from .node_params import msg_classes, parse_settings, resolve_robot_id

PARAMETERS = {
    "robot_id": -1,            # -1: from the namespace (/robot_<id>)
    "robots": 10,              # swarm size (proxy convergence counts more than half of it)
    "seed": 1,
    "behaviour": "rw",         # a behaviour plugin by name: rw, sf, ke or an installed one's (`dsa plugins`)
    "firmware": "",            # further FirmwareParams, "name=value,name=value"
    "plugin_timeout": 1.0,     # [s] a control tick longer than this stops the node (the plugin named); 0: never
    "swarm": "default",
    "rate": 60.0,              # control rate [Hz]
    "twist_frame": "body",
    "compass_offset": 0.0,     # [rad] added to the compass so that 0 is the arena's +x axis
    "telemetry_hz": 10.0,
    "odom_timeout": 10.0,
    "odom_stale": 0.5,
    "obs_max_age": 0.1,
    "radio_window": 1.0,
    "epoch": 0.0,              # [UNIX s]; 0: the arena's /dsa/<swarm>/epoch
    "epoch_timeout": 5.0,
    "duration": 0.0,           # [s]; 0: until stopped
}


class FirmwareNode:
    """The node and its DotsCore; built by :func:`make`, driven by an executor."""

    def __init__(self, node, types: dict) -> None:
        self.node = node
        self.types = types
        self.log = node.get_logger()
        p = {k: node.declare_parameter(k, v).value for k, v in PARAMETERS.items()}
        self.p = p
        ns = node.get_namespace()
        rid = resolve_robot_id(ns, int(p["robot_id"]))
        further = parse_settings(str(p["firmware"]))
        if "behaviour" in further:
            raise ValueError(f"firmware:={p['firmware']!r} names a behaviour: give it as behaviour:=NAME instead")
        self.opts = DotsOptions(
            robot_id=rid, robots=int(p["robots"]), seed=int(p["seed"]), behaviour=str(p["behaviour"]),
            firmware=further, namespace=ns, swarm=str(p["swarm"]), rate=float(p["rate"]),
            twist_frame=str(p["twist_frame"]), compass_offset=float(p["compass_offset"]),
            telemetry_hz=float(p["telemetry_hz"]), odom_timeout=float(p["odom_timeout"]),
            odom_stale=float(p["odom_stale"]), obs_max_age=float(p["obs_max_age"]),
            radio_window=float(p["radio_window"]), epoch=float(p["epoch"]) or None,
            duration=float(p["duration"]) or None)
        self.opts.firmware_params()  # unknown settings: ValueError now, not later
        BEHAVIOURS.load(self.opts.behaviour)  # the plugin: an unknown name is a ValueError, a failed import a PluginError
        self.plugin_timeout = float(p["plugin_timeout"])
        dk.ros_radio_topic(self.opts.swarm, rid)
        self.id = rid
        self.core: DotsCore | None = None
        self.epoch_s: float | None = None
        self.done: int | None = None
        """Exit code once the node should stop."""
        self._pending: list[tuple[str, bytes, int]] = []
        self._radio_pubs: dict[int, object] = {}
        T = types
        o = self.opts
        node.create_subscription(T[ros2.ODOMETRY], o.odom_topic, lambda d: self._input("odom", d), 10, raw=True)
        node.create_subscription(T[ros2.COMPASS], o.compass_topic, lambda d: self._input("compass", d), 10, raw=True)
        node.create_subscription(T[ros2.OBSERVATIONS], o.obs_topic, lambda d: self._input("obs", d), 10, raw=True)
        node.create_subscription(T[ros2.PACKET], dk.ros_radio_topic(o.swarm, rid), lambda d: self._input("radio", d),
                                 50, raw=True)
        from rclpy.qos import DurabilityPolicy, QoSProfile

        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        node.create_subscription(T[ros2.EPOCH], dk.ros_epoch_topic(o.swarm), self._on_epoch, latched, raw=True)
        self.cmd_pub = node.create_publisher(T[ros2.TWIST], o.cmd_topic, 10)
        self.tel_pub = node.create_publisher(T[ros2.TELEMETRY], o.telemetry_topic, 10)
        for dst in range(o.robots):  # made now so DDS discovery is done when the first packet goes
            self._radio_pub(dst)
        self.t_start = time.monotonic()
        self.t_inputs: float | None = None
        # The control timer runs on the steady clock: with use_sim_time it still fires before
        # /clock starts (so a missing input is still reported), and a tick in which simulated
        # time did not move is skipped by the core.
        from rclpy.clock import Clock, ClockType

        self.timer = node.create_timer(1.0 / o.rate, self._tick, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def now_ns(self) -> int:
        return self.node.get_clock().now().nanoseconds

    def _radio_pub(self, dst: int):
        pub = self._radio_pubs.get(dst)
        if pub is None and dst != self.id:
            pub = self.node.create_publisher(self.types[ros2.PACKET], dk.ros_radio_topic(self.opts.swarm, dst), 50)
            self._radio_pubs[dst] = pub
        return pub

    # --- inputs -------------------------------------------------------------------------------

    def _on_epoch(self, data: bytes) -> None:
        try:
            e = ros2.decode_epoch(data)
        except ros2.Ros2Error:
            self.log.warning("malformed epoch message ignored")
            return
        if self.core is None:
            self.epoch_s = e
        elif abs(e * 1e9 - self.core.epoch_ns) > 1e6:
            self.log.warning(f"the arena's epoch {e:.3f} differs from ours {self.core.epoch_ns / 1e9:.3f}: "
                             "timesteps will not line up")

    def _input(self, kind: str, data: bytes) -> None:
        now = self.now_ns()
        if self.core is None:
            if len(self._pending) < 1000:
                self._pending.append((kind, data, now))
            return
        self._dispatch(kind, data, now)

    def _dispatch(self, kind: str, data: bytes, now: int) -> None:
        c = self.core
        assert c is not None  # called once the core exists (_input, _start_core)
        if kind == "odom":
            c.on_odom(data, None, now)
        elif kind == "compass":
            c.on_compass(data, None, now)
        elif kind == "obs":
            c.on_observations(data, None, now)
        else:
            c.on_packet(data, now)

    # --- the control tick ---------------------------------------------------------------------

    def _start_core(self) -> bool:
        o = self.opts
        waited = time.monotonic() - self.t_start
        if self.now_ns() <= 0:  # use_sim_time and no /clock yet
            if waited > float(self.p["epoch_timeout"]) + o.odom_timeout:
                self.log.error(f"no /clock within {waited:.0f} s but use_sim_time is set: start the emulator's "
                               "face (dsa dots world) or set use_sim_time:=false")
                self.done = 1
            return False
        if o.epoch is None and self.epoch_s is None and waited < float(self.p["epoch_timeout"]):
            return False
        replies = {}
        if o.epoch is None and self.epoch_s is not None:
            replies = {dk.ros_epoch_topic(o.swarm): dk.TimeReply(self.now_ns(), round(self.epoch_s * 1e9))}
        epoch_ns, source = choose_epoch(replies, o.epoch, self.now_ns())
        if source.startswith("UTC"):
            self.log.warning(f"no epoch on {dk.ros_epoch_topic(o.swarm)} within {self.p['epoch_timeout']:g} s: "
                             f"epoch = {source}")
        else:
            self.log.info(f"epoch {epoch_ns / 1e9:.3f} from {source}")
        self.core = DotsCore(o, epoch_ns, self.log.warning, attachments=False)
        for kind, data, now in self._pending:
            self._dispatch(kind, data, now)
        self._pending.clear()
        self.t_core = time.monotonic()
        return True

    def _tick(self) -> None:
        if self.done is not None:
            return
        if self.core is None and not self._start_core():
            return
        o = self.opts
        c = self.core
        assert c is not None  # _start_core made it
        mono = time.monotonic()
        if self.t_inputs is None:
            stale = c.stale_inputs(self.now_ns())
            if stale:
                if mono - self.t_core > o.odom_timeout:
                    where = {"odom": self.node.resolve_topic_name(o.odom_topic),
                             "compass": self.node.resolve_topic_name(o.compass_topic)}
                    self.log.error(no_input_message(c, [(m, where[m]) for m in stale],
                                                    f"check robot_name (namespace {o.ns}), ROS_DOMAIN_ID and the "
                                                    "robot's drivers"))
                    self.done = 1
                return
            self.t_inputs = mono
            self.log.info(f"running at {o.rate:g} Hz as robot {self.id}, swarm {o.swarm!r}")
        if o.duration is not None and mono - self.t_inputs >= o.duration:
            self.done = 0
            return
        try:
            out = c.tick(self.now_ns())
            took = time.monotonic() - mono
            if self.plugin_timeout > 0 and took > self.plugin_timeout and out.frame is not None:
                raise PluginError(BEHAVIOURS.label(o.behaviour), f"took {took:.3g} s, longer than the "
                                  f"{self.plugin_timeout:g} s step budget (plugin_timeout)", self.id, out.frame.tick)
        except PluginError as exc:  # the robot stops (stop_robot), the node exits 1 with this one line
            self.log.error(str(exc))
            self.done = 1
            return
        if out.frame is None:
            return
        self.cmd_pub.publish(ros2.encode_twist(*out.cmd_vel))
        for pkt in out.tx:
            pub = self._radio_pub(pkt.dst)
            if pub is not None:
                pub.publish(ros2.encode_packet(pkt.src, pkt.dst, pkt.payload))
        if out.telemetry is not None:
            self.tel_pub.publish(ros2.encode_telemetry(out.telemetry, o.ns))

    def stop_robot(self) -> None:
        """A zero cmd_vel: the robot stands still when the node goes."""
        try:
            self.cmd_pub.publish(ros2.encode_twist(0.0, 0.0))
        except Exception:  # noqa: BLE001 -- the context may already be gone
            pass

    def stats(self) -> dict:
        return {} if self.core is None else self.core.stats.as_dict()


def make(node) -> FirmwareNode:
    return FirmwareNode(node, msg_classes())


def main(argv: list[str] | None = None) -> int:
    from .runner import run_nodes

    return run_nodes(argv, {"dsa_firmware": make})


if __name__ == "__main__":
    sys.exit(main())
