"""The emulator's ROS 2 face, its pure part: the simulated DOTS robots' drivers.

What each simulated robot publishes and how its commands reach the world, with no transport,
thread or clock (time is an argument, ``now_ns``): deploy/shells/ros_face.py steps the world
in real time, feeds these the world's frames and hands their bytes to rclpy or to Zenoh (its
module docstring lists the topics and the Rules).

- :class:`FaceOptions`: the face's settings (the flags of ``dsa dots world``).
- :class:`FaceDrivers`: per robot, odom (an encoder yaw that starts at 0 and drifts), compass
  and tag detections per camera (or direct observations), each at its own rate and phase,
  through the imperfections (dropped with probability ``drop``, delayed by U(0, ``jitter``));
  and the heading model (turns at up to ``yaw_rate``) that takes a body-frame cmd_vel into
  the world frame.
- :class:`TruthHistory`: the ground truth of the last seconds, so that r_error is computed
  against the positions at each telemetry's stamp (ros_face.py rule 2).
- :class:`FaceLink`: what a transport (deploy/shells/ros_face_rclpy.py, ros_face_zenoh.py)
  sees of the face.

Seeded: the drivers draw from ``default_rng([seed, 0xD075])`` (headings, drifts, phases) and
``default_rng([seed, 0xFACE])`` (drops, jitter, compass noise), in the order the face calls them.
"""

from __future__ import annotations

import bisect
import heapq
import math
from collections import Counter, deque
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from dsa.protocol import keys, ros2
from dsa.protocol import tags as tg
from dsa.protocol.frames import Telemetry
from dsa.world.convergence import r_error_of
from dsa.world.world_params import WorldParams

TWIST_FRAMES = ("body", "world")
TRANSPORTS = ("ros2", "zenoh")
PACES = ("robots", "wall")
OBSERVATIONS = ("tags", "direct")


@dataclass
class FaceOptions:
    robots: int = 5
    arena: float = 2.5
    seed: int = 1
    world: dict = field(default_factory=dict)
    """Further WorldParams settings."""
    transport: str = "ros2"
    """``ros2``: a real ROS 2 node (rclpy); ``zenoh``: rmw_zenoh's keys over a Zenoh session."""
    observations: str = "tags"
    """``tags``: camN_tags for the tag node; ``direct``: dsa/observations."""
    swarm: str = keys.DEFAULT_SWARM
    domain: int = 0
    """Zenoh transport: the domain in rmw_zenoh keys (ROS 2: ROS_DOMAIN_ID of the process)."""
    namespace: str = "/robot_{id}"
    """Namespace pattern of robot ``id``."""
    listen: Sequence[str] = ()
    """Zenoh: host the router on these endpoints (default tcp/127.0.0.1:7447 unless --connect)."""
    connect: Sequence[str] = ()
    """Zenoh: join an existing router instead."""
    twist_frame: str = "body"
    yaw_rate: float = 0.2
    """Simulated headings turn at up to this rate [rad/s] (body frame only)."""
    yaw_drift: float = 0.05
    """The odom (encoder) yaw drifts at up to this rate from the true turn rate [rad/s]."""
    compass_sigma: float = 0.005
    """Compass noise [rad]."""
    odom_hz: float = 30.0
    compass_hz: float = 30.0
    tags_hz: float = 20.0
    """Camera (tag detection) rate; also the rate of dsa/observations with ``direct``."""
    cameras: int = 4
    """Cameras around the body (protocol/tags.default_cameras)."""
    drop: float = 0.02
    """Probability that a sensor message is lost."""
    jitter: float = 0.02
    """Sensor messages are delayed by U(0, jitter) [s]."""
    clock: str = "sim"
    """ROS 2: ``sim`` publishes the world's time on /clock (robots run with use_sim_time, so a
    face slower than real time on a loaded machine stays consistent); ``wall``: system time."""
    pace: str = "robots"
    """With the sim clock: ``robots`` advances /clock only once every running robot has answered
    the last one with a cmd_vel (at most ``pace_timeout`` of wall time), so each robot steps once
    per simulated tick however loaded the machine is; ``wall``: real time, robots keep up or not."""
    pace_timeout: float = 0.25
    """[s of wall time]; a robot that misses it is not waited for until its next cmd_vel."""
    cmd_timeout: float = 0.5
    odom_topic: str = "odom"
    compass_topic: str = "sensor/compass"
    cmd_topic: str = "cmd_vel"
    obs_topic: str = "dsa/observations"
    telemetry_topic: str = "dsa/telemetry"
    duration: float = 120.0
    """Wall-clock seconds to run at most (a bound: the run's own times are on the face clock)."""
    stop_at_conv: bool = False
    """Stop as soon as t_conv is reached (the authors' definition, below)."""
    sim_duration: float | None = None
    """Stop this many simulated seconds after every robot reported (``dsa sim --duration``'s run)."""
    stop_below: float | None = None
    """Stop early once every robot reports and r_error stays below this [m] for ``hold`` s."""
    hold: float = 3.0
    """[s of the face clock]."""
    epoch: float | None = None
    """Epoch offered [UNIX s]; None = the face's start time."""
    wait_robots: float = 0.0
    """Hold the world still (robots commanded 0) until every robot has reported, at most this long [s]."""
    verbose: bool = False

    def tag_params(self) -> tg.TagParams:
        return tg.TagParams(cameras=tg.default_cameras(self.cameras))



