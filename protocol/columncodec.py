"""A batching agent host's tick as columns on the wire (FrameBatch, CommandBatch). Sans-IO.

protocol/framecodec.py carries a host's frames and commands as msgpack arrays of frames,
which the world builds and the host reads back one object at a time. These two messages
carry the same batches as protocol/batches.py holds them: each array as one msgpack bin of
little-endian numbers, the packets as columns too, and the rare ragged parts (contacts,
carrier tables, suspicion) as msgpack arrays of (row, value) pairs typed like the frames'
own fields (docs/decisions.md#d104).

    [VERSION, KIND_FRAME_COLUMNS, SCHEMA, tick, t, dt, ids u2, v_sense f8 (n, 2),
     robot_start u4 (n+1), robot_id u2, robot_rel f8 (k, 2), carrier_start, carrier_id,
     carrier_rel, packets, [[row, [x, y]], ...]]
    [VERSION, KIND_COMMAND_COLUMNS, SCHEMA, tick, ids u2, cmd_vel f8 (n, 2),
     packets, telemetry rows u4, p_robot f8 (r, 2), sigma f8,
     converged u1, n_met i8, t_met_half f8 (NaN = None), flops i8, damping_ops i8,
     n_variables i8, n_factors i8, [state, ...], protocol_errors i8,
     [[row, [carrier estimate, ...]], ...], [[row, [[id, score], ...]], ...], garbage]

    packets = [row u4 (m), src u2 (m), dst u2 (m), size u4 (m), payloads]

A tick's radio packets travel as a PacketBatch's columns (protocol/packet_batch.py): packet k
is row row[k]'s, its payload the next size[k] bytes of `payloads` from a 4-byte boundary
(zero bytes pad each to it), so the receiver reads them where they lie and nobody makes a
Packet object per packet (docs/decisions.md#d112).

Rules (those of protocol/framecodec.py, for columns):
1. Exact round trip: a decoded batch holds the same numbers as the one encoded, so its
   frames and commands are those `FrameBatch.frames()` / `CommandBatch.commands()` give
   (tests/test_columncodec.py checks them against framecodec's object form).
2. Strict decoding, by array operations: the envelope, the msgpack types and the ragged
   parts by msgspec in C, then the arrays: lengths that agree, ids ascending and each once,
   CSR offsets from 0, non-decreasing, to the end, rows in range and ascending, finite
   velocities and positions, flags 0 or 1, at most MAX_ITEMS of anything per robot, packet
   rows non-decreasing and payload sizes that fill `payloads` exactly. Anything else raises
   FrameError (a ProtocolError) and nothing else.
3. Encoders check what they produce by decoding it (a sender's bug fails at the sender).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Annotated, Any

import msgspec
import numpy as np
from msgspec import Meta

from dsa.protocol.batches import CommandBatch, FrameBatch, TelemetryBatch
from dsa.protocol.framecodec import MAX_MESSAGE_BYTES, SCHEMA, VERSION, FrameError, _Envelope
from dsa.protocol.frames import MAX_ID, MAX_ITEMS, CarrierEstimate, Count, Finite, Id, Packet, Text, Time, Vec2
from dsa.protocol.packet_batch import PacketBatch

KIND_FRAME_COLUMNS = 9
KIND_COMMAND_COLUMNS = 10
"""Kinds 7 and 8 were these messages with their packets as (row, [packet, ...]) pairs: a peer
of that layout and one of this read each other's batches as garbage, counted (rule 2)."""

_Row = Annotated[int, Meta(ge=0, lt=MAX_ITEMS)]
_PacketColumns = tuple[bytes, bytes, bytes, bytes, bytes]
"""(row u4, src u2, dst u2, size u4, payloads): a PacketBatch on the wire."""
_Many = Meta(max_length=MAX_ITEMS)


class _FrameColumns(_Envelope, frozen=True):
    kind: Annotated[int, Meta(ge=KIND_FRAME_COLUMNS, le=KIND_FRAME_COLUMNS)]
    tick: Count
    t: Time
    dt: Time
    ids: bytes
    v_sense: bytes
    robot_start: bytes
    robot_id: bytes
    robot_rel: bytes
    carrier_start: bytes
    carrier_id: bytes
    carrier_rel: bytes
    rx: _PacketColumns
    contact: Annotated[tuple[tuple[_Row, Vec2], ...], _Many]


