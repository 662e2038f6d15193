"""One tick of many robots as arrays: FrameBatch (world to robots) and CommandBatch (back).

The frames of protocol/frames.py are one robot's tick; a process that holds many robots
(the in-process runner, a batching agent process) would otherwise build and read a thousand
small objects a tick on each side. A batch carries the same fields as columns over the
robots, so the world builds them with a few array operations and the batched firmware
(agent/swarm.py) reads them the same way (docs/decisions.md#d103).

Rules:
1. A batch holds exactly what its frames hold: `FrameBatch.frames()` and
   `CommandBatch.commands()` give the TickFrames and Commands field for field (the same
   floats, ints and packets), and `from_frames` / `from_commands` invert them. So either form
   may cross an interface and the results are the same bits (tests/test_batches.py).
2. Robots are rows, in ascending robot id. Rare, ragged parts (the radio's packets, a
   contact, a robot's carrier table or suspicion list) are dicts keyed by row, holding the
   frames' own tuples (the packets may be a PacketBatch, protocol/packet_batch.py: the same
   mapping over arrays); everything every robot has every tick is an array.
3. A frame's sightings are its robots, then its carriers, each in the world's order; a
   batch keeps the two kinds in two CSR lists (`*_start[i]:*_start[i+1]` are row i's).
4. Telemetry's `t_met_half` None is NaN in a batch (a real t_met_half is a finite time).
5. Batches are values made for one tick: nobody mutates one after building it (they are not
   frozen only because a frozen dataclass costs a Python call per field to build, and the
   world builds one every tick).
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from itertools import chain, repeat
from typing import NamedTuple

import numpy as np

from .frames import CarrierEstimate, Command, ObjectKind, Packet, Sighting, Telemetry, TickFrame
from .packet_batch import PacketBatch, is_run

_ROBOT, _CARRIER = ObjectKind.ROBOT, ObjectKind.CARRIER
_EMPTY: tuple = ()


def _csr(counts: list[int], flat: list[tuple[int, float, float]]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(start (n+1,), id (m,), rel (m, 2)) from each row's count and all rows' (id, x, y) in order."""
    start = np.zeros(len(counts) + 1, np.int64)
    np.cumsum(counts, out=start[1:])
    if not flat:
        return start, np.zeros(0, np.int64), np.zeros((0, 2))
    a = np.array(flat, float)
    return start, a[:, 0].astype(np.int64), a[:, 1:]


