"""msgpack encoding of the tick frames for the Zenoh path (world <-> agent), by msgspec. Sans-IO.

The frames are msgspec Structs (protocol/frames.py) and their annotations are the schema:
msgspec's typed decoders check every message in C against it. This module adds the
envelope (version, kind, schema fingerprint), the error type and the run config.

Rule 1: exact round trip. ``decode_tick(encode_tick(f)) == f`` field for field: floats travel
as msgpack float64 (a numpy float32 is widened exactly on encode), ``bytes`` stay ``bytes``,
enums come back as their enum. So the firmware behind Zenoh sees exactly what the in-process
runner hands it, and lockstep over Zenoh is bit-identical to ``dsa sim``.

Rule 2: strict decoding. Anything that is not a well-formed message of this version and
schema raises :class:`FrameError` (a :class:`protocol.wire.ProtocolError`) and nothing else,
so a receiver counts and drops it. Checked: msgpack syntax, trailing bytes, version, message
kind, schema fingerprint, array lengths (an array longer than its frame is refused; trailing
fields that have defaults may be left out and take them), element types (a bool is not an
int, a str is not bytes), enum values, id ranges, finite numbers in frames and commanded
velocity (telemetry may carry inf/nan: it is only reported), non-negative ticks and times,
size limits. An int where a float is declared is converted to that float, deliberately
(docs/decisions.md): msgpack encoders in languages without a float/int distinction send 1.0
as 1, and the value is the same number.

Rule 3: encoders check what they produce. Every ``encode_*`` decodes its own output through
the same checks, so a sender with a bug (a NaN velocity, an id out of range, a str where a
number belongs) fails at the sender with the message the receiver would have counted.

The schema fingerprint is the CRC-32 of the frames' layout (field names and types in order,
from msgspec's own type information, ``msgspec.inspect``), so a peer built from a different
protocol/frames.py fails loudly on its first message. It is the same text, hence the same
number, that peers of this version have always sent.

Message layout (msgpack arrays, positional)::

    [VERSION, KIND_TICK,    SCHEMA, tickframe]
    [VERSION, KIND_COMMAND, SCHEMA, command, garbage]   garbage: malformed samples the
                                                        agent's node has dropped so far
    [VERSION, KIND_CONTROL, SCHEMA, kind, reason]
    [VERSION, KIND_CONFIG,  SCHEMA, {run config}]   what the world serves to joining agents
    [VERSION, KIND_TICK_BATCH,    SCHEMA, [tickframe, ...]]            the frames of one
    [VERSION, KIND_COMMAND_BATCH, SCHEMA, [command, ...], garbage]     batching agent host
    frame  = [field0, field1, ...] in declaration order
    Vec2   = [x, y]; tuple[X, ...] = [X, ...]; X | None = X or nil; IntEnum = int
"""

from __future__ import annotations

import typing
import zlib
from typing import Annotated, Any, Literal

import msgspec
from msgspec import Meta, Struct

from dsa.protocol.frames import MAX_ITEMS, MAX_STR, Command, Count, Text, TickFrame
from dsa.protocol.wire import ProtocolError

__all__ = [
    "CONTROL_END", "CONTROL_KINDS", "KIND_COMMAND", "KIND_COMMAND_BATCH", "KIND_CONFIG", "KIND_CONTROL",
    "KIND_TICK", "KIND_TICK_BATCH", "MAX_CONFIG_BYTES", "MAX_ITEMS", "MAX_MESSAGE_BYTES", "MAX_STR", "SCHEMA",
    "SCHEMA_TEXT", "VERSION", "Control", "FrameError", "decode_command", "decode_command_batch",
    "decode_command_report", "decode_config", "decode_control", "decode_tick", "decode_tick_batch",
    "encode_command", "encode_command_batch", "encode_config", "encode_control", "encode_tick",
    "encode_tick_batch",
]

