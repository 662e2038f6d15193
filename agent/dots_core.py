"""The DOTS port's core: the unchanged Firmware on a real robot, everything but the transport.

:class:`DotsCore` turns a robot's ROS 2 inputs (CDR bytes, protocol/ros2.py) and the naive radio
bytes into TickFrames at a fixed control rate, steps the firmware and returns what to publish.
Both the ROS 2 node (deploy/ros2/dsa_dots) and the direct-Zenoh shell
(deploy/shells/dots_zenoh.py) drive it with the same bytes, so there is one firmware and one
set of message code. Time is an argument (``now_ns``): the shells own the clocks.

Rules:
1. The firmware is the same pure core the emulator drives (agent/firmware.py): the core
   builds a TickFrame from the latest topics at a fixed control rate and publishes the
   Command's cmd_vel as a geometry_msgs/Twist. It adds nothing to the robot's behaviour.
2. Inputs, per robot namespace (``/robot_<id>`` by default):
     odom               nav_msgs/Odometry: only ``twist.linear`` (body frame, the ROS
                        convention); the pose, and its yaw, are never used: on DOTS they come
                        from the wheel encoders, start at 0 and drift.
     sensor/compass     std_msgs/Float32: the heading [rad], 0 = the arena's +x axis,
                        counter-clockwise. v_sense = twist rotated by it (``twist_frame="body"``)
                        or the twist as is (``"world"``).
     dsa/observations   dsa_msgs/Observations: sightings, world-aligned (the tag node makes them
                        from ``camN_tags``, protocol/tags.py).
   Output: ``cmd_vel`` (Twist, body frame: the firmware's world-aligned command rotated by
   -heading) and ``dsa/telemetry`` (dsa_msgs/Telemetry, diagnostic only).
3. Radio: the naive wire bytes unchanged, straight to the other robot. A robot only addresses
   robots it has seen (observations) or heard from (radio) within ``radio_window`` (1 s);
   other packets are counted and dropped. The ROS 2 node carries packets as dsa_msgs/Packet
   on ``/dsa/<swarm>/radio/robot_<dst>``, the direct-Zenoh shell on
   ``dsa/<swarm>/radio/<dst>/<src>``.
4. Time: t = synchronised system clock - shared epoch; dt = t - t of the previous frame.
5. Garbage on any input (bad CDR, bad attachment, non-finite numbers, bad radio key) is
   counted per topic and dropped, never raised. No odom within ``odom_timeout`` at start is a
   one-line error (exit 1); odom or compass that goes stale later stops the robot (zero
   cmd_vel, zero v_sense) with one warning until it comes back.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from dsa.protocol import dots_radio as dk
from dsa.protocol import keys, paper, ros2
from dsa.protocol.frames import Command, ObjectKind, Packet, Sighting, TickFrame
from dsa.protocol.wire import ProtocolError

from .firmware import Firmware
from .firmware_params import FirmwareParams

TWIST_FRAMES = ("body", "world")
DAY_NS = 86_400 * 1_000_000_000


class DotsError(RuntimeError):
    """A condition the shell cannot run under; the message is one line that says what to check."""


@dataclass
class DotsOptions:
    robot_id: int
    robots: int = paper.DEFAULT_ROBOTS
    """Swarm size (the firmware's proxy convergence counts 'more than half' of it)."""
    seed: int = 1
    behaviour: str = "rw"
    firmware: dict = field(default_factory=dict)
    """Further FirmwareParams settings (unknown names are an error)."""
    namespace: str | None = None
    """ROS namespace of this robot; None = ``/robot_<id>``."""
    domain: int = 0
    """ROS_DOMAIN_ID."""
    swarm: str = keys.DEFAULT_SWARM
    connect: Sequence[str] = ()
    """Zenoh endpoints: the robot's own router/bridge (default tcp/127.0.0.1:7447)."""
    rate: float = 60.0
    """Control rate [Hz]."""
    twist_frame: str = "body"
    """Frame of odom's twist and of cmd_vel: ``body`` (rotated by the compass heading) or ``world``."""
    compass_offset: float = 0.0
    """Added to the compass reading [rad]: the compass heading of the arena's +x axis, negated."""
    peer: str = "rmw_zenoh"
    """Zenoh shell only: what the robot's Zenoh side speaks (protocol/ros2.py PEERS)."""
    attachment: str | None = None
    """Zenoh shell only: override the peer's attachment layout (compact, named, none)."""
    bridge_namespace: str = ""
    """Zenoh shell, ros2dds peer only: the bridge's ``namespace`` setting."""
    odom_topic: str = "odom"
    compass_topic: str = "sensor/compass"
    cmd_topic: str = "cmd_vel"
    obs_topic: str = "dsa/observations"
    telemetry_topic: str = "dsa/telemetry"
    telemetry_hz: float = 10.0
    """0 = no telemetry."""
    odom_timeout: float = 10.0
    """No odom within this long at start is an error [s]."""
    odom_stale: float = 0.5
    """Odom or compass older than this stops the robot [s]."""
    obs_max_age: float = 0.1
    """An observation is used until this long after its stamp (the time of sensing) [s]."""
    obs_compensate: bool = True
    """Move sightings back by our own motion since their stamp (the camera's latency)."""
    radio_window: float = 1.0
    """Only robots seen or heard within this long are addressed [s]."""
    epoch: float | None = None
    """Shared epoch [s since the UNIX epoch]; None = from the time service, else UTC midnight."""
    max_clock_offset: float | None = None
    """Warn above this clock offset [s]; None = protocol.dots.max_offset_for(firmware)."""
    time_timeout: float = 1.0
    """How long one time query waits for replies [s]."""
    time_rounds: int = 4
    clock_skew: float = 0.0
    """Test hook: added to the system clock [s] (simulates an unsynchronised robot)."""
    duration: float | None = None
    """Stop after this long [s]; None = until SIGTERM/SIGINT."""
    verbose: bool = False

    @property
    def ns(self) -> str:
        return ros2.check_namespace(self.namespace if self.namespace is not None else f"/robot_{self.robot_id}")

    def firmware_params(self) -> FirmwareParams:
        # A DOTS robot has no contact sense (TickFrame.contact stays None): its random walk
        # reflects on what its own velocity sensor shows, unless the settings say otherwise.
        d = {"n_robots": self.robots, "behaviour": self.behaviour, "rw_collision": "reflect"}
        d.update(self.firmware)
        return FirmwareParams.from_dict(d)


@dataclass
class DotsStats:
    frames: int = 0
    garbage: Counter = field(default_factory=Counter)
    """Samples counted and dropped, by input: odom, observations, radio, clock."""
    no_attachment: Counter = field(default_factory=Counter)
    """Samples accepted without an rmw_zenoh attachment (e.g. through a DDS bridge), by input."""
    rx_packets: int = 0
    tx_packets: int = 0
    tx_bytes: int = 0
    tx_unaddressed: int = 0
    """Packets to robots not seen or heard within radio_window: dropped."""
    stale_ticks: int = 0
    """Control ticks without fresh odom (robot stopped)."""
    late_ticks: int = 0
    """Control ticks started more than one period late."""

    def total_garbage(self) -> int:
        return sum(self.garbage.values())

    def as_dict(self) -> dict:
        return {"frames": self.frames, "garbage": dict(self.garbage), "no_attachment": dict(self.no_attachment),
                "rx_packets": self.rx_packets, "tx_packets": self.tx_packets, "tx_bytes": self.tx_bytes,
                "tx_unaddressed": self.tx_unaddressed, "stale_ticks": self.stale_ticks,
                "late_ticks": self.late_ticks}


@dataclass(frozen=True)
class TickOutput:
    cmd_vel: tuple[float, float]
    """To publish on cmd_vel [m/s; the twist frame]."""
    tx: tuple[Packet, ...]
    """Radio packets to send (src = this robot), already filtered by the radio window."""
    telemetry: ros2.TelemetryMsg | None
    frame: TickFrame | None
    """The frame the firmware stepped (None: no step this tick)."""
    command: Command | None = None
    """The firmware's Command (cmd_vel in world-aligned axes)."""


def ensure_nep50() -> None:
    """Make numpy promote as NumPy 2 does (NEP 50), or raise DotsError.

    The firmware's float32 arithmetic is NumPy 2's: ``float32 op python float`` stays float32.
    NumPy 1.x promotes such scalars to float64, so the same firmware gives other bits (measured:
    the 3-robot, 60 s replay of tests differs from the first commands on). A robot whose ROS 2
    message packages are built against numpy 1.x (apt ROS on Ubuntu 22.04/24.04) cannot load
    numpy 2; numpy 1.24-1.26 offer NEP 50 as an opt-in, which this turns on for the process
    (the ROS node and the shell own their process; the firmware core stays free of it).
    """
    import numpy as np

    if int(np.__version__.split(".")[0]) >= 2:
        return
    setter = getattr(np, "_set_promotion_state", None)
    if setter is None:
        raise DotsError(f"numpy {np.__version__} promotes float32 as NumPy 1 did and cannot be switched to "
                        "NEP 50: install numpy>=1.26 (docs/dots.md, 'Install')")
    setter("weak")


def rotate(x: float, y: float, angle: float) -> tuple[float, float]:
    c, s = math.cos(angle), math.sin(angle)
    return c * x - s * y, s * x + c * y


class DotsCore:
    """Everything of the port but the transport: topic validation, frames, radio filter.

    Inputs are CDR payloads as they arrive, with the local clock reading ``now_ns`` (ns since
    the UNIX epoch, already skewed); the caller serialises calls (the shells hold a lock).
    ``attachment`` is what an rmw_zenoh sample carried: ``None`` from rclpy or a DDS bridge.
    """

    def __init__(self, opts: DotsOptions, epoch_ns: int, warn: Callable[[str], None] | None = None,
                 attachments: bool = True) -> None:
        if opts.twist_frame not in TWIST_FRAMES:
            raise DotsError(f"twist frame {opts.twist_frame!r}: use body or world")
        if not opts.rate > 0:
            raise DotsError(f"control rate {opts.rate!r} must be > 0 Hz")
        self.id = keys.check_id(opts.robot_id)
        self.opts = opts
        self.params = opts.firmware_params()
        ensure_nep50()
        self.firmware = Firmware(self.id, opts.seed, self.params)
        self.epoch_ns = int(epoch_ns)
        self.period = 1.0 / opts.rate
        self.stats = DotsStats()
        self._warn = warn or (lambda msg: None)
        self._attachments = attachments
        self.odom: ros2.Odom | None = None
        self.odom_rx_ns: int | None = None
        self.heading: float | None = None
        """Compass heading + compass_offset [rad]."""
        self.compass_rx_ns: int | None = None
        self.obs: tuple = ()
        self.obs_rx_ns: int | None = None
        self.obs_stamp: float | None = None
        """header.stamp of the latest observations [s since the UNIX epoch]."""
        self.rx: list[Packet] = []
        self.seen: dict[int, int] = {}
        """Robot id -> last time [ns] it was observed or heard from."""
        self.tick_index = 0
        self.last_t: float | None = None
        self._stale = False
        self._next_telemetry = -math.inf
        self._tel_period = 1.0 / opts.telemetry_hz if opts.telemetry_hz > 0 else math.inf
        self._swarm = keys.check_swarm(opts.swarm)

    # --- inputs -----------------------------------------------------------------------------

    def _attachment_ok(self, topic: str, attachment: bytes | None) -> bool:
        if attachment is None:
            if self._attachments:
                self.stats.no_attachment[topic] += 1
            return True
        try:
            ros2.decode_attachment(attachment)
        except ProtocolError:
            self.stats.garbage[topic] += 1
            return False
        return True

    def on_odom(self, data: bytes, attachment: bytes | None, now_ns: int) -> bool:
        if not self._attachment_ok("odom", attachment):
            return False
        try:
            odom = ros2.decode_odometry(data)
        except ProtocolError:
            self.stats.garbage["odom"] += 1
            return False
        self.odom, self.odom_rx_ns = odom, now_ns
        return True

    def on_compass(self, data: bytes, attachment: bytes | None, now_ns: int) -> bool:
        if not self._attachment_ok("compass", attachment):
            return False
        try:
            h = ros2.decode_compass(data)
        except ProtocolError:
            self.stats.garbage["compass"] += 1
            return False
        self.heading, self.compass_rx_ns = h + self.opts.compass_offset, now_ns
        return True

    def on_observations(self, data: bytes, attachment: bytes | None, now_ns: int) -> bool:
        if not self._attachment_ok("observations", attachment):
            return False
        try:
            stamp, sightings = ros2.decode_observations(data)
        except ProtocolError:
            self.stats.garbage["observations"] += 1
            return False
        self.obs = tuple(s for s in sightings if not (s.kind == ObjectKind.ROBOT and s.id == self.id))
        self.obs_rx_ns = now_ns
        self.obs_stamp = stamp
        for s in self.obs:
            if s.kind == ObjectKind.ROBOT:
                self.seen[s.id] = now_ns
        return True

    def on_radio(self, key: str, data: bytes, now_ns: int) -> bool:
        """A wire payload on a Zenoh radio key (``dsa/<swarm>/radio/<dst>/<src>``)."""
        try:
            dst, src = dk.parse_radio_key(self._swarm, key)
        except ProtocolError:
            self.stats.garbage["radio"] += 1
            return False
        return self._packet(src, dst, data, now_ns)

    def on_packet(self, data: bytes, now_ns: int) -> bool:
        """A dsa_msgs/Packet from the ROS 2 radio topic; the firmware validates the payload."""
        try:
            src, dst, payload = ros2.decode_packet(data)
        except ProtocolError:
            self.stats.garbage["radio"] += 1
            return False
        return self._packet(src, dst, payload, now_ns)

    def _packet(self, src: int, dst: int, payload: bytes, now_ns: int) -> bool:
        if dst != self.id or src == self.id or len(payload) > 65536:
            self.stats.garbage["radio"] += 1
            return False
        self.rx.append(Packet(src, dst, bytes(payload)))
        self.seen[src] = now_ns
        self.stats.rx_packets += 1
        return True

    # --- the control tick -------------------------------------------------------------------

    def t_of(self, now_ns: int) -> float:
        """Firmware time [s] = (synchronised clock - epoch)."""
        return (now_ns - self.epoch_ns) * 1e-9

    def _fresh(self, rx_ns: int | None, now_ns: int) -> bool:
        return rx_ns is not None and (now_ns - rx_ns) * 1e-9 <= self.opts.odom_stale

    def stale_inputs(self, now_ns: int) -> list[str]:
        """The inputs the robot cannot move without that are missing or too old."""
        out = [] if self._fresh(self.odom_rx_ns, now_ns) else ["odom"]
        if self.opts.twist_frame == "body" and not self._fresh(self.compass_rx_ns, now_ns):
            out.append("compass")
        return out

    def tick(self, now_ns: int) -> TickOutput:
        o = self.opts
        t = self.t_of(now_ns)
        if self.last_t is not None and t <= self.last_t:
            if t < self.last_t:  # the clock stepped back: wait it out
                self.stats.garbage["clock"] += 1
            # t == last_t: no time has passed (a simulated /clock between steps): nothing to do
            return TickOutput((0.0, 0.0), (), None, None)
        dt = self.period if self.last_t is None else t - self.last_t
        self.last_t = t

        missing = self.stale_inputs(now_ns)
        stale = bool(missing)
        if stale:
            self.stats.stale_ticks += 1
            if not self._stale:
                self._warn(f"{' and '.join(missing)} stale: robot stopped until it comes back")
            v = (0.0, 0.0)
        else:
            if self._stale:
                self._warn("inputs are back")
            od = self.odom
            assert od is not None  # not stale: odom has come (stale_inputs)
            if o.twist_frame == "body":
                assert self.heading is not None  # not stale: so has the compass, in the body frame
                v = rotate(od.vx, od.vy, self.heading)
            else:
                v = (od.vx, od.vy)
        self._stale = stale

        sightings: tuple[Sighting, ...] = ()
        if self.obs_rx_ns is not None:
            assert self.obs_stamp is not None  # on_observations sets both
            # age from the time of sensing when the stamp is on our clock (its latency before
            # arrival is plausible), else from arrival (a stamp from an unsynchronised clock)
            age = (now_ns - self.obs_rx_ns) * 1e-9
            latency = (self.obs_rx_ns * 1e-9 - self.obs_stamp)
            if -0.01 <= latency <= o.obs_max_age:
                age += max(latency, 0.0)
            if age <= o.obs_max_age:
                sightings = self.obs
                if o.obs_compensate and age > 0 and v != (0.0, 0.0):
                    dx, dy = v[0] * age, v[1] * age
                    sightings = tuple(Sighting(s.kind, s.id, (s.rel[0] - dx, s.rel[1] - dy)) for s in sightings)
        rx, self.rx = tuple(self.rx), []
        frame = TickFrame(self.id, self.tick_index, t, dt, v, sightings, rx)
        self.tick_index += 1
        cmd = self.firmware.step(frame)
        self.stats.frames += 1

        window_ns = o.radio_window * 1e9
        tx = []
        for pkt in cmd.tx:
            last = self.seen.get(pkt.dst)
            if last is None or now_ns - last > window_ns or pkt.dst == self.id:
                self.stats.tx_unaddressed += 1
                continue
            tx.append(Packet(self.id, pkt.dst, pkt.payload))
            self.stats.tx_packets += 1
            self.stats.tx_bytes += len(pkt.payload)

        if stale:
            out_v = (0.0, 0.0)
        elif o.twist_frame == "body":
            assert self.heading is not None  # not stale in the body frame: the compass has come
            out_v = rotate(cmd.cmd_vel[0], cmd.cmd_vel[1], -self.heading)
        else:
            out_v = cmd.cmd_vel

        tel = None
        if cmd.telemetry is not None and t >= self._next_telemetry:
            self._next_telemetry = max(self._next_telemetry + self._tel_period, t)
            tm = cmd.telemetry
            tel = ros2.TelemetryMsg(now_ns * 1e-9, self.id, tm.p_robot, tm.sigma, tm.converged, tm.n_met,
                                    tm.t_met_half, tm.flops, tm.damping_ops, tm.n_variables, tm.n_factors,
                                    tm.protocol_errors, self.stats.total_garbage(), tm.state)
        return TickOutput(out_v, tuple(tx), tel, frame, cmd)


def missing_inputs(core: DotsCore) -> list[str]:
    """Inputs never received that the robot cannot move without (odom; compass in the body frame)."""
    out = [] if core.odom is not None else ["odom"]
    if core.opts.twist_frame == "body" and core.heading is None:
        out.append("compass")
    return out


def no_input_message(core: DotsCore, missing: list[tuple[str, str]], advice: str) -> str:
    """The one line both shells exit with when an input never came."""
    what = " and ".join(f"no {name} on {where}" for name, where in missing)
    bad = sum(core.stats.garbage.get(name, 0) for name, _ in missing)
    extra = f" ({bad} malformed samples dropped)" if bad else ""
    return f"{what} within {core.opts.odom_timeout:g} s{extra}: {advice}"


# --- time ------------------------------------------------------------------------------------


def choose_epoch(replies: dict[str, dk.TimeReply], given: float | None, now_ns: int) -> tuple[int, str]:
    """(epoch [ns], where it came from): --epoch, else the arena's, else a robot's, else UTC midnight."""
    if given is not None:
        return round(given * 1e9), "--epoch"
    for name in sorted(replies, key=lambda n: (not n.endswith("/arena"), n)):
        if replies[name].epoch_ns > 0:
            return replies[name].epoch_ns, name
    return (now_ns // DAY_NS) * DAY_NS, "UTC midnight (no time service answered)"
