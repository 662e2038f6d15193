"""When the world may step: the tick coordinator of the world server, without I/O (sans-IO).

:class:`TickCoordinator` decides *when* the world steps and *with which commands*, for the
world server (deploy/shells/world_server.py's WorldServer, its thin Zenoh driver), as a pure
state machine in the style of h11 (and of agent/dots_core.py's DotsCore): the shell feeds it
events, each with the wall time at which it happened, and carries out the decisions it
returns (plain records: world/tick_events.py, re-exported here). It owns no socket, thread,
lock, queue or clock, so every rule below can be tested by feeding events by hand, in any
order, at any time.

Rules:
1. Time is what the events say. Every event carries ``t`` [s, a monotonic wall clock, the
   shell's choice of origin; best: when the sample arrived]; times that go backwards are
   taken as the latest time seen. A deadline ``d`` has passed for an event at ``t > d``, and
   for a :class:`Timer` at ``t >= d`` (the shell was asked to wake at ``d``): what has passed
   fires *before* the event is applied, so a command that arrives after its deadline has
   missed it, while the events already waiting in the shell's queue when a deadline comes
   (stamped before it) are all applied first, as the server drained its queue before it
   looked at the clock. The shell delivers a Timer at :meth:`TickCoordinator.next_deadline`
   when nothing else arrives, and only once its queue is empty.
2. Phases: joining -> starting -> running -> finished.
   - joining: robots join by liveliness token (:class:`Joined`). The phase ends with a
     :class:`Start` decision once every robot has joined or ``join_timeout`` after ``t0``.
   - starting: the shell runs its on_start work, then feeds :class:`Started`; tick 0 opens
     then (in realtime, its deadline counts from that moment).
   - running: ticks open (:class:`SendFrame`) and close (:class:`Step`) one after another.
   - finished: one :class:`Finish`, after the Step of the last tick (``ticks`` of them) or on
     a :class:`Signal`; every later event yields nothing and changes nothing (but the last
     tick's :class:`Stepped`, which still counts its overrun: Stepped only ever reports).
3. Lockstep: tick k is stepped once every robot waited for has sent its command for k. The
   robots waited for are the live (joined, not dead), responsive ones when k opened; a robot
   that joins during tick k is driven from k+1; one that dies is no longer waited for. A
   tick nobody is waited for is stepped at once (on the next call: see 7).
4. Lockstep, a robot that is late: every ``resend_after`` (2 s) without its command, tick k's
   frame is sent again (:class:`Resend`) to the robots still waited for: a lost frame or a
   lost command costs two seconds, not the lockstep result. After ``cmd_timeout`` the robot
   is frozen (:class:`DeclareFrozen`): tick k is stepped with its last command (the world
   keeps it) and it is not waited for until it answers the current tick again, or one tick
   behind (a stale command for k-1 at tick k), which :class:`Recovered` reports.
5. Realtime: tick k is stepped at ``start + (k+1)/physics_hz``, whatever has arrived. Every
   command received for a tick up to k and newer than the robot's last applied one is
   applied at the next Step, in arrival order (the last to arrive gives the cmd_vel); one
   that missed its tick's deadline is late by ``step tick - command tick`` ticks. A live robot
   with nothing new is counted missed. Realtime never waits, resends or freezes, and has no
   duplicates: two copies of one command both go to the next Step, so its tx are sent twice
   (the server's behaviour: a known bug, kept so that no result moves). A Step that ends
   (:class:`Stepped`) more than one period after its deadline is an overrun.
6. Commands are filed only from the agent they belong to. A robot (a batching host) is bound
   to the first agent incarnation that commands it, joined or not yet, since its token last
   went or it was revived; commands from another incarnation are impostor commands: counted,
   dropped, and that incarnation is told once (:class:`Refuse`, at most 4096 of them). Then:
   a command of a robot that is not live is unexpected; one for a tick not opened yet is
   garbage; one for a tick already closed is stale; a second one for the open tick is a
   duplicate (lockstep). Nothing else is dropped: every command is in one Step or in one
   counter (a batch refused whole, from an unknown host or an impostor, counts once), or on
   its way to a Step (``pending_commands()``).
7. At most one Step per call: between two ticks the shell gets to feed what arrived in the
   meantime (joins, deaths), as the server drained its queue before each tick. When a tick
   could be stepped at once, ``next_deadline()`` is the current time.
8. Deaths and rejoins: a token that goes after tick 0 kills the robot (:class:`MarkDead`: it
   stops and stays an obstacle). Realtime drops its commands not applied yet (counted as
   orphaned); lockstep keeps a command it sent for the open tick in the Step (the world
   ignores a dead robot's command). A token that goes before tick 0 just leaves. A dead
   robot whose token appears again is revived (:class:`Revive`): a restarted agent, bound
   anew, driven from the next tick that opens.

Nothing here is Zenoh-specific: decoding, seals, byte counts and garbage that never decoded
stay in the shell. Commands are opaque payloads (the shell passes protocol.frames.Command);
the coordinator only reads the robot id and tick the shell gives beside them.

Driving it (deploy/shells/world_server.py's one loop): docs/architecture.md, "The tick coordinator".
"""

