"""The naive wire protocol: exact sizes, round trips, strict decoding, golden bytes."""

from __future__ import annotations

import math
import struct
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dsa.protocol import wire
from dsa.protocol.wire import (
    GbpRequest,
    GbpResponse,
    KnowledgeEntry,
    KnowledgeRequest,
    KnowledgeResponse,
    ProtocolError,
    WireItem,
)

FIXTURES = Path(__file__).parent / "fixtures"

ids = st.integers(0, wire.MAX_ID)
seqs = st.integers(0, 0xFFFF)
timesteps = st.integers(0, wire.MAX_TIMESTEP)
f32 = st.floats(width=32, allow_nan=False, allow_infinity=False)
pos_f32 = st.floats(min_value=2.0**-100, max_value=2.0**100, width=32, allow_subnormal=False)


@st.composite
def items(draw):
    if draw(st.booleans()):
        return WireItem(draw(timesteps), (draw(f32), draw(f32)), draw(pos_f32), True)
    return WireItem.invalid(draw(timesteps))


messages = st.one_of(
    st.builds(GbpRequest, ids, ids, seqs, st.lists(timesteps, max_size=40).map(tuple)),
    st.builds(GbpResponse, ids, ids, seqs, st.lists(items(), max_size=20).map(tuple),
              st.lists(items(), max_size=20).map(tuple)),
    st.builds(KnowledgeRequest, ids, ids, seqs,
              st.lists(st.floats(0, 1e6, width=32, allow_subnormal=False), max_size=20).map(tuple)),
    st.builds(KnowledgeResponse, ids, ids, seqs, st.lists(
        st.builds(KnowledgeEntry, ids, st.floats(0, 1e6, width=32, allow_subnormal=False), st.tuples(f32, f32), pos_f32),
        max_size=10).map(tuple)),
)


@pytest.mark.parametrize("k", [0, 1, 2, 3, 7, 10, 100, 1000])
def test_request_is_12_plus_4k_bytes(k):
    data = wire.encode(GbpRequest(1, 2, 3, tuple(range(k))))
    assert len(data) == 12 + 4 * k == wire.request_size(k)


@pytest.mark.parametrize("nb,nm", [(0, 0), (1, 0), (0, 1), (3, 2), (10, 10), (50, 7)])
def test_response_is_12_plus_16m_bytes(nb, nm):
    it = WireItem(5, (1.5, -2.0), 3.0)
    data = wire.encode(GbpResponse(1, 2, 3, (it,) * nb, (WireItem.invalid(4),) * nm))
    assert len(data) == 12 + 16 * (nb + nm) == wire.response_size(nb + nm)


@settings(max_examples=300)
@given(messages)
def test_round_trip(msg):
    data = wire.encode(msg)
    assert wire.decode(data) == msg
    assert wire.encode(wire.decode(data)) == data


@settings(max_examples=500)
@given(st.binary(max_size=200))
def test_random_bytes_raise_protocol_error_or_decode(data):
    try:
        msg = wire.decode(data)
    except ProtocolError:
        return
    assert wire.encode(msg) == data  # whatever decodes is a faithful message


@settings(max_examples=200)
@given(messages, st.data())
def test_truncated_and_extended_messages_raise(msg, data):
    raw = wire.encode(msg)
    cut = data.draw(st.integers(0, len(raw) - 1))
    with pytest.raises(ProtocolError):
        wire.decode(raw[:cut])
    with pytest.raises(ProtocolError):
        wire.decode(raw + b"\x00" * data.draw(st.integers(1, 15)))


def _response_with(ts_flag, ex, ey, lam):
    return wire.HEADER.pack(2, 1, 1, 2, 1, 0, 0) + struct.pack("<Ifff", ts_flag, ex, ey, lam)


