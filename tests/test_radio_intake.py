"""The batched radio intake (agent/radio_intake.py) against each robot's own `_receive`.

A world's packets, and hostile ones slipped in among them (a lying header, a truncated or
ragged payload, a bad version, items the wire refuses, a knowledge message, an unknown type,
a payload that is not bytes), are given to a Swarm and to each robot's Firmware.step: the
Commands (answers, telemetry with its protocol-error counts) and the graphs after must be
the same bytes, and the intake must have taken most packets itself, so that the test is of
the kernel and not only of the fallback.
"""

from __future__ import annotations

import collections
import json
import math
import struct

import msgspec
import numpy as np
import pytest

from dsa.agent import exchange_kernels as X
from dsa.agent import radio_intake
from dsa.agent.firmware import Firmware
from dsa.agent.swarm import Swarm
from dsa.protocol import wire
from dsa.protocol.frames import Packet
from dsa.protocol.packet_batch import PacketBatch
from dsa.settings import make_settings
from dsa.world.core import World

ENC = msgspec.msgpack.Encoder()


def _hostile(rng: np.random.Generator, src: int, dst: int, ts: int) -> list[Packet]:
    """A few packets for robot dst, claiming to come from src, about timesteps near ts."""
    asked = tuple(sorted({max(0, ts - int(d)) for d in rng.integers(0, 6, size=3)}))
    req = wire.encode(wire.GbpRequest(src, dst, int(rng.integers(0, 65536)), asked))
    items = []
    for t in asked:
        items += (t, float(np.float32(rng.normal(0, 50))), float(np.float32(rng.normal(0, 50))),
                  float(np.float32(abs(rng.normal(0, 300)) + 1)))
    resp = wire.encode_response_flat(src, dst, 3, len(asked) - 1, items)
    bad_items = bytearray(resp)
    struct.pack_into("<f", bad_items, wire.HEADER_SIZE + 4, math.nan)
    nb = bytearray(req)
    struct.pack_into("<H", nb, 8, 1)  # a request with a second count
    version = bytearray(req)
    version[1] = 7
    liar = bytearray(resp)
    struct.pack_into("<H", liar, 2, (src + 1) % 40)  # the header's src is not the radio's
    kreq = wire.encode(wire.KnowledgeRequest(src, dst, 1, (0.5,)))
    options = [req, resp, bytes(bad_items), bytes(nb), bytes(version), bytes(liar), kreq, req[:-2], resp + b"\0\0\0\0",
               bytes([9]) + req[1:], b"\1\1"]
    out = []
    for k in rng.choice(len(options), size=int(rng.integers(1, 5))):
        out.append(Packet(src, dst, options[k]))
    if rng.random() < 0.1:
        out.append(Packet(src, dst, bytearray(req)))  # not bytes: the robot's own intake takes it
    if rng.random() < 0.1:
        out.append(Packet(src, (dst + 1) % 40, req))  # not for this robot
    return out


@pytest.mark.parametrize("defence, arrays", [("none", False), ("robust", False), ("none", True), ("robust", True)])
def test_the_intake_counts_answers_and_applies_as_each_robot_would(defence, arrays, monkeypatch) -> None:
    """arrays: the Swarm's world is stepped with its CommandBatch, so its packets come as the
    radio's PacketBatch (protocol/packet_batch.py), hostile ones slipped into it."""
    s = make_settings(robots=12, arena=2.5, duration=25.0, seed=8, defence=defence)
    wa, wb = World(s.world, s.seed), World(s.world, s.seed)
    fws = {i: Firmware(i, s.seed, s.firmware) for i in wa.robot_ids}
    swarm = Swarm(wb.robot_ids, s.seed, s.firmware)
    seen: collections.Counter = collections.Counter()
    original = X.intake

    def counted(*args):
        out = original(*args)
        n, answered, slow = len(args[14]), len(out[0]), len(out[6])  # the packets (at), the answers, the slow
        seen.update({X.ANSWERED: answered, X.SLOW: slow, X.APPLIED: n - answered - slow})
        return out

    monkeypatch.setattr(radio_intake.X, "intake", counted)
    rng = np.random.default_rng(4)
    as_arrays = 0
    for k in range(s.n_ticks):
        fa, fb = wa.frames_batch(), wb.frames_batch()
        if k > 120 and k % 3 == 0:  # once the windows hold variables worth asking about
            for row in rng.choice(len(fa.ids), size=3, replace=False).tolist():
                dst, src = int(fa.ids[row]), int(rng.integers(0, 12))
                extra = tuple(_hostile(rng, src, dst, int(k / 60 / s.firmware.t_node)))  # the newest timestep
                if arrays:  # the radio's arrays hold bytes only
                    extra = tuple(Packet(p.src, p.dst, bytes(p.payload)) for p in extra)
                fa.rx[row] = tuple(fa.rx.get(row, ())) + extra
                if isinstance(fb.rx, PacketBatch):
                    fb.rx = PacketBatch.of({**fb.rx, row: fb.rx.get(row, ()) + extra})
                else:
                    fb.rx[row] = tuple(fb.rx.get(row, ())) + extra
        ref = {f.robot_id: fws[f.robot_id].step(f) for f in fa.frames()}
        cb = swarm.step_batch(fb)
        got = cb.commands()
        assert ENC.encode(got) == ENC.encode(ref), f"tick {k}"
        wa.step(ref)
        wb.step(cb if arrays else got)
        as_arrays += isinstance(wb.frames_batch().rx, PacketBatch)
    swarm.sync()
    for i, fw in swarm.firmware.items():
        assert json.dumps(fw.export_graph()) == json.dumps(fws[i].export_graph())
        assert fw.protocol_errors == fws[i].protocol_errors
    assert sum(fw.protocol_errors for fw in fws.values()) > 50  # the hostile packets were counted
    assert seen[X.ANSWERED] > 300 and seen[X.APPLIED] > 300 and seen[X.SLOW] > 50
    assert (as_arrays > s.n_ticks // 2) == arrays  # the ticks' packets came as the radio's arrays
