"""The world process: the transport-free World driven over Zenoh by the tick coordinator.

Rules:
1. The World core decides everything physical: sensing, range gating, byte counting,
   metrics. When the world steps, and with which commands, world/coordinator.py decides
   (TickCoordinator: lockstep, bit-identical to ``dsa sim``, or realtime; the join; frozen,
   dead and restarted robots; impostors: its Rules, and docs/design.md section 9). This shell
   is its thin driver: it moves the frames and commands and carries out its decisions.
2. Nothing a peer sends can crash or hang the world. Every sample is validated: one that is
   not on a command key, does not verify (protocol/seal.py), does not decode or does not match
   its key and seal is garbage, counted and dropped here; the coordinator sees only commands
   that decoded. Tick frames are published with congestion control DROP, so a frozen reader
   cannot block the world.
3. No Python thread per subscriber and no lock: direct callbacks on Zenoh's receive threads
   validate, unseal and decode a sample and put one item on one queue (when it arrived, the
   coordinator event it makes or None, what to count). The world loop, the caller's thread,
   alone counts, feeds the coordinator and touches the World.
4. The loop waits on the queue until the coordinator's next deadline (0.5 s at most while the
   agents join, for ``on_wait``) and feeds a Timer when nothing came; a sample that only counts
   (garbage) and came after the deadline stands for one, so a flood cannot hold a deadline
   back. Decisions are carried out in order: Start (require_all, on_start, Started), SendFrame
   (publish the frames, a large host's as columns, keeping the bytes), Resend (them again), Step (merge the
   commands, on_tick, World.step, Stepped), MarkDead and Revive (the World), Refuse
   (``refused/<id>``), Finish (leave the loop).
5. One world per swarm on a router: at start the world looks for another world's token in
   its namespace and refuses to start if there is one.

Zenoh accounting: the world counts every frame it publishes and every sample it receives,
with their serialized (msgpack: protocol/framecodec.py, protocol/columncodec.py) sizes, beside the naive
protocol's figure. Zenoh's own framing (a few bytes per message, batched) and TCP/IP headers are
not included; the seal's 34 bytes per message are. Samples still queued when the run finishes
are not counted.
"""

from __future__ import annotations

import contextlib
import queue
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import msgspec

from dsa.protocol import framecodec, gcpolicy, keys
from dsa.protocol import seal as sealing
from dsa.protocol.batches import BatchRows, CommandBatch, CommandsView
from dsa.protocol.errors import SettingsError
from dsa.protocol.frames import Command
from dsa.protocol.wire import ProtocolError
from dsa.shells import session as zs
from dsa.shells.host_columns import as_commands, host_commands, host_messages, step_input
from dsa.shells.server_settings import ServerSettings
from dsa.shells.world_security import SecurityMonitor
from dsa.world import coordinator as co

WAIT_EVERY_S = 0.5
"""While the agents join: the longest wait on the queue, and the interval of on_wait calls."""

# What a receive thread asks the loop to count (an item's third field): a command sample that
# decoded; one that did not, or does not match its key or seal; one whose seal did not verify; a
# sample on a key the world does not take; a liveliness token that names no robot or host.
CMD, GARBAGE, UNSEALED, OTHER, TOKEN = "cmd", "garbage", "unsealed", "other", "token"
Item = tuple[float, co.Event | None, str | None, int]
"""A queue item: (monotonic time it arrived, event for the coordinator or None, what to count, bytes)."""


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
    """What the shell counts; the stepping counters are the coordinator's (StepCounters)."""

    frames_out: int = 0
    frame_bytes_out: int = 0
    commands_in: int = 0
    command_bytes_in: int = 0
    control_bytes_out: int = 0
    config_replies: int = 0
    garbage: dict[str, int] = field(default_factory=lambda: {"cmd": 0, "other": 0})
    """Garbage that never reached the coordinator (its own garbage_commands are added in the report)."""
    unknown_tokens: int = 0
    """Tokens that do not parse or name no robot (the coordinator's are added in the report)."""
    unsealed: int = 0
    """Samples whose seal did not verify (bit flips, forgeries, other runs); also in garbage."""


