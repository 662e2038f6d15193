"""The emulator's ROS 2 face: every simulated robot as a DOTS-like ROS 2 robot.

    python -m world.ros_face --robots 4 --arena 2.5                 a real ROS 2 node (rclpy)
    python -m world.ros_face --transport zenoh --listen tcp/127.0.0.1:7447   rmw_zenoh's wire format
    dsa dots world ...                                              (the same, from the dsa CLI)

The world core (world/core.py) steps at physics_hz. Its clock is the robots' clock: on ROS 2
it publishes simulated time on ``/clock`` (robots run with use_sim_time) and, by default,
advances it only when every running robot has answered the last tick with a cmd_vel
(``pace="robots"``), so each robot steps once per simulated tick however loaded the machine
is, as in ``dsa sim``; on the Zenoh transport (robots on the wall clock) it keeps the world on
real time, catching up physics when it falls behind. Per robot, in its namespace
(``/robot_<id>``), the face does what a DOTS robot's drivers do:

    publishes   odom               nav_msgs/Odometry at odom_hz: twist = the sensed velocity
                                   (v_sense, noisy) in the body frame; pose dead-reckoned with an
                                   encoder yaw that starts at 0 and drifts (DOTS's odom yaw does;
                                   the robot must not use it)
                sensor/compass     std_msgs/Float32 at compass_hz: the true heading + noise
                camN_tags          dsa_msgs/TagDetections at tags_hz, one per camera: the world's
                                   sightings as tag poses in that camera's optical frame
                                   (protocol/tags.py); or, with ``observations="direct"``,
                dsa/observations   dsa_msgs/Observations straight from the sightings
    subscribes  cmd_vel            geometry_msgs/Twist, body frame -> the robot's Command; a
                                   robot without a cmd_vel for cmd_timeout stands still
                dsa/telemetry      dsa_msgs/Telemetry (diagnostic): p_robot for r_error

Imperfections a robot's stack has: every sensor message is dropped with probability
``drop`` and delayed by U(0, ``jitter``) s; headings turn at up to ``yaw_rate``.

Rules:
1. Robots talk to each other directly; the face neither gates nor relays their packets. It
   only counts them (ROS 2: ``/dsa/<swarm>/radio/robot_<id>``, dsa_msgs/Packet; Zenoh:
   ``dsa/<swarm>/radio/**``), by wire type, in wire bytes and in message bytes. So radio
   range here is the robots' "seen within 1 s" rule, not the world's.
2. r_error is computed every tick against the ground truth at each telemetry's stamp (a
   short history of positions is kept), so a 10 Hz telemetry gives a per-tick r_error; t_conv
   is the authors' definition on it (below 2 sigma_position on 60 ticks), in simulated
   seconds from the moment every robot reports (``wait_robots`` holds the world still until
   then). Times and rates in the report are on the robots' clock.
3. The face gives the run's epoch (its start time): ROS 2, latched on ``/dsa/<swarm>/epoch``
   (std_msgs/Float64); Zenoh, the time service on ``dsa/<swarm>/time/arena``.
4. Malformed cmd_vel or telemetry samples are counted and dropped, never raised.
"""

from __future__ import annotations

import argparse
import bisect
import heapq
import json
import math
import signal
import sys
import threading
import time
from collections import Counter, deque
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from protocol import dots as dk
from protocol import keys, paper, ros2
from protocol import tags as tg
from protocol.frames import Command, Telemetry
from protocol.wire import ProtocolError
from world.core import World
from world.metrics import r_error_of
from world.params import WorldParams
from world.radio import TYPE_NAMES, type_index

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


