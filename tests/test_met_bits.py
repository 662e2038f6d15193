"""agent/met_bits.py: the batched step's met sets as bits, grown, refused past the wire's ids."""

from __future__ import annotations

import random

import numpy as np

from dsa.agent.met_bits import MetBits
from dsa.protocol import wire


def test_sets_are_the_ids_added_across_word_boundaries() -> None:
    m = MetBits(3)
    assert m.room(0, 200) and m.bits.shape == (3, 4)
    m.add(0, [0, 63, 64, 200])
    m.add(2, [5, 5])
    assert m.sets() == [{0, 63, 64, 200}, set(), {5}]


def test_room_grows_keeping_the_bits_and_stops_at_the_wire() -> None:
    m = MetBits(2)
    m.room(0, 10)
    m.add(1, [7])
    assert m.room(0, 5000) and m.bits.shape[1] == 5000 // 64 + 1
    assert m.room(0, wire.MAX_ID) and m.bits.shape[1] == wire.MAX_ID // 64 + 1
    assert m.sets() == [set(), {7}]
    assert not m.room(0, wire.MAX_ID + 1) and not m.room(-1, 3)


def test_random_sets_round_trip() -> None:
    r = random.Random(4)
    want = [set(r.sample(range(3000), r.randrange(0, 200))) for _ in range(30)]
    m = MetBits(30)
    m.room(0, 2999)
    for row, ids in enumerate(want):
        m.add(row, ids)
    assert m.sets() == want
    assert int(np.unpackbits(m.bits.view(np.uint8)).sum()) == sum(map(len, want))
