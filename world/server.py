"""The world process: the transport-free World driven over Zenoh.

Rules:
1. The World core decides everything physical: sensing, range gating, byte counting,
   metrics. This shell only moves TickFrames and Commands and decides *when* to step:
   - lockstep: tick k+1 starts once every live, responsive robot's Command for tick k has
     arrived. Same seed and settings as ``dsa sim`` -> bit-identical results.
   - realtime: one tick per 1/physics_hz of wall clock. A Command that misses its tick's
     deadline applies at the next tick (its tx packets go then); late, missed and overrun
     ticks are counted and reported.
2. Nothing a peer sends can crash or hang the world. Every sample is validated; garbage is
   counted and dropped. A killed agent is noticed through its liveliness token: its robot is
   marked dead (stops, stays an obstacle) and the run goes on. A frozen agent is waited for
   ``cmd_timeout`` seconds; then the world proceeds with the robot's last command and stops
   waiting for it until it answers the current tick again. Tick frames are published with
   congestion control DROP, so a frozen reader cannot block the world.
3. No Python thread per subscriber: direct callbacks on Zenoh's receive threads only put
   samples into one queue; the world loop (the caller's thread) does all the work.
4. Join: the world waits up to ``join_timeout`` for every robot's liveliness token before
   tick 0. A robot whose agent is not there yet stays still (not in r_error, no frames); when
   its token appears later it is driven from the next tick on (the firmware starts at that
   tick's time). A robot that dies is not revived.

Zenoh accounting: the world counts every frame it publishes and every sample it receives,
with their serialized (msgpack) sizes, and reports them beside the naive protocol's figure.
Zenoh's own framing (a few bytes per message, batched) and TCP/IP headers are not included.
"""

from __future__ import annotations

import argparse
import json
import math
import queue
import signal
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

from protocol import framecodec, keys
from protocol import session as zs
from protocol.errors import SettingsError
from protocol.frames import Command
from protocol.wire import ProtocolError

CLOCKS = ("lockstep", "realtime")