VERSION = 1
KIND_TICK = 1
KIND_COMMAND = 2
KIND_CONTROL = 3
KIND_CONFIG = 4
KIND_TICK_BATCH = 5
KIND_COMMAND_BATCH = 6
_KIND_NAMES = {KIND_TICK: "tick frame", KIND_COMMAND: "command", KIND_CONTROL: "control message",
               KIND_CONFIG: "run config", KIND_TICK_BATCH: "tick batch", KIND_COMMAND_BATCH: "command batch"}

MAX_MESSAGE_BYTES = 4 << 20
"""Largest message accepted [bytes]; a frame of 150 robots' packets is far below."""
MAX_CONFIG_BYTES = 1 << 16
"""Largest run config accepted [bytes] (a config is about 2 kB)."""
_CONFIG_DEPTH = 8


class FrameError(ProtocolError):
    """Bytes that are not a valid frame, command or control message of this codec."""


ControlKind = Literal["end"]
CONTROL_END = "end"
"""The run is over: agents exit."""
CONTROL_KINDS: tuple[str, ...] = typing.get_args(ControlKind)


class Control(Struct, frozen=True, gc=False):
    """World to every agent of the swarm."""

    kind: str
    """One of CONTROL_KINDS."""
    reason: str = ""


# --- the schema fingerprint, from msgspec's type information -------------------------------


_ENUM_TYPES = tuple(getattr(msgspec.inspect, n) for n in ("EnumType", "IntEnumType") if hasattr(msgspec.inspect, n))


def _schema(t: msgspec.inspect.Type) -> str:
    """One type's text in the fingerprint: Name{field:type,...}, (x,y), [x...], ?x, enum:..., and
    one letter for a scalar (f: a finite float, F: any float)."""
    mi = msgspec.inspect
    if isinstance(t, mi.StructType):
        return t.cls.__name__ + "{" + ",".join(f"{f.name}:{_schema(f.type)}" for f in t.fields) + "}"
    if isinstance(t, mi.UnionType):
        rest = [a for a in t.types if not isinstance(a, mi.NoneType)]
        if len(rest) != 1 or len(t.types) != 2:
            raise TypeError(f"only `X | None` unions are in the frames' schema, not {t}")
        return "?" + _schema(rest[0])
    if isinstance(t, mi.VarTupleType):
        return f"[{_schema(t.item_type)}...]"
    if isinstance(t, mi.TupleType):
        return "(" + ",".join(_schema(a) for a in t.item_types) + ")"
    if isinstance(t, _ENUM_TYPES):
        return f"enum:{t.cls.__name__}:" + ",".join(f"{m.name}={m.value}" for m in t.cls)
    if isinstance(t, mi.FloatType):
        return "f" if t.ge is not None and t.le is not None else "F"
    for cls, letter in ((mi.BoolType, "b"), (mi.IntType, "i"), (mi.StrType, "s"), (mi.BytesType, "y")):
        if isinstance(t, cls):
            return letter
    raise TypeError(f"no fingerprint text for {t}")


SCHEMA_TEXT = (f"v{VERSION};{_schema(msgspec.inspect.type_info(TickFrame))};"
               f"{_schema(msgspec.inspect.type_info(Command))}")
SCHEMA = zlib.crc32(SCHEMA_TEXT.encode())
"""Fingerprint of the frames: peers built from different frames.py disagree."""


# --- the envelopes: one Struct per message kind, checked whole by one decoder -------------


# Each envelope field that must hold one value is an int constrained to exactly that value
# (Meta(ge=v, le=v)), so the one decoder refuses any other version, schema or kind; written out
# as Annotated[...] so that type checkers read them as types.
_Version = Annotated[int, Meta(ge=VERSION, le=VERSION)]
_Schema = Annotated[int, Meta(ge=SCHEMA, le=SCHEMA)]
_Frames = Annotated[tuple[TickFrame, ...], Meta(max_length=MAX_ITEMS)]
_Commands = Annotated[tuple[Command, ...], Meta(max_length=MAX_ITEMS)]


class _Envelope(Struct, array_like=True, forbid_unknown_fields=True, frozen=True, gc=False):
    version: _Version
    kind: int
    schema: _Schema


class _TickMsg(_Envelope, frozen=True):
    kind: Annotated[int, Meta(ge=KIND_TICK, le=KIND_TICK)]
    frame: TickFrame


