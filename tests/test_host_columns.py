"""The world's side of the batching hosts' columns (deploy/shells/host_columns.py), without
Zenoh: a host's share of the FrameBatch is its robots' frames, and a tick of hosts' rows
steps the world as the Commands they stand for would. Over Zenoh: tests/test_zenoh_run.py."""

from __future__ import annotations

import hashlib
import json

import msgspec

from dsa.agent.swarm import Swarm
from dsa.protocol.batches import BatchRows, CommandBatch, CommandRow
from dsa.settings import make_settings
from dsa.shells.host_columns import as_commands, host_frames, step_input
from dsa.world.core import World
from dsa.world.tick_events import StepCommands

ENC = msgspec.msgpack.Encoder()
HOSTS = {0: (0, 1, 2, 3), 4: (4, 5, 6), 7: (7, 8, 9)}


def _digest(w: World) -> str:
    return hashlib.sha256(json.dumps(w.results(), sort_keys=True).encode()).hexdigest()


def test_hosts_rows_step_the_world_as_their_commands() -> None:
    s = make_settings(robots=10, arena=2.5, duration=12.0, seed=6)
    ref, w = World(s.world, s.seed, s.n_ticks), World(s.world, s.seed, s.n_ticks)
    ref_sw = Swarm(list(range(10)), s.seed, s.firmware)
    hosts = {h: Swarm(list(rs), s.seed, s.firmware) for h, rs in HOSTS.items()}
    for k in range(s.n_ticks):
        if k == 200:
            ref.mark_dead(5)
            w.mark_dead(5)
        ref_cmds = ref_sw.step(ref.frames())
        shares = host_frames(w, HOSTS)
        assert [f for h in sorted(shares) for f in shares[h].frames()] == w.frames()
        filed, batches = {}, []
        for h, fb in shares.items():
            cb = hosts[h].step_batch(fb)
            batches.append(cb)
            filed.update({rid: (CommandRow(cb, i),) for i, rid in enumerate(cb.ids.tolist())})
        made = as_commands(filed)
        assert ENC.encode({r: made[r][0] for r in sorted(made)}) == ENC.encode(ref_cmds)
        if k % 2:  # any filing order
            step = step_input(dict(sorted(filed.items(), reverse=True)))
        else:  # the hosts' batches filed whole, as the tick coordinator's Step carries them
            step = step_input(StepCommands({}, [BatchRows(b) for b in reversed(batches)]))
        assert isinstance(step, CommandBatch)  # all rows: one CommandBatch
        assert ENC.encode(step.commands()) == ENC.encode(ref_cmds)
        ref.step(ref_cmds)
        w.step(step)
    assert _digest(w) == _digest(ref)


def test_a_lone_agents_command_among_rows_makes_commands() -> None:
    s = make_settings(robots=4, arena=2.0, duration=1.0, seed=2)
    w = World(s.world, s.seed, s.n_ticks)
    sw = Swarm([0, 1, 2], s.seed, s.firmware)
    cb = sw.step_batch(host_frames(w, {0: (0, 1, 2)})[0])
    lone = Swarm([3], s.seed, s.firmware).step([f for f in w.frames() if f.robot_id == 3])[3]
    filed = {0: (CommandRow(cb, 0),), 1: (CommandRow(cb, 1),), 2: (CommandRow(cb, 2),), 3: (lone,)}
    step = step_input(filed)
    assert isinstance(step, dict) and sorted(step) == [0, 1, 2, 3] and step[3] is lone
    assert ENC.encode([step[r] for r in (0, 1, 2)]) == ENC.encode(list(cb.commands().values()))


