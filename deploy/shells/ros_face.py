"""The emulator's ROS 2 face: every simulated robot as a DOTS-like ROS 2 robot.

    dsa dots world --robots 4 --arena 2.5                 a real ROS 2 node (rclpy)
    dsa dots world --transport zenoh --listen tcp/127.0.0.1:7447   rmw_zenoh's wire format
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

Parts: the drivers (what each robot publishes, its imperfections, its heading), the face's
options and the ground-truth history are pure (world/dots_face.py); this module runs them in
real time (inputs from the transport threads, the tick loop, the pacing, the report); the
transports are deploy/shells/ros_face_rclpy.py and ros_face_zenoh.py; the command line is
deploy/cli/dots_world.py.
"""

from __future__ import annotations

import json
import math
import signal
import sys
import threading
import time
from collections import Counter
from dataclasses import dataclass

import numpy as np

from dsa.protocol import dots_radio as dk
from dsa.protocol import keys, paper, ros2
from dsa.protocol.frames import Command
from dsa.protocol.wire import ProtocolError
from dsa.shells.ros_face_rclpy import RclpyTransport
from dsa.shells.ros_face_zenoh import ZenohTransport
from dsa.world.core import World
from dsa.world.dots_face import (
    OBSERVATIONS,
    PACES,
    TRANSPORTS,
    TWIST_FRAMES,
    FaceDrivers,
    FaceOptions,
    TruthHistory,
    telemetry_of,
)
from dsa.world.radio import TYPE_NAMES, type_index
from dsa.world.world_params import WorldParams

__all__ = ["OBSERVATIONS", "PACES", "TRANSPORTS", "TWIST_FRAMES", "FaceOptions", "RosFace", "run_face"]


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
        n = len(self.ids)
        self.start_ns = time.time_ns()
        self.drivers = FaceDrivers(o, self.params, n, self.start_ns)
        """What each robot publishes, and its heading (world/dots_face.py)."""
        self.channels = self.drivers.channels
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
        self.truth = TruthHistory()
        self.series: list[tuple[float, float, int]] = []
        self.late = 0
        self.caught_up = 0

    def log(self, msg: str) -> None:
        print(f"ros-face: {msg}", file=sys.stderr, flush=True)

    def ns(self, rid: int) -> str:
        return self.drivers.ns(rid)

    def now_ns(self) -> int:
        """The face's clock: the world's time on the epoch (sim), else the system clock."""
        if self.sim_clock:
            return self.start_ns + round(self.world.t * 1e9) if self.world is not None else self.start_ns
        return time.time_ns()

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

    def _flush(self, now_ns: int) -> None:
        for rid, channel, payload in self.drivers.pop_due(now_ns):
            assert self.transport is not None  # run_face sets it before the run
            self.transport.publish(rid, channel, payload)

    def _commands(self, tick: int, now_ns: int, hold_still: bool) -> dict[int, Command]:
        timeout = self.o.cmd_timeout * 1e9
        out = {}
        with self.lock:
            for rid in self.ids:
                v = self.cmd[rid]
                if v is None or hold_still or now_ns - self.cmd_rx[rid] > timeout:
                    v = (0.0, 0.0)
                else:
                    v = self.drivers.velocity(rid, v, now_ns)
                t = self.tel[rid]
                out[rid] = Command(rid, tick, v, (), None if t is None else telemetry_of(t))
        return out

    def _record_gt(self, now_ns: int, history_ns: int) -> None:
        """Keep the ground truth of the last ``history_ns`` for r_error at telemetry stamps."""
        assert self.world is not None  # only with robots
        self.truth.record(now_ns, self.world.ground_truth()["positions"], history_ns)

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

    def r_error_now(self) -> tuple[float, int]:
        """(r_error [m], robots reporting): ground truth matched to each telemetry's stamp."""
        with self.lock:
            tels = [(rid, t) for rid, t in enumerate(self.tel) if t is not None]
        if not tels or not self.truth.t:
            return math.nan, 0
        return self.truth.r_error(tels), len(tels)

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
            self.drivers.sense(frames, w.tick, now_ns, span)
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
                "robot_states": [t.state if t is not None else None for t in self.tel],
                "robot_converged": [bool(t.converged) if t is not None else None for t in self.tel],
                "radio_bytes_per_s_per_robot": float(radio.sum() * per),
                "radio_message_bytes_per_s_per_robot": float(msg_bytes * per),
                "radio_by_type": {name: float(radio[:, k].sum() * per) for k, name in enumerate(TYPE_NAMES)},
                "radio_packets": self.radio_packets,
                "radio_foreign": self.radio_foreign,
                "sensor_messages": dict(self.drivers.sent),
                "sensor_dropped": dict(self.drivers.dropped),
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


def _f(x):
    return None if x is None or not math.isfinite(x) else float(x)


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