class _CommandMsg(_Envelope, frozen=True):
    kind: Annotated[int, Meta(ge=KIND_COMMAND, le=KIND_COMMAND)]
    command: Command
    garbage: Count


class _ControlMsg(_Envelope, frozen=True):
    kind: Annotated[int, Meta(ge=KIND_CONTROL, le=KIND_CONTROL)]
    control: ControlKind
    reason: Text


class _ConfigMsg(_Envelope, frozen=True):
    kind: Annotated[int, Meta(ge=KIND_CONFIG, le=KIND_CONFIG)]
    config: dict[str, Any]


class _TickBatchMsg(_Envelope, frozen=True):
    kind: Annotated[int, Meta(ge=KIND_TICK_BATCH, le=KIND_TICK_BATCH)]
    frames: _Frames


class _CommandBatchMsg(_Envelope, frozen=True):
    kind: Annotated[int, Meta(ge=KIND_COMMAND_BATCH, le=KIND_COMMAND_BATCH)]
    commands: _Commands
    garbage: Count


def _enc_hook(x: Any) -> Any:
    """NumPy scalars (a float32 estimate, a bool_ flag, an int64 count) as the Python number
    they equal; float() of a float32 is exact."""
    if type(x).__module__ == "numpy" and getattr(x, "ndim", None) == 0:
        return x.item()
    raise TypeError(f"a {type(x).__name__} is not a frame value")


_encode = msgspec.msgpack.Encoder(enc_hook=_enc_hook).encode
_DECODERS = {kind: msgspec.msgpack.Decoder(msg) for kind, msg in (
    (KIND_TICK, _TickMsg), (KIND_COMMAND, _CommandMsg), (KIND_CONTROL, _ControlMsg), (KIND_CONFIG, _ConfigMsg),
    (KIND_TICK_BATCH, _TickBatchMsg), (KIND_COMMAND_BATCH, _CommandBatchMsg))}


def _explain(data: bytes, kind: int, exc: Exception) -> FrameError:
    """The one-line reason a message was refused: a mismatched peer is named as such."""
    what = _KIND_NAMES[kind]
    try:
        msg = msgspec.msgpack.decode(data)
    except (msgspec.DecodeError, RecursionError):
        return FrameError(f"{what}: not msgpack: {exc}"[:200])
    if type(msg) is not list or len(msg) < 3:
        return FrameError(f"{what}: not a framecodec message (expected [version, kind, schema, ...])")
    version, got, schema = msg[:3]
    if type(version) is not int or version != VERSION:
        return FrameError(f"unsupported framecodec version {version!r} (this is {VERSION})")
    if type(got) is not int or got != kind:
        return FrameError(f"message kind {got!r} ({_KIND_NAMES.get(got, 'unknown')}), expected {kind} ({what})")
    if type(schema) is not int or schema != SCHEMA:
        return FrameError(f"schema fingerprint {schema!r} differs from ours ({SCHEMA}): "
                          "peer built from another protocol/frames.py")
    return FrameError(f"{what}: {exc}"[:200])


def _decode(data: Any, kind: int, limit: int = MAX_MESSAGE_BYTES) -> Any:
    """The envelope of one message of `kind`, checked whole; FrameError (only) if malformed."""
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise FrameError(f"payload must be bytes, not {type(data).__name__}")
    if len(data) > limit:
        raise FrameError(f"message of {len(data)} bytes exceeds {limit}")
    try:
        return _DECODERS[kind].decode(data)
    except (msgspec.DecodeError, RecursionError) as exc:
        raise _explain(bytes(data), kind, exc) from None


def _encode_checked(msg: list, kind: int) -> bytes:
    """Encode, and check the result as a receiver would (Rule 3)."""
    try:
        data = _encode(msg)
        _DECODERS[kind].decode(data)
    except (msgspec.DecodeError, TypeError, ValueError, OverflowError) as exc:
        raise FrameError(f"cannot encode a {_KIND_NAMES[kind]}: {exc}"[:200]) from None
    return data


# --- public API ---------------------------------------------------------------------------


