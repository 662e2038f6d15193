"""protocol/framecodec.py: exact round trips, golden bytes, and ProtocolError (only) on malformed input."""

from __future__ import annotations

import math
from pathlib import Path

import msgpack
import msgspec
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dsa.protocol import framecodec as fc
from dsa.protocol.frames import (
    CarrierEstimate,
    Command,
    ObjectKind,
    Packet,
    Sighting,
    Telemetry,
    TickFrame,
)
from dsa.protocol.wire import ProtocolError
from tests import framecodec_cases as cases

FIXTURES = Path(__file__).parent / "fixtures"

ids = st.integers(0, 0xFFFF)
finite = st.floats(allow_nan=False, allow_infinity=False)
anyfloat = st.floats(allow_nan=True, allow_infinity=True)
vec = st.tuples(finite, finite)
packets = st.builds(Packet, ids, ids, st.binary(max_size=300))
sightings = st.builds(Sighting, st.sampled_from(list(ObjectKind)), ids, vec)
frames = st.builds(TickFrame, ids, st.integers(0, 2**40), st.floats(0, 1e9), st.floats(0, 10), vec,
                   st.lists(sightings, max_size=8).map(tuple), st.lists(packets, max_size=6).map(tuple))
carriers = st.builds(CarrierEstimate, ids, st.tuples(anyfloat, anyfloat), anyfloat, anyfloat)
telemetry = st.builds(
    Telemetry, st.tuples(anyfloat, anyfloat), anyfloat, st.booleans(), st.integers(0, 1000),
    st.none() | anyfloat, st.integers(0, 2**62), st.integers(0, 2**62), st.integers(0, 100),
    st.integers(0, 100), st.text(max_size=20), st.integers(0, 2**31), st.lists(carriers, max_size=4).map(tuple))
commands = st.builds(Command, ids, st.integers(0, 2**40), vec, st.lists(packets, max_size=6).map(tuple),
                     st.none() | telemetry)


def _same(a, b) -> bool:
    """Equality that treats NaN as equal to NaN and checks float bits (so -0.0 != 0.0)."""
    if isinstance(a, float) and isinstance(b, float):
        return type(a) is type(b) and ((math.isnan(a) and math.isnan(b)) or
                                       np.float64(a).tobytes() == np.float64(b).tobytes())
    if isinstance(a, msgspec.Struct):
        return type(a) is type(b) and all(_same(getattr(a, f), getattr(b, f)) for f in a.__struct_fields__)
    if isinstance(a, tuple) and isinstance(b, tuple):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    return type(a) is type(b) and a == b


@given(frames)
@settings(max_examples=300, deadline=None)
def test_tick_frame_round_trip_is_exact(f):
    g = fc.decode_tick(fc.encode_tick(f))
    assert g == f and _same(g, f)
    assert all(type(s.kind) is ObjectKind for s in g.sightings)
    assert all(type(p.payload) is bytes for p in g.rx)


@given(commands, st.integers(0, 2**40))
@settings(max_examples=300, deadline=None)
def test_command_round_trip_is_exact(c, garbage):
    d, g = fc.decode_command_report(fc.encode_command(c, garbage))
    assert _same(d, c) and g == garbage
    if c.telemetry is not None and not any(isinstance(v, float) and math.isnan(v) for v in
                                           (*c.telemetry.p_robot, c.telemetry.sigma)):
        assert d.telemetry.p_robot == c.telemetry.p_robot


def test_numpy_scalars_are_widened_exactly():
    tel = Telemetry((np.float32(0.1), np.float32(-2.5)), np.float32(0.3), np.bool_(True), np.int64(3), None,
                    np.int64(10), 0, 5, 6, "walk")
    c = Command(1, 2, (np.float32(0.5), 0.25), (), tel)
    d = fc.decode_command(fc.encode_command(c))
    assert d.telemetry.p_robot == (float(np.float32(0.1)), -2.5)
    assert type(d.telemetry.p_robot[0]) is float and type(d.telemetry.converged) is bool
    assert type(d.telemetry.n_met) is int
    assert fc.decode_command(fc.encode_command(Command(1, 2, (np.float64(0.1), 0.0)))).cmd_vel == (0.1, 0.0)


