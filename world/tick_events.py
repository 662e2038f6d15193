"""The tick coordinator's vocabulary: its constants, the events a shell feeds it, the decisions
it returns, its counters, and ranges() for messages about robot ids.

Plain frozen records (world/coordinator.py has the rules and the machine that reads and makes
them; it re-exports every name here, so ``from dsa.world.coordinator import Step`` works).
Times ``t`` are seconds of a monotonic wall clock whose origin the shell picks; robot ids are
0..n-1; commands are opaque payloads the coordinator carries from an event to a :class:`Step`
(the world server passes protocol.frames.Command).
"""

from __future__ import annotations

from collections.abc import ItemsView, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

__all__ = [
    "CLOCKS",
    "EVENTS",
    "EVENT_KINDS",
    "FINISHED",
    "JOINING",
    "REFUSED_MAX",
    "RESEND_AFTER_S",
    "RUNNING",
    "STARTING",
    "BatchArrived",
    "CommandArrived",
    "Decision",
    "DeclareFrozen",
    "Event",
    "Filed",
    "Finish",
    "HostJoined",
    "HostLeft",
    "Joined",
    "Left",
    "MarkDead",
    "Recovered",
    "Refuse",
    "Resend",
    "Revive",
    "SendFrame",
    "Signal",
    "Start",
    "Started",
    "Step",
    "StepCommands",
    "StepCounters",
    "Stepped",
    "Timer",
    "ranges",
]
"""What world/coordinator.py re-exports."""

RESEND_AFTER_S = 2.0
"""Lockstep: wall seconds without a robot's command before its tick frame is sent again."""
REFUSED_MAX = 4096
"""At most this many (robot or host, incarnation) pairs are told they are refused."""
CLOCKS = ("lockstep", "realtime")

# the phases (TickCoordinator.state)
JOINING = "joining"
STARTING = "starting"
RUNNING = "running"
FINISHED = "finished"

EVENT_KINDS = ("dead", "frozen", "recovered", "late_joined", "rejoined", "left_before_start")
"""The fault events recorded (TickCoordinator.faults_report)."""



def ranges(ids: Iterable[int]) -> str:
    """Robot ids as ranges, for messages: [0, 1, 2, 5] -> '0-2,5'."""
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


# --- events (what the shell feeds) --------------------------------------------------------

@dataclass(frozen=True)
class Joined:
    """Robot ``robot``'s liveliness token appeared."""

    robot: int
    t: float


@dataclass(frozen=True)
class Left:
    """Robot ``robot``'s liveliness token vanished (its agent died, or its link dropped)."""

    robot: int
    t: float


@dataclass(frozen=True)
class HostJoined:
    """A batching host's token appeared: it carries the frames and commands of ``members``."""

    host: int
    members: frozenset[int]
    t: float


@dataclass(frozen=True)
class HostLeft:
    host: int
    members: frozenset[int]
    t: float


@dataclass(frozen=True)
class CommandArrived:
    """A command that decoded and verified: robot ``robot``'s command for ``tick``, sent by agent
    incarnation ``incarnation`` (the seal's sender; ``None`` when the run is not sealed: no
    binding then). ``command`` is carried through to :class:`Step` untouched.
    ``agent_garbage``: the agent's own count of garbage it dropped (kept as a maximum, once
    the sender is known to be the robot's agent)."""

    robot: int
    tick: int
    incarnation: bytes | None
    t: float
    command: Any = None
    agent_garbage: int = 0


@dataclass(frozen=True)
class BatchArrived:
    """A batching host's commands, decoded and verified: ``commands`` is a sequence of
    ``(robot, tick, command)`` (from columns, a BatchRows that makes them when read)."""

    host: int
    commands: Sequence[tuple[int, int, Any]]
    incarnation: bytes | None
    t: float
    agent_garbage: int = 0


@dataclass(frozen=True)
class Timer:
    """Nothing happened, but time passed: deliver one at ``next_deadline()`` (or earlier)."""

    t: float


@dataclass(frozen=True)
class Started:
    """The shell did what it does before tick 0 (after :class:`Start`): open tick 0 now."""

    t: float


