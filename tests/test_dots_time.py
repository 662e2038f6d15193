"""protocol/dots_radio.py: radio keys and the time exchange; agent/dots_core.py: choosing the epoch."""

from __future__ import annotations

import math

import pytest

from dsa.agent.dots_core import DAY_NS, choose_epoch
from dsa.protocol import dots_radio as dk
from dsa.protocol.keys import KeyExprError
from dsa.protocol.wire import ProtocolError


def test_radio_keys():
    assert dk.radio_key("s1", 3, 7) == "dsa/s1/radio/3/7"
    assert dk.radio_inbox("s1", 3) == "dsa/s1/radio/3/*"
    assert dk.radio_all("s1") == "dsa/s1/radio/**"
    assert dk.parse_radio_key("s1", "dsa/s1/radio/3/7") == (3, 7)
    for bad in ("dsa/s2/radio/3/7", "dsa/s1/radio/3", "dsa/s1/radio/03/7", "dsa/s1/radio/3/7/8",
                "dsa/s1/radio/3/70000", "dsa/s1/tick/3"):
        with pytest.raises(KeyExprError):
            dk.parse_radio_key("s1", bad)
    assert dk.time_arena("s1") == "dsa/s1/time/arena"
    assert dk.time_robot("s1", 4) == "dsa/s1/time/robot/4"
    assert dk.time_all("s1") == "dsa/s1/time/**"


def test_time_reply_codec_is_strict():
    r = dk.TimeReply(1_700_000_000_000_000_001, 1_699_999_000_000_000_000)
    b = dk.encode_time_reply(r)
    assert len(b) == dk.TIME_REPLY_SIZE == 21 and dk.decode_time_reply(b) == r
    for bad in (b"", b[:-1], b + b"x", b"XXXX" + b[4:], b[:4] + b"\x02" + b[5:]):
        with pytest.raises(ProtocolError):
            dk.decode_time_reply(bad)
    with pytest.raises(ProtocolError):
        dk.encode_time_reply(dk.TimeReply(-1, 0))


def test_offset_from_the_fastest_round_trip():
    ms = 1_000_000
    # remote clock 200 ms ahead; the 2 ms round trip is trusted over the 50 ms one
    slow = dk.ClockSample(0, 200 * ms + 40 * ms, 50 * ms)
    fast = dk.ClockSample(100 * ms, 301 * ms, 102 * ms)
    e = dk.estimate_offset("arena", [slow, fast])
    assert math.isclose(e.offset_s, 0.2, abs_tol=1e-9) and math.isclose(e.uncertainty_s, 0.001)
    assert e.samples == 2 and math.isclose(e.at_least_s, 0.199)
    with pytest.raises(ValueError):
        dk.estimate_offset("x", [dk.ClockSample(10, 0, 5)])


def test_max_offset_and_warnings():
    assert math.isclose(dk.max_offset_for(0.5, 0.02, 0.5), 0.04)
    assert math.isclose(dk.max_offset_for(0.1, 0.02, 0.05), 0.01)  # a tenth of t_node at most
    ok = dk.OffsetEstimate("dsa/x/time/arena", 0.03, 0.001, 4)
    far = dk.OffsetEstimate("dsa/x/time/robot/2", -0.3, 0.001, 4)
    vague = dk.OffsetEstimate("dsa/x/time/robot/3", 0.05, 0.02, 4)  # could be 0.03: no warning
    w = dk.clock_warnings([ok, far, vague], 0.04)
    assert len(w) == 1 and "robot/2" in w[0] and "-300.0 ms" in w[0] and "\n" not in w[0]


def test_epoch_choice():
    now = 1_700_000_123 * 10**9
    arena = {"dsa/s/time/arena": dk.TimeReply(now, 5 * 10**18), "dsa/s/time/robot/1": dk.TimeReply(now, 6 * 10**18)}
    assert choose_epoch(arena, None, now) == (5 * 10**18, "dsa/s/time/arena")
    assert choose_epoch({"dsa/s/time/robot/1": dk.TimeReply(now, 6 * 10**18)}, None, now)[0] == 6 * 10**18
    assert choose_epoch(arena, 12.5, now) == (12_500_000_000, "--epoch")
    e, src = choose_epoch({"dsa/s/time/robot/1": dk.TimeReply(now, 0)}, None, now)
    assert e == (now // DAY_NS) * DAY_NS and src.startswith("UTC midnight")