def test_large_hosts_get_columns_and_small_ones_lists() -> None:
    from dsa.protocol import columncodec, framecodec
    from dsa.shells.host_columns import COLUMNS_FROM, host_commands, host_messages

    n = COLUMNS_FROM + 3
    s = make_settings(robots=n, arena=20.0, duration=1.0, seed=1)
    w = World(s.world, s.seed, s.n_ticks)
    msgs = {h: data for h, _, data in host_messages(w, {0: tuple(range(COLUMNS_FROM)),
                                                          COLUMNS_FROM: tuple(range(COLUMNS_FROM, n))})}
    big, small = msgs[0], msgs[COLUMNS_FROM]
    assert columncodec.kind_of(big) == columncodec.KIND_FRAME_COLUMNS
    assert columncodec.kind_of(small) == framecodec.KIND_TICK_BATCH
    frames = w.frames()
    assert columncodec.decode_frames(big).frames() == frames[:COLUMNS_FROM]
    assert list(framecodec.decode_tick_batch(small)) == frames[COLUMNS_FROM:]
    sw = Swarm(list(range(COLUMNS_FROM)), s.seed, s.firmware)
    cb = sw.step_batch(columncodec.decode_frames(big))
    rows, g = host_commands(columncodec.encode_commands(cb, 4))
    assert g == 4 and [r for r, _, _ in rows] == list(range(COLUMNS_FROM)) and type(rows[0][2]) is CommandRow
    objs, g = host_commands(framecodec.encode_command_batch(list(cb.commands().values()), 2))
    assert g == 2 and ENC.encode([c for _, _, c in objs]) == ENC.encode(list(cb.commands().values()))


def test_a_hosts_columns_are_filed_whole_as_their_rows_one_by_one() -> None:
    """host_commands gives a BatchRows: the same (robot, tick, CommandRow) items as the rows one
    by one, and the tick coordinator files it whole with the same decisions and counters as
    the same items given as a tuple (world/coordinator.py `_file_whole`)."""
    from dsa.protocol import columncodec
    from dsa.protocol.frames import Command
    from dsa.shells.host_columns import host_commands
    from dsa.world import coordinator as co

    def batch(k: int, ids: range) -> CommandBatch:
        return CommandBatch.from_commands(k, {i: Command(i, k, (0.1 * i, 0.0)) for i in ids})

    rows, garbage = host_commands(columncodec.encode_commands(batch(0, range(4))))
    assert isinstance(rows, BatchRows) and garbage == 0 and len(rows) == 4
    assert [(r, t, c.row) for r, t, c in rows] == [(i, 0, i) for i in range(4)]
    assert rows[2][:2] == (2, 0) and rows[2][2].command() == Command(2, 0, (0.1 * 2, 0.0))

    def run(as_tuple: bool) -> tuple:
        c = co.TickCoordinator(6, 3, physics_hz=10.0)
        c.handle(co.HostJoined(0, frozenset(range(4)), 0.0))
        for r in range(6):
            c.handle(co.Joined(r, 0.0))
        out = c.handle(co.Started(0.0))
        for k, t in ((0, 0.1), (1, 0.2), (1, 0.3), (2, 0.4)):  # tick 1 again once stepped: stale
            b = BatchRows(batch(k, range(4)))
            out += c.handle(co.BatchArrived(0, tuple(b) if as_tuple else b, None, t))
            out += c.handle(co.CommandArrived(2, k, None, t, "again"))  # robot 2's second: a duplicate
            out += c.handle(co.CommandArrived(4, k, None, t, f"c4@{k}")) + c.handle(co.CommandArrived(5, k, None, t, "x"))
        steps = [(s.tick, {r: tuple(x.row if hasattr(x, "row") else x for x in v) for r, v in s.commands.items()})
                 for s in out if isinstance(s, co.Step)]
        return steps, [type(d).__name__ for d in out], c.counters

    assert run(False) == run(True)
    steps, _, counters = run(False)
    assert len(steps) == 3 and (counters.stale_commands, counters.accepted_commands) == (7, 18)
    assert counters.duplicate_commands == 3  # ticks 0, 1 and 2; tick 1 again: stale
    assert steps[0][1][3] == (3,) and steps[2][1][4] == ("c4@2",)
