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
   waiting for it until it answers the current tick again (a live agent that missed frames
   resynchronises at the next tick it gets). Before that, every RESEND_AFTER_S the tick's
   frame is sent again to the robots still waited for: a lost frame or a lost command costs
   two seconds, not the lockstep result. Tick frames are published with congestion
   control DROP, so a frozen reader cannot block the world.
3. No Python thread per subscriber: direct callbacks on Zenoh's receive threads only put
   samples into one queue; the world loop (the caller's thread) does all the work.
4. Join: the world waits up to ``join_timeout`` for every robot's liveliness token before
   tick 0. A robot whose agent is not there yet stays still (not in r_error, no frames); when
   its token appears later it is driven from the next tick on (the firmware starts at that
   tick's time). A robot that dies rejoins when an agent for it appears again (a restarted
   agent): it is driven from there, its firmware starting anew.
5. Tamper-evident frames (protocol/seal.py): every frame, command and control message is
   sealed with the run's secret and run id; one that does not verify is garbage. A robot is
   bound to the agent incarnation that commands it first after it joined: commands from a
   second agent claiming a live id are dropped and that agent is told (``refused/<id>``).
6. One world per swarm on a router: at start the world looks for another world's token in
   its namespace and refuses to start if there is one.

Zenoh accounting: the world counts every frame it publishes and every sample it receives,
with their serialized (msgpack, protocol/framecodec.py) sizes, and reports them beside the naive
protocol's figure. Zenoh's own framing (a few bytes per message, batched) and TCP/IP headers are
not included; the seal's 34 bytes per message are.
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import msgspec

from dsa.protocol import framecodec, gcpolicy, keys
from dsa.protocol import seal as sealing
from dsa.protocol.errors import SettingsError
from dsa.protocol.frames import Command
from dsa.protocol.wire import ProtocolError
from dsa.shells import session as zs
from dsa.shells.server_settings import ServerSettings
from dsa.shells.world_security import SecurityMonitor
from dsa.world.roster import Roster, ranges

RESEND_AFTER_S = 2.0
"""Lockstep: wall seconds without a robot's command before its tick frame is sent again."""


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
    robot_ticks_due: int = 0
    """Realtime: commands due (live robots summed over ticks)."""
    unsealed: int = 0
    """Samples whose seal did not verify (bit flips, forgeries, other runs); also in garbage."""
    impostor_commands: int = 0
    """Well-sealed commands from a second agent claiming a live robot (dropped)."""
    resent_frames: int = 0
    """Lockstep: tick frames sent again to robots whose command had not come (RESEND_AFTER_S)."""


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
        self.run_id = sealing.new_run_id()
        self._seal = sealing.Seal(settings.secret, self.run_id) if settings.seal else None
        cfg["seal"] = {"run_id": self.run_id.hex(), "authenticated": bool(settings.secret)} if settings.seal else None
        cfg_bytes = framecodec.encode_config(cfg)
        if settings.seal:  # sealed with the secret alone: agents learn the run id from it
            cfg_bytes = sealing.Seal(settings.secret).seal(keys.config(settings.swarm), 0, cfg_bytes)
        self._config_bytes = cfg_bytes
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
        self.roster = Roster(self.ids)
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
        self.wall_start = 0.0
        self.wall_join = 0.0
        self.wall_run = 0.0
        self._cmd_prefix = keys.prefix(self.swarm) + "/cmd/"
        self._hcmd_prefix = keys.prefix(self.swarm) + "/hcmd/"
        self._host_prefix = keys.prefix(self.swarm) + "/host/"
        self.host_garbage: dict[int, int] = {}
        self._host_pubs: dict[int, Any] = {}
        self._alive_prefix = keys.prefix(self.swarm) + "/alive/"
        self._world_key = keys.world_alive(self.swarm)
        self._owner: dict[int, bytes] = {}
        """Robot (or batching host) -> the agent incarnation bound to it (under _lock)."""
        self._refused: set[tuple[int, bytes]] = set()
        self._sent: dict[int, bytes] = {}
        self._sent_host: dict[int, tuple[Any, bytes]] = {}
        zss = settings.session_settings()
        self.security = SecurityMonitor(settings.security, zss.listen, settings.mode, settings.acl_log)
        """What the router refused, and the warnings (world/security.py)."""

    # --- session -------------------------------------------------------------------------

    def __enter__(self) -> WorldServer:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close("run ended" if exc[0] is None else "world stopped")

    def open(self) -> None:
        ss = self.s.session_settings()
        self.security.start()
        try:
            self.session = s = zs.open_session(ss)
        except zs.ZError as exc:
            self.security.stop()
            where = ", ".join(ss.listen or ss.connect)
            detail = str(exc).strip().splitlines()[-1][:160]
            raise SettingsError(f"cannot open the Zenoh session on {where} ({detail}): "
                                "is the port in use by another world? use --zenoh-listen with a free port") from None
        self._keep.append(self.security.attach(s))
        try:
            other = [r for r in s.liveliness().get(self._world_key, timeout=1.0) if r.ok is not None]
        except Exception:  # noqa: BLE001 -- a failed look-up is no reason not to start
            other = []
        if other:
            self._keep.clear()
            zs.close(s)
            self.session = None
            self.security.stop()
            raise SettingsError(f"another world already serves swarm {self.swarm!r} on this router: "
                                "stop it, or give this run its own --swarm")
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
        self._tick_keys = {rid: keys.tick(self.swarm, rid) for rid in self.ids}
        for rid in self.ids:
            self._pubs[rid] = s.declare_publisher(self._tick_keys[rid], express=False,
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
            if self._seal is not None:
                data = self._seal.seal(keys.control(self.swarm), self.world.tick, data)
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
        self.security.stop()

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
        is_cmd = key.startswith(self._cmd_prefix)
        if not is_cmd and not key.startswith(self._hcmd_prefix):
            with self._lock:
                c.garbage["other"] += 1
            return
        sender, sealed_tick, payload = sealing.WORLD_SENDER, None, data
        if self._seal is not None:
            try:
                sealed_tick, sender, payload = self._seal.open(key, data)
            except ProtocolError:
                with self._lock:
                    c.commands_in += 1
                    c.command_bytes_in += len(data)
                    c.unsealed += 1
                    c.garbage["cmd"] += 1
                return
        if is_cmd:
            rid = self._id_from(key, self._cmd_prefix)
            try:
                cmd, agent_garbage = framecodec.decode_command_report(payload)
            except ProtocolError:
                cmd = None
            with self._lock:
                c.commands_in += 1
                c.command_bytes_in += len(data)
                if cmd is None or rid is None or cmd.robot_id != rid or (
                        sealed_tick is not None and cmd.tick != sealed_tick):
                    c.garbage["cmd"] += 1
                    return
                if not self._bound(rid, rid, sender):
                    return
                if agent_garbage > self.agent_garbage.get(rid, 0):
                    self.agent_garbage[rid] = agent_garbage
                self._file(rid, cmd)
        else:
            h = self._id_from(key, self._hcmd_prefix)
            try:
                cmds, agent_garbage = framecodec.decode_command_batch(payload)
            except ProtocolError:
                cmds = None
            with self._lock:
                c.commands_in += 1
                c.command_bytes_in += len(data)
                members = self.roster.hosts.get(h) if h is not None else None
                if cmds is None or members is None or (
                        sealed_tick is not None and any(cm.tick != sealed_tick for cm in cmds)):
                    c.garbage["cmd"] += 1
                    return
                assert h is not None  # members came from it
                if not self._bound(-1 - h, h, sender):
                    return
                if agent_garbage > self.host_garbage.get(h, 0):
                    self.host_garbage[h] = agent_garbage
                for cmd in cmds:
                    if cmd.robot_id in members:
                        self._file(cmd.robot_id, cmd)
                    else:
                        c.garbage["cmd"] += 1

    def _bound(self, slot: int, rid: int, sender: bytes) -> bool:
        """(under _lock) Whether ``sender`` is the incarnation bound to ``slot`` (a robot id, or
        -1 - host for a batching host); the first one to command it after it joined is bound.
        Another one is an impostor: counted, dropped, and told once."""
        if self._seal is None:
            return True
        owner = self._owner.setdefault(slot, sender)
        if owner == sender:
            return True
        self.c.impostor_commands += 1
        if (slot, sender) not in self._refused and len(self._refused) < 4096 and self.session is not None:
            self._refused.add((slot, sender))
            try:
                key = keys.refused(self.swarm, rid)
                self.session.put(key, self._seal.seal(key, 0, sender))
            except Exception:  # noqa: BLE001 -- telling the impostor is a courtesy
                pass
        return False

    def _file(self, rid: int, cmd: Command) -> None:
        """(under _lock) One well-formed command from robot rid's agent."""
        c = self.c
        r = self.roster
        if rid not in r.joined or rid in r.dead:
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
            if rid in r.unresponsive:
                self._recover(rid)
            self._waiting.discard(rid)
            if not self._waiting:
                self._wake.set()
        else:
            c.stale_commands += 1
            if rid in r.unresponsive and cmd.tick >= k - 1:
                self._recover(rid)  # caught up: waited for again from the next tick

    def _recover(self, rid: int) -> None:
        """(under _lock)"""
        self.roster.recover(rid, self._k, self._k * self._dt, self._now())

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
                if not self.roster.add_host(h, members):
                    self.c.unknown_tokens += 1  # a second host claiming the same robots
            else:
                self.roster.remove_host(h, members)
                self._owner.pop(-1 - h, None)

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
                was_dead = rid in self.roster.dead
                if self.roster.join(rid, w.tick, w.t) and was_dead:
                    self._owner.pop(rid, None)
                    self._applied.pop(rid, None)
                    w.revive(rid)  # a restarted agent: the robot is driven again
                return
            if not self.roster.leave(rid, w.tick, w.t, self._now()):
                self._owner.pop(rid, None)
                return
            self._owner.pop(rid, None)
            self._waiting.discard(rid)
            self._pending.pop(rid, None)
            if self._open and not self._waiting:
                self._wake.set()
        w.mark_dead(rid)

    def _now(self) -> float:
        return time.monotonic() - self.wall_start if self.wall_start else 0.0

    def wait_joined(self, on_wait: Callable[[WorldServer], None] | None = None) -> None:
        """Block until every robot's agent has joined or join_timeout passed."""
        t0 = time.monotonic()
        deadline = t0 + self.s.join_timeout
        while True:
            self._wake.clear()
            self._drain_events()
            if len(self.roster.joined) >= len(self.ids):
                break
            left = deadline - time.monotonic()
            if left <= 0:
                break
            self._wake.wait(min(left, 0.5))
            if on_wait is not None:
                on_wait(self)
        self.wall_join = time.monotonic() - t0
        missing = sorted(self._idset - self.roster.joined)
        if missing and self.s.require_all:
            raise SettingsError(f"{len(missing)} of {len(self.ids)} agents did not join within "
                                f"{self.s.join_timeout:g} s (robots {ranges(missing)}): start them "
                                "or raise --join-timeout")

    def run(self, progress: Callable[[Progress], None] | None = None,
            on_tick: Callable[[Any, dict[int, Command]], None] | None = None,
            on_wait: Callable[[WorldServer], None] | None = None,
            on_start: Callable[[WorldServer], None] | None = None,
            on_finish: Callable[[WorldServer], None] | None = None) -> dict[str, Any]:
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
        with self._lock:
            self.roster.start()
        if on_start is not None:
            on_start(self)
        self.wall_start = time.monotonic()
        w = self.world
        n_ticks = round(self.s.duration * w.params.physics_hz)
        with gcpolicy.run_loop():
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
        seal = self._seal
        sent: dict[int, bytes] = {}
        sent_host: dict[int, tuple[Any, bytes]] = {}
        self._sent, self._sent_host = sent, sent_host
        n = nbytes = 0
        with self._lock:
            host_of = dict(self.roster.host_of) if self.roster.host_of else None
        batches: dict[int, list] = {}
        for f in frames:
            rid = f.robot_id
            if rid in to:
                if host_of is not None and rid in host_of:
                    batches.setdefault(host_of[rid], []).append(f)
                    continue
                data = enc(f)
                if seal is not None:
                    data = seal.seal(self._tick_keys[rid], f.tick, data)
                pubs[rid].put(data)
                sent[rid] = data
                n += 1
                nbytes += len(data)
        for h, fs in batches.items():
            pub = self._host_pubs.get(h)
            if pub is None:
                assert self.session is not None  # frames are published while the session is open
                pub = self._host_pubs[h] = self.session.declare_publisher(
                    keys.host_tick(self.swarm, h), express=False, congestion_control=zs.CongestionControl.DROP)
            data = framecodec.encode_tick_batch(fs)
            if seal is not None:
                data = seal.seal(keys.host_tick(self.swarm, h), fs[0].tick, data)
            pub.put(data)
            sent_host[h] = (pub, data)
            n += 1
            nbytes += len(data)
        with self._lock:
            c.frames_out += n
            c.frame_bytes_out += nbytes

    def _resend(self) -> None:
        """Lockstep: send this tick's frames again to the robots still waited for. An agent that
        missed the frame steps it now; one that stepped it already answers with its last
        command again (its command was lost), so the tick completes as if nothing was lost."""
        with self._lock:
            waiting = set(self._waiting)
            host_of = dict(self.roster.host_of)
        hosts = set()
        for rid in sorted(waiting):
            h = host_of.get(rid)
            if h is not None:
                hosts.add(h)
            elif rid in self._sent:
                self._pubs[rid].put(self._sent[rid])
                self.c.resent_frames += 1
        for h in sorted(hosts):
            if h in self._sent_host:
                pub, data = self._sent_host[h]
                pub.put(data)
                self.c.resent_frames += 1

    def _progress(self, n_ticks: int) -> Progress:
        w = self.world
        wall = time.monotonic() - self.wall_start
        return Progress(w.tick, n_ticks, w.t, w.r_error_last(), wall, w.t / wall if wall > 0 else 0.0,
                        len(self.roster.live), len(self.roster.dead))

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
                live = self.roster.live
                self._waiting = live - self.roster.unresponsive
                self._got = {}
                self._open = True
                wake.clear()
            self._publish(frames, live)
            now = time.monotonic()
            deadline = now + timeout
            resend_at = now + RESEND_AFTER_S
            while True:
                with lock:
                    if not self._waiting:
                        break
                    wake.clear()
                if self._events.qsize():
                    self._drain_events()
                    continue
                now = time.monotonic()
                left = deadline - now
                if left <= 0:
                    break
                if now >= resend_at:  # a frame or its command was lost (DROP, a flood): send it again
                    resend_at = now + RESEND_AFTER_S
                    self._resend()
                    continue
                wake.wait(min(left, resend_at - now))
            with lock:
                self._open = False
                got, self._got = self._got, {}
                timed_out, self._waiting = sorted(self._waiting), set()
                for rid in timed_out:  # frozen (or very slow): proceed with its last command
                    c.timeouts += 1
                    self.roster.freeze(rid, k, w.t, self._now())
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
                live = self.roster.live
                c.robot_ticks_due += len(live)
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
                for rid in sorted(self.roster.live):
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
                        newest = msgspec.structs.replace(newest, tick=k, tx=tuple(p for cm in cmds for p in cm.tx))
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
            "batching_hosts": len(self.roster.hosts),
            "stale_commands": c.stale_commands,
            "duplicate_commands": c.duplicate_commands,
            "unexpected_commands": c.unexpected_commands,
            "unknown_liveliness_tokens": c.unknown_tokens,
            "cmd_timeouts": c.timeouts,
            "sealed": self._seal is not None,
            "authenticated": self._seal is not None and self._seal.authenticated,
            "unsealed_dropped": c.unsealed,
            "impostor_commands": c.impostor_commands,
            "resent_frames": c.resent_frames,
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
                "robot_ticks_due": c.robot_ticks_due,
            })
        return out

    def faults_report(self) -> dict[str, Any]:
        with self._lock:
            return self.roster.faults_report()

    def report(self) -> dict[str, Any]:
        """world.results() plus ``zenoh`` (transport figures) and ``faults``."""
        res = self.world.results()
        res["zenoh"] = self.transport_report()
        naive = res.get("bandwidth_bytes_per_s_per_robot")
        if naive:
            res["zenoh"]["naive_bytes_per_s_per_robot"] = naive
            res["zenoh"]["overhead_ratio"] = res["zenoh"]["zenoh_bytes_per_s_per_robot"] / naive
        res["faults"] = self.faults_report()
        res["security"] = self.security.report()
        return res