def test_control_and_config_round_trip():
    ctl = fc.Control(fc.CONTROL_END, "done")
    assert fc.decode_control(fc.encode_control(ctl)) == ctl
    cfg = {"seed": 3, "firmware": {"n_robots": 10, "t_message": 0.1, "eager": False,
                                   "shapes": [["circle", [["k", 3]]]], "extra": {}}}
    back = fc.decode_config(fc.encode_config(cfg))
    assert back["seed"] == 3 and back["firmware"]["shapes"] == (("circle", (("k", 3),)),)


def test_firmware_params_survive_the_config_round_trip():
    """The agent builds its FirmwareParams from the world's config: it must equal the original."""
    from dsa.agent.firmware_params import FirmwareParams
    from dsa.runners.launch import run_config
    from dsa.settings import make_settings

    for kw in ({}, {"scenario": "shapes"}, {"scenario": "logistics", "comms_dwell": 1.0, "eager": True}):
        s = make_settings(duration=5, **kw)
        cfg = fc.decode_config(fc.encode_config(run_config(s)))
        assert FirmwareParams.from_dict(dict(cfg["firmware"])) == s.firmware
        assert cfg["seed"] == s.seed


FRAME, CMD = cases.FRAME, cases.CMD


def test_golden_bytes_are_written_and_read_unchanged():
    """The fixture's bytes were written by the msgpack-python codec that came before msgspec:
    today's encoders write exactly those bytes, and its decoders read them back to the frames."""
    golden = dict(line.split() for line in (FIXTURES / "framecodec_golden.hex").read_text().splitlines())
    assert set(golden) == set(cases.CASES)
    for name, make in cases.CASES.items():
        assert make().hex() == golden[name], name
    raw = {k: bytes.fromhex(v) for k, v in golden.items()}
    assert _same(fc.decode_tick(raw["tick_full"]), cases.FRAME_FULL)
    assert _same(fc.decode_tick(raw["tick_contact"]), cases.FRAME_CONTACT)
    assert _same(fc.decode_command_report(raw["command_full"]), (cases.CMD_FULL, 7))
    numpy_back = fc.decode_command(raw["command_numpy"])
    assert numpy_back.cmd_vel == (float(np.float32(0.1)), -0.3) and type(numpy_back.telemetry.converged) is bool
    assert fc.decode_command_report(raw["command_bare"]) == (cases.CMD_BARE, 2**40)
    assert fc.decode_control(raw["control_end_bare"]) == fc.Control(fc.CONTROL_END, "")
    assert fc.decode_tick_batch(raw["tick_batch"]) == (FRAME, cases.FRAME_EMPTY, cases.FRAME_FULL)
    assert fc.decode_tick_batch(raw["tick_batch_empty"]) == ()
    cmds, garbage = fc.decode_command_batch(raw["command_batch"])
    assert garbage == 3 and all(_same(a, b) for a, b in zip(cmds, (CMD, cases.CMD_FULL, cases.CMD_BARE), strict=True))
    assert fc.decode_config(raw["config"])["robot_ids"] == (0, 1, 2)


def test_schema_fingerprint_is_the_frames_layout():
    """The fingerprint names every field in order with its type; a frame changed in any of them
    gives another number, so a peer built from another frames.py is refused."""
    assert fc.SCHEMA_TEXT.startswith("v1;TickFrame{robot_id:i,tick:i,t:f,dt:f,v_sense:(f,f),sightings:[Sighting{")
    assert "telemetry:?Telemetry{p_robot:(F,F),sigma:F,converged:b," in fc.SCHEMA_TEXT  # telemetry: any float

    class TickFrame(msgspec.Struct, array_like=True):  # the same name, one field more
        robot_id: int
        extra: int

    assert fc._schema(msgspec.inspect.type_info(TickFrame)) == "TickFrame{robot_id:i,extra:i}"
    other = [fc.VERSION, fc.KIND_TICK, fc.SCHEMA ^ 1, _tick_body()]
    with pytest.raises(fc.FrameError, match=r"peer built from another protocol/frames\.py"):
        fc.decode_tick(_raw(other))


def _raw(obj) -> bytes:
    return msgpack.packb(obj, use_bin_type=True)


def _tick_body():
    return [3, 10, 10 / 60, 1 / 60, [0.1, -0.2], [[0, 2, [0.3, 0.1]]], [[1, 3, b"\x01\x02"]], None]  # contact: None


def test_hand_built_message_decodes():
    assert fc.decode_tick(_raw([fc.VERSION, fc.KIND_TICK, fc.SCHEMA, _tick_body()])) == FRAME


def _mut(i, value):
    body = _tick_body()
    body[i] = value
    return _raw([fc.VERSION, fc.KIND_TICK, fc.SCHEMA, body])


