"""The column messages of a batching host (protocol/columncodec.py): exact, strict, checked.

A batch encoded as columns and decoded holds the frames and commands framecodec's object
messages carry for the same robots (rule 1); whatever is not a well-formed message raises
FrameError and nothing else (rule 2), including the ways a column can lie about itself.
"""

from __future__ import annotations

import math

import msgspec
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dsa.protocol import columncodec as cc
from dsa.protocol import framecodec as fc
from dsa.protocol.batches import CommandBatch, CommandRow, FrameBatch
from dsa.protocol.frames import MAX_ITEMS, CarrierEstimate, Command, ObjectKind, Packet, Sighting, Telemetry, TickFrame
from dsa.protocol.packet_batch import PacketBatch
from dsa.protocol.wire import GbpRequest, ProtocolError, encode

REQ = encode(GbpRequest(0, 0, 0, (1, 2)))
_finite = st.floats(-1e6, 1e6, allow_nan=False)
_ids = st.integers(0, 65535)


@st.composite
def _frames(draw: st.DrawFn) -> list[TickFrame]:
    rids = sorted(draw(st.sets(_ids, min_size=1, max_size=6)))
    tick, t = draw(st.integers(0, 10**6)), draw(st.floats(0.0, 1e6))
    out = []
    for rid in rids:
        robots = [Sighting(ObjectKind.ROBOT, j, (draw(_finite), draw(_finite))) for j in draw(st.lists(_ids, max_size=4))]
        carriers = [Sighting(ObjectKind.CARRIER, j, (draw(_finite), draw(_finite)))
                    for j in draw(st.lists(_ids, max_size=2))]
        rx = tuple(Packet(j, rid, draw(st.binary(max_size=40))) for j in draw(st.lists(_ids, max_size=2)))
        contact = draw(st.none() | st.tuples(_finite, _finite))
        out.append(TickFrame(rid, tick, t, 1 / 60, (draw(_finite), draw(_finite)), tuple(robots + carriers), rx,
                             contact))
    return out


@st.composite
def _commands(draw: st.DrawFn) -> dict[int, Command]:
    out = {}
    for rid in draw(st.sets(_ids, min_size=1, max_size=6)):
        x, y = draw(_finite), draw(_finite)
        tel = None
        if draw(st.booleans()):
            rich = draw(st.booleans())
            tel = Telemetry((x, draw(st.floats())), draw(st.floats()), draw(st.booleans()), draw(st.integers(0, 999)),
                            draw(st.none() | st.floats(0.0, 1e6)), draw(st.integers(0, 2**62)), 7, 4, 5,
                            draw(st.sampled_from(["walk", "converged", "seek"])), draw(st.integers(0, 9)),
                            (CarrierEstimate(1, (x, y), 0.1, 3.0),) if rich else (), ((9, 1.5),) if rich else ())
        tx = tuple(Packet(rid, j, REQ) for j in draw(st.lists(_ids, max_size=2)))
        out[rid] = Command(rid, 4, (x, y), tx, tel)
    return out


@settings(max_examples=80, deadline=None)
@given(_frames())
def test_frame_columns_carry_the_frames_of_framecodec(frames: list[TickFrame]) -> None:
    got = cc.decode_frames(cc.encode_frames(FrameBatch.from_frames(frames))).frames()
    assert got == list(fc.decode_tick_batch(fc.encode_tick_batch(frames))) == frames


@settings(max_examples=80, deadline=None)
@given(_commands(), st.integers(0, 10**9))
def test_command_columns_carry_the_commands_of_framecodec(cmds: dict[int, Command], garbage: int) -> None:
    cb, g = cc.decode_commands(cc.encode_commands(CommandBatch.from_commands(4, cmds), garbage))
    back = cb.commands()
    objects, g2 = fc.decode_command_batch(fc.encode_command_batch([cmds[r] for r in sorted(cmds)], garbage))
    assert g == g2 == garbage
    assert msgspec.msgpack.encode(back) == msgspec.msgpack.encode({c.robot_id: c for c in objects})
    assert list(back) == sorted(cmds)


