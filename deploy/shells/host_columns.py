"""The world's side of the batching hosts' column messages (protocol/columncodec.py).

A host's frames go out as its share of the tick's FrameBatch, and its commands come back
as one CommandBatch; the tick coordinator files them one robot at a time as CommandRows
(a row of its host's batch, not yet a Command). At the step, a tick whose commands are all
hosts' rows goes to the world as one CommandBatch, the hosts' batches joined in id order;
any other tick (a lone agent's Command among them, realtime's merging, a view that reads
Commands) makes the Commands, one call per host batch (docs/decisions.md#d104).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from dsa.protocol.batches import CommandBatch, CommandRow, FrameBatch
from dsa.protocol.frames import Command


def host_frames(world: Any, batches: Mapping[int, Sequence[int]]) -> dict[int, FrameBatch]:
    """Each host's share of the tick's FrameBatch: its robots among `batches[host]` that
    live and are sensed this tick (a world.core.World)."""
    fb: FrameBatch = world.frames_batch()
    ids = fb.ids
    alive = world.alive_ids
    live = set(alive) if len(alive) < len(world.robot_ids) else None
    out = {}
    for h, members in batches.items():
        want = np.array(sorted(r for r in members if live is None or r in live), np.int64)
        rows = np.searchsorted(ids, want)
        found = rows < len(ids)
        found[found] = ids[rows[found]] == want[found]
        rows = rows[found]
        if len(rows):
            out[h] = fb if len(rows) == len(ids) else fb.take(rows)
    return out


def as_commands(commands: Mapping[int, tuple[Any, ...]]) -> dict[int, tuple[Command, ...]]:
    """robot -> its commands as Commands: each host batch's rows made in one call."""
    made: dict[int, dict[int, Command]] = {}

    def one(c: Any) -> Command:
        if type(c) is not CommandRow:
            return c
        by_id = made.get(id(c.batch))
        if by_id is None:
            by_id = made[id(c.batch)] = c.batch.commands()
        return by_id[c.robot_id]

    return {rid: tuple(one(c) for c in cs) for rid, cs in commands.items()}


def step_input(commands: Mapping[int, tuple[Any, ...]]) -> Mapping[int, Command] | CommandBatch:
    """Lockstep's one command per robot, as the world takes it: one CommandBatch when every
    command is a host's row, else the Commands by robot id."""
    first = {rid: cs[0] for rid, cs in commands.items()}
    if not first or any(type(c) is not CommandRow for c in first.values()):
        return {rid: cs[0] for rid, cs in as_commands(commands).items()}
    parts: dict[int, tuple[CommandBatch, list[int]]] = {}
    for rid in sorted(first):
        row: CommandRow = first[rid]
        parts.setdefault(id(row.batch), (row.batch, []))[1].append(row.row)
    batches = [b if len(rows) == len(b.ids) else b.take(np.array(rows, np.int64)) for b, rows in parts.values()]
    batches.sort(key=lambda b: int(b.ids[0]))
    return batches[0] if len(batches) == 1 else CommandBatch.concat(batches)