MALFORMED = {
    "empty": b"",
    "not msgpack": b"\xc1",
    "truncated": fc.encode_tick(FRAME)[:-1],
    "trailing byte": fc.encode_tick(FRAME) + b"\x00",
    "a command, not a frame": fc.encode_command(CMD),
    "wrong version": _raw([2, fc.KIND_TICK, fc.SCHEMA, _tick_body()]),
    "version as float": _raw([1.0, fc.KIND_TICK, fc.SCHEMA, _tick_body()]),
    "wrong schema": _raw([fc.VERSION, fc.KIND_TICK, fc.SCHEMA ^ 1, _tick_body()]),
    "extra top-level element": _raw([fc.VERSION, fc.KIND_TICK, fc.SCHEMA, _tick_body(), 0]),
    "map, not array": _raw({"v": 1}),
    "body without a required field": _raw([fc.VERSION, fc.KIND_TICK, fc.SCHEMA, _tick_body()[:4]]),
    "body with a field too many": _raw([fc.VERSION, fc.KIND_TICK, fc.SCHEMA, [*_tick_body(), []]]),
    "robot id as bool": _mut(0, True),
    "robot id out of range": _mut(0, 70000),
    "robot id negative": _mut(0, -1),
    "negative tick": _mut(1, -1),
    "tick as float": _mut(1, 10.0),
    "time is nan": _mut(2, float("nan")),
    "time is inf": _mut(2, float("inf")),
    "time as str": _mut(2, "0.1"),
    "negative dt": _mut(3, -0.1),
    "v_sense inf": _mut(4, [float("inf"), 0.0]),
    "v_sense nan": _mut(4, [0.0, float("nan")]),
    "v_sense 3 components": _mut(4, [0.0, 0.0, 0.0]),
    "unknown object kind": _mut(5, [[7, 2, [0.3, 0.1]]]),
    "sighting id out of range": _mut(5, [[0, 70000, [0.3, 0.1]]]),
    "payload as str": _mut(6, [[1, 3, "ab"]]),
    "packet dst out of range": _mut(6, [[1, 70000, b""]]),
    "ext type": _mut(6, msgpack.ExtType(5, b"x")),
    "sightings not a list": _mut(5, 3),
    "too many sightings": _mut(5, [[0, 2, [0.3, 0.1]]] * (fc.MAX_ITEMS + 1)),
    "contact nan": _mut(7, [float("nan"), 0.0]),
    "contact 1 component": _mut(7, [1.0]),
}


def test_trailing_fields_with_defaults_may_be_left_out():
    """msgspec's array_like rule, kept on purpose (docs/decisions.md): an array that stops before
    fields with defaults gives those defaults, exactly what the sender's constructor gives."""
    short = _raw([fc.VERSION, fc.KIND_TICK, fc.SCHEMA, _tick_body()[:5]])
    assert fc.decode_tick(short) == TickFrame(3, 10, 10 / 60, 1 / 60, (0.1, -0.2))


def test_an_int_where_a_float_is_declared_becomes_that_float():
    """Converted, deliberately (docs/decisions.md): encoders without a float/int distinction
    send 1.0 as 1. The result is a Python float of the same value, so the firmware sees
    exactly what it would have seen had 1.0 been sent."""
    f = fc.decode_tick(_mut(2, 1))
    assert f.t == 1.0 and type(f.t) is float
    assert fc.decode_tick(_mut(4, [0, -2])).v_sense == (0.0, -2.0)
    assert type(fc.decode_tick(_mut(4, [0, -2])).v_sense[0]) is float
    with pytest.raises(fc.FrameError):
        fc.decode_tick(_mut(3, -1))  # converted, then out of range like any negative dt


@pytest.mark.parametrize("name", sorted(MALFORMED))
def test_malformed_tick_raises_protocol_error(name):
    with pytest.raises(ProtocolError):
        fc.decode_tick(MALFORMED[name])
    with pytest.raises(fc.FrameError):
        fc.decode_tick(MALFORMED[name])