class _CommandColumns(_Envelope, frozen=True):
    kind: Annotated[int, Meta(ge=KIND_COMMAND_COLUMNS, le=KIND_COMMAND_COLUMNS)]
    tick: Count
    ids: bytes
    cmd_vel: bytes
    tx: _PacketColumns
    tel_rows: bytes
    p_robot: bytes
    sigma: bytes
    converged: bytes
    n_met: bytes
    t_met_half: bytes
    flops: bytes
    damping_ops: bytes
    n_variables: bytes
    n_factors: bytes
    state: Annotated[tuple[Text, ...], _Many]
    protocol_errors: bytes
    carriers: Annotated[tuple[tuple[_Row, Annotated[tuple[CarrierEstimate, ...], _Many]], ...], _Many]
    suspicion: Annotated[tuple[tuple[_Row, Annotated[tuple[tuple[Id, Finite], ...], _Many]], ...], _Many]
    garbage: Count


_ENCODE = msgspec.msgpack.Encoder().encode
_DECODE_FRAMES = msgspec.msgpack.Decoder(_FrameColumns).decode
_DECODE_COMMANDS = msgspec.msgpack.Decoder(_CommandColumns).decode
_U2, _U4, _I8, _F8, _U1 = "<u2", "<u4", "<i8", "<f8", "u1"


def _bin(a: np.ndarray, dtype: str) -> bytes:
    return np.ascontiguousarray(a, dtype=dtype).tobytes()


def _ids_bin(ids: np.ndarray) -> bytes:
    if len(ids) and (ids.min() < 0 or ids.max() > 0xFFFF):
        raise FrameError("cannot encode a batch: a robot id out of 0..65535")
    return _bin(ids, _U2)


def _arr(data: bytes, dtype: str, what: str, count: int | None = None, width: int = 1) -> np.ndarray:
    """The array a bin holds (a copy, in native order), of `count` rows of `width` if given."""
    size = np.dtype(dtype).itemsize * width
    if len(data) % size or (count is not None and len(data) != size * count):
        rows = "whole rows" if count is None else f"{count} rows"
        raise FrameError(f"column {what}: {len(data)} bytes do not make {rows} of {size} bytes")
    a = np.frombuffer(data, dtype=dtype).astype(dtype[-2:] if dtype[0] == "<" else dtype)
    return a.reshape(-1, width) if width > 1 else a


def _ascending(a: np.ndarray, what: str) -> None:
    if len(a) > 1 and not (a[1:] > a[:-1]).all():
        raise FrameError(f"{what} must be ascending, each once")


def _finite(a: np.ndarray, what: str) -> None:
    if not np.isfinite(a).all():
        raise FrameError(f"column {what}: a non-finite number")


