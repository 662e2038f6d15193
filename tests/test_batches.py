"""FrameBatch and CommandBatch (protocol/batches.py): the same ticks as the frames, both ways.

A world stepped with CommandBatches must give the bits it gives with the Commands they hold
(results, time series, robot rows), and its FrameBatch must hold exactly its TickFrames;
the round trips frames -> batch -> frames and commands -> batch -> commands are exact. The
scripted robots below exercise what the batched firmware never sends: carriers and their
tables, suspicion lists, missing telemetry, over-speed and non-finite velocities, packets to
dead and unknown robots, a robot that sends no command, and a death mid-run.
"""

from __future__ import annotations

import hashlib
import json
import math

import msgspec
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dsa.protocol.batches import CommandBatch, CommandsView, FrameBatch
from dsa.protocol.frames import CarrierEstimate, Command, ObjectKind, Packet, Sighting, Telemetry, TickFrame
from dsa.protocol.wire import GbpRequest, encode
from dsa.world.arena import Arena
from dsa.world.core import World
from dsa.world.world_params import WorldParams

REQ = encode(GbpRequest(0, 0, 0, (1, 2)))
ENC = msgspec.msgpack.Encoder()


def _commands(k: int, frames: list[TickFrame], gt: np.ndarray) -> dict[int, Command]:
    """Scripted robots: a rotating heading, requests to robots in view and to robots that are
    not (dead, unknown), telemetry of every kind, and the odd bad velocity."""
    out = {}
    for f in frames:
        i = f.robot_id
        if i == 5 and k % 7 == 0:
            continue  # keeps its last command
        a = (k // 50 + 1) * (i + 1) * 0.7
        v = (0.5 * math.cos(a), 0.5 * math.sin(a))
        if k % 37 == i:
            v = (3.0, -4.0)  # over-speed: clamped
        elif k % 53 == i:
            v = (math.nan, 0.1)  # non-finite: 0
        near = [s.id for s in f.sightings if s.kind == ObjectKind.ROBOT]
        tx: tuple[Packet, ...] = ()
        if near and k % 4 == i % 4:
            tx = (Packet(i, near[k % len(near)], REQ), Packet(i, 3, REQ), Packet(i, 999, REQ))
        tel = None
        if i != 6 or k % 2:
            cars = tuple(CarrierEstimate(s.id, (s.rel[0] + 0.1, s.rel[1]), 0.2, f.t)
                         for s in f.sightings if s.kind == ObjectKind.CARRIER)
            sus = ((2, 1.5), (4, 0.3)) if i == 1 and k > 100 else ()
            tel = Telemetry((float(gt[i, 0]) + 0.01 * i, float(gt[i, 1])), 0.1, k > 150, k % 5,
                            None if k < 90 else 1.5, 10 * k + i, k, 2, 3, "walk", i, cars, sus)
        out[i] = Command(i, f.tick, v, tx, tel)
    return out


def _run(as_batch: bool, ticks: int = 260) -> tuple[str, list[bytes]]:
    p = WorldParams(n_robots=8, arena=3.0, n_carriers=3, carrier_v_agg=0.05)
    w = World(p, 4, ticks)
    frames_seen = []
    for k in range(ticks):
        if k == 120:
            w.mark_dead(3)
        frames = w.frames()
        assert w.frames_batch().frames() == frames
        frames_seen.append(ENC.encode(frames))
        cmds = _commands(k, frames, w.ground_truth()["positions"])
        if k >= 120:  # a dead robot's late command: ignored
            cmds[3] = Command(3, w.tick, (0.4, 0.0), (Packet(3, 0, REQ),),
                              Telemetry((9.0, 9.0), 0.1, True, 1, 1.0, 5, 5, 1, 1, "walk"))
        w.step(CommandBatch.from_commands(w.tick, cmds) if as_batch else cmds)
    h = hashlib.sha256(json.dumps(w.results(), sort_keys=True).encode())
    for col in (w.timeseries(), w.robot_rows()):
        for name, arr in col.items():
            h.update(name.encode() + np.ascontiguousarray(arr).tobytes())
    return h.hexdigest(), frames_seen


def test_a_world_stepped_by_batches_gives_the_same_bits() -> None:
    ref, ref_frames = _run(False)
    got, frames = _run(True)
    assert frames == ref_frames
    assert got == ref


def test_the_frame_batch_holds_the_frames_of_the_live_robots() -> None:
    w = World(WorldParams(n_robots=6, arena=2.0, n_carriers=2), 1)
    for k in range(30):
        if k == 10:
            w.mark_dead(2)
        fb = w.frames_batch()
        frames = w.frames()
        assert fb.ids.tolist() == [f.robot_id for f in frames] == [i for i in range(6) if k < 10 or i != 2]
        assert fb.frames() == frames
        assert FrameBatch.from_frames(frames).frames() == frames
        assert sum(len(f.sightings) for f in frames) == len(fb.robot_id) + len(fb.carrier_id) > 0
        w.step({f.robot_id: Command(f.robot_id, w.tick, (0.3, 0.0)) for f in frames})


def test_a_bad_batch_is_refused_with_its_reason() -> None:
    w = World(WorldParams(n_robots=3), 0)
    w.frames()
    v = np.zeros((2, 2))
    with pytest.raises(ValueError, match="tick 5 at tick 0"):
        w.step(CommandBatch(5, np.array([0, 1]), v))
    with pytest.raises(ValueError, match="unknown robot 7"):
        w.step(CommandBatch(0, np.array([0, 7]), v))
    with pytest.raises(ValueError, match="ascending"):
        w.step(CommandBatch(0, np.array([1, 0]), v))
    with pytest.raises(ValueError, match="velocities"):
        w.step(CommandBatch(0, np.array([0, 1]), np.zeros((3, 2))))
    with pytest.raises(ValueError, match="ascending"):
        FrameBatch.from_frames([TickFrame(1, 0, 0.0, 0.1, (0.0, 0.0)), TickFrame(0, 0, 0.0, 0.1, (0.0, 0.0))])
    with pytest.raises(ValueError, match="one tick"):
        FrameBatch.from_frames([TickFrame(0, 0, 0.0, 0.1, (0.0, 0.0)), TickFrame(1, 1, 0.0, 0.1, (0.0, 0.0))])


def test_set_commands_is_set_command_for_each_robot() -> None:
    p = WorldParams(n_robots=6)
    rng = np.random.default_rng(0)
    one, many = Arena(p, np.random.default_rng(1)), Arena(p, np.random.default_rng(1))
    cases = [(0.1, 0.2), (-0.0, 0.0), (0.0, 0.0), (3.0, 4.0), (math.nan, 1.0), (math.inf, 0.0), (1e-300, 0.0)]
    for _ in range(12):
        ids = np.sort(rng.choice(6, size=int(rng.integers(1, 7)), replace=False))
        v = np.array([cases[int(j)] for j in rng.integers(0, len(cases), len(ids))])
        for rid, (x, y) in zip(ids.tolist(), v.tolist()):
            one.set_command(rid, x, y)
        many.set_commands(ids, v)
        assert one.cmd.tobytes() == many.cmd.tobytes()
        assert one._ff.tobytes() == many._ff.tobytes()
        assert one._last == many._last


_finite = st.floats(-1e6, 1e6, allow_nan=False)
_ids = st.integers(0, 50)


@st.composite
def _frame_lists(draw: st.DrawFn) -> list[TickFrame]:
    rids = sorted(draw(st.sets(_ids, min_size=1, max_size=6)))
    tick, t = draw(st.integers(0, 1000)), draw(st.floats(0.0, 100.0))
    out = []
    for rid in rids:
        robots = [Sighting(ObjectKind.ROBOT, j, (draw(_finite), draw(_finite)))
                  for j in draw(st.lists(_ids, max_size=4))]
        carriers = [Sighting(ObjectKind.CARRIER, j, (draw(_finite), draw(_finite)))
                    for j in draw(st.lists(_ids, max_size=2))]
        rx = tuple(Packet(j, rid, REQ) for j in draw(st.lists(_ids, max_size=2)))
        contact = draw(st.none() | st.tuples(_finite, _finite))
        out.append(TickFrame(rid, tick, t, 1 / 60, (draw(_finite), draw(_finite)), tuple(robots + carriers),
                             rx, contact))
    return out


@settings(max_examples=60, deadline=None)
@given(_frame_lists())
def test_frames_to_a_batch_and_back_are_the_same_frames(frames: list[TickFrame]) -> None:
    assert FrameBatch.from_frames(frames).frames() == frames


@settings(max_examples=60, deadline=None)
@given(st.dictionaries(_ids, st.tuples(_finite, _finite, st.booleans(), st.booleans()), min_size=1, max_size=6))
def test_commands_to_a_batch_and_back_are_the_same_commands(spec: dict) -> None:
    cmds = {}
    for rid, (x, y, reports, rich) in spec.items():
        tel = None
        if reports:
            tel = Telemetry((x, math.inf if rich else y), 0.5, rich, 3, 2.5 if rich else None, 10**12, 7, 4, 5,
                            "seek" if rich else "walk", 2,
                            (CarrierEstimate(1, (x, y), 0.1, 3.0),) if rich else (), ((9, 1.5),) if rich else ())
        tx = (Packet(rid, 1, REQ),) if rich else ()
        cmds[rid] = Command(rid, 4, (x, y), tx, tel)
    back = CommandBatch.from_commands(4, cmds).commands()
    assert list(back) == sorted(cmds)
    assert back == cmds


def test_a_commands_view_is_the_batchs_commands_made_on_demand() -> None:
    cmds = {r: Command(r, 2, (0.1 * r, 0.0), (Packet(r, 0, REQ),) if r == 3 else ()) for r in (1, 3, 8)}
    view = CommandsView(CommandBatch.from_commands(2, cmds))
    assert len(view) == 3 and 3 in view and 4 not in view and list(view) == [1, 3, 8]
    assert view._made is None  # nothing made for len, in and iteration
    assert dict(view) == cmds