@settings(max_examples=60, deadline=None)
@given(_commands(), st.data(), st.booleans())
def test_take_concat_and_rows_keep_each_robots_command(cmds: dict[int, Command], data: st.DataObject,
                                                       arrays: bool) -> None:
    """With tx as a dict (from Commands) and as a PacketBatch (the batched firmware's, and the
    column decoder's), through the codec too."""
    cb = CommandBatch.from_commands(4, cmds)
    if arrays:
        cb.tx = PacketBatch.of(cb.tx)
        cb = cc.decode_commands(cc.encode_commands(cb))[0]
        assert isinstance(cb.tx, PacketBatch)
    n = len(cb.ids)
    cut = data.draw(st.integers(0, n))
    parts = [p for p in (cb.take(np.arange(cut)), cb.take(np.arange(cut, n))) if len(p.ids)]
    enc = msgspec.msgpack.encode
    joined = CommandBatch.concat(parts)
    assert enc(joined.commands()) == enc(cb.commands())
    assert isinstance(joined.tx, PacketBatch) == arrays or len(parts) < 2
    assert enc(cc.decode_commands(cc.encode_commands(joined))[0].commands()) == enc(cb.commands())
    keep = sorted(data.draw(st.sets(st.integers(0, n - 1), min_size=1)))
    sub = cb.take(np.array(keep)).commands()
    ids = cb.ids.tolist()
    assert enc(sub) == enc({ids[i]: cmds[ids[i]] for i in keep})
    assert all(enc(CommandRow(cb, i).command()) == enc(cmds[ids[i]]) for i in range(n))


def test_frame_take_keeps_each_robots_frame() -> None:
    frames = [TickFrame(r, 3, 0.05, 1 / 60, (0.1 * r, 0.0),
                        tuple(Sighting(ObjectKind(k >= 3), k, (float(k), -1.0)) for k in range(r)),
                        (Packet(0, r, REQ),) if r % 2 else (), (1.0, 0.0) if r == 2 else None) for r in range(6)]
    fb = FrameBatch.from_frames(frames)
    assert fb.take(np.array([1, 2, 5])).frames() == [frames[1], frames[2], frames[5]]
    fb.rx = PacketBatch.of(fb.rx)
    for rows in ([1, 2, 5], [0, 1, 2], [2, 3, 4, 5], [4]):  # runs of rows take slices
        assert fb.take(np.array(rows)).frames() == [frames[r] for r in rows]


def _valid_frames() -> list:
    fb = FrameBatch.from_frames([TickFrame(1, 0, 0.0, 0.1, (0.0, 0.0), (Sighting(ObjectKind.ROBOT, 2, (1.0, 0.0)),)),
                                 TickFrame(2, 0, 0.0, 0.1, (0.5, 0.0))])
    return msgspec.msgpack.decode(cc.encode_frames(fb))


def _valid_commands() -> list:
    cmds = {1: Command(1, 0, (0.1, 0.0), (), Telemetry((0.0, 0.0), 0.1, False, 1, None, 3, 0, 1, 1, "walk")),
            2: Command(2, 0, (0.1, 0.0))}
    return msgspec.msgpack.decode(cc.encode_commands(CommandBatch.from_commands(0, cmds)))


def _u2(*v: int) -> bytes:
    return np.array(v, "<u2").tobytes()


def _f8(*v: float) -> bytes:
    return np.array(v, "<f8").tobytes()


FRAME_LIES = {
    "ids not ascending": (6, _u2(2, 1)),
    "a ragged id column": (6, b"\x01"),
    "v_sense too short": (7, _f8(0.0, 0.0, 0.5)),
    "a NaN velocity": (7, _f8(0.0, math.nan, 0.5, 0.0)),
    "offsets past the end": (8, np.array([0, 1, 2], "<u4").tobytes()),
    "offsets going back": (8, np.array([0, 2, 1], "<u4").tobytes()),
    "an infinite position": (10, _f8(math.inf, 0.0)),
    "packets as objects": (14, [[0, [[1, 1, b""]]]]),
    "a negative tick": (3, -1),
}
COMMAND_LIES = {
    "ids not ascending": (4, _u2(2, 1)),
    "a NaN command": (5, _f8(0.1, 0.0, math.nan, 0.0)),
    "telemetry row out of range": (7, np.array([5], "<u4").tobytes()),
    "a flag of 2": (10, b"\x02"),
    "states for no rows": (17, ["walk", "walk"]),
    "carriers of a silent row": (19, [[1, [[1, [0.0, 0.0], 0.1, 1.0]]]]),
    "packets as objects": (6, [[0, [[1, 1, b""]]]]),
    "negative garbage": (21, -1),
}


LIES = [("frames", k) for k in sorted(FRAME_LIES)] + [("commands", k) for k in sorted(COMMAND_LIES)]


@pytest.mark.parametrize("kind,lie", LIES)
def test_a_column_that_lies_is_refused(kind: str, lie: str) -> None:
    msg, (k, v) = (_valid_frames(), FRAME_LIES[lie]) if kind == "frames" else (_valid_commands(), COMMAND_LIES[lie])
    msg[k] = v
    with pytest.raises(fc.FrameError):
        (cc.decode_frames if kind == "frames" else cc.decode_commands)(msgspec.msgpack.encode(msg))