@dataclass(frozen=True)
class ServerSettings:
    """How the world process runs (what the World core does not know)."""

    swarm: str = keys.DEFAULT_SWARM
    clock: str = "lockstep"
    """lockstep | realtime."""
    duration: float = 120.0
    """Simulated time to run [s]."""
    join_timeout: float = 60.0
    """Wait at most this long [s, wall] for every robot's agent before tick 0."""
    require_all: bool = False
    """Fail (SettingsError) instead of starting when not every agent joined in time."""
    cmd_timeout: float = 5.0
    """Lockstep: wait at most this long [s, wall] for a robot's Command, then proceed."""
    mode: str = "router"
    """router: host the Zenoh router in this process; client: join the routers in connect."""
    listen: Sequence[str] = ()
    connect: Sequence[str] = ()
    lease_ms: int | None = None
    progress_every: float = 0.25
    """Wall-clock interval between progress callbacks [s]."""

    def __post_init__(self) -> None:
        keys.check_swarm(self.swarm)
        if self.clock not in CLOCKS:
            raise SettingsError(f"unknown clock {self.clock!r}: choose lockstep or realtime")
        for name in ("duration", "join_timeout", "cmd_timeout"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise SettingsError(f"{name} must be a number >= 0, not {v!r}")
        if self.cmd_timeout <= 0:
            raise SettingsError("cmd_timeout must be > 0")
        if self.mode not in ("router", "client", "peer"):
            raise SettingsError(f"zenoh mode {self.mode!r} must be router, client or peer")

    def session_settings(self) -> zs.SessionSettings:
        if self.mode == "router":
            return zs.SessionSettings(mode="router", listen=tuple(self.listen) or (zs.endpoint(),),
                                      connect=tuple(self.connect), lease_ms=self.lease_ms)
        return zs.SessionSettings(mode=self.mode, listen=tuple(self.listen),
                                  connect=tuple(self.connect) or (zs.endpoint(),), lease_ms=self.lease_ms)


@dataclass
class Progress:
    """Handed to the progress callback."""

    tick: int
    ticks: int
    t: float
    """Simulated time [s]."""
    r_error: float | None
    wall: float
    """Wall time since tick 0 [s]."""
    rtf: float
    """Real-time factor so far: simulated / wall."""
    live: int
    dead: int


@dataclass
class _Counters:
    frames_out: int = 0
    frame_bytes_out: int = 0
    commands_in: int = 0
    command_bytes_in: int = 0
    control_bytes_out: int = 0
    config_replies: int = 0
    garbage: dict[str, int] = field(default_factory=lambda: {"cmd": 0, "other": 0})
    stale_commands: int = 0
    duplicate_commands: int = 0
    unexpected_commands: int = 0
    """Well-formed commands from robots that are not (or no longer) driven."""
    unknown_tokens: int = 0
    late_commands: int = 0
    late_ticks_max: int = 0
    late_ticks_sum: int = 0
    missed_commands: int = 0
    overruns: int = 0
    timeouts: int = 0


class WorldServer:
    """One world over Zenoh. ``with WorldServer(world, settings, config) as s: s.run()``.

    Threads: commands are decoded and filed on Zenoh's receive threads (under ``_lock``), which
    wake the world loop once the tick is complete; liveliness changes go through ``_events``
    to the world loop, the only thread that touches the World.
    """

    def __init__(self, world: Any, settings: ServerSettings, run_config: dict[str, Any]) -> None:
        """``world``: a world.core.World. ``run_config``: served to agents at
        ``dsa/<swarm>/config`` -- at least ``seed`` and ``firmware`` (FirmwareParams as a dict)."""
        self.world = world
        self.s = settings
        self.swarm = settings.swarm
        cfg = dict(run_config)
        cfg.setdefault("robot_ids", list(world.robot_ids))
        cfg.setdefault("clock", settings.clock)
        cfg.setdefault("swarm", settings.swarm)
        self._config_bytes = framecodec.encode_config(cfg)
        self.ids = list(world.robot_ids)
        self._idset = set(self.ids)
        self._dt = 1.0 / world.params.physics_hz
        self.c = _Counters()
        self.session: zs.Session | None = None
        self._keep: list = []
        self._pubs: dict[int, Any] = {}
        self._on_tick: Callable[[Any, dict[int, Command]], None] | None = None
        self._ended = False
        self._ended_at = 0.0
        # shared with the receive threads, under _lock:
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._events: queue.SimpleQueue = queue.SimpleQueue()
        self.joined: set[int] = set()
        self.dead: set[int] = set()
        self.unresponsive: set[int] = set()
        self.agent_garbage: dict[int, int] = {}
        self._k = -1
        """The tick whose commands are being collected."""
        self._open = False
        """Lockstep: commands for _k are still being collected."""
        self._waiting: set[int] = set()
        self._got: dict[int, Command] = {}
        self._pending: dict[int, list[Command]] = {}
        """Realtime: commands received and not applied yet, per robot, in arrival order."""
        self._applied: dict[int, int] = {}
        """Realtime: tick of the newest command applied, per robot."""
        self.events: dict[str, list[dict[str, Any]]] = {"dead": [], "frozen": [], "recovered": [],
                                                        "late_joined": [], "left_before_start": []}
        self._timeouts_by_robot: dict[int, int] = {}
        self.started = False
        self.absent_at_start: list[int] = []
        self.wall_start = 0.0
        self.wall_join = 0.0
        self.wall_run = 0.0
        self._cmd_prefix = keys.prefix(self.swarm) + "/cmd/"
        self._hcmd_prefix = keys.prefix(self.swarm) + "/hcmd/"
        self._host_prefix = keys.prefix(self.swarm) + "/host/"
        self.hosts: dict[int, frozenset[int]] = {}
        """Batching agent hosts: first id -> its robots (under _lock)."""
        self.host_of: dict[int, int] = {}
        self.host_garbage: dict[int, int] = {}
        self._host_pubs: dict[int, Any] = {}
        self._alive_prefix = keys.prefix(self.swarm) + "/alive/"
        self._world_key = keys.world_alive(self.swarm)

    # --- session -------------------------------------------------------------------------

    def __enter__(self) -> "WorldServer":
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close("run ended" if exc[0] is None else "world stopped")

    def open(self) -> None:
        self.session = s = zs.open_session(self.s.session_settings())
        cfg_bytes = self._config_bytes
        cfg_key = keys.config(self.swarm)
        events, wake = self._events, self._wake

        def on_live(sample: zs.Sample) -> None:
            events.put((str(sample.key_expr), sample.kind == zs.SampleKind.PUT))
            wake.set()

        def on_query(query: Any) -> None:
            try:
                query.reply(cfg_key, cfg_bytes)
                self.c.config_replies += 1
            except Exception:  # noqa: BLE001 -- a vanished querier must not hurt the world
                pass

        self._keep.append(s.declare_subscriber(keys.all_keys(self.swarm), zs.direct_callback(self._on_data),
                                               allowed_origin=zs.Locality.REMOTE))
        self._keep.append(s.liveliness().declare_subscriber(
            keys.alive_all(self.swarm), zs.direct_callback(on_live), history=True))
        self._keep.append(s.liveliness().declare_subscriber(
            keys.host_alive_all(self.swarm), zs.direct_callback(on_live), history=True))
        self._keep.append(s.declare_queryable(cfg_key, zs.direct_callback(on_query)))
        for rid in self.ids:
            self._pubs[rid] = s.declare_publisher(keys.tick(self.swarm, rid), express=False,
                                                  congestion_control=zs.CongestionControl.DROP)
        self._control = s.declare_publisher(keys.control(self.swarm), express=True)
        self._keep.append(s.liveliness().declare_token(self._world_key))

    def end(self, reason: str = "run ended") -> None:
        """Tell the agents the run is over (once)."""
        if self.session is None or self._ended:
            return
        self._ended = True
        self._ended_at = time.monotonic()
        try:
            data = framecodec.encode_control(framecodec.Control(framecodec.CONTROL_END, reason))
            self._control.put(data)
            self.c.control_bytes_out += len(data)
        except Exception:  # noqa: BLE001
            pass

    def close(self, reason: str = "run ended") -> None:
        """End the run for the agents, then close the session (always safe to call)."""
        if self.session is None:
            return
        if not self._ended:
            self.end(reason)
        linger = 0.05 - (time.monotonic() - self._ended_at)
        if linger > 0:
            time.sleep(linger)  # let the "end" message leave before the links close
        self._keep.clear()
        self._pubs.clear()
        self._host_pubs.clear()
        zs.close(self.session)
        self.session = None

    # --- receive threads -----------------------------------------------------------------

    def _id_from(self, key: str, pre: str) -> int | None:
        tail = key[len(pre):]
        if not tail.isdigit() or (len(tail) > 1 and tail[0] == "0"):
            return None
        rid = int(tail)
        return rid if rid in self._idset else None

    def _on_data(self, sample: zs.Sample) -> None:
        """Zenoh receive thread: validate and file one sample; wake the loop when a tick is complete."""
        key = str(sample.key_expr)
        data = sample.payload.to_bytes()
        c = self.c
        if key.startswith(self._cmd_prefix):
            rid = self._id_from(key, self._cmd_prefix)
            try:
                cmd, agent_garbage = framecodec.decode_command_report(data)
            except ProtocolError:
                cmd = None
            with self._lock:
                c.commands_in += 1
                c.command_bytes_in += len(data)
                if cmd is None or rid is None or cmd.robot_id != rid:
                    c.garbage["cmd"] += 1
                    return
                if agent_garbage > self.agent_garbage.get(rid, 0):
                    self.agent_garbage[rid] = agent_garbage
                self._file(rid, cmd)
        elif key.startswith(self._hcmd_prefix):
            h = self._id_from(key, self._hcmd_prefix)
            try:
                cmds, agent_garbage = framecodec.decode_command_batch(data)
            except ProtocolError:
                cmds = None
            with self._lock:
                c.commands_in += 1
                c.command_bytes_in += len(data)
                members = self.hosts.get(h) if h is not None else None
                if cmds is None or members is None:
                    c.garbage["cmd"] += 1
                    return
                if agent_garbage > self.host_garbage.get(h, 0):
                    self.host_garbage[h] = agent_garbage
                for cmd in cmds:
                    if cmd.robot_id in members:
                        self._file(cmd.robot_id, cmd)
                    else:
                        c.garbage["cmd"] += 1
        else:
            with self._lock:
                c.garbage["other"] += 1

    def _file(self, rid: int, cmd: Command) -> None:
        """(under _lock) One well-formed command from robot rid's agent."""
        c = self.c
        if rid not in self.joined or rid in self.dead:
            c.unexpected_commands += 1
            return
        k = self._k
        if cmd.tick > k:
            c.garbage["cmd"] += 1  # a command for a tick that has not been sent
        elif self.s.clock == "realtime":
            if cmd.tick <= self._applied.get(rid, -1):
                c.stale_commands += 1
            else:
                self._pending.setdefault(rid, []).append(cmd)
        elif cmd.tick == k and self._open:
            if rid in self._got:
                c.duplicate_commands += 1
                return
            self._got[rid] = cmd
            if rid in self.unresponsive:
                self._recover(rid)
            self._waiting.discard(rid)
            if not self._waiting:
                self._wake.set()
        else:
            c.stale_commands += 1
            if rid in self.unresponsive and cmd.tick >= k - 1:
                self._recover(rid)  # caught up: waited for again from the next tick

    def _recover(self, rid: int) -> None:
        """(under _lock)"""
        self.unresponsive.discard(rid)
        self.events["recovered"].append({"id": rid, "tick": self._k, "t_s": self._k * self._dt,
                                         "wall_s": self._now()})

    # --- world loop ----------------------------------------------------------------------

    def _drain_events(self) -> None:
        """Apply liveliness changes (world loop only: it calls World.mark_dead)."""
        while True:
            try:
                key, present = self._events.get_nowait()
            except queue.Empty:
                return
            self._on_live(key, present)

    def _on_host(self, key: str, present: bool) -> None:
        try:
            h, a, b = keys.parse_host(self.swarm, key)
        except ProtocolError:
            self.c.unknown_tokens += 1
            return
        members = frozenset(range(a, b + 1)) & self._idset
        with self._lock:
            if present:
                if h in self.hosts or any(m in self.host_of for m in members):
                    self.c.unknown_tokens += 1  # a second host claiming the same robots
                    return
                self.hosts[h] = members
                for m in members:
                    self.host_of[m] = h
            elif self.hosts.get(h) == members:
                del self.hosts[h]
                for m in members:
                    self.host_of.pop(m, None)

    def _on_live(self, key: str, present: bool) -> None:
        if key.startswith(self._host_prefix):
            self._on_host(key, present)
            return
        if not key.startswith(self._alive_prefix):
            return
        rid = self._id_from(key, self._alive_prefix)
        if rid is None:
            self.c.unknown_tokens += 1
            return
        w = self.world
        with self._lock:
            if present:
                if rid in self.joined or rid in self.dead:
                    return
                self.joined.add(rid)
                if self.started:
                    self.events["late_joined"].append({"id": rid, "tick": w.tick, "t_s": w.t})
                return
            if rid not in self.joined:
                return
            self.joined.discard(rid)
            if not self.started:
                self.events["left_before_start"].append({"id": rid})
                return
            self.dead.add(rid)
            self.unresponsive.discard(rid)
            self._waiting.discard(rid)
            self._pending.pop(rid, None)
            if self._open and not self._waiting:
                self._wake.set()
            self.events["dead"].append({"id": rid, "tick": w.tick, "t_s": w.t, "wall_s": self._now()})
        w.mark_dead(rid)

    def _now(self) -> float:
        return time.monotonic() - self.wall_start if self.wall_start else 0.0

    def wait_joined(self, on_wait: Callable[["WorldServer"], None] | None = None) -> None:
        """Block until every robot's agent has joined or join_timeout passed."""
        t0 = time.monotonic()
        deadline = t0 + self.s.join_timeout
        while True:
            self._wake.clear()
            self._drain_events()
            if len(self.joined) >= len(self.ids):
                break
            left = deadline - time.monotonic()
            if left <= 0:
                break
            self._wake.wait(min(left, 0.5))
            if on_wait is not None:
                on_wait(self)
        self.wall_join = time.monotonic() - t0
        missing = sorted(self._idset - self.joined)
        if missing and self.s.require_all:
            raise SettingsError(f"{len(missing)} of {len(self.ids)} agents did not join within "
                                f"{self.s.join_timeout:g} s (robots {_ranges(missing)}): start them "
                                "or raise --join-timeout")

    def run(self, progress: Callable[[Progress], None] | None = None,
            on_tick: Callable[[Any, dict[int, Command]], None] | None = None,
            on_wait: Callable[["WorldServer"], None] | None = None,
            on_start: Callable[["WorldServer"], None] | None = None,
            on_finish: Callable[["WorldServer"], None] | None = None) -> dict[str, Any]:
        """Join, run for ``duration`` of simulated time, return the report.

        ``progress(Progress)`` every progress_every wall seconds; ``on_tick(world, commands)``
        before each step (views, recorders); ``on_wait(server)`` about twice a second while
        waiting for agents to join (may raise to abort, e.g. when an agent process died);
        ``on_start(server)`` once, after the join and before tick 0; ``on_finish(server)`` once
        after the last tick, before the agents are told the run is over."""
        if self.session is None:
            self.open()
        self._on_tick = on_tick
        self.wait_joined(on_wait)
        self.absent_at_start = sorted(self._idset - self.joined)
        if on_start is not None:
            on_start(self)
        self.started = True
        self.wall_start = time.monotonic()
        w = self.world
        n_ticks = int(round(self.s.duration * w.params.physics_hz))
        if self.s.clock == "lockstep":
            self._run_lockstep(n_ticks, progress)
        else:
            self._run_realtime(n_ticks, progress)
        self.wall_run = time.monotonic() - self.wall_start
        if on_finish is not None:
            on_finish(self)
        self.end()
        if progress is not None:
            progress(self._progress(n_ticks))
        return self.report()

    def _publish(self, frames: list, to: set[int]) -> None:
        """Send each frame to its robot: alone on tick/<id>, or with its host's other robots."""
        c = self.c
        pubs = self._pubs
        enc = framecodec.encode_tick
        n = nbytes = 0
        with self._lock:
            host_of = dict(self.host_of) if self.host_of else None
        batches: dict[int, list] = {}
        for f in frames:
            rid = f.robot_id
            if rid in to:
                if host_of is not None and rid in host_of:
                    batches.setdefault(host_of[rid], []).append(f)
                    continue
                data = enc(f)
                pubs[rid].put(data)
                n += 1
                nbytes += len(data)
        for h, fs in batches.items():
            pub = self._host_pubs.get(h)
            if pub is None:
                pub = self._host_pubs[h] = self.session.declare_publisher(
                    keys.host_tick(self.swarm, h), express=False, congestion_control=zs.CongestionControl.DROP)
            data = framecodec.encode_tick_batch(fs)
            pub.put(data)
            n += 1
            nbytes += len(data)
        with self._lock:
            c.frames_out += n
            c.frame_bytes_out += nbytes

    def _progress(self, n_ticks: int) -> Progress:
        w = self.world
        wall = time.monotonic() - self.wall_start
        r = w.r_error_series()
        r_err = float(r[-1]) if len(r) else None
        return Progress(w.tick, n_ticks, w.t, r_err, wall, w.t / wall if wall > 0 else 0.0,
                        len(self.joined - self.dead), len(self.dead))

    def _run_lockstep(self, n_ticks: int, progress: Callable[[Progress], None] | None) -> None:
        w = self.world
        c = self.c
        lock, wake = self._lock, self._wake
        timeout = self.s.cmd_timeout
        next_progress = time.monotonic() + self.s.progress_every
        while w.tick < n_ticks:
            k = w.tick
            self._drain_events()
            frames = w.frames()
            with lock:
                self._k = k
                live = self.joined - self.dead
                self._waiting = live - self.unresponsive
                self._got = {}
                self._open = True
                wake.clear()
            self._publish(frames, live)
            deadline = time.monotonic() + timeout
            while True:
                with lock:
                    if not self._waiting:
                        break
                    wake.clear()
                if self._events.qsize():
                    self._drain_events()
                    continue
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                wake.wait(left)
            with lock:
                self._open = False
                got, self._got = self._got, {}
                timed_out, self._waiting = sorted(self._waiting), set()
                for rid in timed_out:  # frozen (or very slow): proceed with its last command
                    self.unresponsive.add(rid)
                    c.timeouts += 1
                    self._timeouts_by_robot[rid] = self._timeouts_by_robot.get(rid, 0) + 1
                    self.events["frozen"].append({"id": rid, "tick": k, "t_s": w.t, "wall_s": self._now()})
            if self._on_tick is not None:
                self._on_tick(w, got)
            w.step(got)
            if progress is not None and time.monotonic() >= next_progress:
                next_progress = time.monotonic() + self.s.progress_every
                progress(self._progress(n_ticks))

    def _run_realtime(self, n_ticks: int, progress: Callable[[Progress], None] | None) -> None:
        w = self.world
        c = self.c
        lock, wake = self._lock, self._wake
        period = 1.0 / w.params.physics_hz
        t0 = time.monotonic()
        next_progress = t0 + self.s.progress_every
        while w.tick < n_ticks:
            k = w.tick
            self._drain_events()
            frames = w.frames()
            with lock:
                self._k = k
                live = self.joined - self.dead
            self._publish(frames, live)
            deadline = t0 + (k + 1) * period
            while True:
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                wake.clear()
                if self._events.qsize():
                    self._drain_events()
                    continue
                wake.wait(left)
            commands: dict[int, Command] = {}
            with lock:
                for rid in sorted(self.joined - self.dead):
                    cmds = self._pending.pop(rid, None)
                    if not cmds:
                        c.missed_commands += 1  # keeps its last cmd_vel, sends nothing
                        continue
                    newest = cmds[-1]
                    late = k - newest.tick
                    if late > 0:
                        c.late_commands += 1
                        c.late_ticks_sum += late
                        c.late_ticks_max = max(c.late_ticks_max, late)
                    self._applied[rid] = newest.tick
                    if late or len(cmds) > 1:
                        newest = replace(newest, tick=k, tx=tuple(p for cm in cmds for p in cm.tx))
                    commands[rid] = newest
                self._pending.clear()
            if self._on_tick is not None:
                self._on_tick(w, commands)
            w.step(commands)
            now = time.monotonic()
            if now > deadline + period:
                c.overruns += 1
            if progress is not None and now >= next_progress:
                next_progress = now + self.s.progress_every
                progress(self._progress(n_ticks))

    # --- report --------------------------------------------------------------------------

    def transport_report(self) -> dict[str, Any]:
        """What Zenoh carried and what went wrong, beside the world's own results."""
        w = self.world
        c = self.c
        elapsed = w.t
        n = len(self.ids)
        zen_bytes = c.frame_bytes_out + c.command_bytes_in
        per = 1.0 / (n * elapsed) if elapsed > 0 else 0.0
        out: dict[str, Any] = {
            "clock": self.s.clock,
            "swarm": self.swarm,
            "mode": self.s.mode,
            "frames_out": c.frames_out,
            "frame_bytes_out": c.frame_bytes_out,
            "commands_in": c.commands_in,
            "command_bytes_in": c.command_bytes_in,
            "control_bytes_out": c.control_bytes_out,
            "config_replies": c.config_replies,
            "zenoh_bytes_per_s_per_robot": zen_bytes * per,
            "mean_frame_bytes": c.frame_bytes_out / c.frames_out if c.frames_out else None,
            "mean_command_bytes": c.command_bytes_in / c.commands_in if c.commands_in else None,
            "garbage_dropped_by_world": dict(c.garbage),
            "garbage_dropped_by_agents": sum(self.agent_garbage.values()) + sum(self.host_garbage.values()),
            "batching_hosts": len(self.hosts),
            "stale_commands": c.stale_commands,
            "duplicate_commands": c.duplicate_commands,
            "unexpected_commands": c.unexpected_commands,
            "unknown_liveliness_tokens": c.unknown_tokens,
            "cmd_timeouts": c.timeouts,
            "wall_join_s": self.wall_join,
            "wall_run_s": self.wall_run,
            "rtf": (elapsed / self.wall_run) if self.wall_run > 0 else None,
        }
        if self.s.clock == "realtime":
            out.update({
                "late_commands": c.late_commands,
                "late_ticks_max": c.late_ticks_max,
                "late_ticks_mean": c.late_ticks_sum / c.late_commands if c.late_commands else 0.0,
                "missed_commands": c.missed_commands,
                "overrun_ticks": c.overruns,
            })
        return out

    def faults_report(self) -> dict[str, Any]:
        frozen = [{"id": rid, "timeouts": n, "ticks": [e["tick"] for e in self.events["frozen"] if e["id"] == rid]}
                  for rid, n in sorted(self._timeouts_by_robot.items())]
        return {
            "dead": list(self.events["dead"]),
            "frozen": frozen,
            "recovered": list(self.events["recovered"]),
            "late_joined": list(self.events["late_joined"]),
            "absent_at_start": list(self.absent_at_start),
            "never_joined": sorted(self._idset - self.joined - self.dead),
            "left_before_start": list(self.events["left_before_start"]),
        }

    def report(self) -> dict[str, Any]:
        """world.results() plus ``zenoh`` (transport figures) and ``faults``."""
        res = self.world.results()
        res["zenoh"] = self.transport_report()
        naive = res.get("bandwidth_bytes_per_s_per_robot")
        if naive:
            res["zenoh"]["naive_bytes_per_s_per_robot"] = naive
            res["zenoh"]["overhead_ratio"] = res["zenoh"]["zenoh_bytes_per_s_per_robot"] / naive
        res["faults"] = self.faults_report()
        return res


def _ranges(ids: Sequence[int]) -> str:
    """[0,1,2,5] -> '0-2,5'."""
    out: list[str] = []
    ids = sorted(ids)
    i = 0
    while i < len(ids):
        j = i
        while j + 1 < len(ids) and ids[j + 1] == ids[j] + 1:
            j += 1
        out.append(str(ids[i]) if i == j else f"{ids[i]}-{ids[j]}")
        i = j + 1
    return ",".join(out)


# --- the shell: `python -m world` ------------------------------------------------------------


def add_server_arguments(parser: argparse.ArgumentParser, zenoh_prefix: bool = False) -> None:
    """The transport flags shared by `python -m world`, `dsa world` and `dsa run`.

    ``zenoh_prefix``: only --zenoh-listen/--zenoh-connect (for commands whose --connect means
    the Rerun viewer); else --listen/--connect as well. Dests are zenoh_listen / zenoh_connect.
    """
    def names(what: str) -> list[str]:
        return [f"--zenoh-{what}"] if zenoh_prefix else [f"--{what}", f"--zenoh-{what}"]

    g = parser.add_argument_group("zenoh world server")
    g.add_argument("--swarm", default=keys.DEFAULT_SWARM, help="swarm namespace: keys are dsa/<swarm>/...")
    g.add_argument("--clock", choices=CLOCKS, default="lockstep",
                   help="lockstep: wait for every robot each tick (bit-identical to dsa sim); realtime: 60 Hz wall clock")
    g.add_argument(*names("listen"), dest="zenoh_listen", action="append", default=None, metavar="ENDPOINT",
                   help="Zenoh endpoint to listen on (repeatable), e.g. tcp/0.0.0.0:7447 (default tcp/127.0.0.1:7447)")
    g.add_argument(*names("connect"), dest="zenoh_connect", action="append", default=None, metavar="ENDPOINT",
                   help="join an existing Zenoh router instead of hosting one (repeatable)")
    g.add_argument("--join-timeout", type=float, default=60.0, help="wait this long [s] for all agents before tick 0")
    g.add_argument("--require-all", action="store_true", help="fail if not every agent joined in time")
    g.add_argument("--cmd-timeout", type=float, default=5.0,
                   help="lockstep: proceed without a robot's command after this long [s] (frozen agent)")
    g.add_argument("--lease-ms", type=int, default=None,
                   help="Zenoh link lease [ms]: how soon a frozen peer's link drops (default Zenoh's 10000)")


def server_settings_from_args(args: argparse.Namespace, duration: float, **over: Any) -> ServerSettings:
    connect = tuple(args.zenoh_connect or ())
    mode = "client" if connect else "router"
    kw: dict[str, Any] = dict(swarm=args.swarm, clock=args.clock, duration=duration, join_timeout=args.join_timeout,
                              require_all=args.require_all, cmd_timeout=args.cmd_timeout, mode=mode,
                              listen=tuple(args.zenoh_listen or ()), connect=connect, lease_ms=args.lease_ms)
    kw.update(over)
    return ServerSettings(**kw)


def _parse_kv(items: Sequence[str] | None, what: str) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for item in items or ():
        if "=" not in item:
            raise SettingsError(f"{what} {item!r} must be KEY=VALUE")
        k, v = item.split("=", 1)
        try:
            out[k] = json.loads(v)
        except json.JSONDecodeError:
            out[k] = v
    return out


def announce_start(server: WorldServer) -> None:
    """One stderr line when tick 0 starts: who joined, who is absent."""
    n, j = len(server.ids), len(server.joined)
    absent = f" (absent: {_ranges(server.absent_at_start)}; they join when their agents appear)" \
        if server.absent_at_start else ""
    print(f"world: starting, {j} of {n} robots joined in {server.wall_join:.1f} s{absent}",
          file=sys.stderr, flush=True)


def progress_line(p: Progress) -> str:
    r = "-" if p.r_error is None else f"{p.r_error:.4f}"
    return (f"t={p.t:7.1f} s, tick {p.tick}/{p.ticks}  r_error={r} m  rtf={p.rtf:5.1f}x  "
            f"live={p.live} dead={p.dead}")


def main(argv: Sequence[str] | None = None) -> int:
    """`python -m world`: the world process with plain flags (no deploy/ imports).

    `dsa world` offers the same server with the scenario flags of `dsa sim`.
    """
    from world.core import World
    from world.params import WorldParams

    ap = argparse.ArgumentParser(prog="python -m world", description=__doc__.split("\n")[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--robots", type=int, default=10)
    ap.add_argument("--arena", type=float, default=5.0, help="arena side [m]")
    ap.add_argument("--carriers", type=int, default=0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--duration", type=float, default=120.0, help="simulated time [s]")
    ap.add_argument("--set", action="append", metavar="KEY=VALUE", help="a WorldParams setting (repeatable)")
    ap.add_argument("--firmware", action="append", metavar="KEY=VALUE",
                    help="a FirmwareParams setting served to the agents (repeatable)")
    ap.add_argument("--settings", metavar="FILE",
                    help="run settings as JSON (deploy.settings.RunSettings.to_dict: seed, duration, world, "
                    "firmware); replaces the flags above")
    ap.add_argument("--json", action="store_true", help="print the report as one JSON object")
    add_server_arguments(ap)
    args = ap.parse_args(argv)
    try:
        if args.settings:
            with open(args.settings) as fh:
                d = json.load(fh)
            wp = WorldParams.from_dict(d["world"])
            seed, duration, fw = int(d["seed"]), float(d["duration"]), dict(d["firmware"])
        else:
            wp = WorldParams.from_dict({"n_robots": args.robots, "arena": args.arena, "n_carriers": args.carriers,
                                        **_parse_kv(args.set, "--set")})
            seed, duration = args.seed, args.duration
            fw = {"n_robots": wp.n_robots, "n_carriers": wp.n_carriers, **_parse_kv(args.firmware, "--firmware")}
        world = World(wp, seed)
        settings = server_settings_from_args(args, duration)
        report = serve(world, settings, {"seed": seed, "firmware": fw},
                       progress=lambda p: print(progress_line(p), file=sys.stderr, flush=True))
    except SettingsError as exc:
        print(f"world: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("world: interrupted", file=sys.stderr)
        return 130
    if args.json:
        print(json.dumps(report))
    else:
        for k in ("t_conv_s", "t_settle_s", "r_error_m", "bandwidth_bytes_per_s_per_robot"):
            print(f"{k:36s} {report.get(k)}")
        print(f"{'zenoh_bytes_per_s_per_robot':36s} {report['zenoh']['zenoh_bytes_per_s_per_robot']:.1f}")
        print(f"{'rtf':36s} {report['zenoh']['rtf']}")
        print(f"{'faults':36s} {json.dumps(report['faults'])}")
    return 0


def serve(world: Any, settings: ServerSettings, run_config: dict[str, Any],
          progress: Callable[[Progress], None] | None = None,
          on_start: Callable[[WorldServer], None] | None = None) -> dict[str, Any]:
    """Run one world over Zenoh to the end and return its report. SIGTERM acts like Ctrl-C;
    the session is closed on every exit path."""
    old = signal.getsignal(signal.SIGTERM)

    def on_term(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt

    in_main = _in_main_thread()
    if in_main:
        signal.signal(signal.SIGTERM, on_term)
    try:
        with WorldServer(world, settings, run_config) as server:
            return server.run(progress, on_start=on_start if on_start is not None else announce_start)
    finally:
        if in_main:
            signal.signal(signal.SIGTERM, old)


def _in_main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()
