"""The paper's naive wire protocol, byte for byte (docs/design.md section 4). Sans-IO.

Every message is a 12-byte little-endian header followed by fixed-size items:

    header  <B B H H H H H>  = type, version, src, dst, count_a, count_b, seq      (12 bytes)

    GBP_REQUEST         count_a timesteps, u32 each                         12 + 4k
    GBP_RESPONSE        count_a beliefs then count_b factor-to-variable     12 + 16m
                        messages, each item <I f f f>:
                        u32 timestep (bit 31 set = invalid, the variable is gone),
                        eta_x, eta_y, lam as float32
    KNOWLEDGE_REQUEST   count_a carriers' t_observed, f32 each (0 = never)  12 + 4n
    KNOWLEDGE_RESPONSE  count_a entries <I f f f f>: carrier id,            12 + 20n
                        t_observed, mean_x, mean_y, variance

The first two are exactly the paper's accounting (12-byte overhead, 4 bytes per
outward-facing factor, 16 bytes per returned belief or message). The knowledge messages of
DSA-KE are our own, sized the same naive way, and counted in their own bandwidth column.

Rule: decoding is strict. Wrong length, unknown type or version, counts that disagree with
the length, non-finite floats, lam <= 0 on a valid item, or non-zero numbers on an invalid
item all raise ProtocolError (and nothing else), so receivers count and drop the packet.
"""

from __future__ import annotations

import math
import struct
from enum import IntEnum

import msgspec

VERSION = 1
HEADER = struct.Struct("<BBHHHHH")
HEADER_SIZE = HEADER.size  # 12
TIMESTEP_SIZE = 4
ITEM_SIZE = 16
KNOWLEDGE_TIME_SIZE = 4
KNOWLEDGE_ENTRY_SIZE = 20
INVALID_FLAG = 0x8000_0000
MAX_TIMESTEP = INVALID_FLAG - 1
MAX_ID = 0xFFFF
MAX_COUNT = 0xFFFF

_ENTRY = struct.Struct("<Iffff")


class ProtocolError(ValueError):
    """A byte string is not a valid message of the naive wire protocol."""


class MessageType(IntEnum):
    GBP_REQUEST = 1
    GBP_RESPONSE = 2
    KNOWLEDGE_REQUEST = 3
    KNOWLEDGE_RESPONSE = 4


_TYPE_OF = {int(t): t for t in MessageType}
"""First byte -> type: a dict lookup, where MessageType(b) costs a microsecond a packet."""


class _Record(msgspec.Struct, frozen=True, gc=False):
    """Decoded messages are frozen msgspec Structs, like the frames (protocol/frames.py):
    one C call to build, immutable, compared field by field; they hold only numbers and
    tuples, so the cycle collector need not track them."""


class WireItem(_Record, frozen=True):
    """A Gaussian for one timestep's variable, in information form, or an invalid marker."""

    ts: int
    """Timestep of the variable this belief is of, or this message is for."""
    eta: tuple[float, float]
    """Information vector [1/m], float32 on the wire."""
    lam: float
    """Isotropic precision [1/m^2], > 0 when valid."""
    valid: bool = True
    """False: the variable no longer exists on the sender (eta and lam are then zero)."""

    @staticmethod
    def invalid(ts: int) -> WireItem:
        return WireItem(ts, (0.0, 0.0), 0.0, False)


class GbpRequest(_Record, frozen=True):
    """'Send me what I need for my outward factors that point at you' (paper, Methods)."""

    src: int
    dst: int
    seq: int
    timesteps: tuple[int, ...]
    """Timesteps of all the requester's outward factors that point at dst."""


class GbpResponse(_Record, frozen=True):
    """Beliefs asked for, then messages from the responder's outward factors to our variables."""

    src: int
    dst: int
    seq: int
    """Echoes the request's seq."""
    beliefs: tuple[WireItem, ...]
    messages: tuple[WireItem, ...]


class KnowledgeRequest(_Record, frozen=True):
    """DSA-KE: the requester's t_observed per carrier (index = carrier id, 0.0 = never)."""

    src: int
    dst: int
    seq: int
    t_observed: tuple[float, ...]


class KnowledgeEntry(_Record, frozen=True):
    """DSA-KE: one carrier observation, newer than the requester's."""

    carrier: int
    t_observed: float
    mean: tuple[float, float]
    """Carrier position [m; the sender's swarm frame]."""
    variance: float
    """Isotropic variance [m^2], > 0."""


class KnowledgeResponse(_Record, frozen=True):
    src: int
    dst: int
    seq: int
    entries: tuple[KnowledgeEntry, ...]