def _csr(start_b: bytes, id_b: bytes, rel_b: bytes, n: int, what: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    start = _arr(start_b, _U4, f"{what}_start", n + 1).astype(np.int64)
    ids = _arr(id_b, _U2, f"{what}_id").astype(np.int64)
    rel = _arr(rel_b, _F8, f"{what}_rel", len(ids), 2)
    steps = np.diff(start)
    if start[0] != 0 or start[-1] != len(ids) or (steps < 0).any() or (steps > MAX_ITEMS).any():
        raise FrameError(f"column {what}_start: offsets that do not cover the {len(ids)} sightings in order")
    _finite(rel, f"{what}_rel")
    return start, ids, rel


def _packets_bin(packets: Mapping[int, Sequence[Packet]]) -> list[bytes]:
    """A by-row Mapping of packets as the wire's packet columns: in row order, each payload
    from a 4-byte boundary of one bin, zero-padded to it."""
    pb = PacketBatch.of(packets)
    for name, a in (("src", pb.src), ("dst", pb.dst)):
        if len(a) and (a.min() < 0 or a.max() > MAX_ID):
            raise FrameError(f"cannot encode a batch: a packet's {name} out of 0..{MAX_ID}")
    size = pb.size
    padded = (size + 3) & ~3
    end = np.cumsum(padded)
    total = int(end[-1]) if len(end) else 0
    start = end - padded
    if (pb.off == start).all() and len(pb.data) == total:
        data = pb.data  # laid out as the wire's already (PacketBatch.of, join, the kernels' buffers)
    else:  # a take's or select's packets: gathered, in order, with zero padding
        src = np.frombuffer(pb.data, np.uint8)
        within = np.arange(total) - np.repeat(start, padded)
        at = np.repeat(pb.off, padded) + within
        real = within < np.repeat(size, padded)
        out = np.zeros(total, np.uint8)
        out[real] = src[at[real]]
        data = out.tobytes()
    return [_bin(pb.row, _U4), _bin(pb.src, _U2), _bin(pb.dst, _U2), _bin(size, _U4), data]


def _packets(cols: _PacketColumns, n: int, what: str) -> PacketBatch:
    """The PacketBatch of a batch of n rows from its packet columns (rule 2)."""
    row_b, src_b, dst_b, size_b, data = cols
    row = _arr(row_b, _U4, f"{what} rows").astype(np.int64)
    m = len(row)
    src = _arr(src_b, _U2, f"{what} src", m).astype(np.int64)
    dst = _arr(dst_b, _U2, f"{what} dst", m).astype(np.int64)
    size = _arr(size_b, _U4, f"{what} sizes", m).astype(np.int64)
    if m and ((row[1:] < row[:-1]).any() or row[-1] >= n):
        raise FrameError(f"{what}: packet rows must be non-decreasing, below {n}")
    if m and np.bincount(row).max() > MAX_ITEMS:
        raise FrameError(f"{what}: more than {MAX_ITEMS} packets in a row")
    padded = (size + 3) & ~3
    end = np.cumsum(padded)
    if (int(end[-1]) if m else 0) != len(data):
        raise FrameError(f"{what}: {len(data)} payload bytes, where the sizes pad to {int(end[-1]) if m else 0}")
    return PacketBatch(row, src, dst, end - padded, size, data)


def _rows(pairs: tuple, n: int, what: str) -> dict:
    rows = [r for r, _ in pairs]
    if rows and (rows != sorted(set(rows)) or rows[-1] >= n):
        raise FrameError(f"{what}: rows must be ascending, each once, below {n}")
    return dict(pairs)


def _encoded(msg: list, what: str) -> bytes:
    try:
        return _ENCODE(msg)
    except (TypeError, ValueError, OverflowError) as exc:
        raise FrameError(f"cannot encode a {what}: {exc}"[:200]) from None


def _limit(data: object) -> bytes:
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise FrameError(f"payload must be bytes, not {type(data).__name__}")
    if len(data) > MAX_MESSAGE_BYTES:
        raise FrameError(f"message of {len(data)} bytes exceeds {MAX_MESSAGE_BYTES}")
    return bytes(data)


def kind_of(data: bytes) -> int | None:
    """The message kind from a message's first bytes, to tell the two forms of a host's
    batch apart before decoding one (None: not a framecodec or column message's start)."""
    if len(data) >= 3 and 0x90 <= data[0] <= 0x9F:  # fixarray: the object messages
        return data[2]
    if len(data) >= 5 and data[0] == 0xDC:  # array16: the column messages
        return data[4]
    return None


# --- frames ---------------------------------------------------------------------------------


def encode_frames(fb: FrameBatch) -> bytes:
    """A FrameBatch as one message; FrameError if it is not a valid one (rule 3)."""
    msg = [VERSION, KIND_FRAME_COLUMNS, SCHEMA, fb.tick, fb.t, fb.dt, _ids_bin(fb.ids), _bin(fb.v_sense, _F8),
           _bin(fb.robot_start, _U4), _ids_bin(fb.robot_id), _bin(fb.robot_rel, _F8),
           _bin(fb.carrier_start, _U4), _ids_bin(fb.carrier_id), _bin(fb.carrier_rel, _F8),
           _packets_bin(fb.rx), sorted(fb.contact.items())]
    data = _encoded(msg, "frame batch")
    decode_frames(data)
    return data


def _decoded(decode: Callable[[bytes], Any], data: bytes, what: str) -> Any:
    """msgspec's typed decode of one message, its errors as FrameError (rule 2)."""
    try:
        return decode(_limit(data))
    except (msgspec.DecodeError, RecursionError) as exc:
        raise FrameError(f"{what}: {exc}"[:200]) from None


def _ids_and_velocities(ids_bin: bytes, vel_bin: bytes, vel_name: str) -> tuple[np.ndarray, np.ndarray]:
    """The batch's robot ids (ascending) and their (n, 2) finite velocities, both messages' head."""
    ids = _arr(ids_bin, _U2, "ids").astype(np.int64)
    _ascending(ids, "robot ids")
    v = _arr(vel_bin, _F8, vel_name, len(ids), 2)
    _finite(v, vel_name)
    return ids, v


def decode_frames(data: bytes) -> FrameBatch:
    """The FrameBatch of one message; FrameError (only) on anything malformed (rule 2)."""
    m = _decoded(_DECODE_FRAMES, data, "frame columns")
    ids, v = _ids_and_velocities(m.ids, m.v_sense, "v_sense")
    n = len(ids)
    robots = _csr(m.robot_start, m.robot_id, m.robot_rel, n, "robot")
    carriers = _csr(m.carrier_start, m.carrier_id, m.carrier_rel, n, "carrier")
    return FrameBatch(m.tick, m.t, m.dt, ids, v, *robots, *carriers, _packets(m.rx, n, "rx"),
                      _rows(m.contact, n, "contact"))


# --- commands ---------------------------------------------------------------------------------

_NONE_I, _NONE_F = np.zeros(0, np.int64), np.zeros(0)
_NO_TELEMETRY = TelemetryBatch(_NONE_I, np.zeros((0, 2)), _NONE_F, np.zeros(0, bool), _NONE_I, _NONE_F, _NONE_I,
                               _NONE_I, _NONE_I, _NONE_I, (), _NONE_I)


def encode_commands(cb: CommandBatch, garbage: int = 0) -> bytes:
    """A CommandBatch, with the host's count of dropped malformed samples (rule 3)."""
    tb = cb.telemetry if cb.telemetry is not None else _NO_TELEMETRY
    msg = [VERSION, KIND_COMMAND_COLUMNS, SCHEMA, cb.tick, _ids_bin(cb.ids), _bin(cb.cmd_vel, _F8),
           _packets_bin(cb.tx), _bin(tb.rows, _U4), _bin(tb.p_robot, _F8), _bin(tb.sigma, _F8),
           _bin(tb.converged, _U1), _bin(tb.n_met, _I8), _bin(tb.t_met_half, _F8), _bin(tb.flops, _I8),
           _bin(tb.damping_ops, _I8), _bin(tb.n_variables, _I8), _bin(tb.n_factors, _I8), list(tb.state),
           _bin(tb.protocol_errors, _I8), sorted(tb.carriers.items()), sorted(tb.suspicion.items()), garbage]
    data = _encoded(msg, "command batch")
    decode_commands(data)
    return data


def decode_commands(data: bytes) -> tuple[CommandBatch, int]:
    """(the CommandBatch, the host's garbage count) of one message; FrameError (only) on
    anything malformed (rule 2)."""
    m = _decoded(_DECODE_COMMANDS, data, "command columns")
    ids, v = _ids_and_velocities(m.ids, m.cmd_vel, "cmd_vel")
    n = len(ids)
    rows = _arr(m.tel_rows, _U4, "telemetry rows").astype(np.int64)
    r = len(rows)
    _ascending(rows, "telemetry rows")
    if r and rows[-1] >= n:
        raise FrameError(f"telemetry rows must be below {n}")
    converged = _arr(m.converged, _U1, "converged", r)
    if (converged > 1).any():
        raise FrameError("column converged: a flag other than 0 or 1")
    if len(m.state) != r:
        raise FrameError(f"column state: {len(m.state)} states for {r} rows")
    tb = TelemetryBatch(
        rows, _arr(m.p_robot, _F8, "p_robot", r, 2), _arr(m.sigma, _F8, "sigma", r), converged.astype(bool),
        _arr(m.n_met, _I8, "n_met", r), _arr(m.t_met_half, _F8, "t_met_half", r), _arr(m.flops, _I8, "flops", r),
        _arr(m.damping_ops, _I8, "damping_ops", r), _arr(m.n_variables, _I8, "n_variables", r),
        _arr(m.n_factors, _I8, "n_factors", r), m.state, _arr(m.protocol_errors, _I8, "protocol_errors", r),
        _rows(m.carriers, n, "carriers"), _rows(m.suspicion, n, "suspicion"))
    reporting = set(rows.tolist())
    if not (set(tb.carriers) <= reporting and set(tb.suspicion) <= reporting):
        raise FrameError("carriers and suspicion belong to rows that report telemetry")
    return CommandBatch(m.tick, ids, v, _packets(m.tx, n, "tx"), tb if r else None), m.garbage