class FaceDrivers:
    """Every simulated robot's drivers: the messages it publishes, when, and through which
    imperfections; and its heading, which turns a body-frame cmd_vel into the world frame."""

    def __init__(self, o: FaceOptions, params: WorldParams, n: int, start_ns: int) -> None:
        self.o = o
        self.params = params
        self.tags = o.tag_params()
        self.sent: Counter[str] = Counter()
        self.dropped: Counter[str] = Counter()
        rng = np.random.default_rng([o.seed, 0xD075])
        body = o.twist_frame == "body"
        self.yaw0 = rng.uniform(-math.pi, math.pi, n) if body else np.zeros(n)
        self.yaw_w = rng.uniform(-o.yaw_rate, o.yaw_rate, n) if body else np.zeros(n)
        self.enc_bias = rng.uniform(-o.yaw_drift, o.yaw_drift, n)
        self.phase = rng.uniform(0.0, 1.0, (n, 3))
        self.rng = np.random.default_rng([o.seed, 0xFACE])
        self.enc_yaw = np.zeros(n)
        self.pose = np.zeros((n, 2))
        self.start_ns = start_ns
        """The face's start [ns]: headings turn from yaw0 at this time."""
        self._queue: list[tuple[int, int, int, str, bytes]] = []
        self._qseq = 0
        self.channels = self._channels()

    def ns(self, rid: int) -> str:
        return ros2.check_namespace(self.o.namespace.format(id=rid))

    def _channels(self) -> dict[str, tuple[str, str]]:
        """Published channel -> (topic relative to the robot's namespace, message type)."""
        o = self.o
        ch = {"odom": (o.odom_topic, ros2.ODOMETRY), "compass": (o.compass_topic, ros2.COMPASS)}
        if o.observations == "direct":
            ch["observations"] = (o.obs_topic, ros2.OBSERVATIONS)
        else:
            for c in self.tags.cameras:
                ch[c.name] = (c.name, ros2.TAG_DETECTIONS)
        return ch

    def yaw(self, rid: int, now_ns: int) -> float:
        return float(self.yaw0[rid] + self.yaw_w[rid] * (now_ns - self.start_ns) * 1e-9)

    def velocity(self, rid: int, v: tuple[float, float], now_ns: int) -> tuple[float, float]:
        """A cmd_vel's (vx, vy) in the world frame: rotated by the heading in the body frame."""
        return rotate(v[0], v[1], self.yaw(rid, now_ns)) if self.o.twist_frame == "body" else v

    def _due(self, rid: int, k: int, hz: float, tick: int, span: int = 1) -> bool:
        """Sensor k of robot rid publishes on this tick (its own rate and phase), or was due in the
        ``span - 1`` ticks before it that the face skipped while catching up."""
        per = self.params.physics_hz / hz
        ph = self.phase[rid, k]
        return math.floor((tick + 1) / per + ph) > math.floor((tick + 1 - span) / per + ph)

    def send(self, rid: int, channel: str, payload: bytes, now_ns: int) -> None:
        """Through the imperfections: dropped with probability drop, else delayed by U(0, jitter)."""
        self.sent[channel] += 1
        if self.o.drop and self.rng.random() < self.o.drop:
            self.dropped[channel] += 1
            return
        delay = int(self.rng.uniform(0.0, self.o.jitter) * 1e9) if self.o.jitter else 0
        self._qseq += 1
        heapq.heappush(self._queue, (now_ns + delay, self._qseq, rid, channel, payload))

    def pop_due(self, now_ns: int) -> Iterator[tuple[int, str, bytes]]:
        """(robot, channel, payload) of every message whose delay is over, in the order they fall due."""
        q = self._queue
        while q and q[0][0] <= now_ns:
            _, _, rid, channel, payload = heapq.heappop(q)
            yield rid, channel, payload

    def sense(self, frames, tick: int, now_ns: int, span: int = 1) -> None:
        """Send what is due of every robot's sensors at world tick ``tick``; ``span`` ticks have
        passed since the last call."""
        o = self.o
        body = o.twist_frame == "body"
        stamp = now_ns * 1e-9
        for f in frames:
            rid = f.robot_id
            ns = self.ns(rid)
            vx, vy = f.v_sense
            yaw = self.yaw(rid, now_ns)
            bx, by = rotate(vx, vy, -yaw) if body else (vx, vy)
            # the encoders' yaw: starts at 0, follows the true turn rate plus a bias
            dt = f.dt * span
            self.enc_yaw[rid] += (self.yaw_w[rid] + self.enc_bias[rid]) * dt
            ex, ey = rotate(bx, by, self.enc_yaw[rid])
            self.pose[rid] += (ex * dt, ey * dt)
            if self._due(rid, 0, o.odom_hz, tick, span):
                od = ros2.Odom(stamp, float(self.pose[rid, 0]), float(self.pose[rid, 1]), float(self.enc_yaw[rid]),
                               bx, by, float(self.yaw_w[rid] + self.enc_bias[rid]))
                self.send(rid, "odom", ros2.encode_odometry(od, "odom", f"{ns.strip('/')}/base_link"), now_ns)
            if self._due(rid, 1, o.compass_hz, tick, span):
                h = yaw + (self.rng.normal(0.0, o.compass_sigma) if o.compass_sigma else 0.0) if body else 0.0
                self.send(rid, "compass", ros2.encode_compass(math.atan2(math.sin(h), math.cos(h))), now_ns)
            if self._due(rid, 2, o.tags_hz, tick, span):
                if o.observations == "direct":
                    self.send(rid, "observations", ros2.encode_observations(stamp, ns, f.sightings), now_ns)
                else:
                    per_cam: dict[str, list] = {c.name: [] for c in self.tags.cameras}
                    for sg in f.sightings:
                        d = tg.tags_from_sighting(self.tags, yaw if body else 0.0, sg)
                        if d is not None:
                            cam, tid, pos, q = d
                            per_cam[cam.name].append(ros2.TagPose(tid, pos, q))
                    for name, tl in per_cam.items():
                        self.send(rid, name, ros2.encode_tags(stamp, f"{ns.strip('/')}/{name}", tl), now_ns)