Message = GbpRequest | GbpResponse | KnowledgeRequest | KnowledgeResponse


# --- sizes ------------------------------------------------------------------------------


def request_size(n_timesteps: int) -> int:
    return HEADER_SIZE + TIMESTEP_SIZE * n_timesteps


def response_size(n_items: int) -> int:
    return HEADER_SIZE + ITEM_SIZE * n_items


# --- encoding ---------------------------------------------------------------------------


def check_header(src: int, dst: int, seq: int, *counts: int) -> None:
    """Raise ProtocolError unless the ids, the sequence number and the counts fit the header."""
    if 0 <= src <= MAX_ID and 0 <= dst <= MAX_ID and 0 <= seq <= MAX_COUNT and \
            (not counts or max(counts) <= MAX_COUNT):
        return  # the common case, in one expression
    for name, v, hi in (("src", src, MAX_ID), ("dst", dst, MAX_ID), ("seq", seq, MAX_COUNT)):
        if not 0 <= v <= hi:
            raise ProtocolError(f"{name}={v} does not fit the u16 header field")
    for c in counts:
        if c > MAX_COUNT:
            raise ProtocolError(f"{c} items do not fit one message (max {MAX_COUNT})")


def _check_ts(ts: int) -> None:
    if not 0 <= ts <= MAX_TIMESTEP:
        raise ProtocolError(f"timestep {ts} out of range 0..{MAX_TIMESTEP}")


_ITEM = struct.Struct("<Ifff")
"""One response item: u32 timestep (bit 31 = invalid), eta_x, eta_y, lam as f32. The single
definition of the 16-byte item layout: the message API (encode/decode of GbpResponse)
and the firmware's flat API (encode_response_flat/decode_response_flat) both use it."""
assert _ITEM.size == ITEM_SIZE
_ITEMS: dict[int, struct.Struct] = {}
"""n -> the Struct of n items (Ifff)."""
_TIMESTEPS: dict[int, struct.Struct] = {}
"""n -> the Struct of n timesteps (I)."""
_CACHED_COUNTS = 256
"""Structs are cached for counts up to this (a window holds ~40 factors); a larger count, which
only a malformed or hostile header asks for, gets a fresh Struct, so the caches stay small."""


def _counted_struct(cache: dict[int, struct.Struct], unit: str, n: int) -> struct.Struct:
    """The little-endian Struct of `n` times `unit`, from `cache` when n is small."""
    st = cache.get(n)
    if st is None:
        st = struct.Struct("<" + unit * n)
        if n <= _CACHED_COUNTS:
            cache[n] = st
    return st


def _check_item(tsf: int, ex: float, ey: float, lam: float, encoding: bool) -> None:
    ts = tsf & ~INVALID_FLAG
    if tsf & INVALID_FLAG:
        if ex != 0.0 or ey != 0.0 or lam != 0.0:
            raise ProtocolError(f"invalid item for ts {ts} carries non-zero numbers")
    elif not (math.isfinite(ex) and math.isfinite(ey) and math.isfinite(lam)):
        raise ProtocolError(f"{'cannot encode' if encoding else 'non-finite number in'} item for ts {ts}"
                            + (": non-finite or lam <= 0" if encoding else ""))
    elif lam <= 0.0:
        raise ProtocolError(f"{'cannot encode' if encoding else 'precision <= 0 in'} item for ts {ts}"
                            + (": non-finite or lam <= 0" if encoding else ""))


def _all_valid(flat: tuple | list) -> bool:
    """Every item of a flat response valid (0 <= ts <= MAX_TIMESTEP, finite numbers, lam > 0)?

    The common case, decided by a few C-level calls instead of a Python loop over the items:
    a sum is finite only if every number in it is (inf and NaN propagate). False sends the
    caller to its item-by-item check, which raises the precise error or, for an invalid
    item's zeros or a sum that merely overflowed, passes.
    """
    if not flat:
        return True
    ts = flat[0::4]
    return min(ts) >= 0 and max(ts) <= MAX_TIMESTEP and min(flat[3::4]) > 0.0 and math.isfinite(sum(flat))


def _check_items(flat: tuple | list, encoding: bool) -> None:
    """Item by item, after _all_valid said no: raises the precise error for the first bad item."""
    isfinite = math.isfinite
    for k in range(0, len(flat), 4):
        tsf, ex, ey, lam = flat[k:k + 4]
        if 0 <= tsf <= MAX_TIMESTEP and 0.0 < lam < math.inf and isfinite(ex) and isfinite(ey):
            continue
        if not 0 <= tsf <= 0xFFFF_FFFF:
            raise ProtocolError(f"timestep {tsf} out of range")
        _check_item(tsf, ex, ey, lam, encoding)


