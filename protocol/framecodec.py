"""msgpack encoding of the tick frames for the Zenoh path (world <-> agent). Sans-IO.

Rule 1: exact round trip. ``decode_tick(encode_tick(f)) == f`` field for field: floats travel
as msgpack float64 (a numpy float32 is widened exactly on encode), ``bytes`` stay ``bytes``,
enums come back as their enum. So the firmware behind Zenoh sees exactly what the in-process
runner hands it, and lockstep over Zenoh is bit-identical to ``dsa sim``.

Rule 2: strict decoding. Anything that is not a well-formed message of this version and
schema raises :class:`FrameError` (a :class:`protocol.wire.ProtocolError`) and nothing else,
so a receiver counts and drops it. Checked: msgpack syntax, trailing bytes, version, message
kind, schema fingerprint, array lengths, exact element types (an int is not a float, a bool
is not an int), enum values, id ranges, finite numbers in frames and commanded velocity
(telemetry may carry inf/nan: it is only reported), size limits.

The codec is derived from the dataclasses of protocol/frames.py by their type hints, so a
field added there is carried without touching this file; the schema fingerprint (CRC-32 of
the field names and types) changes with it and a mismatched peer fails loudly.

Message layout (msgpack arrays, positional)::

    [VERSION, KIND_TICK,    SCHEMA, tickframe]
    [VERSION, KIND_COMMAND, SCHEMA, command, garbage]   garbage: malformed samples the
                                                        agent's node has dropped so far
    [VERSION, KIND_CONTROL, SCHEMA, kind, reason]
    [VERSION, KIND_CONFIG,  SCHEMA, {run config}]   what the world serves to joining agents
    [VERSION, KIND_TICK_BATCH,    SCHEMA, [tickframe, ...]]            the frames of one
    [VERSION, KIND_COMMAND_BATCH, SCHEMA, [command, ...], garbage]     batching agent host
    dataclass  = [field0, field1, ...] in declaration order
    Vec2       = [x, y]; tuple[X, ...] = [X, ...]; X | None = X or nil; IntEnum = int
"""

from __future__ import annotations

import dataclasses
import enum
import math
import numbers
import operator
import types
import typing
import zlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import msgpack

from protocol import frames
from protocol.frames import Command, TickFrame
from protocol.wire import MAX_ID, ProtocolError

VERSION = 1
KIND_TICK = 1
KIND_COMMAND = 2
KIND_CONTROL = 3
KIND_CONFIG = 4
KIND_TICK_BATCH = 5
KIND_COMMAND_BATCH = 6

MAX_MESSAGE_BYTES = 4 << 20
"""Largest message accepted [bytes]; a frame of 150 robots' packets is far below."""
MAX_ITEMS = 1 << 16
"""Longest array accepted (sightings, packets, carriers)."""
MAX_STR = 256
_I64 = 1 << 63

# Telemetry is only reported, never acted on: it may carry non-finite numbers.
_NONFINITE_OK = (frames.Telemetry, frames.CarrierEstimate)


class FrameError(ProtocolError):
    """Bytes that are not a valid frame, command or control message of this codec."""


CONTROL_END = "end"
"""The run is over: agents exit."""
CONTROL_KINDS = (CONTROL_END,)


@dataclass(frozen=True, slots=True)
class Control:
    """World to every agent of the swarm."""

    kind: str
    """One of CONTROL_KINDS."""
    reason: str = ""


# --- the codec, built from type hints --------------------------------------------------

Enc = Callable[[Any], Any]
Dec = Callable[[Any], Any]


def _float_codec(finite: bool, where: str) -> tuple[Enc, Dec]:
    def enc(x: Any) -> float:
        if isinstance(x, bool) or not isinstance(x, numbers.Real):
            raise FrameError(f"{where}: expected a number, got {type(x).__name__}")
        v = float(x)
        if finite and not math.isfinite(v):
            raise FrameError(f"{where}: non-finite {v}")
        return v

    def dec(v: Any) -> float:
        if type(v) is not float:
            raise FrameError(f"{where}: expected a float, got {type(v).__name__}")
        if finite and not math.isfinite(v):
            raise FrameError(f"{where}: non-finite {v}")
        return v

    return enc, dec


