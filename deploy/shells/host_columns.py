"""The world's side of the batching hosts' messages: columns for a large host, frames for a small one.

A host of COLUMNS_FROM robots or more gets its frames as its share of the tick's FrameBatch
(protocol/columncodec.py) and answers with one CommandBatch; a smaller host gets and sends
framecodec's lists of frames and Commands, whose fixed cost a tick is lower. A host answers in
the form it was sent. The tick coordinator files a CommandBatch as CommandRows (a row of its
host's batch, not yet a Command): a BatchRows, whole when it can (docs/decisions.md#d111),
else one robot at a time. At the step, a tick whose commands are all
hosts' rows goes to the world as one CommandBatch, the hosts' batches joined in id order;
any other tick (a lone agent's Command among them, realtime's merging, a view that reads
Commands) makes the Commands, one call per host batch (docs/decisions.md#d104).
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from itertools import groupby
from operator import attrgetter
from typing import Any

import numpy as np

from dsa.protocol import columncodec, framecodec
from dsa.protocol.batches import BatchRows, CommandBatch, CommandRow, FrameBatch
from dsa.protocol.frames import Command
from dsa.world.tick_events import StepCommands

COLUMNS_FROM = 200
"""Hosts of this many robots or more get columns. Timing each side's work for two hosts of K
robots on one world (600 to 3000 ticks, 2026-12-24 23:35 UTC): the world's share per tick was
0.90 ms in columns against 0.47 ms in frames at K = 50, about even at 150 and 250, and 4.0
against 4.2-6.7 ms at 500, where the hosts' own work is 3.5 against 5.7-9.4 ms
(docs/decisions.md#d104)."""


def host_messages(world: Any, batches: Mapping[int, Sequence[int]]) -> Iterator[tuple[int, int, bytes]]:
    """(host, tick, its message of this tick's frames) for the hosts `batches` (host -> its
    robots that are sent a frame): columns from COLUMNS_FROM robots, a framecodec list below.
    Made one host at a time, so the world can publish each before it encodes the next."""
    big = {h: rs for h, rs in batches.items() if len(rs) >= COLUMNS_FROM}
    for h, fb in _shares(world, big) if big else ():
        yield h, fb.tick, columncodec.encode_frames(fb)
    small = {r: h for h, rs in batches.items() if len(rs) < COLUMNS_FROM for r in rs}
    if small:
        lists: dict[int, list] = {}
        for f in world.frames():
            host = small.get(f.robot_id)
            if host is not None:
                lists.setdefault(host, []).append(f)
        for h, fs in lists.items():
            yield h, fs[0].tick, framecodec.encode_tick_batch(fs)


def host_commands(payload: bytes) -> tuple[Sequence[tuple[int, int, Any]], int]:
    """((robot, tick, command) for each of a host's commands, its garbage count), from either
    form (columns: a BatchRows, whose CommandRows are made when read); ProtocolError if it is
    neither."""
    if columncodec.kind_of(payload) == columncodec.KIND_COMMAND_COLUMNS:
        cb, garbage = columncodec.decode_commands(payload)
        return BatchRows(cb), garbage
    cmds, garbage = framecodec.decode_command_batch(payload)
    return tuple((c.robot_id, c.tick, c) for c in cmds), garbage


def host_frames(world: Any, batches: Mapping[int, Sequence[int]]) -> dict[int, FrameBatch]:
    """Each host's share of the tick's FrameBatch: its robots among `batches[host]` that
    live and are sensed this tick (a world.core.World)."""
    return dict(_shares(world, batches))


def _shares(world: Any, batches: Mapping[int, Sequence[int]]) -> Iterator[tuple[int, FrameBatch]]:
    fb: FrameBatch = world.frames_batch()
    ids = fb.ids
    alive = world.alive_ids
    live = np.asarray(alive, np.int64) if len(alive) < len(world.robot_ids) else None
    for h, members in batches.items():
        want = np.asarray(members, np.int64)
        if len(want) > 1 and not (want[1:] > want[:-1]).all():
            want = np.unique(want)  # ascending, each once (the coordinator's are already)
        if live is not None:
            want = want[np.isin(want, live)]
        rows = np.searchsorted(ids, want)
        found = rows < len(ids)
        found[found] = ids[rows[found]] == want[found]
        rows = rows[found]
        if len(rows):
            yield h, fb if len(rows) == len(ids) else fb.take(rows)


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


_batch_of, _row_of = attrgetter("batch"), attrgetter("row")


def step_input(commands: Mapping[int, tuple[Any, ...]]) -> Mapping[int, Command] | CommandBatch:
    """Lockstep's one command per robot, as the world takes it: one CommandBatch when every
    command is a host's row, else the Commands by robot id. A Step whose commands are all
    hosts' batches filed whole (world/tick_events.py StepCommands) joins those as they are."""
    if isinstance(commands, StepCommands) and commands.wholes and not commands.loose:
        whole = sorted((w.batch for w in commands.wholes), key=lambda b: int(b.ids[0]))  # contiguous id ranges
        return whole[0] if len(whole) == 1 else CommandBatch.concat(whole)
    first = [cs[0] for _, cs in sorted(commands.items())]
    kinds = set(map(type, first))
    if CommandRow not in kinds:
        return {rid: cs[0] for rid, cs in commands.items()}
    if len(kinds) > 1:
        return {rid: cs[0] for rid, cs in as_commands(commands).items()}
    parts: dict[int, tuple[CommandBatch, list[int]]] = {}
    for batch, group in groupby(first, key=_batch_of):  # a host's robots: a run of its rows, mostly
        parts.setdefault(id(batch), (batch, []))[1].extend(map(_row_of, group))
    batches = [b if len(rows) == len(b.ids) else b.take(np.array(rows, np.int64)) for b, rows in parts.values()]
    batches.sort(key=lambda b: int(b.ids[0]))
    return batches[0] if len(batches) == 1 else CommandBatch.concat(batches)