def encode_response_flat(src: int, dst: int, seq: int, n_beliefs: int, flat: list) -> bytes:
    """A GBP_RESPONSE from a flat list (ts | flag, eta_x, eta_y, lam, ts | flag, ...): the
    firmware's path, and the one encode() of a GbpResponse goes through."""
    n = len(flat) // 4
    if len(flat) != 4 * n or not 0 <= n_beliefs <= n:
        raise ProtocolError(f"{len(flat)} numbers are not {n_beliefs} beliefs and some messages")
    check_header(src, dst, seq, n_beliefs, n - n_beliefs)
    if not _all_valid(flat):
        _check_items(flat, encoding=True)
    head = HEADER.pack(MessageType.GBP_RESPONSE, VERSION, src, dst, n_beliefs, n - n_beliefs, seq)
    try:
        return head + _counted_struct(_ITEMS, "Ifff", n).pack(*flat)
    except (struct.error, OverflowError) as exc:
        raise ProtocolError(f"cannot encode response: {exc}") from None


def _items_flat(items: tuple[WireItem, ...]) -> list:
    flat: list = []
    for item in items:
        _check_ts(item.ts)
        if item.valid:
            flat += (item.ts, item.eta[0], item.eta[1], item.lam)
        else:
            flat += (item.ts | INVALID_FLAG, 0.0, 0.0, 0.0)
    return flat


def encode(msg: Message) -> bytes:
    """Encode one message; raises ProtocolError if it cannot be represented."""
    if isinstance(msg, GbpRequest):
        ts_all = msg.timesteps
        check_header(msg.src, msg.dst, msg.seq, len(ts_all))
        if ts_all and not (min(ts_all) >= 0 and max(ts_all) <= MAX_TIMESTEP):
            for ts in ts_all:
                _check_ts(ts)
        head = HEADER.pack(MessageType.GBP_REQUEST, VERSION, msg.src, msg.dst, len(ts_all), 0, msg.seq)
        return head + _counted_struct(_TIMESTEPS, "I", len(ts_all)).pack(*ts_all)
    if isinstance(msg, GbpResponse):
        check_header(msg.src, msg.dst, msg.seq, len(msg.beliefs), len(msg.messages))
        return encode_response_flat(msg.src, msg.dst, msg.seq, len(msg.beliefs),
                                    _items_flat(msg.beliefs + msg.messages))
    if isinstance(msg, KnowledgeRequest):
        check_header(msg.src, msg.dst, msg.seq, len(msg.t_observed))
        for t in msg.t_observed:
            if not math.isfinite(t) or t < 0:
                raise ProtocolError(f"t_observed {t} must be finite and >= 0")
        head = HEADER.pack(MessageType.KNOWLEDGE_REQUEST, VERSION, msg.src, msg.dst, len(msg.t_observed), 0, msg.seq)
        return head + struct.pack(f"<{len(msg.t_observed)}f", *msg.t_observed)
    if isinstance(msg, KnowledgeResponse):
        check_header(msg.src, msg.dst, msg.seq, len(msg.entries))
        head = HEADER.pack(MessageType.KNOWLEDGE_RESPONSE, VERSION, msg.src, msg.dst, len(msg.entries), 0, msg.seq)
        parts = [head]
        for e in msg.entries:
            vals = (e.t_observed, e.mean[0], e.mean[1], e.variance)
            if not all(math.isfinite(v) for v in vals) or e.variance <= 0 or e.t_observed < 0:
                raise ProtocolError(f"cannot encode knowledge of carrier {e.carrier}: bad numbers")
            if not 0 <= e.carrier <= MAX_ID:
                raise ProtocolError(f"carrier id {e.carrier} out of range")
            parts.append(_ENTRY.pack(e.carrier, *vals))
        return b"".join(parts)
    raise ProtocolError(f"not a wire message: {type(msg).__name__}")


# --- decoding ---------------------------------------------------------------------------


def peek_type(payload: bytes) -> MessageType:
    """The message type from the first byte, for byte accounting; strict like decode."""
    if len(payload) < HEADER_SIZE:
        raise ProtocolError(f"{len(payload)} bytes is shorter than the {HEADER_SIZE}-byte header")
    kind = _TYPE_OF.get(payload[0])
    if kind is None:
        raise ProtocolError(f"unknown message type {payload[0]}")
    return kind


def _expect_len(payload: bytes, want: int, what: str) -> None:
    if len(payload) != want:
        raise ProtocolError(f"{what}: header says {want} bytes, got {len(payload)}")