def _int_codec(where: str) -> tuple[Enc, Dec]:
    def enc(x: Any) -> int:
        if isinstance(x, bool):
            raise FrameError(f"{where}: expected an int, got bool")
        try:
            v = operator.index(x)
        except TypeError:
            raise FrameError(f"{where}: expected an int, got {type(x).__name__}") from None
        if not -_I64 <= v < _I64:
            raise FrameError(f"{where}: {v} out of int64 range")
        return v

    def dec(v: Any) -> int:
        if type(v) is not int:
            raise FrameError(f"{where}: expected an int, got {type(v).__name__}")
        return v

    return enc, dec


def _bool_codec(where: str) -> tuple[Enc, Dec]:
    def enc(x: Any) -> bool:
        if x is True or x is False:
            return x
        if type(x).__name__ in ("bool_", "bool") and type(x).__module__ == "numpy":
            return bool(x)  # numpy.bool_ (named numpy.bool in numpy 2), without importing numpy
        raise FrameError(f"{where}: expected a bool, got {type(x).__name__}")

    def dec(v: Any) -> bool:
        if type(v) is not bool:
            raise FrameError(f"{where}: expected a bool, got {type(v).__name__}")
        return v

    return enc, dec


def _str_codec(where: str) -> tuple[Enc, Dec]:
    def enc(x: Any) -> str:
        if not isinstance(x, str):
            raise FrameError(f"{where}: expected a str, got {type(x).__name__}")
        if len(x) > MAX_STR:
            raise FrameError(f"{where}: string longer than {MAX_STR}")
        return x

    def dec(v: Any) -> str:
        if type(v) is not str:
            raise FrameError(f"{where}: expected a str, got {type(v).__name__}")
        if len(v) > MAX_STR:
            raise FrameError(f"{where}: string longer than {MAX_STR}")
        return v

    return enc, dec


def _bytes_codec(where: str) -> tuple[Enc, Dec]:
    def enc(x: Any) -> bytes:
        if not isinstance(x, (bytes, bytearray, memoryview)):
            raise FrameError(f"{where}: expected bytes, got {type(x).__name__}")
        return bytes(x)

    def dec(v: Any) -> bytes:
        if type(v) is not bytes:
            raise FrameError(f"{where}: expected bytes, got {type(v).__name__}")
        return v

    return enc, dec


def _enum_codec(cls: type[enum.IntEnum], where: str) -> tuple[Enc, Dec]:
    def enc(x: Any) -> int:
        try:
            return int(cls(x))
        except (ValueError, TypeError):
            raise FrameError(f"{where}: {x!r} is not a {cls.__name__}") from None

    def dec(v: Any) -> enum.IntEnum:
        if type(v) is not int:
            raise FrameError(f"{where}: expected a {cls.__name__} int, got {type(v).__name__}")
        try:
            return cls(v)
        except ValueError:
            raise FrameError(f"{where}: {v} is not a {cls.__name__}") from None

    return enc, dec


def _seq(x: Any, where: str) -> tuple | list:
    if not isinstance(x, (tuple, list)):
        raise FrameError(f"{where}: expected an array, got {type(x).__name__}")
    return x


def _fixed_tuple_codec(parts: list[tuple[Enc, Dec]], where: str) -> tuple[Enc, Dec]:
    n = len(parts)
    encs = [p[0] for p in parts]
    decs = [p[1] for p in parts]

    def enc(x: Any) -> list:
        x = _seq(x, where)
        if len(x) != n:
            raise FrameError(f"{where}: expected {n} elements, got {len(x)}")
        return [e(v) for e, v in zip(encs, x)]

    def dec(v: Any) -> tuple:
        v = _seq(v, where)
        if len(v) != n:
            raise FrameError(f"{where}: expected {n} elements, got {len(v)}")
        return tuple(d(a) for d, a in zip(decs, v))

    return enc, dec


def _var_tuple_codec(item: tuple[Enc, Dec], where: str) -> tuple[Enc, Dec]:
    ienc, idec = item

    def enc(x: Any) -> list:
        x = _seq(x, where)
        if len(x) > MAX_ITEMS:
            raise FrameError(f"{where}: more than {MAX_ITEMS} elements")
        return [ienc(v) for v in x]

    def dec(v: Any) -> tuple:
        v = _seq(v, where)
        if len(v) > MAX_ITEMS:
            raise FrameError(f"{where}: more than {MAX_ITEMS} elements")
        return tuple(idec(a) for a in v)

    return enc, dec