class RosFace:
    """The world core in real time, seen through DOTS-like topics (module docstring)."""

    def __init__(self, o: FaceOptions) -> None:
        if o.twist_frame not in TWIST_FRAMES:
            raise ValueError(f"twist frame {o.twist_frame!r}: use body or world")
        if o.transport not in TRANSPORTS:
            raise ValueError(f"transport {o.transport!r}: use ros2 or zenoh")
        if o.clock not in ("sim", "wall"):
            raise ValueError(f"clock {o.clock!r}: use sim or wall")
        if o.pace not in PACES:
            raise ValueError(f"pace {o.pace!r}: use robots or wall")
        if o.observations not in OBSERVATIONS:
            raise ValueError(f"observations {o.observations!r}: use tags or direct")
        if not (0.0 <= o.drop < 1.0 and o.jitter >= 0.0):
            raise ValueError(f"--drop {o.drop} must be in [0, 1) and --jitter {o.jitter} >= 0")
        for name in ("odom_hz", "compass_hz", "tags_hz"):
            if not getattr(o, name) > 0:
                raise ValueError(f"--{name.replace('_', '-')} must be > 0")
        self.o = o
        self.swarm = keys.check_swarm(o.swarm)
        if o.robots < 0:
            raise ValueError(f"--robots {o.robots}: use 0 (arena services only) or more")
        self.params = WorldParams.from_dict({"n_robots": max(o.robots, 1), "arena": o.arena, **o.world})
        self.world = World(self.params, o.seed) if o.robots else None
        self.ids = self.world.robot_ids if self.world is not None else []
        self.arena_only = self.world is None
        """--robots 0: no simulation, only the arena's services (router, time, radio count)."""
        self.tags = o.tag_params()
        n = len(self.ids)
        self.lock = threading.Lock()
        self.cmd: list[tuple[float, float] | None] = [None] * n
        self.cmd_rx = [0] * n
        """now_ns() when each robot's last cmd_vel arrived."""
        self.cmd_n = [0] * n
        """cmd_vel samples received per robot (pacing waits for the next one)."""
        self._cmd_arrived = threading.Condition(self.lock)
        self.tel: list[ros2.TelemetryMsg | None] = [None] * n
        self.garbage: Counter = Counter()
        self.no_attachment: Counter = Counter()
        self.radio_bytes = np.zeros((max(n, 1), len(TYPE_NAMES)), dtype=np.int64)
        self.radio_msg_bytes = 0
        """Bytes of the messages that carried the packets (CDR for ROS 2, = wire bytes on Zenoh)."""
        self.radio_packets = 0
        self.radio_foreign = 0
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
        self.start_ns = time.time_ns()
        self.epoch_ns = round(o.epoch * 1e9) if o.epoch is not None else self.start_ns
        self.sim_clock = o.clock == "sim" and o.transport == "ros2"
        self.paced = self.sim_clock and o.pace == "robots"
        self._lagging: dict[int, int] = {}
        """Robots not waited for -> their cmd_vel count when they missed the deadline."""
        self.pace_timeouts = 0
        """Ticks on which some robot missed pace_timeout."""
        self._now = self.start_ns
        self.stop = threading.Event()
        self.transport: RclpyTransport | ZenohTransport | None = None
        """Set by run_face before run()."""
        self._queue: list[tuple[int, int, int, str, bytes]] = []
        self._qseq = 0
        self._gt_t: deque[int] = deque()
        self._gt_p: deque[np.ndarray] = deque()
        self.series: list[tuple[float, float, int]] = []
        self.late = 0
        self.caught_up = 0
        self.channels = self._channels()

    def log(self, msg: str) -> None:
        print(f"ros-face: {msg}", file=sys.stderr, flush=True)

    def ns(self, rid: int) -> str:
        return ros2.check_namespace(self.o.namespace.format(id=rid))

    def now_ns(self) -> int:
        """The face's clock: the world's time on the epoch (sim), else the system clock."""
        if self.sim_clock:
            return self.start_ns + round(self.world.t * 1e9) if self.world is not None else self.start_ns
        return time.time_ns()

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

    def radio_topic(self, rid: int) -> str:
        return dk.ros_radio_topic(self.swarm, rid)

    # --- inputs (transport threads) ----------------------------------------------------------

    def _attachment_ok(self, topic: str, attachment: bytes | None, expected: bool) -> bool:
        if attachment is None:
            if expected:
                self.no_attachment[topic] += 1
            return True
        try:
            ros2.decode_attachment(attachment)
        except ProtocolError:
            self.garbage[topic] += 1
            return False
        return True

    def on_cmd(self, rid: int, data: bytes, attachment: bytes | None = None, expected: bool = False) -> None:
        with self.lock:
            if not self._attachment_ok("cmd_vel", attachment, expected):
                return
            try:
                vx, vy, _ = ros2.decode_twist(data)
            except ProtocolError:
                self.garbage["cmd_vel"] += 1
                return
            self.cmd[rid] = (vx, vy)
            self.cmd_rx[rid] = self._now
            self.cmd_n[rid] += 1
            self._cmd_arrived.notify_all()

    def on_tel(self, rid: int, data: bytes, attachment: bytes | None = None, expected: bool = False) -> None:
        with self.lock:
            if not self._attachment_ok("telemetry", attachment, expected):
                return
            try:
                tel = ros2.decode_telemetry(data)
            except ProtocolError:
                self.garbage["telemetry"] += 1
                return
            if tel.robot_id != rid:
                self.garbage["telemetry"] += 1
                return
            self.tel[rid] = tel

    def on_radio(self, src: int, payload: bytes, msg_bytes: int) -> None:
        """One packet seen on the radio (counted only)."""
        with self.lock:
            if src >= len(self.radio_bytes):
                if not self.arena_only or src > 0xFFFF:
                    self.radio_foreign += 1
                    return
                grow = np.zeros((src + 1 - len(self.radio_bytes), len(TYPE_NAMES)), dtype=np.int64)
                self.radio_bytes = np.vstack([self.radio_bytes, grow])
            self.radio_bytes[src, type_index(payload)] += len(payload)
            self.radio_msg_bytes += msg_bytes
            self.radio_packets += 1

    def on_radio_foreign(self) -> None:
        with self.lock:
            self.radio_foreign += 1

    # --- the realtime loop ------------------------------------------------------------------

    def yaw(self, rid: int, now_ns: int) -> float:
        return float(self.yaw0[rid] + self.yaw_w[rid] * (now_ns - self.start_ns) * 1e-9)

    def _due(self, rid: int, k: int, hz: float, tick: int, span: int = 1) -> bool:
        """Sensor k of robot rid publishes on this tick (its own rate and phase), or was due in the
        ``span - 1`` ticks before it that the face skipped while catching up."""
        per = self.params.physics_hz / hz
        ph = self.phase[rid, k]
        return math.floor((tick + 1) / per + ph) > math.floor((tick + 1 - span) / per + ph)

    def _send(self, rid: int, channel: str, payload: bytes, now_ns: int) -> None:
        """Through the imperfections: dropped with probability drop, else delayed by U(0, jitter)."""
        self.sent[channel] += 1
        if self.o.drop and self.rng.random() < self.o.drop:
            self.dropped[channel] += 1
            return
        delay = int(self.rng.uniform(0.0, self.o.jitter) * 1e9) if self.o.jitter else 0
        self._qseq += 1
        heapq.heappush(self._queue, (now_ns + delay, self._qseq, rid, channel, payload))

    def _flush(self, now_ns: int) -> None:
        q = self._queue
        while q and q[0][0] <= now_ns:
            _, _, rid, channel, payload = heapq.heappop(q)
            assert self.transport is not None  # run_face sets it before the run
            self.transport.publish(rid, channel, payload)

    def _sense(self, frames, now_ns: int, span: int = 1) -> None:
        """Publish what is due of every robot's sensors; ``span`` ticks have passed since the last call."""
        o = self.o
        body = o.twist_frame == "body"
        stamp = now_ns * 1e-9
        assert self.world is not None  # robots are sensed only with robots
        tick = self.world.tick
        for f in frames:
            rid = f.robot_id
            ns = self.ns(rid)
            vx, vy = f.v_sense
            yaw = self.yaw(rid, now_ns)
            bx, by = _rotate(vx, vy, -yaw) if body else (vx, vy)
            # the encoders' yaw: starts at 0, follows the true turn rate plus a bias
            dt = f.dt * span
            self.enc_yaw[rid] += (self.yaw_w[rid] + self.enc_bias[rid]) * dt
            ex, ey = _rotate(bx, by, self.enc_yaw[rid])
            self.pose[rid] += (ex * dt, ey * dt)
            if self._due(rid, 0, o.odom_hz, tick, span):
                od = ros2.Odom(stamp, float(self.pose[rid, 0]), float(self.pose[rid, 1]), float(self.enc_yaw[rid]),
                               bx, by, float(self.yaw_w[rid] + self.enc_bias[rid]))
                self._send(rid, "odom", ros2.encode_odometry(od, "odom", f"{ns.strip('/')}/base_link"), now_ns)
            if self._due(rid, 1, o.compass_hz, tick, span):
                h = yaw + (self.rng.normal(0.0, o.compass_sigma) if o.compass_sigma else 0.0) if body else 0.0
                self._send(rid, "compass", ros2.encode_compass(math.atan2(math.sin(h), math.cos(h))), now_ns)
            if self._due(rid, 2, o.tags_hz, tick, span):
                if o.observations == "direct":
                    self._send(rid, "observations", ros2.encode_observations(stamp, ns, f.sightings), now_ns)
                else:
                    per_cam: dict[str, list] = {c.name: [] for c in self.tags.cameras}
                    for sg in f.sightings:
                        d = tg.tags_from_sighting(self.tags, yaw if body else 0.0, sg)
                        if d is not None:
                            cam, tid, pos, q = d
                            per_cam[cam.name].append(ros2.TagPose(tid, pos, q))
                    for name, tl in per_cam.items():
                        self._send(rid, name, ros2.encode_tags(stamp, f"{ns.strip('/')}/{name}", tl), now_ns)

    def _commands(self, tick: int, now_ns: int, hold_still: bool) -> dict[int, Command]:
        body = self.o.twist_frame == "body"
        timeout = self.o.cmd_timeout * 1e9
        out = {}
        with self.lock:
            for rid in self.ids:
                v = self.cmd[rid]
                if v is None or hold_still or now_ns - self.cmd_rx[rid] > timeout:
                    v = (0.0, 0.0)
                elif body:
                    v = _rotate(v[0], v[1], self.yaw(rid, now_ns))
                t = self.tel[rid]
                tel = None if t is None else Telemetry(
                    p_robot=t.p_robot, sigma=t.sigma, converged=t.converged, n_met=t.n_met, t_met_half=t.t_met_half,
                    flops=t.flops, damping_ops=t.damping_ops, n_variables=t.n_variables, n_factors=t.n_factors,
                    state=t.state, protocol_errors=t.protocol_errors)
                out[rid] = Command(rid, tick, v, (), tel)
        return out

    def _record_gt(self, now_ns: int, history_ns: int) -> None:
        """Keep the ground truth of the last ``history_ns`` for r_error at telemetry stamps."""
        assert self.world is not None  # only with robots
        self._gt_t.append(now_ns)
        self._gt_p.append(self.world.ground_truth()["positions"])
        while self._gt_t and now_ns - self._gt_t[0] > history_ns:
            self._gt_t.popleft()
            self._gt_p.popleft()

    def _await_commands(self, before: list[int]) -> None:
        """Wait until every running robot has sent a cmd_vel since ``before`` (its answer to this
        tick's /clock), at most pace_timeout; robots that miss it are not waited for until they
        answer again (a stopped robot costs one timeout, not one per tick)."""
        deadline = time.monotonic() + self.o.pace_timeout
        with self._cmd_arrived:
            self._lagging = {r: n for r, n in self._lagging.items() if self.cmd_n[r] == n}
            waiting = [r for r in self.ids if before[r] > 0 and r not in self._lagging]
            while not self.stop.is_set():
                late = [r for r in waiting if self.cmd_n[r] == before[r]]
                if not late:
                    return
                left = deadline - time.monotonic()
                if left <= 0:
                    self._lagging.update({r: self.cmd_n[r] for r in late})
                    self.pace_timeouts += 1
                    return
                self._cmd_arrived.wait(min(left, 0.05))

    def _gt_at(self, stamp_ns: int) -> np.ndarray:
        i = bisect.bisect_left(self._gt_t, stamp_ns)
        if i >= len(self._gt_t):
            i = len(self._gt_t) - 1
        elif i > 0 and stamp_ns - self._gt_t[i - 1] < self._gt_t[i] - stamp_ns:
            i -= 1
        return self._gt_p[i]

    def r_error_now(self) -> tuple[float, int]:
        """(r_error [m], robots reporting): ground truth matched to each telemetry's stamp."""
        with self.lock:
            tels = [(rid, t) for rid, t in enumerate(self.tel) if t is not None]
        if not tels or not self._gt_t:
            return math.nan, 0
        gt = np.array([self._gt_at(int(t.stamp * 1e9))[rid] for rid, t in tels])
        p = np.array([t.p_robot for _, t in tels])
        return r_error_of(gt, p), len(tels)

    def clock_s(self, now_ns: int) -> float:
        """Seconds of the face clock (the robots' time: simulated with /clock, else the system's) since start."""
        return (now_ns - self.start_ns) * 1e-9

    def run(self) -> dict:
        """Step the world at physics_hz of wall time until a stop; the report's times are on the face clock.

        With /clock the robots live on simulated time, so a face that falls behind real time on a
        loaded machine (``late_resyncs``) slows the robots' world down with it instead of
        starving them: t_conv, hold and bandwidth are per simulated second, as in ``dsa sim``.
        Robots on the wall clock (Zenoh transport, ``--clock wall``) integrate their odometry
        over wall time, so there a face that falls behind catches the world up (physics only,
        up to 0.25 s at once; ``caught_up_ticks``) rather than let simulated time lag theirs.
        """
        if self.arena_only:
            return self._run_arena_only()
        o = self.o
        w = self.world
        assert w is not None  # not arena_only
        n = len(self.ids)
        period_ns = round(1e9 / self.params.physics_hz)
        wall0 = time.monotonic_ns()
        deadline = wall0 + int(o.duration * 1e9)
        wait_until = wall0 + int(o.wait_robots * 1e9)
        next_ns = wall0
        run = _Progress()
        history_ns = int(10e9)
        threshold = 2 * paper.SIGMA_POSITION
        ticks_below = 0
        reason = "duration"
        catch_up = not self.sim_clock
        while not self.stop.is_set():
            mono = time.monotonic_ns()
            if mono >= deadline:
                break
            if mono < next_ns:
                self.stop.wait((next_ns - mono) * 1e-9)
                continue
            span = 1
            if mono - next_ns > 0.25e9:
                self.late += 1
                next_ns = mono
            elif catch_up and mono - next_ns >= period_ns:
                hold_still = run.all_clock is None and mono < wait_until
                for _ in range((mono - next_ns) // period_ns):
                    now_ns = self.now_ns()
                    self._record_gt(now_ns, history_ns)
                    w.step(self._commands(w.tick, now_ns, hold_still))
                    next_ns += period_ns
                    span += 1
                self.caught_up += span - 1
            next_ns += period_ns
            now_ns = self.now_ns()
            with self.lock:
                self._now = now_ns
            frames = w.frames()
            self._record_gt(now_ns, history_ns)
            self._sense(frames, now_ns, span)
            self._flush(now_ns)
            with self.lock:
                answered = list(self.cmd_n)
            assert self.transport is not None  # run_face sets it before the run
            self.transport.publish_clock(now_ns)
            if self.paced:
                self._await_commands(answered)
            r, k = self.r_error_now()
            clock = self.clock_s(now_ns)
            run.r_last = r
            if k == n and run.all_clock is None:
                run.all_wall, run.all_clock, run.all_sim, run.r_first = (mono - wall0) * 1e-9, clock, w.t, r
                with self.lock:  # the radio's rates count from here, as the span they are divided by
                    run.radio_at_all, run.msg_bytes_at_all = self.radio_bytes.copy(), self.radio_msg_bytes
                if o.verbose:
                    self.log(f"all {n} robots reporting after {run.all_wall:.1f} s; r_error {r:.3f} m")
            if run.all_clock is not None and k == n and r < threshold and run.t_conv is None:
                ticks_below += span
                if ticks_below >= paper.CONV_TICKS:
                    run.t_conv = w.t - run.all_sim  # simulated seconds, as dsa sim's t_conv
                    if o.verbose:
                        self.log(f"t_conv {run.t_conv:.2f} s (simulated), r_error {r:.3f} m")
                    if o.stop_at_conv:
                        reason = "converged"
                        break
            if o.sim_duration is not None and run.all_clock is not None and w.t - run.all_sim >= o.sim_duration:
                reason = "sim_duration"
                break
            hold_still = run.all_clock is None and mono < wait_until
            w.step(self._commands(w.tick, now_ns, hold_still))
            if clock - run.last_sample >= 0.5:
                run.last_sample = clock
                self.series.append((round(clock, 2), r, k))
                if o.verbose and len(self.series) % 10 == 0:
                    self.log(f"t={clock:5.1f} s  r_error={r:.3f} m  reporting {k}/{n}")
            if o.stop_below is not None and k == n and math.isfinite(r):
                if r < o.stop_below:
                    run.below_since = clock if run.below_since is None else run.below_since
                    if clock - run.below_since >= o.hold:
                        reason = "converged"
                        break
                else:
                    run.below_since = None
        else:
            reason = "signal"
        run.end_clock = self.clock_s(self.now_ns())
        return self.report((time.monotonic_ns() - wall0) * 1e-9, run, reason)

    def _run_arena_only(self) -> dict:
        wall0 = time.monotonic()
        self.stop.wait(self.o.duration)
        wall = time.monotonic() - wall0
        with self.lock:
            senders = int((self.radio_bytes.sum(axis=1) > 0).sum())
            return {"backend": f"ros2-face/{self.o.transport}", "stop": "signal" if self.stop.is_set() else "duration",
                    "robots": 0, "wall_s": wall, "radio_packets": self.radio_packets,
                    "radio_bytes_per_s_per_sender": float(self.radio_bytes.sum() / max(1, senders) / wall)
                    if wall > 0 else 0.0, "radio_senders": senders}

    def report(self, wall: float, run: _Progress, reason: str) -> dict:
        o = self.o
        assert self.world is not None  # a report is of a run with robots (not arena_only)
        n = len(self.ids)
        rs = [r for _, r, k in self.series if k == n and math.isfinite(r)]
        tail = [r for t, r, k in self.series if k == n and math.isfinite(r) and t >= run.end_clock - 3.0]
        res = self.world.results()
        # bandwidth per second of the robots' clock, from every robot reporting to the end
        span = run.end_clock - (run.all_clock if run.all_clock is not None else 0.0)
        per = 1.0 / (n * span) if span > 0 else 0.0
        with self.lock:
            radio = self.radio_bytes.copy()
            if run.radio_at_all is not None:
                radio[: len(run.radio_at_all)] -= run.radio_at_all
            msg_bytes = self.radio_msg_bytes - run.msg_bytes_at_all
            out = {
                "backend": f"ros2-face/{o.transport}",
                "stop": reason,
                "robots": n,
                "arena_m": self.params.arena,
                "seed": o.seed,
                "observations": o.observations,
                "clock": "sim" if self.sim_clock else "wall",
                "wall_s": wall,
                "simulated_s": self.world.t,
                "rtf": self.world.t / wall if wall > 0 else None,
                "late_resyncs": self.late,
                "caught_up_ticks": self.caught_up,
                "pace": "robots" if self.paced else "wall",
                "pace_timeouts": self.pace_timeouts,
                "t_all_reporting_s": run.all_clock,
                "t_all_reporting_wall_s": run.all_wall,
                "t_conv_s": run.t_conv,
                "r_error_first_m": _f(run.r_first),
                "r_error_m": _f(run.r_last),
                "r_error_final_m": float(np.median(tail)) if tail else None,
                "r_error_min_m": min(rs) if rs else None,
                "t_below_s": None if run.below_since is None or run.all_clock is None
                else run.below_since - run.all_clock,
                "robots_reporting": sum(t is not None for t in self.tel),
                "robots_converged_flag": sum(bool(t and t.converged) for t in self.tel),
                "radio_bytes_per_s_per_robot": float(radio.sum() * per),
                "radio_message_bytes_per_s_per_robot": float(msg_bytes * per),
                "radio_by_type": {name: float(radio[:, k].sum() * per) for k, name in enumerate(TYPE_NAMES)},
                "radio_packets": self.radio_packets,
                "radio_foreign": self.radio_foreign,
                "sensor_messages": dict(self.sent),
                "sensor_dropped": dict(self.dropped),
                "garbage": dict(self.garbage),
                "no_attachment": dict(self.no_attachment),
                "shell_garbage": sum(t.garbage for t in self.tel if t is not None),
                "protocol_errors": sum(t.protocol_errors for t in self.tel if t is not None),
                "world_r_error_m": res.get("r_error_m"),
                "flops_per_s_per_robot": res.get("flops_per_s_per_robot"),
                "series": self.series,
            }
        return out


@dataclass
class _Progress:
    """Where a run stands: when every robot first reported (wall, face clock, simulated), t_conv."""

    all_wall: float | None = None
    all_clock: float | None = None
    all_sim: float = 0.0
    r_first: float | None = None
    r_last: float | None = None
    t_conv: float | None = None
    below_since: float | None = None
    """Face clock [s] since r_error has stayed below stop_below."""
    last_sample: float = -math.inf
    end_clock: float = 0.0
    radio_at_all: np.ndarray | None = None
    """Radio bytes per sender and type when every robot first reported (rates count from there)."""
    msg_bytes_at_all: int = 0


def _rotate(x: float, y: float, a: float) -> tuple[float, float]:
    c, s = math.cos(a), math.sin(a)
    return c * x - s * y, s * x + c * y


def _f(x):
    return None if x is None or not math.isfinite(x) else float(x)


# --- transports ----------------------------------------------------------------------------------


class ZenohTransport:
    """rmw_zenoh's keys, CDR and attachments over a Zenoh session (for agent/dots.py's shell)."""

    expects_attachments = True

    def __init__(self, face: RosFace) -> None:
        from protocol import session as zs

        self.zs = zs
        self.face = face
        o = face.o
        st = zs.client_settings(o.connect) if o.connect and not o.listen else zs.router_settings(o.listen)
        self.session = s = zs.open_session(st)
        self._keep: list = []
        self._pubs: dict[tuple[int, str], tuple] = {}
        d = o.domain
        for rid in face.ids:
            ns = face.ns(rid)
            for channel, (topic, msgtype) in face.channels.items():
                key = ros2.topic_key(d, ros2.topic_name(ns, topic), msgtype)
                pub = ros2.Publication(key, msgtype, ros2.make_gid(f"face/{key}"))
                zp = s.declare_publisher(key, express=True)
                self._keep.append(zp)
                self._pubs[(rid, channel)] = (pub, zp)
            ckey = ros2.subscription_key(d, ros2.topic_name(ns, o.cmd_topic), ros2.TWIST)
            tkey = ros2.subscription_key(d, ros2.topic_name(ns, o.telemetry_topic), ros2.TELEMETRY)
            self._keep.append(s.declare_subscriber(ckey, zs.direct_callback(
                lambda smp, r=rid: face.on_cmd(r, zs.payload_bytes(smp), self._att(smp), True))))
            self._keep.append(s.declare_subscriber(tkey, zs.direct_callback(
                lambda smp, r=rid: face.on_tel(r, zs.payload_bytes(smp), self._att(smp), True))))
        self._keep.append(s.declare_subscriber(dk.radio_all(face.swarm), zs.direct_callback(self._on_radio)))
        self._keep.append(s.declare_queryable(dk.time_arena(face.swarm), zs.direct_callback(self._on_time)))

    @staticmethod
    def _att(sample) -> bytes | None:
        return None if sample.attachment is None else sample.attachment.to_bytes()

    def publish_clock(self, now_ns: int) -> None:
        """The Zenoh path runs on the system clock."""

    def publish(self, rid: int, channel: str, payload: bytes) -> None:
        pub, zp = self._pubs[(rid, channel)]
        zp.put(payload, attachment=pub.attach(time.time_ns()))

    def _on_radio(self, sample) -> None:
        try:
            _, src = dk.parse_radio_key(self.face.swarm, self.zs.key_of(sample))
        except ProtocolError:
            self.face.on_radio_foreign()
            return
        data = self.zs.payload_bytes(sample)
        self.face.on_radio(src, data, len(data))

    def _on_time(self, query) -> None:
        try:
            query.reply(dk.time_arena(self.face.swarm),
                        dk.encode_time_reply(dk.TimeReply(time.time_ns(), self.face.epoch_ns)))
        except Exception:  # noqa: BLE001 -- never raise on Zenoh's thread
            pass

    def close(self) -> None:
        self.zs.close(self.session)
        self._keep.clear()


class RclpyTransport:
    """A real ROS 2 node, ``/dsa_world``: raw CDR (protocol/ros2.py) through rclpy's publishers.

    Needs rclpy, the standard message packages and dsa_msgs (deploy/ros2/dsa_msgs), importable
    in this process (docs/dots.md, "Install").
    """

    expects_attachments = False

    def __init__(self, face: RosFace) -> None:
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


def run_face(o: FaceOptions, json_out: bool = False) -> int:
    try:
        face = RosFace(o)
    except ValueError as exc:  # SettingsError included
        print(f"ros-face: {exc}", file=sys.stderr)
        return 2

    def on_signal(signum, _frame) -> None:
        face.stop.set()

    old = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGTERM, signal.SIGINT)}
    try:
        try:
            face.transport = RclpyTransport(face) if o.transport == "ros2" else ZenohTransport(face)
        except RuntimeError as exc:
            face.log(str(exc).splitlines()[0])
            return 1
        except Exception as exc:  # noqa: BLE001 -- zenoh.ZError and rclpy errors: one line
            where = ", ".join(o.listen or o.connect) or "tcp/127.0.0.1:7447"
            face.log(f"cannot open the {o.transport} transport ({where}): {exc}".splitlines()[0])
            return 1
        if o.verbose and face.arena_only:
            face.log(f"arena services for swarm {o.swarm!r} ({o.transport})")
        elif o.verbose:
            face.log(f"{len(face.ids)} robots in a {o.arena:g} m arena, namespaces {o.namespace}, "
                     f"swarm {o.swarm!r}, {o.transport}, {o.observations}")
        out = face.run()
    finally:
        if face.transport is not None:
            face.transport.close()
        for sig, h in old.items():
            signal.signal(sig, h)
    if json_out:
        print(json.dumps(out))
    elif face.arena_only:
        print(f"{out['stop']}: arena services for {out['wall_s']:.0f} s, {out['radio_packets']} radio packets "
              f"from {out['radio_senders']} robots")
    else:
        print(f"{out['stop']}: {out['robots']} robots, {out['wall_s']:.1f} s wall, t_conv {out['t_conv_s']} s, "
              f"r_error first {out['r_error_first_m']} m, final {out['r_error_final_m']} m, "
              f"radio {out['radio_bytes_per_s_per_robot']:.0f} B/s/robot "
              f"({out['radio_message_bytes_per_s_per_robot']:.0f} B/s/robot as messages)")
    return 0