def _take_csr(rows: np.ndarray, start: np.ndarray, ids: np.ndarray, rel: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The CSR lists (start, ids, rel) of the rows `rows` only, in their order."""
    if is_run(rows):
        lo, hi = int(start[rows[0]]), int(start[rows[-1] + 1])
        return start[rows[0]:rows[-1] + 2] - lo, ids[lo:hi].astype(np.int64), rel[lo:hi]
    a, b = start[rows], start[rows + 1]
    lengths = b - a
    out = np.zeros(len(rows) + 1, np.int64)
    np.cumsum(lengths, out=out[1:])
    take = np.repeat(a - out[:-1], lengths) + np.arange(out[-1])
    return out, ids[take].astype(np.int64), rel[take]


def _remap(d: Mapping[int, object], rows: np.ndarray) -> dict:
    """A by-row dict for the rows `rows` (ascending), keyed by their new positions."""
    if not d:
        return {}
    if is_run(rows):
        lo, hi = int(rows[0]), int(rows[-1])
        return {r - lo: v for r, v in sorted(d.items()) if lo <= r <= hi}
    new = {r: i for i, r in enumerate(rows.tolist())}
    return {new[r]: v for r, v in sorted(d.items()) if r in new}


@dataclass(slots=True, eq=False)
class FrameBatch:
    """The TickFrames of one tick for the robots `ids` (rows), as columns."""

    tick: int
    t: float
    dt: float
    ids: np.ndarray
    """(n,) int64 robot ids, ascending."""
    v_sense: np.ndarray
    """(n, 2) float64 sensed velocities [m/s]."""
    robot_start: np.ndarray
    """(n+1,) int64: row i's robot sightings are robot_id/robot_rel[robot_start[i]:robot_start[i+1]]."""
    robot_id: np.ndarray
    """(k,) int64 sighted robot ids."""
    robot_rel: np.ndarray
    """(k, 2) float64 noisy relative positions [m]."""
    carrier_start: np.ndarray
    carrier_id: np.ndarray
    carrier_rel: np.ndarray
    rx: Mapping[int, tuple[Packet, ...]] = field(default_factory=dict)
    """Row -> its packets of this tick (rows with none are absent)."""
    contact: Mapping[int, tuple[float, float]] = field(default_factory=dict)
    """Row -> the unit normal of a contact that began this tick."""

    def __len__(self) -> int:
        return len(self.ids)

    def frames(self) -> list[TickFrame]:
        """The TickFrames, by row (rule 1)."""
        tick, t, dt = self.tick, self.t, self.dt
        flat = self.v_sense.ravel().tolist()
        vs = list(zip(flat[0::2], flat[1::2]))
        rs = self.robot_start.tolist()
        robots = [Sighting(_ROBOT, j, (x, y)) for j, (x, y) in zip(self.robot_id.tolist(), self.robot_rel.tolist())]
        has_carriers = len(self.carrier_id) > 0
        cs: list[int] = []
        carriers: list[Sighting] = []
        if has_carriers:
            cs = self.carrier_start.tolist()
            carriers = [Sighting(_CARRIER, j, (x, y))
                        for j, (x, y) in zip(self.carrier_id.tolist(), self.carrier_rel.tolist())]
        rx, contact = self.rx.get, self.contact.get
        out = []
        for i, rid in enumerate(self.ids.tolist()):
            a, b = rs[i], rs[i + 1]
            sights = tuple(robots[a:b]) if a != b else _EMPTY
            if has_carriers and cs[i] != cs[i + 1]:
                sights += tuple(carriers[cs[i]:cs[i + 1]])
            out.append(TickFrame(rid, tick, t, dt, vs[i], sights, rx(i, _EMPTY), contact(i)))
        return out

    def take(self, rows: np.ndarray) -> FrameBatch:
        """The batch of the rows `rows` (ascending) only: a host's share of the world's."""
        rows = np.asarray(rows, np.int64)
        return FrameBatch(self.tick, self.t, self.dt, self.ids[rows], self.v_sense[rows],
                          *_take_csr(rows, self.robot_start, self.robot_id, self.robot_rel),
                          *_take_csr(rows, self.carrier_start, self.carrier_id, self.carrier_rel),
                          self.rx.take(rows) if isinstance(self.rx, PacketBatch) else _remap(self.rx, rows),
                          _remap(self.contact, rows))

    @classmethod
    def from_frames(cls, frames: Sequence[TickFrame]) -> FrameBatch:
        """The batch of frames of one tick (ascending robot ids; ValueError otherwise)."""
        if not frames:
            raise ValueError("a FrameBatch needs at least one frame")
        f0 = frames[0]
        ids = np.fromiter((f.robot_id for f in frames), np.int64, len(frames))
        if len(ids) > 1 and not (ids[1:] > ids[:-1]).all():
            raise ValueError("frames of a batch must come in ascending robot id, each once")
        if any(f.tick != f0.tick or f.t != f0.t or f.dt != f0.dt for f in frames):
            raise ValueError("frames of a batch must be of one tick (tick, t and dt)")
        n = len(frames)
        robots: list[tuple[int, float, float]] = []  # every frame's, in order; n_robots[i] of row i
        carriers: list[tuple[int, float, float]] = []
        n_robots, n_carriers = [0] * n, [0] * n
        rx: dict[int, tuple[Packet, ...]] = {}
        contact: dict[int, tuple[float, float]] = {}
        for i, f in enumerate(frames):
            if f.sightings:
                r0, c0 = len(robots), len(carriers)
                for sg in f.sightings:
                    (robots if sg.kind == _ROBOT else carriers).append((sg.id, sg.rel[0], sg.rel[1]))
                n_robots[i], n_carriers[i] = len(robots) - r0, len(carriers) - c0
            if f.rx:
                rx[i] = f.rx
            if f.contact is not None:
                contact[i] = f.contact
        v = np.array([f.v_sense for f in frames], float).reshape(-1, 2)
        return cls(f0.tick, f0.t, f0.dt, ids, v, *_csr(n_robots, robots), *_csr(n_carriers, carriers), rx, contact)


@dataclass(slots=True, eq=False)
class TelemetryBatch:
    """The Telemetry of the rows `rows` of a CommandBatch (those that reported), as columns."""

    rows: np.ndarray
    """(r,) int64 rows of the CommandBatch that carry telemetry, ascending."""
    p_robot: np.ndarray
    """(r, 2) float64."""
    sigma: np.ndarray
    converged: np.ndarray
    """(r,) bool."""
    n_met: np.ndarray
    t_met_half: np.ndarray
    """(r,) float64, NaN for None (rule 4)."""
    flops: np.ndarray
    damping_ops: np.ndarray
    n_variables: np.ndarray
    n_factors: np.ndarray
    state: Sequence[str]
    protocol_errors: np.ndarray
    carriers: Mapping[int, tuple[CarrierEstimate, ...]] = field(default_factory=dict)
    """Row (of the CommandBatch) -> its carrier table, where not empty."""
    suspicion: Mapping[int, tuple[tuple[int, float], ...]] = field(default_factory=dict)
    """Row -> its suspicion list, where not empty."""

    def telemetry(self) -> list[Telemetry]:
        """The Telemetry of each reporting row, in the order of `rows`."""
        car, sus = self.carriers.get, self.suspicion.get
        return [Telemetry((px, py), sg, c, nm, None if tm != tm else tm, fl, dmp, nv, nf, s, pe,
                          car(r, _EMPTY), sus(r, _EMPTY))
                for r, (px, py), sg, c, nm, tm, fl, dmp, nv, nf, s, pe in zip(
                    self.rows.tolist(), self.p_robot.tolist(), self.sigma.tolist(), self.converged.tolist(),
                    self.n_met.tolist(), self.t_met_half.tolist(), self.flops.tolist(), self.damping_ops.tolist(),
                    self.n_variables.tolist(), self.n_factors.tolist(), self.state, self.protocol_errors.tolist())]

    _COLUMNS = ("p_robot", "sigma", "converged", "n_met", "t_met_half", "flops", "damping_ops", "n_variables",
                "n_factors", "protocol_errors")

    def select(self, keep: np.ndarray, rows: np.ndarray) -> TelemetryBatch:
        """The entries `keep` (a mask over these rows), given the new row numbers `rows`."""
        at = dict(zip(self.rows[keep].tolist(), rows.tolist()))
        state = [s for s, k in zip(self.state, keep.tolist()) if k]
        return self._with(rows, [getattr(self, c)[keep] for c in self._COLUMNS], state,
                          {at[r]: v for r, v in self.carriers.items() if r in at},
                          {at[r]: v for r, v in self.suspicion.items() if r in at})

    @classmethod
    def concat(cls, parts: Sequence[tuple[int, TelemetryBatch]]) -> TelemetryBatch:
        """One batch of (row offset, batch) parts, in their order."""
        cols = [np.concatenate([getattr(tb, c) for _, tb in parts]) for c in cls._COLUMNS]
        rows = np.concatenate([tb.rows + off for off, tb in parts])
        state = tuple(chain.from_iterable(tb.state for _, tb in parts))
        carriers = {r + off: v for off, tb in parts for r, v in tb.carriers.items()}
        suspicion = {r + off: v for off, tb in parts for r, v in tb.suspicion.items()}
        return cls._with(rows, cols, state, carriers, suspicion)

    @classmethod
    def _with(cls, rows: np.ndarray, cols: list[np.ndarray], state: Sequence[str], carriers: dict,
              suspicion: dict) -> TelemetryBatch:
        p, sg, cv, nm, tm, fl, dp, nv, nf, pe = cols
        return cls(rows, p.reshape(-1, 2), sg, cv, nm, tm, fl, dp, nv, nf, tuple(state), pe, carriers, suspicion)

    @classmethod
    def from_telemetry(cls, rows: Sequence[int], tels: Sequence[Telemetry]) -> TelemetryBatch:
        i64 = np.int64
        return cls(
            np.array(rows, i64), np.array([t.p_robot for t in tels], float).reshape(-1, 2),
            np.array([t.sigma for t in tels], float), np.array([t.converged for t in tels], bool),
            np.array([t.n_met for t in tels], i64),
            np.array([np.nan if t.t_met_half is None else t.t_met_half for t in tels], float),
            np.array([t.flops for t in tels], i64), np.array([t.damping_ops for t in tels], i64),
            np.array([t.n_variables for t in tels], i64), np.array([t.n_factors for t in tels], i64),
            tuple(t.state for t in tels), np.array([t.protocol_errors for t in tels], i64),
            {r: t.carriers for r, t in zip(rows, tels) if t.carriers},
            {r: t.suspicion for r, t in zip(rows, tels) if t.suspicion})


@dataclass(slots=True, eq=False)
class CommandBatch:
    """The Commands of one tick for the robots `ids` (rows), as columns."""

    tick: int
    ids: np.ndarray
    """(n,) int64 robot ids, ascending."""
    cmd_vel: np.ndarray
    """(n, 2) float64 commanded velocities [m/s]."""
    tx: Mapping[int, tuple[Packet, ...]] = field(default_factory=dict)
    """Row -> its packets to send (rows that send none are absent)."""
    telemetry: TelemetryBatch | None = None
    """The rows' Telemetry (None: no row reported)."""

    def __len__(self) -> int:
        return len(self.ids)

    def commands(self) -> dict[int, Command]:
        """The Commands, by robot id (rule 1)."""
        tick, tx = self.tick, self.tx.get
        tel: list[Telemetry | None] = [None] * len(self.ids)
        if self.telemetry is not None:
            for r, t in zip(self.telemetry.rows.tolist(), self.telemetry.telemetry()):
                tel[r] = t
        return {rid: Command(rid, tick, (x, y), tx(i, _EMPTY), tel[i])
                for i, (rid, (x, y)) in enumerate(zip(self.ids.tolist(), self.cmd_vel.tolist()))}

    def take(self, rows: np.ndarray) -> CommandBatch:
        """The batch of the rows `rows` (ascending) only."""
        rows = np.asarray(rows, np.int64)
        tb = self.telemetry
        if tb is not None:
            at = np.full(len(self.ids), -1, np.int64)
            at[rows] = np.arange(len(rows))
            new = at[tb.rows]
            keep = new >= 0
            tb = tb.select(keep, new[keep]) if keep.any() else None
        tx = self.tx.take(rows) if isinstance(self.tx, PacketBatch) else _remap(self.tx, rows)
        return CommandBatch(self.tick, self.ids[rows], self.cmd_vel[rows], tx, tb)

    @classmethod
    def concat(cls, parts: Sequence[CommandBatch]) -> CommandBatch:
        """One batch of batches of one tick whose ids follow each other (ValueError otherwise)."""
        if not parts or any(p.tick != parts[0].tick for p in parts):
            raise ValueError("concat needs batches of one tick")
        ids = np.concatenate([p.ids for p in parts])
        if len(ids) > 1 and not (ids[1:] > ids[:-1]).all():
            raise ValueError("the batches' robot ids must follow each other, ascending")
        offsets = np.cumsum([0] + [len(p.ids) for p in parts[:-1]]).tolist()
        tx: Mapping[int, tuple[Packet, ...]]
        if all(isinstance(p.tx, PacketBatch) for p in parts):  # the hosts' columns: joined as arrays
            tx = PacketBatch.join([p.tx.moved(off) for off, p in zip(offsets, parts)])  # type: ignore[attr-defined]
        else:
            tx = {off + r: v for off, p in zip(offsets, parts) for r, v in p.tx.items()}
        tels = [(off, p.telemetry) for off, p in zip(offsets, parts) if p.telemetry is not None]
        return cls(parts[0].tick, ids, np.concatenate([p.cmd_vel for p in parts]).reshape(-1, 2), tx,
                   TelemetryBatch.concat(tels) if tels else None)

    @classmethod
    def from_commands(cls, tick: int, commands: Mapping[int, Command]) -> CommandBatch:
        """The batch of one tick's Commands (their ticks are the caller's to check)."""
        rids = sorted(commands)
        cmds = [commands[r] for r in rids]
        tx = {i: c.tx for i, c in enumerate(cmds) if c.tx}
        rows = [i for i, c in enumerate(cmds) if c.telemetry is not None]
        tb = TelemetryBatch.from_telemetry(rows, [cmds[i].telemetry for i in rows]) if rows else None  # type: ignore[misc]
        v = np.array([c.cmd_vel for c in cmds], float).reshape(-1, 2)
        return cls(tick, np.array(rids, np.int64), v, tx, tb)


class CommandRow(NamedTuple):
    """Row `row` of a CommandBatch: one robot's command, left in its batch (the world's tick
    coordinator files commands one robot at a time; `command()` makes the Command itself).
    A NamedTuple: a host's 500 of them are made every tick, and a tuple is the cheapest."""

    batch: CommandBatch
    row: int

    @property
    def tick(self) -> int:
        return self.batch.tick

    @property
    def robot_id(self) -> int:
        return int(self.batch.ids[self.row])

    def command(self) -> Command:
        return self.batch.take(np.array([self.row])).commands()[self.robot_id]


class BatchRows(Sequence[tuple[int, int, CommandRow]]):
    """A host's CommandBatch as the (robot, tick, CommandRow) items the world's tick coordinator
    files, made only when read one by one: the coordinator files a whole batch from `ids`,
    `tick` and `rows()` (world/coordinator.py `_file_whole`), without an item per robot."""

    __slots__ = ("batch", "ids", "tick")

    def __init__(self, batch: CommandBatch) -> None:
        self.batch = batch
        self.ids: list[int] = batch.ids.tolist()
        self.tick = batch.tick

    def __len__(self) -> int:
        return len(self.ids)

    def __getitem__(self, i):  # int only: the coordinator never slices
        return self.ids[i], self.tick, CommandRow(self.batch, range(len(self.ids))[i])

    def __iter__(self) -> Iterator[tuple[int, int, CommandRow]]:
        return zip(self.ids, repeat(self.tick), self.rows())

    def rows(self) -> Iterator[CommandRow]:
        """Each robot's CommandRow, in row order."""
        return map(CommandRow, repeat(self.batch), range(len(self.ids)))


class CommandsView(Mapping[int, Command]):
    """A CommandBatch as the Mapping robot id -> Command that a tick's observers take (views,
    a launcher's watch): its length, its ids and `in` need only the ids; the Commands are made
    at the first look at one."""

    __slots__ = ("_batch", "_ids", "_made")

    def __init__(self, batch: CommandBatch) -> None:
        self._batch = batch
        self._ids: frozenset[int] | None = None
        self._made: dict[int, Command] | None = None

    def __len__(self) -> int:
        return len(self._batch.ids)

    def __iter__(self) -> Iterator[int]:
        return iter(self._batch.ids.tolist())

    def __contains__(self, rid: object) -> bool:
        if self._ids is None:
            self._ids = frozenset(self._batch.ids.tolist())
        return rid in self._ids

    def __getitem__(self, rid: int) -> Command:
        if self._made is None:
            self._made = self._batch.commands()
        return self._made[rid]