def _optional_codec(inner: tuple[Enc, Dec]) -> tuple[Enc, Dec]:
    ienc, idec = inner
    return (lambda x: None if x is None else ienc(x)), (lambda v: None if v is None else idec(v))


_CACHE: dict[type, tuple[Enc, Dec, str]] = {}


def _codec_for(tp: Any, where: str, finite: bool) -> tuple[Enc, Dec, str]:
    """(encode, decode, schema text) for one type hint."""
    if dataclasses.is_dataclass(tp) and isinstance(tp, type):
        return _dataclass_codec(tp)
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (types.UnionType, typing.Union):
        rest = [a for a in args if a is not type(None)]
        if len(rest) != 1 or len(args) != 2:
            raise TypeError(f"{where}: only `X | None` unions are supported, not {tp}")
        e, d, s = _codec_for(rest[0], where, finite)
        oe, od = _optional_codec((e, d))
        return oe, od, f"?{s}"
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            e, d, s = _codec_for(args[0], where, finite)
            ve, vd = _var_tuple_codec((e, d), where)
            return ve, vd, f"[{s}...]"
        parts = [_codec_for(a, where, finite) for a in args]
        fe, fd = _fixed_tuple_codec([(p[0], p[1]) for p in parts], where)
        return fe, fd, "(" + ",".join(p[2] for p in parts) + ")"
    if isinstance(tp, type) and issubclass(tp, enum.IntEnum):
        e, d = _enum_codec(tp, where)
        return e, d, f"enum:{tp.__name__}:" + ",".join(f"{m.name}={m.value}" for m in tp)
    if tp is bool:
        return (*_bool_codec(where), "b")
    if tp is int:
        return (*_int_codec(where), "i")
    if tp is float:
        return (*_float_codec(finite, where), "f" if finite else "F")
    if tp is str:
        return (*_str_codec(where), "s")
    if tp is bytes:
        return (*_bytes_codec(where), "y")
    raise TypeError(f"{where}: no msgpack codec for type {tp!r}")


def _dataclass_codec(cls: type) -> tuple[Enc, Dec, str]:
    if cls in _CACHE:
        return _CACHE[cls]
    hints = typing.get_type_hints(cls)
    finite = cls not in _NONFINITE_OK
    fields = dataclasses.fields(cls)
    parts = [_codec_for(hints[f.name], f"{cls.__name__}.{f.name}", finite) for f in fields]
    encs = [p[0] for p in parts]
    decs = [p[1] for p in parts]
    names = [f.name for f in fields]
    n = len(fields)
    cname = cls.__name__

    def enc(x: Any) -> list:
        if not isinstance(x, cls):
            raise FrameError(f"expected a {cname}, got {type(x).__name__}")
        return [e(getattr(x, name)) for e, name in zip(encs, names)]

    def dec(v: Any) -> Any:
        if not isinstance(v, (tuple, list)) or len(v) != n:
            raise FrameError(f"{cname}: expected an array of {n} fields")
        return cls(*[d(a) for d, a in zip(decs, v)])

    schema = cname + "{" + ",".join(f"{nm}:{p[2]}" for nm, p in zip(names, parts)) + "}"
    _CACHE[cls] = (enc, dec, schema)
    return _CACHE[cls]


_enc_tick, _dec_tick, _schema_tick = _dataclass_codec(TickFrame)
_enc_cmd, _dec_cmd, _schema_cmd = _dataclass_codec(Command)

SCHEMA_TEXT = f"v{VERSION};{_schema_tick};{_schema_cmd}"
SCHEMA = zlib.crc32(SCHEMA_TEXT.encode())
"""Fingerprint of the frame dataclasses: peers built from different frames.py disagree."""


# --- semantic checks beyond types --------------------------------------------------------


def _check_id(v: int, what: str) -> None:
    if not 0 <= v <= MAX_ID:
        raise FrameError(f"{what} {v} out of range 0..{MAX_ID}")