# --- command line ------------------------------------------------------------------------------


def add_arguments(p: argparse.ArgumentParser) -> None:
    d = FaceOptions()
    p.add_argument("--robots", type=int, default=5,
                   help="simulated robots; 0 = only the arena's services (router, time/epoch, radio count)")
    p.add_argument("--arena", type=float, default=2.5, help="arena side [m]")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--set", dest="settings", action="append", type=dk.parse_setting, default=[], metavar="NAME=VALUE",
                   help="a world setting (world/params.py), repeatable")
    p.add_argument("--transport", choices=TRANSPORTS, default="ros2",
                   help="ros2: a real ROS 2 node (rclpy); zenoh: rmw_zenoh's wire format over Zenoh")
    p.add_argument("--observations", choices=OBSERVATIONS, default="tags",
                   help="tags: camN_tags for the tag node; direct: dsa/observations")
    p.add_argument("--swarm", default=keys.DEFAULT_SWARM)
    p.add_argument("--domain", type=int, default=0, help="zenoh: ROS_DOMAIN_ID in the keys")
    p.add_argument("--namespace", default="/robot_{id}", help="namespace pattern of robot {id}")
    p.add_argument("--listen", action="append", default=None, metavar="ENDPOINT",
                   help="zenoh: host the Zenoh router here (default tcp/127.0.0.1:7447)")
    p.add_argument("--connect", action="append", default=None, metavar="ENDPOINT",
                   help="zenoh: join an existing Zenoh router instead")
    p.add_argument("--twist-frame", choices=TWIST_FRAMES, default="body")
    p.add_argument("--yaw-rate", type=float, default=d.yaw_rate, help="max simulated heading rate [rad/s]")
    p.add_argument("--yaw-drift", type=float, default=d.yaw_drift, help="max odom (encoder) yaw drift [rad/s]")
    p.add_argument("--compass-sigma", type=float, default=d.compass_sigma, help="compass noise [rad]")
    p.add_argument("--odom-hz", type=float, default=d.odom_hz)
    p.add_argument("--compass-hz", type=float, default=d.compass_hz)
    p.add_argument("--tags-hz", type=float, default=d.tags_hz, help="camera (tag detection) rate [Hz]")
    p.add_argument("--cameras", type=int, default=d.cameras, help="cameras around each robot")
    p.add_argument("--drop", type=float, default=d.drop, help="probability a sensor message is lost")
    p.add_argument("--jitter", type=float, default=d.jitter, help="sensor messages delayed by U(0, this) [s]")
    p.add_argument("--clock", choices=("sim", "wall"), default="sim",
                   help="ros2: publish the world's time on /clock (robots need use_sim_time:=true), or wall")
    p.add_argument("--pace", choices=PACES, default=d.pace,
                   help="sim clock: advance /clock when every robot has answered (robots) or in real time (wall)")
    p.add_argument("--pace-timeout", type=float, default=d.pace_timeout,
                   help="robots pace: wait at most this long for a robot's cmd_vel [s of wall time]")
    p.add_argument("--cmd-timeout", type=float, default=0.5, help="stand still without cmd_vel for this long [s]")
    p.add_argument("--duration", type=float, default=120.0, help="wall-clock seconds to run at most")
    p.add_argument("--stop-at-conv", action="store_true",
                   help="stop at t_conv (r_error below 2 sigma_position on 60 ticks, the authors' definition)")
    p.add_argument("--sim-duration", type=float, default=None,
                   help="stop this many simulated seconds after every robot reported")
    p.add_argument("--stop-below", type=float, default=None, help="stop once r_error < this [m] ...")
    p.add_argument("--hold", type=float, default=3.0, help="... for this long [s of the face clock]")
    p.add_argument("--wait-robots", type=float, default=0.0,
                   help="hold the robots still until all report, at most this long [s]")
    p.add_argument("--epoch", type=float, default=None, help="epoch to offer [UNIX s] (default: now)")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.add_argument("-v", "--verbose", action="store_true")