def encode_tick(frame: TickFrame) -> bytes:
    """Encode a TickFrame; raises FrameError if it is not a valid one."""
    return _encode_checked([VERSION, KIND_TICK, SCHEMA, frame], KIND_TICK)


def decode_tick(data: bytes) -> TickFrame:
    """Decode a TickFrame; raises FrameError (only) on anything malformed."""
    return _decode(data, KIND_TICK).frame


def encode_command(cmd: Command, garbage: int = 0) -> bytes:
    """Encode a Command, with the sending node's count of dropped malformed samples."""
    return _encode_checked([VERSION, KIND_COMMAND, SCHEMA, cmd, garbage], KIND_COMMAND)


def decode_command_report(data: bytes) -> tuple[Command, int]:
    """Decode a Command and the node's garbage count; raises FrameError on anything malformed."""
    msg = _decode(data, KIND_COMMAND)
    return msg.command, msg.garbage


def decode_command(data: bytes) -> Command:
    return decode_command_report(data)[0]


def encode_control(ctl: Control) -> bytes:
    return _encode_checked([VERSION, KIND_CONTROL, SCHEMA, ctl.kind, ctl.reason], KIND_CONTROL)


def decode_control(data: bytes) -> Control:
    msg = _decode(data, KIND_CONTROL)
    return Control(msg.control, msg.reason)


# --- batches: the frames and commands of all robots of one batching agent host -------------


def encode_tick_batch(frames_: list[TickFrame] | tuple[TickFrame, ...]) -> bytes:
    return _encode_checked([VERSION, KIND_TICK_BATCH, SCHEMA, frames_], KIND_TICK_BATCH)


def decode_tick_batch(data: bytes) -> tuple[TickFrame, ...]:
    return _decode(data, KIND_TICK_BATCH).frames


def encode_command_batch(cmds: list[Command] | tuple[Command, ...], garbage: int = 0) -> bytes:
    return _encode_checked([VERSION, KIND_COMMAND_BATCH, SCHEMA, cmds, garbage], KIND_COMMAND_BATCH)


def decode_command_batch(data: bytes) -> tuple[tuple[Command, ...], int]:
    msg = _decode(data, KIND_COMMAND_BATCH)
    return msg.commands, msg.garbage


# --- the run config: plain values, no schema of its own here -------------------------------
#
# The config's fields belong to agent/ and world/ (FirmwareParams and the run settings), which
# protocol/ may not import, so it travels as plain data and its reader checks the fields.

_PLAIN = (str, int, float, bool, type(None))


def _plain(v: Any, where: str, depth: int = 0) -> Any:
    """`v` with every array as a tuple; FrameError for anything but plain str-keyed data."""
    if isinstance(v, _PLAIN):
        return v
    if depth >= _CONFIG_DEPTH:
        raise FrameError(f"{where}: nested too deeply")
    if isinstance(v, (list, tuple)):
        return tuple(_plain(a, f"{where}[{i}]", depth + 1) for i, a in enumerate(v))
    if isinstance(v, dict):
        out = {}
        for k, a in v.items():
            if type(k) is not str:
                raise FrameError(f"{where}: map key {k!r} is not a str")
            out[k] = _plain(a, f"{where}.{k}", depth + 1)
        return out
    raise FrameError(f"{where}: {type(v).__name__} is not a plain value")


def encode_config(config: dict[str, Any]) -> bytes:
    """Encode a run config (plain str-keyed maps, arrays, str, int, float, bool, None)."""
    if not isinstance(config, dict):
        raise FrameError("config must be a dict")
    _plain(config, "config")
    data = _encode_checked([VERSION, KIND_CONFIG, SCHEMA, config], KIND_CONFIG)
    if len(data) > MAX_CONFIG_BYTES:
        raise FrameError(f"config of {len(data)} bytes exceeds {MAX_CONFIG_BYTES}")
    return data


def decode_config(data: bytes) -> dict[str, Any]:
    """Decode a run config; arrays come back as tuples. Raises FrameError if malformed."""
    return _plain(_decode(data, KIND_CONFIG, MAX_CONFIG_BYTES).config, "config")