def _check_packets(pkts: tuple[frames.Packet, ...], what: str) -> None:
    for p in pkts:
        _check_id(p.src, f"{what} packet src")
        _check_id(p.dst, f"{what} packet dst")


def _check_tick(f: TickFrame) -> None:
    _check_id(f.robot_id, "robot id")
    if f.tick < 0:
        raise FrameError(f"tick {f.tick} < 0")
    if f.t < 0 or f.dt < 0:
        raise FrameError(f"negative time t={f.t} dt={f.dt}")
    for s in f.sightings:
        _check_id(s.id, "sighting id")
    _check_packets(f.rx, "rx")


def _check_cmd(c: Command) -> None:
    _check_id(c.robot_id, "robot id")
    if c.tick < 0:
        raise FrameError(f"tick {c.tick} < 0")
    _check_packets(c.tx, "tx")


# --- public API ---------------------------------------------------------------------------


def _pack(obj: list) -> bytes:
    return msgpack.packb(obj, use_bin_type=True, use_single_float=False, strict_types=False)


def _unpack(data: Any, kind: int, n: int, max_map_len: int = 0) -> tuple:
    """Unpack a top-level message and check its header; return the whole array."""
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise FrameError(f"payload must be bytes, not {type(data).__name__}")
    if len(data) > MAX_MESSAGE_BYTES:
        raise FrameError(f"message of {len(data)} bytes exceeds {MAX_MESSAGE_BYTES}")
    try:
        msg = msgpack.unpackb(
            data, raw=False, use_list=False, strict_map_key=True, max_bin_len=MAX_MESSAGE_BYTES,
            max_str_len=MAX_STR, max_array_len=MAX_ITEMS, max_map_len=max_map_len, max_ext_len=0,
        )
    except Exception as exc:  # untrusted bytes: any unpacker failure is a malformed message
        raise FrameError(f"not msgpack: {type(exc).__name__}: {exc}"[:200]) from None
    if type(msg) is not tuple or len(msg) < 3:
        raise FrameError("not a framecodec message (expected [version, kind, schema, ...])")
    if msg[0] != VERSION or type(msg[0]) is not int:
        raise FrameError(f"unsupported framecodec version {msg[0]!r} (this is {VERSION})")
    if msg[1] != kind or type(msg[1]) is not int:
        raise FrameError(f"message kind {msg[1]!r}, expected {kind}")
    if msg[2] != SCHEMA or type(msg[2]) is not int:
        raise FrameError(f"schema fingerprint {msg[2]!r} differs from ours ({SCHEMA}): "
                         "peer built from another protocol/frames.py")
    if len(msg) != n:
        raise FrameError(f"expected {n} top-level elements, got {len(msg)}")
    return msg


def encode_tick(frame: TickFrame) -> bytes:
    """Encode a TickFrame; raises FrameError if it cannot be represented."""
    body = _enc_tick(frame)
    _check_tick(frame)
    return _pack([VERSION, KIND_TICK, SCHEMA, body])


def decode_tick(data: bytes) -> TickFrame:
    """Decode a TickFrame; raises FrameError (only) on anything malformed."""
    msg = _unpack(data, KIND_TICK, 4)
    frame = _dec_tick(msg[3])
    _check_tick(frame)
    return frame


def encode_command(cmd: Command, garbage: int = 0) -> bytes:
    """Encode a Command, with the sending node's count of dropped malformed samples."""
    body = _enc_cmd(cmd)
    _check_cmd(cmd)
    if isinstance(garbage, bool) or not isinstance(garbage, int) or not 0 <= garbage < _I64:
        raise FrameError(f"garbage count {garbage!r} must be a non-negative int")
    return _pack([VERSION, KIND_COMMAND, SCHEMA, body, garbage])


def decode_command_report(data: bytes) -> tuple[Command, int]:
    """Decode a Command and the node's garbage count; raises FrameError on anything malformed."""
    msg = _unpack(data, KIND_COMMAND, 5)
    cmd = _dec_cmd(msg[3])
    _check_cmd(cmd)
    garbage = msg[4]
    if type(garbage) is not int or garbage < 0:
        raise FrameError(f"garbage count {garbage!r} must be a non-negative int")
    return cmd, garbage


def decode_command(data: bytes) -> Command:
    return decode_command_report(data)[0]