def _pk(rows: list[int], src: list[int], dst: list[int], sizes: list[int], data: bytes) -> list[bytes]:
    return [np.array(rows, "<u4").tobytes(), _u2(*src), _u2(*dst), np.array(sizes, "<u4").tobytes(), data]


PACKET_LIES = {  # the valid messages have 2 rows
    "a row out of range": (_pk([2], [1], [2], [4], bytes(4)), "below 2"),
    "rows going back": (_pk([1, 0], [1, 1], [2, 2], [4, 4], bytes(8)), "non-decreasing"),
    "sizes past the payloads": (_pk([0], [1], [1], [8], bytes(4)), "pad to 8"),
    "payloads past the sizes": (_pk([0], [1], [1], [4], bytes(8)), "8 payload bytes"),
    "a payload not padded": (_pk([0], [1], [1], [3], bytes(3)), "pad to 4"),
    "a ragged src column": (_pk([0], [1], [1], [4], bytes(4))[:1] + [b"\x01"] + _pk([0], [1], [1], [4], bytes(4))[2:],
                            "src"),
    "a short dst column": (_pk([0, 0], [1, 1], [1], [4, 4], bytes(8)), "dst"),
    "a sizes column of the wrong width": (_pk([0], [1], [1], [], bytes(4))[:3] + [b"\x04\x00"] + [bytes(4)], "sizes"),
    "too many packets in a row": (_pk([0] * (MAX_ITEMS + 1), [1] * (MAX_ITEMS + 1), [1] * (MAX_ITEMS + 1),
                                      [0] * (MAX_ITEMS + 1), b""), f"more than {MAX_ITEMS}"),
    "four columns": (_pk([0], [1], [1], [4], bytes(4))[:4], "columns"),
}


@pytest.mark.parametrize("lie", sorted(PACKET_LIES))
@pytest.mark.parametrize("kind", ["frames", "commands"])
def test_packet_columns_that_lie_are_refused_saying_what(kind: str, lie: str) -> None:
    msg, k, decode = ((_valid_frames(), 14, cc.decode_frames) if kind == "frames"
                      else (_valid_commands(), 6, cc.decode_commands))
    cols, says = PACKET_LIES[lie]
    msg[k] = cols
    with pytest.raises(fc.FrameError, match=says):
        decode(msgspec.msgpack.encode(msg))


def test_packets_of_a_take_are_laid_out_and_padded_again() -> None:
    """A host's share of the world's PacketBatch points into the whole tick's payloads: the
    encoder gathers its own, each zero-padded to a word, and the receiver gets exactly them."""
    pk = {0: (Packet(3, 0, b"abc"),), 1: (Packet(4, 1, b"0123456789"), Packet(5, 1, b"")), 2: (Packet(6, 2, REQ),),
          4: (Packet(7, 4, b"\xff" * 5),)}
    frames = [TickFrame(r, 3, 0.05, 1 / 60, (0.0, 0.0), (), pk.get(r, ())) for r in range(5)]
    fb = FrameBatch.from_frames(frames)
    fb.rx = PacketBatch.of(fb.rx)
    sub = fb.take(np.array([1, 2, 4]))
    assert not (sub.rx.off == np.array([0, 12, 12, 32])).all()  # not laid out as the wire's
    data = cc.encode_frames(sub)
    back = cc.decode_frames(data)
    assert back.frames() == [frames[1], frames[2], frames[4]]
    assert isinstance(back.rx, PacketBatch)
    assert back.rx.off.tolist() == [0, 12, 12, 32] and back.rx.data == b"0123456789\0\0" + REQ + b"\xff" * 5 + bytes(3)


def test_a_packet_id_past_the_wire_is_refused_at_the_sender() -> None:
    bad = CommandBatch(0, np.array([0]), np.zeros((1, 2)), {0: (Packet(0, 70000, REQ),)})
    with pytest.raises(fc.FrameError, match=r"packet's dst out of 0\.\.65535"):
        cc.encode_commands(bad)


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=300))
def test_bytes_that_are_no_message_raise_only_frame_error(data: bytes) -> None:
    for decode in (cc.decode_frames, cc.decode_commands):
        with pytest.raises(ProtocolError):
            decode(data)


def test_the_encoders_refuse_what_the_decoders_would() -> None:
    bad = CommandBatch(0, np.array([0]), np.array([[math.nan, 0.0]]))
    with pytest.raises(fc.FrameError, match="non-finite"):
        cc.encode_commands(bad)
    with pytest.raises(fc.FrameError, match="65535"):
        cc.encode_commands(CommandBatch(0, np.array([70000]), np.zeros((1, 2))))
    assert cc.decode_frames(_frame_bytes()).frames()[0].robot_id == 1


def _frame_bytes() -> bytes:
    return msgspec.msgpack.encode(_valid_frames())
