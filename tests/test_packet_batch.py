"""Packets as arrays (protocol/packet_batch.py): the Mapping of Packets a batch would hold, and
the radio's `send_batch`, which gates, counts and delivers exactly as `send` packet by packet."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from dsa.protocol import wire
from dsa.protocol.frames import Packet
from dsa.protocol.packet_batch import PacketBatch
from dsa.world.neighbours import neighbours
from dsa.world.radio import ModelRadio, Radio
from dsa.world.world_params import RadioParams

REQ = wire.encode(wire.GbpRequest(0, 0, 0, (1, 2, 3)))
RESP = wire.encode(wire.GbpResponse(0, 0, 0, (wire.WireItem(1, (0.0, 0.0), 1.0),), ()))
PAYLOADS = (REQ, RESP, b"\xff" * 15, b"", b"\x01", REQ + b"x")  # the last three: malformed, ragged

packets = st.lists(st.tuples(st.integers(0, 9), st.integers(-2, 12), st.sampled_from(PAYLOADS)), max_size=60)
"""(sender, destination, payload): destinations beyond the robots, negative, itself."""


def _by_sender(sent: list[tuple[int, int, bytes]]) -> dict[int, tuple[Packet, ...]]:
    out: dict[int, list[Packet]] = {}
    for s, d, p in sent:
        out.setdefault(s, []).append(Packet(999, d, p))  # a lying src: the radio sets its own
    return {s: tuple(v) for s, v in sorted(out.items())}


@settings(max_examples=60, deadline=None)
@given(packets)
def test_a_packet_batch_is_the_mapping_of_its_packets(sent):
    d = _by_sender(sent)
    pb = PacketBatch.of(d)
    assert dict(pb) == d and len(pb) == len(d) and list(pb) == sorted(d)
    assert pb.n_packets == len(sent) and all(r in pb for r in d) and 99 not in pb
    rows = np.array(sorted(d)[::2], np.int64)
    assert dict(pb.take(rows)) == {i: d[r] for i, r in enumerate(rows.tolist())}
    for lo, hi in ((0, 3), (2, 7), (5, 6)):  # runs of rows, with and without packets: the sliced path
        run = np.arange(lo, hi)
        assert dict(pb.take(run)) == {r - lo: d[r] for r in run.tolist() if r in d}
    half = len(sent) // 2
    a, b = PacketBatch.of(_by_sender(sent[:half])), PacketBatch.of(_by_sender(sent[half:]))
    joined = PacketBatch.join([a, b])  # within a row: a's packets, then b's
    assert dict(joined) == {r: a.get(r, ()) + b.get(r, ()) for r in sorted(set(a) | set(b))}


@settings(max_examples=80, deadline=None)
@given(packets, st.integers(0, 2**32 - 1), st.sets(st.integers(0, 9)), st.sampled_from([None, 3, 7]))
def test_send_batch_gates_counts_and_delivers_as_send(sent, seed, dead, killed):
    """Range, death, bad destinations, malformed payloads, a robot that dies with packets in
    flight: the same counters, causes, order and packets either way."""
    n = 10
    z = np.random.default_rng(seed).uniform(0, 3, n) + 1j * np.random.default_rng(seed + 1).uniform(0, 3, n)
    link, _ = neighbours(z, 1.5)
    alive = np.array([i not in dead for i in range(n)])
    d = {s: tx for s, tx in _by_sender(sent).items() if alive[s]}  # the world sends for the living
    one, many = Radio(n), Radio(n)
    for s, tx in d.items():
        one.send(s, tx, link, alive.tolist())
    pb = PacketBatch.of(d)
    many.send_batch(pb.row, pb, link, alive)  # rows are the senders' ids here
    for r in (one, many):
        if killed is not None:
            r.kill(killed)
        r.advance()
    for name, a in one.totals().items():
        assert np.array_equal(a, many.totals()[name]), name
    assert (one.cause_packets, one.cause_bytes, one.in_flight()) == (many.cause_packets, many.cause_bytes,
                                                                     many.in_flight())
    ids = [i for i in range(n) if alive[i]]
    assert dict(one.take_all(ids)) == dict(many.take_all(ids))  # by receiver, each by sender then in order


def test_a_model_radio_takes_a_batch_packet_by_packet_with_the_same_draws():
    rp = RadioParams(loss=0.3, latency_s=0.05, jitter_s=0.05, duplicate=0.2)
    z = np.linspace(0, 2, 6) + 0j
    link, _ = neighbours(z, 1.5)
    alive = np.ones(6, bool)
    d = {s: tuple(Packet(s, (s + k) % 6, REQ) for k in (1, 2, 3)) for s in range(6)}
    one, many = ModelRadio(6, rp, 60.0, 1.5, 4), ModelRadio(6, rp, 60.0, 1.5, 4)
    for s, tx in d.items():
        one.send(s, tx, link, alive.tolist())
    pb = PacketBatch.of(d)
    many.send_batch(pb.row, pb, link, alive)
    got = []
    for _ in range(12):
        got.append((one.take_all(list(range(6))), many.take_all(list(range(6)))))
        one.advance()
        many.advance()
    assert all(a == b for a, b in got) and sum(len(a) for a, _ in got) > 5
    assert one.cause_packets == many.cause_packets and one.duplicated_packets == many.duplicated_packets


def test_payloads_start_on_word_boundaries_whatever_comes_before():
    """A ragged payload (a hostile one) does not push the whole-word messages after it off
    the u32 boundaries the firmware's radio kernel reads them at."""
    a = PacketBatch.of({0: (Packet(0, 1, b"\x01\x02\x03"), Packet(0, 2, REQ)), 2: (Packet(2, 1, RESP),)})
    b = PacketBatch.of({1: (Packet(1, 0, b"\xff" * 5),)})
    for pb in (a, b, PacketBatch.join([a, b]), PacketBatch.join([b, a])):
        assert (pb.off % 4 == 0).all()
        assert {r: tuple(pk.payload for pk in v) for r, v in pb.items()} == \
            {r: tuple(pk.payload for pk in v) for r, v in {**dict(a), **{1: b[1]}}.items() if r in pb}