@dataclass(frozen=True)
class Stepped:
    """The shell finished carrying out ``Step(tick)`` (world.step returned) at ``t``. Realtime
    counts overruns from it; lockstep ignores it. It only reports: it never yields decisions
    and moves no clock (the next event or Timer does), so the shell can feed it and go on.
    Optional: without it no overrun is counted."""

    tick: int
    t: float


@dataclass(frozen=True)
class Signal:
    """SIGINT/SIGTERM (``name``): finish now, without stepping further."""

    name: str
    t: float


Event = Joined | Left | HostJoined | HostLeft | CommandArrived | BatchArrived | Timer | Started | Stepped | Signal
EVENTS = (Joined, Left, HostJoined, HostLeft, CommandArrived, BatchArrived, Timer, Started, Stepped, Signal)


# --- decisions (what the shell carries out, in the order given) -----------------------------

@dataclass(frozen=True)
class Start:
    """The join is over: tick 0 is next. ``absent``: robots that had not joined (they may join
    later). The shell runs its on_start work (or refuses to start when all were required),
    then feeds :class:`Started`."""

    joined: tuple[int, ...]
    absent: tuple[int, ...]


@dataclass(frozen=True)
class SendFrame:
    """Tick ``tick`` is open: publish its frames to ``robots`` (the live robots). Those in
    ``batches`` (host -> its robots among them) go in their host's batch, the others alone."""

    tick: int
    robots: tuple[int, ...]
    batches: Mapping[int, tuple[int, ...]] = field(default_factory=dict, hash=False)

    @property
    def alone(self) -> tuple[int, ...]:
        """The robots whose frames go alone, on their own tick key."""
        hosted = {r for rs in self.batches.values() for r in rs}
        return tuple(r for r in self.robots if r not in hosted)


@dataclass(frozen=True)
class Resend:
    """Lockstep: send tick ``tick``'s frames again, as published, to ``robots`` (alone) and to
    ``hosts`` (their batch). ``waiting``: every robot still waited for."""

    tick: int
    robots: tuple[int, ...]
    hosts: tuple[int, ...]
    waiting: tuple[int, ...]


@dataclass(frozen=True)
class Step:
    """Step the world for tick ``tick``. ``commands``: robot -> the commands to apply, in
    arrival order. Lockstep: exactly one, the robot's command for ``tick``. Realtime: every
    command received since the robot's previous Step; the world takes the newest's cmd_vel
    and every one's tx, stamped with ``tick`` (deploy/shells/world_server.py merges them). A robot
    that is not in ``commands`` keeps its last command."""

    tick: int
    commands: Mapping[int, tuple[Any, ...]] = field(default_factory=dict, hash=False)

    def newest(self) -> dict[int, Any]:
        """robot -> its newest command (lockstep: the only one)."""
        return {r: cs[-1] for r, cs in self.commands.items()}


class StepCommands(Mapping[int, tuple[Any, ...]]):
    """A lockstep Step's commands: robot -> (its command,), in robot order. The hosts' batches
    filed whole stay whole (`wholes`: BatchRows, protocol/batches.py, with `ids`, `rows()` and
    `batch`; `loose`: robot -> the command filed alone), so the world server hands them to the
    world as they came (deploy/shells/host_columns.py step_input); the by-robot mapping is
    made at the first look at one robot's."""

    __slots__ = ("_by_robot", "loose", "wholes")

    def __init__(self, loose: Mapping[int, Any], wholes: Sequence[Any]) -> None:
        self.loose, self.wholes = loose, wholes
        self._by_robot: dict[int, tuple[Any, ...]] | None = None

    def _made(self) -> dict[int, tuple[Any, ...]]:
        if self._by_robot is None:
            d = {rid: (c,) for rid, c in self.loose.items()}
            for w in self.wholes:
                d.update(zip(w.ids, zip(w.rows())))
            self._by_robot = dict(sorted(d.items()))
        return self._by_robot

    def __getitem__(self, rid: int) -> tuple[Any, ...]:
        return self._made()[rid]

    def __iter__(self) -> Iterator[int]:
        return iter(self._made())

    def __len__(self) -> int:
        return len(self.loose) + sum(len(w.ids) for w in self.wholes)

    def items(self) -> ItemsView[int, tuple[Any, ...]]:
        """The dict's own view (C speed): a tick of lone agents' commands is read whole."""
        return self._made().items()