from __future__ import annotations

from dataclasses import fields
from typing import Any

from dsa.world import tick_events as te
from dsa.world.tick_events import *  # noqa: F403 -- the records, re-exported: `from dsa.world.coordinator import Step`


class TickCoordinator:
    """Decides when the world steps and with which commands; see the Rules at the top.

    ``handle(event)`` returns the decisions to carry out, in order; ``next_deadline()`` is
    when the shell must deliver a :class:`Timer` if no other event comes first (``None``:
    only events matter). Not thread-safe: one caller feeds it (the world server's loop).
    """

    def __init__(self, n_robots: int, ticks: int, clock: str = "lockstep", physics_hz: float = 60.0,
                 cmd_timeout: float = 5.0, join_timeout: float = 60.0, resend_after: float = te.RESEND_AFTER_S,
                 t0: float = 0.0) -> None:
        """``n_robots``: robots 0..n-1. ``ticks``: how many ticks to step (round(duration *
        physics_hz)). ``t0``: the wall time the join starts (WorldServer.run's start)."""
        if clock not in te.CLOCKS:
            raise ValueError(f"unknown clock {clock!r}: choose lockstep or realtime")
        if isinstance(n_robots, bool) or not isinstance(n_robots, int) or n_robots < 0:
            raise ValueError(f"n_robots must be an int >= 0, not {n_robots!r}")
        if isinstance(ticks, bool) or not isinstance(ticks, int) or ticks < 0:
            raise ValueError(f"ticks must be an int >= 0, not {ticks!r}")
        for name, v in (("physics_hz", physics_hz), ("cmd_timeout", cmd_timeout), ("resend_after", resend_after)):
            if not v > 0:
                raise ValueError(f"{name} must be > 0, not {v!r}")
        if not join_timeout >= 0:
            raise ValueError(f"join_timeout must be >= 0, not {join_timeout!r}")
        self.clock = clock
        self.lockstep = clock == "lockstep"
        self.ids = tuple(range(n_robots))
        self._idset = frozenset(self.ids)
        self.ticks = ticks
        self.physics_hz = physics_hz
        self._dt = 1.0 / physics_hz
        self.cmd_timeout = cmd_timeout
        self.join_timeout = join_timeout
        self.resend_after = resend_after
        self.t0 = t0
        self.now = t0
        """The latest time seen."""
        self.state = te.JOINING
        self.tick = 0
        """The world's tick: how many Steps have been decided."""
        self.wall_start: float | None = None
        """When tick 0 opened (the Started event)."""
        self._c = te.StepCounters()
        self._join_deadline = t0 + join_timeout
        # membership
        self._joined: set[int] = set()
        self._dead: set[int] = set()
        self._unresponsive: set[int] = set()
        self._hosts: dict[int, frozenset[int]] = {}
        self._host_of: dict[int, int] = {}
        self._grouping: tuple[tuple[int, ...], dict[int, tuple[int, ...]], frozenset[int]] | None = None
        """(live, by host, alone) while nobody joins, leaves or changes host; None: to compute."""
        self.started = False
        self.absent_at_start: tuple[int, ...] = ()
        self._events: dict[str, list[dict[str, Any]]] = {k: [] for k in te.EVENT_KINDS}
        self._timeouts_by_robot: dict[int, int] = {}
        # binding
        self._owner: dict[int, bytes] = {}
        self._host_owner: dict[int, bytes] = {}
        self._refused: set[tuple[bool, int, bytes]] = set()
        self.agent_garbage: dict[int, int] = {}
        self.host_garbage: dict[int, int] = {}
        # the tick being collected
        self._k = -1
        """The tick whose commands are being collected (-1 before tick 0)."""
        self._open = False
        """Lockstep: commands for _k are still being collected."""
        self._waiting: set[int] = set()
        self._got = te.Filed()
        self._deadline = 0.0
        """Lockstep: cmd_timeout deadline of _k; realtime: _k's step time."""
        self._resend_at = 0.0
        self._sent_alone: set[int] = set()
        self._sent_hosts: set[int] = set()
        self._pending: dict[int, list[tuple[int, Any]]] = {}
        """Realtime: (tick, command) received and not applied yet, per robot, in arrival order."""
        self._applied: dict[int, int] = {}
        """Realtime: tick of the newest command applied, per robot."""
        self._overrun_checked = -1
        self._stepped = False
        """A Step was decided during the current handle() call (rule 7)."""

    # --- read-only views ----------------------------------------------------------------

    @property
    def counters(self) -> te.StepCounters:
        """A copy of the counters."""
        return te.StepCounters(**{f.name: getattr(self._c, f.name) for f in fields(te.StepCounters)})

    @property
    def joined(self) -> frozenset[int]:
        return frozenset(self._joined)

    @property
    def dead(self) -> frozenset[int]:
        return frozenset(self._dead)

    @property
    def live(self) -> frozenset[int]:
        """Joined and not dead (frozen robots included)."""
        return frozenset(self._joined - self._dead)

    @property
    def unresponsive(self) -> frozenset[int]:
        """Lockstep: frozen robots, not waited for."""
        return frozenset(self._unresponsive)

    @property
    def waiting(self) -> frozenset[int]:
        """Lockstep: robots whose command for the open tick has not come yet."""
        return frozenset(self._waiting)

    @property
    def collecting(self) -> int:
        """The tick whose commands are being collected (-1 before tick 0)."""
        return self._k

    @property
    def hosts(self) -> dict[int, frozenset[int]]:
        return dict(self._hosts)

    @property
    def host_of(self) -> dict[int, int]:
        return dict(self._host_of)

    def owner(self, robot: int, host: bool = False) -> bytes | None:
        """The agent incarnation robot ``robot`` (with ``host``: batching host ``robot``) is
        bound to; None: not bound."""
        return (self._host_owner if host else self._owner).get(robot)

    def pending_commands(self) -> int:
        """Commands accepted and not stepped yet (lockstep: for the open tick)."""
        if self.lockstep:
            return len(self._got)
        return sum(len(v) for v in self._pending.values())

    def faults_report(self) -> dict[str, Any]:
        """The ``faults`` section of the world's report: dead, frozen, recovered, late-joined,
        rejoined and absent robots."""
        ev = self._events
        frozen = [{"id": rid, "timeouts": n, "ticks": [e["tick"] for e in ev["frozen"] if e["id"] == rid]}
                  for rid, n in sorted(self._timeouts_by_robot.items())]
        return {
            "dead": list(ev["dead"]),
            "frozen": frozen,
            "recovered": list(ev["recovered"]),
            "late_joined": list(ev["late_joined"]),
            "rejoined": list(ev["rejoined"]),
            "absent_at_start": list(self.absent_at_start),
            "never_joined": sorted(self._idset - self._joined - self._dead),
            "left_before_start": list(ev["left_before_start"]),
        }

    def next_deadline(self) -> float | None:
        """When the shell must deliver a Timer if nothing else arrives (<= now: at once).

        joining: the join timeout; running: lockstep, the earlier of the resend and the
        cmd_timeout of the open tick (now if nobody is waited for), realtime, the open tick's
        step time; starting and finished: None."""
        if self.state == te.JOINING:
            return self.now if len(self._joined) >= len(self.ids) else self._join_deadline
        if self.state != te.RUNNING:
            return None
        if not self.lockstep:
            return self._deadline
        if not self._waiting:
            return self.now
        return min(self._deadline, self._resend_at)

    # --- the one entry point ------------------------------------------------------------

    def handle(self, event: te.Event) -> list[te.Decision]:
        """Feed one event; return the decisions to carry out, in order (rule 1: the deadlines
        due at the event's time first, then the event, then what it made due)."""
        if not isinstance(event, te.EVENTS):
            raise TypeError(f"not a coordinator event: {event!r}")
        if isinstance(event, te.Stepped):  # a report on the past (also on the last tick): it decides nothing
            self._on_stepped(event)
            return []
        if self.state == te.FINISHED:
            return []
        t = event.t
        if not t >= self.now:  # backwards (or NaN): the latest time seen
            t = self.now
        self.now = t
        out: list[te.Decision] = []
        self._stepped = False
        if isinstance(event, te.Signal):
            self._finish(out, "world stopped", event.name)
            return out
        self._advance(t, isinstance(event, te.Timer), out)
        if self.state != te.FINISHED:
            self._apply(event, t, out)
        if self.state != te.FINISHED:
            self._settle(t, out)
        return out

    # --- time ---------------------------------------------------------------------------

    def _advance(self, t: float, timer: bool, out: list[te.Decision]) -> None:
        """Fire the deadline that has passed at t (rule 1; at most one Step, rule 7)."""

        def passed(d: float) -> bool:
            return t >= d if timer else t > d

        if self.state == te.JOINING:
            if passed(self._join_deadline):
                self._start(out)
        elif self.state != te.RUNNING:
            return
        elif not self.lockstep:
            if passed(self._deadline):
                self._step_realtime(t, out)
        elif self._open and self._waiting:  # nobody waited for: _settle steps it
            if passed(self._deadline):
                self._step_lockstep(t, out)
            elif passed(self._resend_at):
                self._resend(t, out)

    def _settle(self, t: float, out: list[te.Decision]) -> None:
        """What is complete after the event: the join, or the lockstep tick (every robot waited
        for has answered, or left, or nobody was waited for). Stepped after the event is applied,
        so a join that came with it is driven from the next tick, as the server drained its
        queue before each tick."""
        if self.state == te.JOINING:
            if len(self._joined) >= len(self.ids):
                self._start(out)
        elif self.state == te.RUNNING and self.lockstep and self._open and not self._waiting and not self._stepped:
            self._step_lockstep(t, out)

    # --- events -------------------------------------------------------------------------

    def _apply(self, ev: te.Event, t: float, out: list[te.Decision]) -> None:
        if isinstance(ev, te.CommandArrived):
            self._on_command(ev, out)
        elif isinstance(ev, te.BatchArrived):
            self._on_batch(ev, out)
        elif isinstance(ev, te.Joined):
            self._on_join(ev.robot, out)
        elif isinstance(ev, te.Left):
            self._on_leave(ev.robot, out)
        elif isinstance(ev, te.HostJoined):
            self._grouping = None
            members = frozenset(ev.members) & self._idset
            if ev.host in self._hosts or any(m in self._host_of for m in members):
                self._c.unknown_tokens += 1  # a second host claiming the same robots
            else:
                self._hosts[ev.host] = members
                for m in members:
                    self._host_of[m] = ev.host
        elif isinstance(ev, te.HostLeft):
            self._grouping = None
            members = frozenset(ev.members) & self._idset
            if self._hosts.get(ev.host) == members:
                del self._hosts[ev.host]
                for m in members:
                    self._host_of.pop(m, None)
            self._host_owner.pop(ev.host, None)
        elif isinstance(ev, te.Started) and self.state == te.STARTING:
            self.wall_start = t
            self.state = te.RUNNING
            if self.ticks <= 0:
                self._finish(out, "run ended")
            else:
                self._open_tick(0, t, out)

    def _on_command(self, ev: te.CommandArrived, out: list[te.Decision]) -> None:
        rid = ev.robot
        if rid not in self._idset:
            self._c.garbage_commands += 1
            return
        if not self._bound(False, rid, ev.incarnation, out):
            return
        if ev.agent_garbage > self.agent_garbage.get(rid, 0):
            self.agent_garbage[rid] = ev.agent_garbage
        self._file(rid, ev.tick, ev.command, out)

    def _on_batch(self, ev: te.BatchArrived, out: list[te.Decision]) -> None:
        members = self._hosts.get(ev.host)
        if members is None:
            self._c.garbage_commands += 1  # the whole sample, as the server counts it
            return
        if not self._bound(True, ev.host, ev.incarnation, out):
            return
        if ev.agent_garbage > self.host_garbage.get(ev.host, 0):
            self.host_garbage[ev.host] = ev.agent_garbage
        if self._file_whole(ev.commands, members):
            return
        for rid, tick, command in ev.commands:
            if rid in members:
                self._file(rid, tick, command, out)
            else:
                self._c.garbage_commands += 1

    def _file_whole(self, commands: Any, members: frozenset[int]) -> bool:
        """Lockstep, a host's commands for the open tick, one for each of its robots waited for:
        filed at once, as `_file` one by one would (False: nothing changed). A batch with `ids`,
        `tick` and `rows()` (protocol/batches.py BatchRows) is read without an item per robot."""
        if not (self.lockstep and self._open and commands):
            return False
        whole = hasattr(commands, "rows")
        ids = commands.ids if whole else [rid for rid, _, _ in commands]
        got, k = set(ids), self._k
        if len(got) != len(ids) or not got <= self._waiting or not got <= members or \
                (commands.tick != k if whole else any(tick != k for _, tick, _ in commands)):
            return False  # the robots must be waited for: live, responsive, no command yet
        self._got.file(commands, got, whole)
        self._c.accepted_commands += len(ids)
        self._waiting -= got
        return True

    def _bound(self, host: bool, slot: int, incarnation: bytes | None, out: list[te.Decision]) -> bool:
        """Whether ``incarnation`` is the one bound to robot (host) ``slot``; the first one to
        command it is bound (rule 6). An impostor is counted, dropped and told once."""
        if incarnation is None:
            return True
        owners = self._host_owner if host else self._owner
        owner = owners.setdefault(slot, incarnation)
        if owner == incarnation:
            return True
        self._c.impostor_commands += 1
        key = (host, slot, incarnation)
        if key not in self._refused and len(self._refused) < te.REFUSED_MAX:
            self._refused.add(key)
            out.append(te.Refuse(slot, incarnation, host))
        return False

    def _file(self, rid: int, tick: int, command: Any, out: list[te.Decision]) -> None:
        """One command of robot rid's own agent: filed for a Step, or counted (rule 6)."""
        c = self._c
        if rid not in self._joined or rid in self._dead:
            c.unexpected_commands += 1
            return
        k = self._k
        if tick > k:
            c.garbage_commands += 1  # a command for a tick that has not been sent
        elif not self.lockstep:
            if tick <= self._applied.get(rid, -1):
                c.stale_commands += 1
            else:
                self._pending.setdefault(rid, []).append((tick, command))
                c.accepted_commands += 1
        elif tick == k and self._open:
            if rid in self._got:
                c.duplicate_commands += 1
                return
            self._got[rid] = command
            c.accepted_commands += 1
            if rid in self._unresponsive:
                self._recover(rid, out)
            self._waiting.discard(rid)
        else:
            c.stale_commands += 1
            if rid in self._unresponsive and tick >= k - 1:
                self._recover(rid, out)  # caught up: waited for again from the next tick

    def _recover(self, rid: int, out: list[te.Decision]) -> None:
        self._unresponsive.discard(rid)
        k = self._k
        self._events["recovered"].append({"id": rid, "tick": k, "t_s": k * self._dt, "wall_s": self._wall()})
        out.append(te.Recovered(rid, k))

    def _on_join(self, rid: int, out: list[te.Decision]) -> None:
        if rid not in self._idset:
            self._c.unknown_tokens += 1
            return
        if rid in self._joined:
            return
        self._grouping = None
        if rid in self._dead:  # a restarted agent: the robot is driven again, bound anew
            self._dead.discard(rid)
            self._joined.add(rid)
            self._events["rejoined"].append({"id": rid, "tick": self.tick, "t_s": self._t_s()})
            self._owner.pop(rid, None)
            self._applied.pop(rid, None)
            out.append(te.Revive(rid, self.tick))
            return
        self._joined.add(rid)
        if self.started:
            self._events["late_joined"].append({"id": rid, "tick": self.tick, "t_s": self._t_s()})

    def _on_leave(self, rid: int, out: list[te.Decision]) -> None:
        if rid not in self._idset:
            self._c.unknown_tokens += 1
            return
        self._owner.pop(rid, None)
        if rid not in self._joined:
            return
        self._grouping = None
        self._joined.discard(rid)
        if not self.started:
            self._events["left_before_start"].append({"id": rid})
            return
        self._dead.add(rid)
        self._unresponsive.discard(rid)
        self._events["dead"].append({"id": rid, "tick": self.tick, "t_s": self._t_s(), "wall_s": self._wall()})
        self._waiting.discard(rid)
        self._c.orphaned_commands += len(self._pending.pop(rid, ()))
        out.append(te.MarkDead(rid, self.tick))

    def _on_stepped(self, ev: te.Stepped) -> None:
        """Realtime overrun: the step of tick k ended after tick k+1's deadline."""
        k = ev.tick
        if self.lockstep or self.wall_start is None or not self._overrun_checked < k < self.tick:
            return
        self._overrun_checked = k
        if ev.t > self.wall_start + (k + 2) * self._dt:
            self._c.overruns += 1

    # --- ticks --------------------------------------------------------------------------

    def _start(self, out: list[te.Decision]) -> None:
        self.started = True
        self.absent_at_start = tuple(sorted(self._idset - self._joined))
        self.state = te.STARTING
        out.append(te.Start(tuple(sorted(self._joined)), self.absent_at_start))

    def _open_tick(self, k: int, t: float, out: list[te.Decision]) -> None:
        """Tick k's frames go to the live robots; lockstep waits for the responsive ones."""
        self._k = k
        if self._grouping is None:
            live = tuple(sorted(self._joined - self._dead))
            by_host: dict[int | None, list[int]] = {}
            for rid in live:
                by_host.setdefault(self._host_of.get(rid), []).append(rid)
            alone = frozenset(by_host.pop(None, ()))
            self._grouping = (live, {h: tuple(rs) for h, rs in sorted(by_host.items())}, alone)  # type: ignore[misc]
        live, batches, frozen_alone = self._grouping
        self._sent_alone, self._sent_hosts = set(frozen_alone), set(batches)
        if self.lockstep:
            self._waiting = set(live) - self._unresponsive
            self._got = te.Filed()
            self._open = True
            self._deadline = t + self.cmd_timeout
            self._resend_at = t + self.resend_after
        else:
            assert self.wall_start is not None  # ticks open once Started
            self._c.robot_ticks_due += len(live)
            self._deadline = self.wall_start + (k + 1) * self._dt
        out.append(te.SendFrame(k, live, dict(batches)))

    def _resend(self, t: float, out: list[te.Decision]) -> None:
        """Lockstep: the open tick's frames again, to the robots still waited for (alone if
        they were sent alone, else their host's batch)."""
        self._resend_at = t + self.resend_after
        waiting = sorted(self._waiting)
        robots: list[int] = []
        hosts: set[int] = set()
        for rid in waiting:
            h = self._host_of.get(rid)
            if h is not None:
                if h in self._sent_hosts:
                    hosts.add(h)
            elif rid in self._sent_alone:
                robots.append(rid)
        if robots or hosts:
            self._c.resent_frames += len(robots) + len(hosts)
            out.append(te.Resend(self._k, tuple(robots), tuple(sorted(hosts)), tuple(waiting)))

    def _step_lockstep(self, t: float, out: list[te.Decision]) -> None:
        k = self._k
        self._open = False
        for rid in sorted(self._waiting):  # frozen (or very slow): proceed with its last command
            self._c.timeouts += 1
            self._unresponsive.add(rid)
            self._timeouts_by_robot[rid] = self._timeouts_by_robot.get(rid, 0) + 1
            self._events["frozen"].append({"id": rid, "tick": k, "t_s": self._t_s(), "wall_s": self._wall()})
            out.append(te.DeclareFrozen(rid, k))
        self._waiting = set()
        got, self._got = self._got, te.Filed()
        self._stepped_to(k, got.commands(), t, out)

    def _step_realtime(self, t: float, out: list[te.Decision]) -> None:
        k = self._k
        c = self._c
        commands: dict[int, tuple[Any, ...]] = {}
        for rid in sorted(self._joined - self._dead):
            cmds = self._pending.pop(rid, None)
            if not cmds:
                c.missed_commands += 1  # keeps its last cmd_vel, sends nothing
                continue
            newest = cmds[-1][0]
            late = k - newest
            if late > 0:
                c.late_commands += 1
                c.late_ticks_sum += late
                c.late_ticks_max = max(c.late_ticks_max, late)
            self._applied[rid] = newest
            commands[rid] = tuple(cmd for _, cmd in cmds)
        c.orphaned_commands += sum(len(v) for v in self._pending.values())  # none: leaving pops them
        self._pending.clear()
        self._stepped_to(k, commands, t, out)

    def _stepped_to(self, k: int, commands: te.StepCommands | dict[int, tuple[Any, ...]], t: float,
                    out: list[te.Decision]) -> None:
        out.append(te.Step(k, commands))
        self._stepped = True
        self.tick = k + 1
        if self.tick >= self.ticks:
            self._finish(out, "run ended")
        else:
            self._open_tick(k + 1, t, out)

    def _finish(self, out: list[te.Decision], reason: str, signal: str | None = None) -> None:
        self.state = te.FINISHED
        self._open = False
        out.append(te.Finish(reason, signal))

    # --- records ------------------------------------------------------------------------

    def _t_s(self) -> float:
        """Simulated time of the world's tick, as World.t computes it."""
        return self.tick / self.physics_hz

    def _wall(self) -> float:
        """Wall time since tick 0 (0 before it), as WorldServer._now."""
        return self.now - self.wall_start if self.wall_start is not None else 0.0