class WorldServer:
    """One world over Zenoh. ``with WorldServer(world, settings, config) as s: s.run()``.

    Threads: Zenoh's receive threads only put items on ``_queue``; the world loop in run()
    (the caller's thread) does all the rest: counts, the coordinator, the World, publishing.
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
        if self.ids != list(range(len(self.ids))):
            raise ValueError(f"the world's robot ids must be 0..n-1, not {self.ids!r}")
        self._idset = set(self.ids)
        self.n_ticks = round(settings.duration * world.params.physics_hz)
        self.c = _Counters()
        self.coord = self._coordinator()
        """The tick coordinator (a new one when run() starts the join)."""
        self.session: zs.Session | None = None
        self._keep: list = []
        self._pubs: dict[int, Any] = {}
        self._host_pubs: dict[int, Any] = {}
        self._queue: queue.SimpleQueue[Item] = queue.SimpleQueue()
        self._sent: dict[int, bytes] = {}
        """The open tick's frames as published: alone, per robot; in batches, per host (for Resend)."""
        self._sent_host: dict[int, tuple[Any, bytes]] = {}
        self._progress_cb: Callable[[Progress], None] | None = None
        self._on_tick: Callable[[Any, Mapping[int, Command]], None] | None = None
        self._on_start: Callable[[WorldServer], None] | None = None
        self._next_progress = 0.0
        self._gc: contextlib.ExitStack | None = None
        self._finish = co.Finish("run ended")
        self._ended, self._ended_at, self._t0 = False, 0.0, 0.0
        self.wall_start = self.wall_join = self.wall_run = 0.0
        """Monotonic time of tick 0; wall seconds the join took; wall seconds from tick 0 to the end."""
        pre = keys.prefix(self.swarm)
        self._cmd_prefix, self._hcmd_prefix = pre + "/cmd/", pre + "/hcmd/"
        self._alive_prefix, self._host_prefix = pre + "/alive/", pre + "/host/"
        self._world_key = keys.world_alive(self.swarm)
        zss = settings.session_settings()
        self.security = SecurityMonitor(settings.security, zss.listen, settings.mode, settings.acl_log)
        """What the router refused, and the warnings (deploy/shells/world_security.py)."""
        self._do: dict[type, Callable[[Any], list[co.Decision] | None]] = {
            co.Start: self._start, co.SendFrame: self._send, co.Resend: self._resend, co.Step: self._step,
            co.MarkDead: lambda d: world.mark_dead(d.robot), co.Revive: lambda d: world.revive(d.robot),
            co.Refuse: self._refuse, co.Finish: self._finished,
            co.DeclareFrozen: lambda d: None, co.Recovered: lambda d: None,  # recorded by the coordinator
        }

    def _coordinator(self, t0: float = 0.0) -> co.TickCoordinator:
        s = self.s
        return co.TickCoordinator(len(self.ids), self.n_ticks, s.clock, self.world.params.physics_hz,
                                  s.cmd_timeout, s.join_timeout, t0=t0)

    @property
    def roster(self) -> co.TickCoordinator:
        """Who takes part (``joined``, ``live``, ``dead``, ``absent_at_start``): the coordinator."""
        return self.coord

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

        def on_query(query: Any) -> None:
            try:
                query.reply(cfg_key, cfg_bytes)
                self.c.config_replies += 1
            except Exception:  # noqa: BLE001 -- a vanished querier must not hurt the world
                pass

        self._keep.append(s.declare_subscriber(keys.all_keys(self.swarm), zs.direct_callback(self._on_data),
                                               allowed_origin=zs.Locality.REMOTE))
        self._keep.append(s.liveliness().declare_subscriber(
            keys.alive_all(self.swarm), zs.direct_callback(self._on_live), history=True))
        self._keep.append(s.liveliness().declare_subscriber(
            keys.host_alive_all(self.swarm), zs.direct_callback(self._on_live), history=True))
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

    def stop(self, signal: str = "SIGTERM") -> None:
        """Finish the run at the next turn of the loop, without stepping further (any thread,
        e.g. a signal handler): the agents are told "world stopped" and run() returns the report."""
        t = time.monotonic()
        self._queue.put((t, co.Signal(signal, t), None, 0))

    # --- receive threads: validate, decode, put one item on the queue -----------------------

    def _id_from(self, key: str, pre: str) -> int | None:
        tail = key[len(pre):]
        if not tail.isdigit() or (len(tail) > 1 and tail[0] == "0"):
            return None
        rid = int(tail)
        return rid if rid in self._idset else None

    def _on_data(self, sample: zs.Sample) -> None:
        """A sample on the swarm's keys: a robot's command (cmd/<id>) or a host's (hcmd/<a>)."""
        t = time.monotonic()
        key = str(sample.key_expr)
        data = sample.payload.to_bytes()
        batch = key.startswith(self._hcmd_prefix)
        if not batch and not key.startswith(self._cmd_prefix):
            self._queue.put((t, None, OTHER, 0))
            return
        sealed_tick, sender, payload = None, None, data
        if self._seal is not None:
            try:
                sealed_tick, sender, payload = self._seal.open(key, data)
            except ProtocolError:
                self._queue.put((t, None, UNSEALED, len(data)))
                return
        ev = self._decode(key, batch, payload, sealed_tick, sender, t)
        self._queue.put((t, ev, GARBAGE if ev is None else CMD, len(data)))

    def _decode(self, key: str, batch: bool, payload: bytes, sealed_tick: int | None, sender: bytes | None,
                t: float) -> co.CommandArrived | co.BatchArrived | None:
        """The one decode path of both command keys; None: garbage (it does not decode, a robot's
        command is not its key's robot, or a command's tick is not its seal's)."""
        slot = self._id_from(key, self._hcmd_prefix if batch else self._cmd_prefix)
        if slot is None:
            return None
        try:
            if batch:
                cmds, agent_garbage = host_commands(payload)  # either form (deploy/shells/host_columns.py)
            else:
                cmd, agent_garbage = framecodec.decode_command_report(payload)
        except ProtocolError:
            return None
        if batch:
            if sealed_tick is not None and (cmds.tick != sealed_tick if isinstance(cmds, BatchRows)
                                            else any(tick != sealed_tick for _, tick, _ in cmds)):
                return None
            return co.BatchArrived(slot, cmds, sender, t, agent_garbage)
        if cmd.robot_id != slot or (sealed_tick is not None and cmd.tick != sealed_tick):
            return None
        return co.CommandArrived(slot, cmd.tick, sender, t, cmd, agent_garbage)

    def _on_live(self, sample: zs.Sample) -> None:
        """A robot's (alive/<id>) or a batching host's (host/<a>/<a>-<b>) token appeared or went."""
        t = time.monotonic()
        key = str(sample.key_expr)
        present = sample.kind == zs.SampleKind.PUT
        ev: co.Event | None = None
        if key.startswith(self._host_prefix):
            try:
                h, a, b = keys.parse_host(self.swarm, key)
            except ProtocolError:
                h = None
            if h is not None:
                members = frozenset(range(a, min(b, len(self.ids) - 1) + 1))
                ev = co.HostJoined(h, members, t) if present else co.HostLeft(h, members, t)
        elif key.startswith(self._alive_prefix):
            rid = self._id_from(key, self._alive_prefix)
            if rid is not None:
                ev = co.Joined(rid, t) if present else co.Left(rid, t)
        else:
            return
        self._queue.put((t, ev, TOKEN if ev is None else None, 0))

    # --- the world loop ------------------------------------------------------------------

    def run(self, progress: Callable[[Progress], None] | None = None,
            on_tick: Callable[[Any, Mapping[int, Command]], None] | None = None,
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
        self._progress_cb, self._on_tick, self._on_start = progress, on_tick, on_start
        self._t0 = time.monotonic()
        self.coord = coord = self._coordinator(self._t0)
        with contextlib.ExitStack() as self._gc:  # gcpolicy.run_loop() from Start on
            self._loop(coord, on_wait)
        self.wall_run = time.monotonic() - self.wall_start
        if on_finish is not None and self._finish.signal is None:
            on_finish(self)
        self.end(self._finish.reason)
        if progress is not None:
            progress(self._progress())
        return self.report()

    def _loop(self, coord: co.TickCoordinator, on_wait: Callable[[WorldServer], None] | None) -> None:
        """Feed the coordinator what arrives, or a Timer at its deadline; carry out its decisions."""
        get, mono, timer = self._queue.get, time.monotonic, co.Timer
        next_wait = self._t0 + WAIT_EVERY_S
        while coord.state != co.FINISHED:
            d = coord.next_deadline()
            joining = coord.state == co.JOINING
            wait = None if d is None else max(0.0, d - mono())
            if joining:
                wait = WAIT_EVERY_S if wait is None else min(wait, WAIT_EVERY_S)
            timed_out = False
            try:
                item = get(timeout=wait)
            except queue.Empty:
                timed_out, now = True, mono()
                item = (now, timer(now), None, 0)
            if joining and on_wait is not None and (timed_out or mono() >= next_wait):
                next_wait = mono() + WAIT_EVERY_S
                on_wait(self)
            ev = self._take(item, d)
            if ev is not None:
                self._carry_out(coord.handle(ev))

    def _take(self, item: Item, deadline: float | None) -> co.Event | None:
        """Count what a queue item says; its event, or a Timer for a counted sample that came
        after the deadline, or None."""
        t, ev, tally, nbytes = item
        if tally is not None:
            c = self.c
            if tally == TOKEN:
                c.unknown_tokens += 1
            elif tally == OTHER:
                c.garbage["other"] += 1
            else:
                c.commands_in += 1
                c.command_bytes_in += nbytes
                if tally != CMD:
                    c.garbage["cmd"] += 1
                    if tally == UNSEALED:
                        c.unsealed += 1
        if ev is None and deadline is not None and t > deadline:
            return co.Timer(t)
        return ev

    def _carry_out(self, todo: list[co.Decision]) -> None:
        """The decisions, in order; the coordinator's reply to Started joins the end of the list."""
        do = self._do
        i = 0
        while i < len(todo):
            more = do[type(todo[i])](todo[i])
            i += 1
            if more:
                todo += more

    def _start(self, dec: co.Start) -> list[co.Decision]:
        """The join is over: require_all, on_start, then tick 0 (Started)."""
        self.wall_join = time.monotonic() - self._t0
        if dec.absent and self.s.require_all:
            raise SettingsError(f"{len(dec.absent)} of {len(self.ids)} agents did not join within "
                                f"{self.s.join_timeout:g} s (robots {co.ranges(dec.absent)}): start them "
                                "or raise --join-timeout")
        if self._on_start is not None:
            self._on_start(self)
        assert self._gc is not None  # Start comes inside run()
        self._gc.enter_context(gcpolicy.run_loop())
        self.wall_start = time.monotonic()
        self._next_progress = self.wall_start + self.s.progress_every
        return self.coord.handle(co.Started(self.wall_start))

    def _send(self, dec: co.SendFrame) -> None:
        """Tick ``dec.tick`` opens: each frame to its robot, alone on tick/<id> or in its host's batch."""
        c = self.c
        pubs, tick_keys, enc, seal = self._pubs, self._tick_keys, framecodec.encode_tick, self._seal
        hosted = {r for rs in dec.batches.values() for r in rs}
        to = set(dec.robots) - hosted
        sent: dict[int, bytes] = {}
        sent_host: dict[int, tuple[Any, bytes]] = {}
        self._sent, self._sent_host = sent, sent_host
        n = nbytes = 0
        for f in self.world.frames() if to else ():
            rid = f.robot_id
            if rid not in to:
                continue
            data = enc(f)
            if seal is not None:
                data = seal.seal(tick_keys[rid], f.tick, data)
            pubs[rid].put(data)
            sent[rid] = data
            n += 1
            nbytes += len(data)
        for h, tick, data in host_messages(self.world, dec.batches):  # deploy/shells/host_columns.py
            pub = self._host_pubs.get(h)
            if pub is None:
                assert self.session is not None  # frames are published while the session is open
                pub = self._host_pubs[h] = self.session.declare_publisher(
                    keys.host_tick(self.swarm, h), express=False, congestion_control=zs.CongestionControl.DROP)
            if seal is not None:
                data = seal.seal(keys.host_tick(self.swarm, h), tick, data)
            pub.put(data)
            sent_host[h] = (pub, data)
            n += 1
            nbytes += len(data)
        c.frames_out += n
        c.frame_bytes_out += nbytes

    def _resend(self, dec: co.Resend) -> None:
        """Lockstep: the open tick's frames again, as published, to the robots still waited for.
        An agent that missed the frame steps it now; one that stepped it already answers with its
        last command again (its command was lost), so the tick completes as if nothing was lost."""
        for rid in dec.robots:
            if (data := self._sent.get(rid)) is not None:
                self._pubs[rid].put(data)
        for h in dec.hosts:
            if (ph := self._sent_host.get(h)) is not None:
                ph[0].put(ph[1])

    def _step(self, dec: co.Step) -> None:
        """Step the world. Lockstep: each robot's one command. Realtime: every command received
        since the robot's last step, in arrival order: the newest's cmd_vel, all their tx,
        stamped with this tick (a duplicated command is applied twice: its tx go twice)."""
        k = dec.tick
        w = self.world
        commands: Mapping[int, Command] | CommandBatch
        if self.coord.lockstep:
            commands = step_input(dec.commands)  # one CommandBatch if all came from hosts
        else:
            commands = {}
            for rid, cs in as_commands(dec.commands).items():
                newest = cs[-1]
                if newest.tick != k or len(cs) > 1:
                    newest = msgspec.structs.replace(newest, tick=k, tx=tuple(p for cm in cs for p in cm.tx))
                commands[rid] = newest
        if self._on_tick is not None:
            self._on_tick(w, CommandsView(commands) if isinstance(commands, CommandBatch) else commands)
        w.step(commands)
        now = time.monotonic()
        self.coord.handle(co.Stepped(k, now))
        if self._progress_cb is not None and now >= self._next_progress:
            self._next_progress = time.monotonic() + self.s.progress_every
            self._progress_cb(self._progress())

    def _refuse(self, dec: co.Refuse) -> None:
        """Tell an impostor agent it is refused (once; a courtesy: a failure is ignored)."""
        if self.session is None or self._seal is None:
            return
        try:
            key = keys.refused(self.swarm, dec.robot)
            self.session.put(key, self._seal.seal(key, 0, dec.incarnation))
        except Exception:  # noqa: BLE001 -- telling the impostor is a courtesy
            pass

    def _finished(self, dec: co.Finish) -> None:
        self._finish = dec

    def _progress(self) -> Progress:
        w = self.world
        wall = time.monotonic() - self.wall_start
        return Progress(w.tick, self.n_ticks, w.t, w.r_error_last(), wall, w.t / wall if wall > 0 else 0.0,
                        len(self.coord.live), len(self.coord.dead))

    # --- report --------------------------------------------------------------------------

    def transport_report(self) -> dict[str, Any]:
        """What Zenoh carried and what went wrong, beside the world's own results."""
        w = self.world
        c = self.c
        coord = self.coord
        k = coord.counters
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
            "garbage_dropped_by_world": {"cmd": c.garbage["cmd"] + k.garbage_commands, "other": c.garbage["other"]},
            "garbage_dropped_by_agents": sum(coord.agent_garbage.values()) + sum(coord.host_garbage.values()),
            "batching_hosts": len(coord.hosts),
            "stale_commands": k.stale_commands,
            "duplicate_commands": k.duplicate_commands,
            "unexpected_commands": k.unexpected_commands,
            "unknown_liveliness_tokens": c.unknown_tokens + k.unknown_tokens,
            "cmd_timeouts": k.timeouts,
            "sealed": self._seal is not None,
            "authenticated": self._seal is not None and self._seal.authenticated,
            "unsealed_dropped": c.unsealed,
            "impostor_commands": k.impostor_commands,
            "resent_frames": k.resent_frames,
            "wall_join_s": self.wall_join,
            "wall_run_s": self.wall_run,
            "rtf": (elapsed / self.wall_run) if self.wall_run > 0 else None,
        }
        if self.s.clock == "realtime":
            out.update({
                "late_commands": k.late_commands,
                "late_ticks_max": k.late_ticks_max,
                "late_ticks_mean": k.late_ticks_sum / k.late_commands if k.late_commands else 0.0,
                "missed_commands": k.missed_commands,
                "overrun_ticks": k.overruns,
                "robot_ticks_due": k.robot_ticks_due,
            })
        return out

    def faults_report(self) -> dict[str, Any]:
        return self.coord.faults_report()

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