def encode_control(ctl: Control) -> bytes:
    if ctl.kind not in CONTROL_KINDS:
        raise FrameError(f"unknown control kind {ctl.kind!r}")
    reason = _str_codec("Control.reason")[0](ctl.reason)
    return _pack([VERSION, KIND_CONTROL, SCHEMA, ctl.kind, reason])


def decode_control(data: bytes) -> Control:
    msg = _unpack(data, KIND_CONTROL, 5)
    kind, reason = msg[3], msg[4]
    if type(kind) is not str or kind not in CONTROL_KINDS:
        raise FrameError(f"unknown control kind {kind!r}")
    if type(reason) is not str:
        raise FrameError("control reason must be a str")
    return Control(kind, reason)


_JSONABLE = (str, int, float, bool, type(None))


def _check_plain(v: Any, where: str, depth: int = 0) -> None:
    if depth > 8:
        raise FrameError(f"{where}: nested too deeply")
    if isinstance(v, _JSONABLE):
        return
    if isinstance(v, (list, tuple)):
        for i, a in enumerate(v):
            _check_plain(a, f"{where}[{i}]", depth + 1)
        return
    if isinstance(v, dict):
        for k, a in v.items():
            if type(k) is not str:
                raise FrameError(f"{where}: map key {k!r} is not a str")
            _check_plain(a, f"{where}.{k}", depth + 1)
        return
    raise FrameError(f"{where}: {type(v).__name__} is not a plain value")


def encode_config(config: dict[str, Any]) -> bytes:
    """Encode a run config (plain str-keyed maps, arrays, str, int, float, bool, None)."""
    if not isinstance(config, dict):
        raise FrameError("config must be a dict")
    _check_plain(config, "config")
    return _pack([VERSION, KIND_CONFIG, SCHEMA, config])


def decode_config(data: bytes) -> dict[str, Any]:
    """Decode a run config; arrays come back as tuples. Raises FrameError if malformed."""
    msg = _unpack(data, KIND_CONFIG, 4, max_map_len=1024)
    if type(msg[3]) is not dict:
        raise FrameError("config must be a map")
    _check_plain(msg[3], "config")
    return msg[3]


# --- batches: the frames and commands of all robots of one batching agent host -------------


def encode_tick_batch(frames_: list[TickFrame] | tuple[TickFrame, ...]) -> bytes:
    if len(frames_) > MAX_ITEMS:
        raise FrameError(f"more than {MAX_ITEMS} frames in a batch")
    bodies = []
    for f in frames_:
        bodies.append(_enc_tick(f))
        _check_tick(f)
    return _pack([VERSION, KIND_TICK_BATCH, SCHEMA, bodies])


def decode_tick_batch(data: bytes) -> tuple[TickFrame, ...]:
    msg = _unpack(data, KIND_TICK_BATCH, 4)
    if type(msg[3]) is not tuple:
        raise FrameError("tick batch: expected an array of frames")
    out = tuple(_dec_tick(b) for b in msg[3])
    for f in out:
        _check_tick(f)
    return out


def encode_command_batch(cmds: list[Command] | tuple[Command, ...], garbage: int = 0) -> bytes:
    if len(cmds) > MAX_ITEMS:
        raise FrameError(f"more than {MAX_ITEMS} commands in a batch")
    bodies = []
    for c in cmds:
        bodies.append(_enc_cmd(c))
        _check_cmd(c)
    if isinstance(garbage, bool) or not isinstance(garbage, int) or not 0 <= garbage < _I64:
        raise FrameError(f"garbage count {garbage!r} must be a non-negative int")
    return _pack([VERSION, KIND_COMMAND_BATCH, SCHEMA, bodies, garbage])


def decode_command_batch(data: bytes) -> tuple[tuple[Command, ...], int]:
    msg = _unpack(data, KIND_COMMAND_BATCH, 5)
    if type(msg[3]) is not tuple:
        raise FrameError("command batch: expected an array of commands")
    cmds = tuple(_dec_cmd(b) for b in msg[3])
    for c in cmds:
        _check_cmd(c)
    garbage = msg[4]
    if type(garbage) is not int or garbage < 0:
        raise FrameError(f"garbage count {garbage!r} must be a non-negative int")
    return cmds, garbage