def telemetry_of(t: ros2.TelemetryMsg) -> Telemetry:
    """A robot's dsa_msgs/Telemetry as the world core's Telemetry (what its metrics read)."""
    return Telemetry(
        p_robot=t.p_robot, sigma=t.sigma, converged=t.converged, n_met=t.n_met, t_met_half=t.t_met_half,
        flops=t.flops, damping_ops=t.damping_ops, n_variables=t.n_variables, n_factors=t.n_factors,
        state=t.state, protocol_errors=t.protocol_errors)


class TruthHistory:
    """The ground truth of the last ``history_ns`` (ros_face.py rule 2): r_error at telemetry stamps."""

    def __init__(self) -> None:
        self.t: deque[int] = deque()
        self.p: deque[np.ndarray] = deque()

    def record(self, now_ns: int, positions: np.ndarray, history_ns: int) -> None:
        self.t.append(now_ns)
        self.p.append(positions)
        while self.t and now_ns - self.t[0] > history_ns:
            self.t.popleft()
            self.p.popleft()

    def at(self, stamp_ns: int) -> np.ndarray:
        """The positions recorded nearest to ``stamp_ns`` (the last ones for a later stamp)."""
        i = bisect.bisect_left(self.t, stamp_ns)
        if i >= len(self.t):
            i = len(self.t) - 1
        elif i > 0 and stamp_ns - self.t[i - 1] < self.t[i] - stamp_ns:
            i -= 1
        return self.p[i]

    def r_error(self, tels: Sequence[tuple[int, ros2.TelemetryMsg]]) -> float:
        """r_error of (robot, telemetry) pairs, each against the ground truth at its stamp."""
        gt = np.array([self.at(int(t.stamp * 1e9))[rid] for rid, t in tels])
        p = np.array([t.p_robot for _, t in tels])
        return r_error_of(gt, p)


class FaceLink(Protocol):
    """What a transport sees of the face (deploy/shells/ros_face.py's RosFace)."""

    @property
    def o(self) -> FaceOptions: ...
    @property
    def ids(self) -> list[int]: ...
    @property
    def swarm(self) -> str: ...
    @property
    def channels(self) -> dict[str, tuple[str, str]]: ...
    @property
    def sim_clock(self) -> bool: ...
    @property
    def epoch_ns(self) -> int: ...

    def ns(self, rid: int) -> str: ...
    def on_cmd(self, rid: int, data: bytes, attachment: bytes | None = None, expected: bool = False) -> None: ...
    def on_tel(self, rid: int, data: bytes, attachment: bytes | None = None, expected: bool = False) -> None: ...
    def on_radio(self, src: int, payload: bytes, msg_bytes: int) -> None: ...
    def on_radio_foreign(self) -> None: ...


def rotate(x: float, y: float, a: float) -> tuple[float, float]:
    c, s = math.cos(a), math.sin(a)
    return c * x - s * y, s * x + c * y
