"""World: the transport-free world core (docs/architecture.md, "The world API").

One tick, lockstep:

    frames()        TickFrames of tick k: sensing at tick-k positions, packets sent at k-1
                    (frames_batch(): the same as one FrameBatch of arrays, protocol/batches.py)
    step(commands)  tick-k commands (Commands by id, or one CommandBatch): cmd_vel applied;
                    tx gated by tick-k range, counted and queued for tick k+1; metrics
                    recorded with tick-k ground truth and the commands' telemetry; physics
                    and carriers advance -> tick k+1

Rules:
1. Deterministic: randomness only from three Generators spawned from SeedSequence(seed)
   (placement, sensing, carriers), and a fourth for a radio model other than the paper's
   perfect radio (world/radio.py, rule 6); pymunk single-threaded; iteration by robot id. The sensing
   noise of tick k is drawn when the world reaches tick k, whether or not frames() is called.
2. A robot missing from `commands` keeps its last cmd_vel (and sends nothing that tick).
   cmd_vel is clamped to v_max (a non-finite one becomes 0). A command's tick must be k.
3. A dead robot (mark_dead) is commanded 0, stays a physical (and sensed) obstacle, gets no
   frames, receives no packets, and is left out of r_error from then on.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from dsa.protocol.batches import CommandBatch, FrameBatch
from dsa.protocol.errors import SettingsError
from dsa.protocol.frames import Command, TickFrame
from dsa.protocol.packet_batch import PacketBatch
from dsa.world.arena import Arena, Carriers
from dsa.world.metrics import Metrics
from dsa.world.radio import make_radio
from dsa.world.sensors import Sensors
from dsa.world.world_params import WorldParams


class World:
    """Physics, sensors, radio and metrics for one run. Transport-free."""

    def __init__(self, params: WorldParams, seed: int, ticks: int | None = None) -> None:
        """``ticks``: the run's length, if known: the metrics sample its last tick too (the
        final rows of the output files are then those of the final figures)."""
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise SettingsError(f"seed must be an integer >= 0, not {seed!r}")
        self.params = params
        self.seed = int(seed)
        ss_place, ss_sense, ss_carrier = np.random.SeedSequence(self.seed).spawn(3)
        place_rng = np.random.default_rng(ss_place)
        self._arena = Arena(params, place_rng)
        self._carriers = Carriers(params, place_rng, np.random.default_rng(ss_carrier))
        self._sensors = Sensors(params, ss_sense)
        n = params.n_robots
        self._n = n
        self._ids = list(range(n))
        self._radio = make_radio(params, self.seed)
        self._radio_model = not params.radio.perfect
        self._metrics = Metrics(params, params.n_carriers, ticks)
        self._alive = np.ones(n, dtype=bool)
        self._alive_list = [True] * n
        self._dead: list[dict[str, Any]] = []
        self._tick = 0
        self._dt = params.dt
        self._hz = params.physics_hz
        self._frames: list[TickFrame] | None = None
        self._batch: FrameBatch | None = None
        self._n_alive = n
        self._all_ids = np.arange(n, dtype=np.int64)
        self._sense()

    # --- clock and ids ----------------------------------------------------------------

    @property
    def robot_ids(self) -> list[int]:
        """All robot ids, 0..n-1 (dead ones included)."""
        return list(self._ids)

    @property
    def alive_ids(self) -> list[int]:
        return [i for i in self._ids if self._alive_list[i]]

    @property
    def tick(self) -> int:
        return self._tick

    @property
    def t(self) -> float:
        """Time of the current tick [s] = tick / physics_hz (correctly rounded)."""
        return self._tick / self._hz

    # --- the tick -----------------------------------------------------------------------

    def _sense(self) -> None:
        a = self._arena
        self._s = self._sensors.sense(a.pos, a.vel_sensed, self._carriers.pos)
        self._frames = self._batch = None

    def frames(self) -> list[TickFrame]:
        """What every live robot senses at the current tick, by robot id (cached per tick)."""
        if self._frames is None:
            self._frames = self.frames_batch().frames()
        if self._n_alive == len(self._frames):
            return list(self._frames)
        alive = self._alive_list  # a robot that died since the frames were built gets none
        return [f for f in self._frames if alive[f.robot_id]]

    def frames_batch(self) -> FrameBatch:
        """The same frames as one FrameBatch (protocol/batches.py), for batched robots: the
        robots alive when this tick's frames were first asked for (cached)."""
        if self._batch is None:
            self._batch = self._build_batch()
        return self._batch

    def _build_batch(self) -> FrameBatch:
        s = self._s
        n = self._n
        v = s.v_sense.reshape(n, 2)
        r_rel = s.r_rel.view(np.float64).reshape(-1, 2)
        c_rel = s.c_rel.view(np.float64).reshape(-1, 2)
        every = self._n_alive == n
        rx = self._radio.take_all(self._ids if every else self.alive_ids)  # by robot id = row of all
        fb = FrameBatch(self._tick, self._tick / self._hz, self._dt, self._all_ids, v, s.r_start, s.r_tgt, r_rel,
                        s.c_start, s.c_id, c_rel, rx, self._arena.contacts)  # the arena replaces, never edits, it
        return fb if every else fb.take(self._alive.nonzero()[0])  # the live robots' rows only

    def step(self, commands: Mapping[int, Command] | CommandBatch) -> None:
        """Apply the tick-k commands, count and queue their tx, record metrics, advance to k+1.

        ``commands``: the Commands by robot id, or the same as one CommandBatch
        (protocol/batches.py), which the world takes in with array operations."""
        tick = self._tick
        if self._radio_model:
            self._radio.begin(tick, self._arena.pos_c)
        if isinstance(commands, CommandBatch):
            self._take_batch(commands)
        else:
            self._take_commands(commands)
        self._metrics.record(tick, self._arena.pos, self._arena.pos_c, self._alive, self._radio, self._carriers.pos)
        self._radio.advance()
        self._arena.step()
        self._carriers.step(self._dt)
        self._tick = tick + 1
        self._sense()

    def _take_commands(self, commands: Mapping[int, Command]) -> None:
        """Rule 2, one Command at a time (by robot id: the radio queues in that order)."""
        tick = self._tick
        alive = self._alive_list
        link = self._s.link
        radio, metrics, arena = self._radio, self._metrics, self._arena
        commanded = metrics.commanded
        n = self._n
        all_joined = metrics.all_joined()  # then commanded[rid], a numpy read per robot, is True
        for rid in sorted(commands):
            c = commands[rid]
            if not (isinstance(rid, int) and 0 <= rid < n):
                raise ValueError(f"command for unknown robot {rid!r}")
            if c.tick != tick:
                raise ValueError(f"robot {rid}: command for tick {c.tick} at tick {tick}")
            if not alive[rid]:
                continue
            if not all_joined and not commanded[rid]:
                metrics.joined(rid)
            vx, vy = c.cmd_vel
            arena.set_command(rid, vx, vy)
            if c.tx:
                radio.send(rid, c.tx, link, alive)
            if c.telemetry is not None:
                metrics.telemetry_in(rid, c.telemetry)

    def _take_batch(self, cb: CommandBatch) -> None:
        """Rule 2 for a CommandBatch: the same effects as its Commands one by one."""
        tick, n = self._tick, self._n
        if cb.tick != tick:
            raise ValueError(f"command batch for tick {cb.tick} at tick {tick}")
        ids = cb.ids
        if not len(ids):
            return
        if ids.dtype.kind not in "iu" or ids.ndim != 1 or cb.cmd_vel.shape != (len(ids), 2):
            raise ValueError("a command batch needs (n,) integer ids and (n, 2) velocities")
        bad = ids[(ids < 0) | (ids >= n)]
        if len(bad):
            raise ValueError(f"command for unknown robot {int(bad[0])!r}")
        if len(ids) > 1 and not (ids[1:] > ids[:-1]).all():
            raise ValueError("a command batch's robot ids must be ascending, each once")
        alive = self._alive_list
        live = self._alive[ids]
        every = bool(live.all())
        rows = slice(None) if every else live.nonzero()[0]
        metrics, radio = self._metrics, self._radio
        if not metrics.all_joined():
            metrics.joined_many(ids[rows])
        self._arena.set_commands(ids[rows], cb.cmd_vel[rows])
        tx = cb.tx
        if isinstance(tx, PacketBatch):  # the batched firmware's arrays: sent as they are
            if tx.n_packets:
                src = ids[tx.row]
                live_src = self._alive[src]
                if not live_src.all():
                    keep = np.flatnonzero(live_src)
                    tx, src = tx.select(keep), src[keep]
                radio.send_batch(src, tx, self._s.link, self._alive)
        elif tx:
            link = self._s.link
            idl = ids.tolist()
            for i in sorted(tx):
                rid = idl[i]
                if alive[rid] and tx[i]:
                    radio.send(rid, tx[i], link, alive)
        if cb.telemetry is not None:
            metrics.telemetry_batch(ids, cb.telemetry, None if every else live)

    def mark_dead(self, robot_id: int) -> None:
        """Robot stops for good: commanded 0, stays an obstacle, no more frames or packets."""
        if not 0 <= robot_id < self._n:
            raise ValueError(f"unknown robot {robot_id!r}")
        if not self._alive_list[robot_id]:
            return
        self._alive[robot_id] = False
        self._alive_list[robot_id] = False
        self._n_alive -= 1
        self._arena.set_command(robot_id, 0.0, 0.0)
        self._metrics.alive_changed(self._alive)
        self._radio.kill(robot_id)
        self._dead.append({"id": int(robot_id), "tick": self._tick, "t_s": self.t})

    def revive(self, robot_id: int) -> None:
        """A dead robot's agent came back (restarted): the robot is driven again from here,
        where it stopped; its firmware starts anew. For the realtime soak and real swarms,
        where a rebooted robot rejoins; a lockstep run of the same seed never revives."""
        if not 0 <= robot_id < self._n:
            raise ValueError(f"unknown robot {robot_id!r}")
        if self._alive_list[robot_id]:
            return
        self._alive[robot_id] = True
        self._alive_list[robot_id] = True
        self._metrics.alive_changed(self._alive)  # the radio gates by `alive` at send time
        self._n_alive += 1
        self._frames = self._batch = None

    def stream(self, timeseries: Any = None, robots: Any = None) -> None:
        """Stream the metrics_hz rows (timeseries, robots) to sinks with ``write(rows)``
        instead of keeping them in memory (world.metrics.RowSink). Call before tick 0."""
        self._metrics.stream(timeseries, robots)

    def teleport(self, positions: Any, velocities: Any = None) -> None:
        """Move every robot (ground truth) to positions (n, 2) [m], velocities (n, 2) or 0.

        For tests and scripted set-ups only: the current tick is sensed again (fresh noise
        draws) so frames() reflects the new positions.
        """
        self._arena.teleport(np.asarray(positions, dtype=np.float64),
                             None if velocities is None else np.asarray(velocities, dtype=np.float64))
        self._sense()

    # --- outputs ------------------------------------------------------------------------

    def results(self) -> dict[str, Any]:
        """JSON-able summary of the run so far (ground-truth side)."""
        p = self.params
        elapsed = self.t
        out: dict[str, Any] = {
            "seed": self.seed,
            "n_robots": p.n_robots,
            "arena_m": p.arena,
            "n_carriers": p.n_carriers,
            "ticks": self._tick,
            "duration_s": elapsed,
        }
        out.update(self._metrics.summary(elapsed, self._radio, self._arena.pos, self._alive, self._carriers.pos))
        out["carrier_moves"] = self._carriers.moves_completed
        out["dead"] = [dict(d) for d in self._dead]
        out["params"] = p.to_dict()
        return out

    def timeseries(self) -> dict[str, np.ndarray]:
        """Columns sampled at metrics_hz (see world.metrics.TIMESERIES_COLUMNS)."""
        return self._metrics.timeseries()

    def robot_rows(self) -> dict[str, np.ndarray]:
        """Per-robot rows at metrics_hz for robots.csv (see world.metrics.ROBOT_COLUMNS)."""
        return self._metrics.robot_rows()

    def r_error_series(self) -> np.ndarray:
        """r_error of every recorded tick (index = tick) [m]."""
        return np.array(self._metrics.r_error)

    def r_error_last(self) -> float | None:
        """r_error of the last recorded tick [m]; None before tick 0 or without a shared frame."""
        r = self._metrics.r_error
        return float(r[-1]) if len(r) and not np.isnan(r[-1]) else None

    def ground_truth(self) -> dict[str, Any]:
        """Copies of the ground truth at the current tick, for views and tests ("links": the
        tick's world.neighbours.Links, sparse; ``links.dense()`` for the (n, n) matrix)."""
        return {
            "tick": self._tick,
            "t": self.t,
            "positions": self._arena.pos.copy(),
            "velocities": self._arena.vel.copy(),
            "alive": self._alive.copy(),
            "carriers": self._carriers.pos.copy(),
            "carrier_size": self.params.carrier_size,
            "arena": self.params.arena,
            "links": self._s.link,  # world.neighbours.Links: immutable, made afresh each tick
        }

    def radio_state(self) -> dict[str, Any]:
        """The radio's counters now, for views: dropped packets by cause (cumulative) and the
        per-link attempts and channel losses ((n, n) copies; None for the perfect radio)."""
        r = self._radio
        counts = r.link_counts()
        return {
            "model": r.model,
            "dropped_packets_by_cause": list(r.cause_packets),
            "packets_sent": int(r.sent_packets.sum()),
            "link_attempts": None if counts is None else counts[0].copy(),
            "link_lost": None if counts is None else counts[1].copy(),
        }

    def __repr__(self) -> str:
        return f"World(n_robots={self._n}, seed={self.seed}, tick={self._tick})"