def test_malformed_command_and_control():
    good = msgpack.unpackb(fc.encode_command(CMD, 0), use_list=True)
    bad_garbage = list(good)
    bad_garbage[4] = -1
    bad_cmd_vel = list(good)
    bad_cmd_vel[3] = list(bad_cmd_vel[3])
    bad_cmd_vel[3][2] = [float("nan"), 0.0]
    for data in (_raw(bad_garbage), _raw(bad_cmd_vel), fc.encode_tick(FRAME), b"\x90"):
        with pytest.raises(ProtocolError):
            fc.decode_command(data)
    for data in (_raw([fc.VERSION, fc.KIND_CONTROL, fc.SCHEMA, "explode", ""]), fc.encode_tick(FRAME)):
        with pytest.raises(ProtocolError):
            fc.decode_control(data)


@given(st.binary(max_size=400))
@settings(max_examples=500, deadline=None)
def test_random_bytes_raise_only_protocol_error(data):
    for decode in (fc.decode_tick, fc.decode_command, fc.decode_control, fc.decode_config):
        try:
            decode(data)
        except ProtocolError:
            pass


@given(frames, st.data())
@settings(max_examples=200, deadline=None)
def test_bit_flips_raise_only_protocol_error_or_decode(f, data):
    raw = bytearray(fc.encode_tick(f))
    i = data.draw(st.integers(0, len(raw) - 1))
    raw[i] ^= 1 << data.draw(st.integers(0, 7))
    try:
        fc.decode_tick(bytes(raw))
    except ProtocolError:
        pass


def test_encode_rejects_what_a_receiver_would_refuse():
    """Rule 3: a sender's bug fails at the sender, with the receiver's reason."""
    bad = {
        "non-finite v_sense": lambda: fc.encode_tick(TickFrame(3, 1, 0.0, 1 / 60, (float("nan"), 0.0))),
        "negative time": lambda: fc.encode_tick(TickFrame(3, 1, -1.0, 1 / 60, (0.0, 0.0))),
        "not a frame": lambda: fc.encode_tick(CMD),  # type: ignore[arg-type]
        "robot id out of range": lambda: fc.encode_command(Command(70000, 1, (0.0, 0.0))),
        "str velocity": lambda: fc.encode_command(Command(1, 1, ("fast", 0.0))),  # type: ignore[arg-type]
        "inf velocity": lambda: fc.encode_command(Command(1, 1, (math.inf, 0.0))),
        "packet dst out of range": lambda: fc.encode_command(Command(1, 1, (0.0, 0.0), (Packet(1, 70000, b""),))),
        "long state": lambda: fc.encode_command(
            msgspec.structs.replace(CMD, telemetry=msgspec.structs.replace(CMD.telemetry, state="x" * 300))),
        "negative garbage": lambda: fc.encode_command(CMD, -1),
        "bool garbage": lambda: fc.encode_command(CMD, True),
        "huge garbage": lambda: fc.encode_command(CMD, 2**70),
        "unknown control": lambda: fc.encode_control(fc.Control("explode")),
        "batch with a bad frame": lambda: fc.encode_tick_batch([FRAME, TickFrame(1, -1, 0.0, 0.0, (0.0, 0.0))]),
        "unencodable config value": lambda: fc.encode_config({"x": object()}),
        "config bytes": lambda: fc.encode_config({"x": b"raw"}),
        "config int keys": lambda: fc.encode_config({1: 2}),  # type: ignore[dict-item]
    }
    for name, call in bad.items():
        with pytest.raises(fc.FrameError):
            call()
            pytest.fail(name)


@given(st.lists(frames, max_size=5), st.lists(commands, max_size=5), st.integers(0, 100))
@settings(max_examples=100, deadline=None)
def test_batches_round_trip(fs, cs, garbage):
    assert fc.decode_tick_batch(fc.encode_tick_batch(fs)) == tuple(fs)
    back, g = fc.decode_command_batch(fc.encode_command_batch(cs, garbage))
    assert g == garbage and len(back) == len(cs) and all(_same(a, b) for a, b in zip(back, cs))


def test_malformed_batches():
    for data in (fc.encode_tick(FRAME), _raw([fc.VERSION, fc.KIND_TICK_BATCH, fc.SCHEMA, 3]),
                 _raw([fc.VERSION, fc.KIND_TICK_BATCH, fc.SCHEMA, [_tick_body()[:4]]]),
                 _raw([fc.VERSION, fc.KIND_TICK_BATCH, fc.SCHEMA, [_tick_body(), 3]])):
        with pytest.raises(ProtocolError):
            fc.decode_tick_batch(data)
    for data in (fc.encode_command(CMD), _raw([fc.VERSION, fc.KIND_COMMAND_BATCH, fc.SCHEMA, [], -1])):
        with pytest.raises(ProtocolError):
            fc.decode_command_batch(data)
