"""Every robot's last Telemetry, as columns: what the metrics read of it.

The world takes telemetry in two forms, one Telemetry per robot (`put`) or a whole
TelemetryBatch (`put_batch`, protocol/batches.py), and the metrics must not care which. So
the fields they read are kept here as plain per-robot lists, written by either form with
the same values: a Python list takes one robot's store in a few nanoseconds and a whole
swarm's as one slice assignment from an array's `tolist()`, where a numpy column would make
the per-robot form pay a numpy store per field.

Rules: readers of anything but p_robot call `settle()` first. A robot is `known` from its
first telemetry; before it, its counters are 0, its flag
False, its t_met_half None and its p_robot NaN (so it stays out of r_error).
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping
from typing import Any

import numpy as np

from dsa.protocol.batches import TelemetryBatch
from dsa.protocol.frames import CarrierEstimate, Telemetry


class LastTelemetry:
    """The last telemetry of robots 0..n-1."""

    def __init__(self, n: int) -> None:
        self.n = n
        self.known = np.zeros(n, dtype=bool)
        self.n_known = 0
        self.p_x: list[float] = [math.nan] * n
        self.p_y: list[float] = [math.nan] * n
        self.flops: list[int] = [0] * n
        self.damping_ops: list[int] = [0] * n
        self.converged: list[bool] = [False] * n
        self.t_met_half: list[float | None] = [None] * n
        self.protocol_errors: list[int] = [0] * n
        self.carriers: dict[int, tuple[CarrierEstimate, ...]] = {}
        """Robot -> its carrier table, where not empty."""
        self.suspicion: dict[int, tuple[tuple[int, float], ...]] = {}
        """Robot -> its suspicion list, where not empty."""
        self._pending: dict[int, Telemetry] = {}
        """Robot -> its latest Telemetry from `put`, not yet stored field by field."""
        self._pending_batches: list[tuple[np.ndarray, TelemetryBatch, np.ndarray | None]] = []
        """The `put_batch` calls not yet stored field by field, oldest first (all older than
        `_pending`: put_batch settles the single puts before it queues)."""

    def put(self, rid: int, tel: Telemetry) -> bool:
        """Robot rid's telemetry of this tick; True if it is the robot's first. Its p_robot is
        stored now (r_error reads it every tick), the rest when a reader asks (`settle`): the
        metrics read them at metrics_hz, and a robot's telemetry of the ticks between is
        replaced unread."""
        first = self.n_known < self.n and not self.known[rid]  # a numpy read only until all are known
        if first:
            self.known[rid] = True
            self.n_known += 1
        self.p_x[rid], self.p_y[rid] = tel.p_robot
        self._pending[rid] = tel
        return first

    def settle(self) -> None:
        """Store the fields of the telemetry `put` since the last call (readers call it first)."""
        if self._pending_batches:
            batches, self._pending_batches = self._pending_batches, []
            for ids, tb, live in batches:
                self._store_batch(ids, tb, live)
        if not self._pending:
            return
        for rid, tel in self._pending.items():
            self.flops[rid] = tel.flops
            self.damping_ops[rid] = tel.damping_ops
            self.converged[rid] = tel.converged
            self.t_met_half[rid] = tel.t_met_half
            self.protocol_errors[rid] = tel.protocol_errors
            if tel.carriers:
                self.carriers[rid] = tel.carriers
            elif self.carriers:
                self.carriers.pop(rid, None)
            if tel.suspicion:
                self.suspicion[rid] = tel.suspicion
            elif self.suspicion:
                self.suspicion.pop(rid, None)
        self._pending.clear()

    def put_batch(self, ids: np.ndarray, tb: TelemetryBatch, live: np.ndarray | None = None) -> None:
        """The telemetry of the rows `tb.rows` of a batch of robots `ids` (only the rows
        `live[row]` is True of, when given): the same stores as `put`, row by row. As `put`,
        p_robot and `known` now, the rest when a reader asks; a batch of every robot replaces
        the batches before it unread."""
        if self._pending:
            self.settle()  # older single puts first
        rows = tb.rows
        keep = slice(None) if live is None else live[rows]
        rids = ids[rows][keep]
        p = tb.p_robot[keep]
        if len(rids) == self.n:  # every robot, in id order (ids ascending, each once): whole lists
            self.p_x[:] = p[:, 0].tolist()
            self.p_y[:] = p[:, 1].tolist()
            self._pending_batches.clear()  # every field of every robot is replaced by this one
        else:
            p_x, p_y = self.p_x, self.p_y
            for r, x, y in zip(rids.tolist(), p[:, 0].tolist(), p[:, 1].tolist()):
                p_x[r] = x
                p_y[r] = y
        self._pending_batches.append((ids, tb, live))
        if self.n_known < self.n:
            new = ~self.known[rids]
            if new.any():
                self.known[rids] = True
                self.n_known += int(np.count_nonzero(new))

    def _store_batch(self, ids: np.ndarray, tb: TelemetryBatch, live: np.ndarray | None) -> None:
        """The fields but p_robot of a `put_batch`."""
        rows = tb.rows
        keep = slice(None) if live is None else live[rows]
        rids = ids[rows][keep]
        values: list[list[Any]] = [c[keep].tolist() for c in (tb.flops, tb.damping_ops, tb.converged,
                                                              tb.protocol_errors)]
        values.append([None if t != t else t for t in tb.t_met_half[keep].tolist()])
        stores: list[list[Any]] = [self.flops, self.damping_ops, self.converged, self.protocol_errors,
                                   self.t_met_half]
        if len(rids) == self.n:
            for store, v in zip(stores, values):
                store[:] = v
        else:
            rl = rids.tolist()
            for store, v in zip(stores, values):
                for r, x in zip(rl, v):
                    store[r] = x
        if not (tb.carriers or tb.suspicion or self.carriers or self.suspicion):
            return
        row_of = dict(zip(rows.tolist(), ids[rows].tolist()))
        if live is not None:
            row_of = {r: rid for r, rid in row_of.items() if live[r]}
        _replace(self.carriers, tb.carriers, row_of)
        _replace(self.suspicion, tb.suspicion, row_of)

    def sorted_carriers(self) -> Iterator[tuple[int, tuple[CarrierEstimate, ...]]]:
        """(robot, carrier table) by robot id."""
        self.settle()
        return iter(sorted(self.carriers.items()))

    def sorted_suspicion(self) -> Iterator[tuple[int, tuple[tuple[int, float], ...]]]:
        """(robot, suspicion list) by robot id."""
        self.settle()
        return iter(sorted(self.suspicion.items()))


def _replace(store: dict[int, Any], given: Mapping[int, Any], row_of: dict[int, int]) -> None:
    """The ragged field of the robots row_of.values(): given (by row) where not empty, else gone."""
    if store:
        for rid in row_of.values():
            store.pop(rid, None)
    for r, v in given.items():
        if r in row_of and v:
            store[row_of[r]] = v