def options_from_args(a: argparse.Namespace) -> FaceOptions:
    return FaceOptions(robots=a.robots, arena=a.arena, seed=a.seed, world=dict(a.settings), transport=a.transport,
                       observations=a.observations, swarm=a.swarm, domain=a.domain, namespace=a.namespace,
                       listen=tuple(a.listen or ()), connect=tuple(a.connect or ()), twist_frame=a.twist_frame,
                       yaw_rate=a.yaw_rate, yaw_drift=a.yaw_drift, compass_sigma=a.compass_sigma,
                       odom_hz=a.odom_hz, compass_hz=a.compass_hz, tags_hz=a.tags_hz, cameras=a.cameras,
                       drop=a.drop, jitter=a.jitter, clock=a.clock, pace=a.pace,
                       pace_timeout=a.pace_timeout, cmd_timeout=a.cmd_timeout, duration=a.duration,
                       stop_at_conv=a.stop_at_conv, sim_duration=a.sim_duration, stop_below=a.stop_below,
                       hold=a.hold, wait_robots=a.wait_robots, epoch=a.epoch,
                       verbose=a.verbose)


def run_from_args(a: argparse.Namespace) -> int:
    try:
        o = options_from_args(a)
        keys.check_swarm(o.swarm)
        if o.transport == "ros2":
            dk.ros_radio_topic(o.swarm, 0)
        ros2.check_domain(o.domain)
        ros2.check_namespace(o.namespace.format(id=0))
    except (ValueError, KeyError, IndexError, ProtocolError) as exc:
        print(f"ros-face: {exc}", file=sys.stderr)
        return 2
    return run_face(o, a.json)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m world.ros_face", description=__doc__.split("\n")[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    add_arguments(ap)
    return run_from_args(ap.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
