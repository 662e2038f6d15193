"""The DOTS port's core and its direct-Zenoh shell: the unchanged Firmware on a real robot.

    ros2 launch dsa_dots dsa.launch.py robot_name:=robot_3     the ROS 2 node (deploy/ros2/dsa_dots)
    python -m agent.dots --robot-id 3 --robots 5 ...           this shell: ROS 2 topics over Zenoh
    dsa dots robot --robot-id 3 ...                            (the same, from the dsa CLI)

:class:`DotsCore` is everything but the transport, and both the ROS 2 node and this shell
drive it with the same CDR bytes (protocol/ros2.py), so there is one firmware and one set of
message code. :class:`DotsShell` binds it to a Zenoh session for robots or laptops without
ROS 2: it speaks rmw_zenoh's keys and attachments (either layout, Humble's GID and missing
type hashes) or zenoh-bridge-ros2dds's plain keys (``--peer``, protocol/ros2.py).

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
   on ``/dsa/<swarm>/radio/robot_<dst>``, this shell on ``dsa/<swarm>/radio/<dst>/<src>``.
4. Time: t = synchronised system clock - shared epoch; dt = t - t of the previous frame.
5. Garbage on any input (bad CDR, bad attachment, non-finite numbers, bad radio key) is
   counted per topic and dropped, never raised. No odom within ``odom_timeout`` at start is a
   one-line error (exit 1); odom or compass that goes stale later stops the robot (zero
   cmd_vel, zero v_sense) with one warning until it comes back.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import signal
import sys
import threading
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TypedDict

from protocol import dots as dk
from protocol import keys, paper, ros2
from protocol import session as zs
from protocol.frames import Command, ObjectKind, Packet, Sighting, TickFrame
from protocol.wire import ProtocolError

from .firmware import Firmware
from .params import FirmwareParams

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


# --- the Zenoh shell ---------------------------------------------------------------------------


class DotsShell:
    """One robot: its DotsCore bound to a Zenoh client session."""

    def __init__(self, opts: DotsOptions, clock_ns: Callable[[], int] | None = None) -> None:
        self.opts = opts
        self.id = keys.check_id(opts.robot_id)
        self.swarm = keys.check_swarm(opts.swarm)
        ns = opts.ns
        d = opts.domain
        peer = peer_of(opts)
        self.peer = peer
        kw = {"style": peer.style, "bridge_namespace": opts.bridge_namespace}
        hash_ = None if peer.hashes else ros2.HASH_NOT_SUPPORTED

        def sub(topic: str, msgtype: str) -> str:
            return ros2.subscription_key(d, ros2.topic_name(ns, topic), msgtype, **kw)

        def pub(topic: str, msgtype: str) -> ros2.Publication:
            key = ros2.topic_key(d, ros2.topic_name(ns, topic), msgtype, hash_=hash_, **kw)
            return ros2.Publication(key, msgtype, ros2.make_gid(f"{self.swarm}/{key}", peer.gid_size), peer.attachment)

        self.odom_key = sub(opts.odom_topic, ros2.ODOMETRY)
        self.compass_key = sub(opts.compass_topic, ros2.COMPASS)
        self.obs_key = sub(opts.obs_topic, ros2.OBSERVATIONS)
        self.cmd_pub = pub(opts.cmd_topic, ros2.TWIST)
        self.tel_pub = pub(opts.telemetry_topic, ros2.TELEMETRY)
        skew = round(opts.clock_skew * 1e9)
        self.clock_ns = clock_ns or (lambda: time.time_ns() + skew)
        self.core: DotsCore | None = None
        self.session: zs.Session | None = None
        self.stop = threading.Event()
        self.lock = threading.Lock()
        self.epoch_ns = 0
        self.offsets: list[dk.OffsetEstimate] = []
        self.warnings: list[str] = []
        self._keep: list = []
        self.cmd_publisher: zs.Publisher | None = None
        self.tel_publisher: zs.Publisher | None = None
        self._pending: list[tuple[str, bytes, bytes | None, int]] = []

    def log(self, msg: str) -> None:
        print(f"dots[{self.id}]: {msg}", file=sys.stderr, flush=True)

    def warn(self, msg: str) -> None:
        self.warnings.append(msg)
        self.log(f"warning: {msg}")

    # --- lifecycle ------------------------------------------------------------------------

    def open(self) -> None:
        o = self.opts
        try:
            self.session = zs.open_session(zs.client_settings(o.connect,
                                                              connect_timeout_ms=int(o.odom_timeout * 1000)))
        except zs.ZError as exc:
            where = ", ".join(o.connect) or zs.endpoint()
            raise DotsError(f"cannot reach the Zenoh router at {where}: {exc}") from None
        s = self.session
        # Inputs are buffered until the core exists (the epoch is known after the time check).
        self._keep.append(s.declare_subscriber(self.odom_key, zs.direct_callback(self._on_odom)))
        self._keep.append(s.declare_subscriber(self.compass_key, zs.direct_callback(self._on_compass)))
        self._keep.append(s.declare_subscriber(self.obs_key, zs.direct_callback(self._on_obs)))
        self._keep.append(s.declare_subscriber(dk.radio_inbox(self.swarm, self.id), zs.direct_callback(self._on_radio)))
        self._keep.append(s.declare_queryable(dk.time_robot(self.swarm, self.id), zs.direct_callback(self._on_time)))
        replies = self.check_clock()
        self.epoch_ns, source = choose_epoch(replies, o.epoch, self.clock_ns())
        if source.startswith("UTC") and o.epoch is None:
            self.warn(f"no time service answered on {dk.time_all(self.swarm)}: epoch = {source}")
        elif o.verbose:
            self.log(f"epoch {self.epoch_ns / 1e9:.3f} from {source}")
        for name, r in replies.items():
            if r.epoch_ns and r.epoch_ns != self.epoch_ns:
                self.warn(f"{name} uses epoch {r.epoch_ns / 1e9:.3f}, we use {self.epoch_ns / 1e9:.3f} ({source}): "
                          "timesteps will not line up")
        with self.lock:
            self.core = DotsCore(o, self.epoch_ns, self.warn, attachments=self.peer.attachment != "none")
            for kind, a, b, now in self._pending:
                self._dispatch(kind, a, b, now)
            self._pending.clear()
        # DROP (Zenoh's default, stated): under load a control tick's cmd_vel may be lost, the next
        # one replaces it; the stop on exit blocks instead (_publish_stop)
        drop = zs.CongestionControl.DROP
        self.cmd_publisher = s.declare_publisher(self.cmd_pub.key, express=True, congestion_control=drop)
        self.tel_publisher = s.declare_publisher(self.tel_pub.key, express=True, congestion_control=drop)
        self._keep += [self.cmd_publisher, self.tel_publisher]

    def close(self) -> None:
        if self.session is not None and getattr(self, "cmd_publisher", None) is not None:
            try:  # leave the robot standing still
                self._publish_stop()
            except Exception:  # noqa: BLE001
                pass
        zs.close(self.session)
        self._keep.clear()

    # --- time -------------------------------------------------------------------------------

    def check_clock(self) -> dict[str, dk.TimeReply]:
        """Ask the time service; warn per responder whose clock is too far off. Returns replies."""
        o = self.opts
        own = dk.time_robot(self.swarm, self.id)
        assert self.session is not None, "open() first"
        samples: dict[str, list[dk.ClockSample]] = {}
        replies: dict[str, dk.TimeReply] = {}
        for _ in range(max(1, o.time_rounds)):
            t0 = self.clock_ns()
            for reply in self.session.get(dk.time_all(self.swarm), target=zs.QueryTarget.ALL,
                                          consolidation=zs.ConsolidationMode.NONE, timeout=o.time_timeout):
                t1 = self.clock_ns()
                if reply.ok is None:
                    continue
                name = str(reply.ok.key_expr)
                if name == own:
                    continue
                try:
                    r = dk.decode_time_reply(reply.ok.payload.to_bytes())
                except ProtocolError:
                    self.warn(f"malformed time reply from {name}: ignored")
                    continue
                replies[name] = r
                samples.setdefault(name, []).append(dk.ClockSample(t0, r.now_ns, t1))
            if not replies:
                break  # nobody there: do not wait for more rounds
        self.offsets = [dk.estimate_offset(n, s) for n, s in sorted(samples.items())]
        p = o.firmware_params()
        limit = o.max_clock_offset if o.max_clock_offset is not None else \
            dk.max_offset_for(p.t_node, p.sigma_position, p.v_fast)
        for w in dk.clock_warnings(self.offsets, limit):
            self.warn(w)
        if o.verbose:
            for e in self.offsets:
                self.log(f"clock offset to {e.responder}: {e.offset_s * 1e3:+.2f} ms (+-{e.uncertainty_s * 1e3:.2f})")
        return replies

    def _on_time(self, query) -> None:
        try:
            payload = dk.encode_time_reply(dk.TimeReply(self.clock_ns(), self.epoch_ns))
            query.reply(dk.time_robot(self.swarm, self.id), payload)
        except Exception:  # noqa: BLE001 -- never raise on Zenoh's thread
            pass

    # --- inputs (Zenoh receive thread) --------------------------------------------------------

    def _dispatch(self, kind: str, a, b, now: int) -> None:
        c = self.core
        assert c is not None  # called under the lock once the core exists (_input, open)
        if kind == "odom":
            c.on_odom(a, b, now)
        elif kind == "compass":
            c.on_compass(a, b, now)
        elif kind == "obs":
            c.on_observations(a, b, now)
        else:
            c.on_radio(a, b, now)

    def _input(self, kind: str, a, b) -> None:
        now = self.clock_ns()
        with self.lock:
            if self.core is None:
                if len(self._pending) < 1000:
                    self._pending.append((kind, a, b, now))
                return
            self._dispatch(kind, a, b, now)

    @staticmethod
    def _attachment(sample) -> bytes | None:
        att = sample.attachment
        return None if att is None else att.to_bytes()

    def _on_odom(self, sample) -> None:
        self._input("odom", zs.payload_bytes(sample), self._attachment(sample))

    def _on_compass(self, sample) -> None:
        self._input("compass", zs.payload_bytes(sample), self._attachment(sample))

    def _on_obs(self, sample) -> None:
        self._input("obs", zs.payload_bytes(sample), self._attachment(sample))

    def _on_radio(self, sample) -> None:
        self._input("radio", zs.key_of(sample), zs.payload_bytes(sample))

    # --- outputs ------------------------------------------------------------------------------

    def _publish_cmd(self, v: tuple[float, float]) -> None:
        now = self.clock_ns()
        _put(self.cmd_publisher, ros2.encode_twist(v[0], v[1]), self.cmd_pub.attach(now))

    def _publish_stop(self) -> None:
        """The zero cmd_vel on exit, which must arrive: the control loop's cmd_vel goes with
        congestion control DROP (a late command is worth less than the next one, and a loaded
        robot must not block its loop), so under load some are lost; this one blocks until
        Zenoh has queued it, and closing the session flushes the queue."""
        att = self.cmd_pub.attach(self.clock_ns())
        kw: _PutOptions = {} if att is None else {"attachment": att}
        assert self.session is not None  # close() calls this only with a session open
        self.session.put(self.cmd_pub.key, ros2.encode_twist(0.0, 0.0), congestion_control=zs.CongestionControl.BLOCK,
                         express=True, **kw)

    # --- the control loop ---------------------------------------------------------------------

    def wait_for_odom(self) -> None:
        """Wait for odom (and the compass, in the body frame); a one-line DotsError if they never come."""
        o = self.opts
        assert self.core is not None, "open() first"
        deadline = time.monotonic() + o.odom_timeout
        while time.monotonic() < deadline and not self.stop.is_set():
            with self.lock:
                missing = missing_inputs(self.core)
            if not missing:
                return
            time.sleep(0.02)
        if self.stop.is_set():
            return
        keys_ = {"odom": self.odom_key, "compass": self.compass_key}
        with self.lock:
            raise DotsError(no_input_message(self.core, [(m, keys_[m]) for m in missing_inputs(self.core)],
                                             f"check the robot's ROS 2 bridge, --peer ({o.peer}), "
                                             f"--namespace ({o.ns}) and --domain ({o.domain})"))

    def run(self) -> None:
        o = self.opts
        self.wait_for_odom()
        if self.stop.is_set():
            return
        assert self.core is not None and self.session is not None, "open() first"
        period = 1.0 / o.rate
        obs_check: float | None = time.monotonic() + max(1.0, o.obs_max_age)
        t_end = None if o.duration is None else time.monotonic() + o.duration
        next_t = time.monotonic()
        while not self.stop.is_set():
            now_m = time.monotonic()
            if t_end is not None and now_m >= t_end:
                break
            if now_m < next_t:
                self.stop.wait(next_t - now_m)
                continue
            if now_m - next_t > period:
                self.core.stats.late_ticks += 1
                next_t = now_m
            next_t += period
            with self.lock:
                out = self.core.tick(self.clock_ns())
                if obs_check is not None and now_m >= obs_check:
                    obs_check = None
                    if self.core.obs_rx_ns is None:
                        self.warn(f"no observations on {self.obs_key} within 1 s of odom: "
                                  "the robot senses nobody until they come")
            if out.frame is None:
                continue
            self._publish_cmd(out.cmd_vel)
            for pkt in out.tx:
                self.session.put(dk.radio_key(self.swarm, pkt.dst, pkt.src), pkt.payload, express=True)
            if out.telemetry is not None:
                payload = ros2.encode_telemetry(out.telemetry, self.opts.ns)
                _put(self.tel_publisher, payload, self.tel_pub.attach(self.clock_ns()))


class _PutOptions(TypedDict, total=False):
    """The optional keywords of a Zenoh put that are passed only when set."""

    attachment: bytes


def _put(publisher, payload: bytes, attachment: bytes | None) -> None:
    if attachment is None:
        publisher.put(payload)
    else:
        publisher.put(payload, attachment=attachment)


def peer_of(opts: DotsOptions) -> ros2.Peer:
    """The ``--peer`` preset with the ``--attachment`` override applied."""
    try:
        peer = ros2.PEERS[opts.peer]
    except KeyError:
        raise DotsError(f"peer {opts.peer!r}: use one of {', '.join(ros2.PEERS)}") from None
    if opts.attachment is not None:
        if opts.attachment not in ros2.ATTACHMENT_LAYOUTS:
            raise DotsError(f"attachment {opts.attachment!r}: use one of {', '.join(ros2.ATTACHMENT_LAYOUTS)}")
        peer = dataclasses.replace(peer, attachment=opts.attachment)
    return peer


def run_shell(opts: DotsOptions) -> int:
    """Run one robot until SIGTERM/SIGINT or ``duration``. Returns an exit code."""
    shell = DotsShell(opts)

    def on_signal(signum, _frame) -> None:
        shell.stop.set()

    old = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGTERM, signal.SIGINT)}
    code = 0
    try:
        shell.open()
        if opts.verbose:
            shell.log(f"running at {opts.rate:g} Hz in {opts.ns}, swarm {opts.swarm!r}")
        shell.run()
    except (DotsError, ValueError) as exc:  # SettingsError is a ValueError
        shell.log(str(exc))
        code = 1
    finally:
        shell.close()
        for sig, h in old.items():
            signal.signal(sig, h)
    if shell.core is not None and (opts.verbose or code):
        shell.log("stats " + json.dumps(shell.core.stats.as_dict(), sort_keys=True))
    return code


# --- command line ------------------------------------------------------------------------------


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--robot-id", type=int, required=True, help="this robot's id (its tag id)")
    p.add_argument("--namespace", default=None, help="ROS namespace of this robot (default /robot_<id>)")
    p.add_argument("--domain", type=int, default=0, help="ROS_DOMAIN_ID")
    p.add_argument("--swarm", default=keys.DEFAULT_SWARM, help="swarm name: radio and time keys dsa/<swarm>/...")
    p.add_argument("--connect", action="append", default=None, metavar="ENDPOINT",
                   help="Zenoh router/bridge endpoint (repeatable); default tcp/127.0.0.1:7447")
    p.add_argument("--robots", type=int, default=paper.DEFAULT_ROBOTS, help="swarm size")
    p.add_argument("--seed", type=int, default=1, help="firmware seed (with the robot id)")
    p.add_argument("--behaviour", default="rw", help="rw, sf or ke")
    p.add_argument("--set", dest="settings", action="append", type=dk.parse_setting, default=[], metavar="NAME=VALUE",
                   help="a firmware setting (agent/params.py), repeatable, e.g. --set t_message=0.1")
    p.add_argument("--rate", type=float, default=60.0, help="control rate [Hz]")
    p.add_argument("--twist-frame", choices=TWIST_FRAMES, default="body",
                   help="frame of odom's twist and cmd_vel: body (rotated by the compass heading) or world")
    p.add_argument("--compass-offset", type=float, default=0.0,
                   help="added to the compass heading [rad] so that 0 is the arena's +x axis")
    p.add_argument("--peer", choices=list(ros2.PEERS), default="rmw_zenoh",
                   help="the robot's Zenoh side: " + "; ".join(f"{k}: {v.note}" for k, v in ros2.PEERS.items()))
    p.add_argument("--attachment", choices=ros2.ATTACHMENT_LAYOUTS, default=None,
                   help="override the peer's attachment layout")
    p.add_argument("--bridge-namespace", default="", help="ros2dds peer: the bridge's namespace setting")
    p.add_argument("--odom-topic", default="odom")
    p.add_argument("--compass-topic", default="sensor/compass")
    p.add_argument("--cmd-topic", default="cmd_vel")
    p.add_argument("--obs-topic", default="dsa/observations")
    p.add_argument("--telemetry-topic", default="dsa/telemetry")
    p.add_argument("--telemetry-hz", type=float, default=10.0, help="telemetry rate [Hz], 0 = off")
    p.add_argument("--odom-timeout", type=float, default=10.0, help="fail if no odom within this long [s]")
    p.add_argument("--odom-stale", type=float, default=0.5, help="stop the robot when odom is older [s]")
    p.add_argument("--obs-max-age", type=float, default=0.1, help="use an observation this long [s]")
    p.add_argument("--radio-window", type=float, default=1.0, help="address robots seen within [s]")
    p.add_argument("--epoch", type=float, default=None,
                   help="shared epoch [UNIX s]; default: the time service's, else UTC midnight")
    p.add_argument("--max-clock-offset", type=float, default=None,
                   help="warn above this clock offset [s] (default sigma_position / v_fast)")
    p.add_argument("--time-timeout", type=float, default=1.0, help="time query timeout [s]")
    p.add_argument("--clock-skew", type=float, default=0.0, help=argparse.SUPPRESS)
    p.add_argument("--duration", type=float, default=None, help="stop after this long [s]")
    p.add_argument("-v", "--verbose", action="store_true")


def options_from_args(a: argparse.Namespace) -> DotsOptions:
    return DotsOptions(
        robot_id=a.robot_id, robots=a.robots, seed=a.seed, behaviour=a.behaviour, firmware=dict(a.settings),
        namespace=a.namespace, domain=a.domain, swarm=a.swarm, connect=tuple(a.connect or ()), rate=a.rate,
        twist_frame=a.twist_frame, compass_offset=a.compass_offset, peer=a.peer, attachment=a.attachment,
        bridge_namespace=a.bridge_namespace, compass_topic=a.compass_topic, odom_topic=a.odom_topic,
        cmd_topic=a.cmd_topic, obs_topic=a.obs_topic,
        telemetry_topic=a.telemetry_topic, telemetry_hz=a.telemetry_hz, odom_timeout=a.odom_timeout,
        odom_stale=a.odom_stale, obs_max_age=a.obs_max_age, radio_window=a.radio_window, epoch=a.epoch,
        max_clock_offset=a.max_clock_offset, time_timeout=a.time_timeout, clock_skew=a.clock_skew,
        duration=a.duration, verbose=a.verbose)


def run_from_args(a: argparse.Namespace) -> int:
    try:
        opts = options_from_args(a)
        keys.check_id(opts.robot_id)
        keys.check_swarm(opts.swarm)
        opts.ns  # noqa: B018 -- validates the namespace
        opts.firmware_params()
        peer_of(opts)
    except (ValueError, ProtocolError, DotsError) as exc:
        print(f"dots: {exc}", file=sys.stderr)
        return 2
    return run_shell(opts)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m agent.dots", description=__doc__.split("\n")[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    add_arguments(ap)
    return run_from_args(ap.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