@pytest.mark.parametrize("raw,why", [
    (_response_with(1, math.nan, 0, 1), "non-finite"),
    (_response_with(1, 0, math.inf, 1), "non-finite"),
    (_response_with(1, 0, 0, 0.0), "precision"),
    (_response_with(1, 0, 0, -1.0), "precision"),
    (_response_with(wire.INVALID_FLAG | 1, 1.0, 0, 0), "non-zero"),
    (bytes([9]) + bytes(11), "unknown message type"),
    (wire.HEADER.pack(1, 7, 0, 0, 0, 0, 0), "version"),
    (wire.HEADER.pack(1, 1, 0, 0, 2, 0, 0) + bytes(4), "header says"),
    (wire.HEADER.pack(2, 1, 0, 0, 1, 1, 0) + bytes(16), "header says"),
    (b"\x01\x01", "shorter"),
])
def test_malformed_messages_say_what_is_wrong(raw, why):
    with pytest.raises(ProtocolError, match=why):
        wire.decode(raw)


def test_decode_rejects_non_bytes():
    with pytest.raises(ProtocolError):
        wire.decode("hello")  # type: ignore[arg-type]


def test_golden_bytes():
    """The layout is frozen: these bytes are what a DOTS robot or a C port must produce."""
    req = GbpRequest(src=3, dst=7, seq=258, timesteps=(5, 6))
    resp = GbpResponse(src=7, dst=3, seq=258, beliefs=(WireItem(6, (1.0, -2.0), 4.0), WireItem.invalid(5)),
                       messages=(WireItem(5, (0.5, 0.25), 2.0),))
    golden = (FIXTURES / "wire_golden.hex").read_text().split()
    assert wire.encode(req).hex() == golden[0]
    assert wire.encode(resp).hex() == golden[1]
    assert wire.decode(bytes.fromhex(golden[1])) == resp


@settings(max_examples=200)
@given(st.builds(GbpResponse, ids, ids, seqs, st.lists(items(), max_size=12).map(tuple),
                 st.lists(items(), max_size=12).map(tuple)))
def test_flat_view_agrees_with_the_dataclasses(msg):
    """The firmware's fast path (one flat tuple of the items) reads what decode() reads."""
    payload = wire.encode(msg)
    src, dst, seq, nb, flat = wire.decode_response_flat(payload)
    assert (src, dst, seq, nb) == (msg.src, msg.dst, msg.seq, len(msg.beliefs))
    assert wire.flat_to_items(flat) == msg.beliefs + msg.messages
    assert len(flat) == 4 * (len(payload) - wire.HEADER_SIZE) // wire.ITEM_SIZE
    assert wire.encode_response_flat(src, dst, seq, nb, list(flat)) == payload  # the two flat forms mirror


def test_struct_caches_stay_bounded_against_odd_counts():
    """A hostile peer sending every count up to the u16 limit must not grow the codec's caches."""
    for n in (300, 1000, 5000):
        req = GbpRequest(1, 2, 3, tuple(range(n)))
        assert wire.decode(wire.encode(req)) == req
    assert max(wire._TIMESTEPS) <= wire._CACHED_COUNTS
    assert not wire._ITEMS or max(wire._ITEMS) <= wire._CACHED_COUNTS


@settings(max_examples=300)
@given(st.lists(st.tuples(st.integers(0, 0xFFFF_FFFF), st.floats(width=32), st.floats(width=32),
                          st.floats(width=32)), max_size=8))
def test_the_fast_validity_check_agrees_with_the_item_by_item_one(items):
    """Encoder and decoder accept a response by a few C-level calls; for float32 numbers that
    must say exactly what checking every item says (NaN, inf, lam <= 0, flagged timesteps)."""
    def item_ok(tsf, ex, ey, lam):
        return tsf <= wire.MAX_TIMESTEP and 0.0 < lam < math.inf and math.isfinite(ex) and math.isfinite(ey)

    flat = [x for item in items for x in item]
    assert wire._all_valid(flat) == all(item_ok(*item) for item in items)
    assert wire._all_valid(tuple(flat)) == wire._all_valid(flat)