def response_header(payload: bytes) -> tuple[int, int, int, int, int]:
    """The header of a GBP_RESPONSE as (src, dst, seq, n_beliefs, n_messages), checked as
    decode_response_flat checks it (type, version, length). The items after it are not
    checked here: a caller that reads them in place checks them as `_check_items` does, and
    calls decode_response_flat for the error when they fail (agent/graph_arrays.py)."""
    if not isinstance(payload, (bytes, bytearray, memoryview)):
        raise ProtocolError(f"payload must be bytes, not {type(payload).__name__}")
    if peek_type(payload) is not MessageType.GBP_RESPONSE:
        raise ProtocolError(f"not a GBP response (type {payload[0]})")
    _, version, src, dst, na, nb, seq = HEADER.unpack_from(payload)
    if version != VERSION:
        raise ProtocolError(f"unsupported protocol version {version} (this is {VERSION})")
    _expect_len(payload, response_size(na + nb), "response")
    return src, dst, seq, na, nb


def decode_response_flat(payload: bytes) -> tuple[int, int, int, int, tuple]:
    """A GBP_RESPONSE as (src, dst, seq, n_beliefs, flat); strict like decode.

    flat = (ts | flag, eta_x, eta_y, lam, ts | flag, ...), the mirror of encode_response_flat:
    one struct call for all items. The floats are the payload's float32 values, exactly
    (every float32 is a Python float).
    """
    src, dst, seq, na, nb = response_header(payload)
    flat = _counted_struct(_ITEMS, "Ifff", na + nb).unpack_from(bytes(payload), HEADER_SIZE)
    if not _all_valid(flat):
        _check_items(flat, encoding=False)  # timesteps come out of the u32 unpack in range
    return src, dst, seq, na, flat


def flat_to_items(flat: tuple) -> tuple[WireItem, ...]:
    out = []
    for k in range(0, len(flat), 4):
        tsf, ex, ey, lam = flat[k:k + 4]
        if tsf & INVALID_FLAG:
            out.append(WireItem(tsf & ~INVALID_FLAG, (0.0, 0.0), 0.0, False))
        else:
            out.append(WireItem(tsf, (ex, ey), lam, True))
    return tuple(out)


def decode(payload: bytes) -> Message:
    """Decode one message; raises ProtocolError (only) on anything malformed."""
    if not isinstance(payload, (bytes, bytearray, memoryview)):
        raise ProtocolError(f"payload must be bytes, not {type(payload).__name__}")
    payload = bytes(payload)
    kind = peek_type(payload)
    _, version, src, dst, na, nb, seq = HEADER.unpack_from(payload)
    if version != VERSION:
        raise ProtocolError(f"unsupported protocol version {version} (this is {VERSION})")
    body = memoryview(payload)[HEADER_SIZE:]
    if kind is MessageType.GBP_REQUEST:
        if nb:
            raise ProtocolError("request with a non-zero second count")
        _expect_len(payload, request_size(na), "request")
        return GbpRequest(src, dst, seq, _counted_struct(_TIMESTEPS, "I", na).unpack(body))
    if kind is MessageType.GBP_RESPONSE:
        _, _, _, _, flat = decode_response_flat(payload)
        items = flat_to_items(flat)
        return GbpResponse(src, dst, seq, items[:na], items[na:])
    if kind is MessageType.KNOWLEDGE_REQUEST:
        if nb:
            raise ProtocolError("knowledge request with a non-zero second count")
        _expect_len(payload, HEADER_SIZE + KNOWLEDGE_TIME_SIZE * na, "knowledge request")
        times = struct.unpack(f"<{na}f", body)
        for t in times:
            if not math.isfinite(t) or t < 0:
                raise ProtocolError(f"bad t_observed {t}")
        return KnowledgeRequest(src, dst, seq, times)
    # KNOWLEDGE_RESPONSE
    if nb:
        raise ProtocolError("knowledge response with a non-zero second count")
    _expect_len(payload, HEADER_SIZE + KNOWLEDGE_ENTRY_SIZE * na, "knowledge response")
    entries = []
    for cid, t, mx, my, var in _ENTRY.iter_unpack(body):
        if not all(math.isfinite(v) for v in (t, mx, my, var)) or var <= 0 or t < 0 or cid > MAX_ID:
            raise ProtocolError(f"bad knowledge entry for carrier {cid}")
        entries.append(KnowledgeEntry(cid, t, (mx, my), var))
    return KnowledgeResponse(src, dst, seq, tuple(entries))