class Filed:
    """Lockstep: the commands filed for the open tick, by robot, one at a time or a host's
    batch whole (the coordinator's `_file_whole`); `commands()` is the Step's."""

    __slots__ = ("_ids", "_one", "_wholes")

    def __init__(self) -> None:
        self._one: dict[int, Any] = {}
        self._wholes: list[Any] = []
        self._ids: set[int] = set()
        """The robots of the whole batches."""

    def __setitem__(self, rid: int, command: Any) -> None:
        self._one[rid] = command

    def file(self, commands: Any, ids: set[int], whole: bool) -> None:
        """A host's commands for robots `ids` that have none filed yet: (robot, tick, command)
        items, or (`whole`) a BatchRows, kept as it is."""
        if whole:
            self._wholes.append(commands)
            self._ids |= ids
        else:
            self._one.update((rid, c) for rid, _, c in commands)

    def __contains__(self, rid: object) -> bool:
        return rid in self._one or rid in self._ids

    def __len__(self) -> int:
        return len(self._one) + len(self._ids)

    def commands(self) -> StepCommands:
        return StepCommands(self._one, self._wholes)


@dataclass(frozen=True)
class DeclareFrozen:
    """Lockstep: ``robot`` did not answer tick ``tick`` within cmd_timeout; not waited for
    until it answers again."""

    robot: int
    tick: int


@dataclass(frozen=True)
class Recovered:
    """A frozen robot answered the current tick (or the one before) at tick ``tick``."""

    robot: int
    tick: int


@dataclass(frozen=True)
class MarkDead:
    """``robot``'s token vanished after tick 0: the world stops it (World.mark_dead)."""

    robot: int
    tick: int


@dataclass(frozen=True)
class Revive:
    """A dead robot's agent is back: the world drives it again (World.revive)."""

    robot: int
    tick: int


@dataclass(frozen=True)
class Refuse:
    """Tell ``incarnation`` that robot ``robot`` (with ``host``: the batching host whose first
    robot is ``robot``) is bound to another agent (``refused/<robot>``)."""

    robot: int
    incarnation: bytes
    host: bool = False


@dataclass(frozen=True)
class Finish:
    """The run is over: ``reason`` is what the agents are told ("run ended" after the last
    tick, "world stopped" on a signal, then ``signal`` is its name). Nothing follows."""

    reason: str
    signal: str | None = None


Decision = Start | SendFrame | Resend | Step | DeclareFrozen | Recovered | MarkDead | Revive | Refuse | Finish


@dataclass
class StepCounters:
    """The stepping counters, under the names of the world server's report
    (deploy/shells/world_server.py), plus what only the coordinator sees."""

    stale_commands: int = 0
    duplicate_commands: int = 0
    unexpected_commands: int = 0
    """Well-formed commands from robots that are not (or no longer) driven."""
    impostor_commands: int = 0
    """Commands from a second agent claiming a bound robot or host (dropped)."""
    garbage_commands: int = 0
    """Commands for a tick not opened yet, from an unknown robot or host, or for a robot its
    host does not carry: the shell adds them to its garbage["cmd"]."""
    unknown_tokens: int = 0
    """Tokens of unknown robots, and hosts claiming robots another host carries: the shell adds
    its unparsable tokens."""
    late_commands: int = 0
    late_ticks_max: int = 0
    late_ticks_sum: int = 0
    missed_commands: int = 0
    overruns: int = 0
    timeouts: int = 0
    robot_ticks_due: int = 0
    """Realtime: commands due (live robots summed over ticks)."""
    resent_frames: int = 0
    accepted_commands: int = 0
    """Commands filed for a Step (lockstep: for the current tick; realtime: pending)."""
    orphaned_commands: int = 0
    """Realtime: commands filed and then dropped because their robot died before its Step."""
