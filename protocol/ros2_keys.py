"""ROS 2 over Zenoh as rmw_zenoh and zenoh-bridge-ros2dds put it on the wire: ROS names, key
expressions, the attachment rmw_zenoh requires, publisher GIDs.

Sans-IO: no zenoh or rclpy import (protocol/ros2.py re-exports this module; the payloads
themselves are protocol/ros2_cdr.py's).

1. Key expressions, two styles (:data:`KEY_STYLES`):

   ``rmw_zenoh`` (rmw_zenoh's ``TopicInfo``)::

       <domain_id>/<fully qualified topic without the leading '/'>/<dds type>/<type hash>
       0/robot_3/cmd_vel/geometry_msgs::msg::dds_::Twist_/RIHS01_9c45bf16...

   Humble has no type hashes: its rmw_zenoh writes ``TypeHashNotSupported`` there.

   ``ros2dds`` (zenoh-bridge-ros2dds / zenoh-plugin-ros2dds): the topic name alone, under
   the bridge's optional namespace, with no domain, type or hash::

       robot_3/cmd_vel

   A subscription in the rmw_zenoh style uses ``*`` for the hash (:func:`subscription_key`).
2. The attachment rmw_zenoh subscribers require (zenoh-ext serialisation), in two layouts
   (:data:`ATTACHMENT_LAYOUTS`):

   ``compact`` (rmw_zenoh#601, in Jazzy from 0.2.4 and in Kilted/Rolling), 33 bytes::

       offset 0   int64 LE   sequence number (per publisher, from 1)
       offset 8   int64 LE   source timestamp [ns since the UNIX epoch, system clock]
       offset 16  0x10       LEB128 length of the GID (16; Humble: 24)
       offset 17  16 bytes   source GID

   ``named`` (Jazzy 0.2.0-0.2.3): each field after its name as a zenoh-ext string
   ("sequence_number", "source_timestamp", "source_gid"), 77 bytes with a 16-byte GID.

   :func:`decode_attachment` reads both with a 16- or 24-byte GID. zenoh-bridge-ros2dds sends
   no attachment (layout ``none``).

Rule: reading is strict. A name, key expression or attachment that is not valid raises
:class:`Ros2Error` (protocol/ros2_cdr.py), a :class:`protocol.wire.ProtocolError`, and
nothing else: receivers count and drop it.
"""

from __future__ import annotations

import re
import struct
from dataclasses import dataclass
from typing import Any

from dsa.protocol.ros2_cdr import Ros2Error, serialize, type_hash

KEY_STYLES = ("rmw_zenoh", "ros2dds")
ATTACHMENT_LAYOUTS = ("compact", "named", "none")
HASH_NOT_SUPPORTED = "TypeHashNotSupported"
"""What Humble's rmw_zenoh writes in place of a type hash (Humble has none)."""

GID_SIZE = 16
"""RMW_GID_STORAGE_SIZE from ROS 2 Iron on."""
GID_SIZE_HUMBLE = 24
"""RMW_GID_STORAGE_SIZE in Humble."""
GID_SIZES = (GID_SIZE, GID_SIZE_HUMBLE)
ATTACHMENT_SIZE = 8 + 8 + 1 + GID_SIZE  # 33


@dataclass(frozen=True)
class Peer:
    """What the Zenoh side of a robot's ROS 2 stack speaks: key style, attachment, hash, GID size."""

    style: str
    attachment: str
    hashes: bool
    """Put the RIHS01 type hash in rmw_zenoh keys; False writes TypeHashNotSupported (Humble)."""
    gid_size: int
    note: str


PEERS: dict[str, Peer] = {
    "rmw_zenoh": Peer("rmw_zenoh", "compact", True, GID_SIZE,
                      "rmw_zenoh with rmw_zenoh#601: Jazzy >= 0.2.4, Kilted, Rolling"),
    "rmw_zenoh_named": Peer("rmw_zenoh", "named", True, GID_SIZE,
                            "rmw_zenoh Jazzy 0.2.0-0.2.3 (attachment fields after their names)"),
    "rmw_zenoh_humble": Peer("rmw_zenoh", "compact", False, GID_SIZE_HUMBLE,
                             "rmw_zenoh on Humble: 24-byte GID, TypeHashNotSupported in keys"),
    "ros2dds": Peer("ros2dds", "none", False, GID_SIZE,
                    "zenoh-bridge-ros2dds / zenoh-plugin-ros2dds: <namespace>/<topic>, no attachment"),
}
"""``--peer`` choices of the direct-Zenoh shell (docs/dots.md)."""


# --- names and key expressions ----------------------------------------------------------

_NAME_TOKEN = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
_MSGTYPE = re.compile(r"([A-Za-z][A-Za-z0-9_]*)/(msg)/([A-Z][A-Za-z0-9]*)")
_HASH = re.compile(r"RIHS01_[0-9a-f]{64}")


def _check_tokens(name: str, what: str) -> list[str]:
    parts = name.strip("/").split("/") if name.strip("/") else []
    for p in parts:
        if not _NAME_TOKEN.fullmatch(p):
            raise Ros2Error(f"{what} {name!r}: {p!r} is not a valid ROS name token")
    return parts


def check_namespace(ns: str) -> str:
    """Normalise a ROS namespace: '' or '/' -> '/', 'robot_3' -> '/robot_3'."""
    if not isinstance(ns, str):
        raise Ros2Error(f"namespace {ns!r} must be a string")
    parts = _check_tokens(ns, "namespace")
    return "/" + "/".join(parts)


def topic_name(namespace: str, topic: str) -> str:
    """Fully qualified topic name: ('/robot_3', 'odom') -> '/robot_3/odom'.

    A topic starting with '/' is absolute and ignores the namespace, as in ROS.
    """
    if not isinstance(topic, str) or not topic.strip("/"):
        raise Ros2Error(f"topic {topic!r} must be a non-empty name")
    tparts = _check_tokens(topic, "topic")
    if topic.startswith("/"):
        return "/" + "/".join(tparts)
    ns = check_namespace(namespace)
    return (ns.rstrip("/") + "/" + "/".join(tparts)) if ns != "/" else "/" + "/".join(tparts)


def dds_type_name(msgtype: str) -> str:
    """'geometry_msgs/msg/Twist' -> 'geometry_msgs::msg::dds_::Twist_' (rmw_zenoh type name)."""
    m = _MSGTYPE.fullmatch(msgtype) if isinstance(msgtype, str) else None
    if not m:
        raise Ros2Error(f"message type {msgtype!r} must look like pkg/msg/Name")
    return f"{m.group(1)}::{m.group(2)}::dds_::{m.group(3)}_"


def check_domain(domain_id: int) -> int:
    if isinstance(domain_id, bool) or not isinstance(domain_id, int) or not 0 <= domain_id <= 232:
        raise Ros2Error(f"ROS domain id {domain_id!r} must be an integer 0..232")
    return domain_id


def check_style(style: str) -> str:
    if style not in KEY_STYLES:
        raise Ros2Error(f"key style {style!r}: use one of {', '.join(KEY_STYLES)}")
    return style


def topic_key(domain_id: int, fq_topic: str, msgtype: str, hash_: str | None = None,
              style: str = "rmw_zenoh", bridge_namespace: str = "") -> str:
    """The key a publisher puts on.

    ``rmw_zenoh``: ``<domain>/<topic>/<dds type>/<hash>``, the hash defaulting to
    :func:`type_hash` (pass :data:`HASH_NOT_SUPPORTED` for Humble). ``ros2dds``: the topic
    under ``bridge_namespace`` (the bridge's ``namespace`` setting), nothing else.
    """
    if check_style(style) == "ros2dds":
        return _ros2dds_key(fq_topic, bridge_namespace)
    dds_type_name(msgtype)
    h = type_hash(msgtype) if hash_ is None else hash_
    if not (_HASH.fullmatch(h) or h == HASH_NOT_SUPPORTED):
        raise Ros2Error(f"type hash {h!r} must be RIHS01_ and 64 lowercase hex digits, or {HASH_NOT_SUPPORTED}")
    return f"{_key_prefix(domain_id, fq_topic)}/{dds_type_name(msgtype)}/{h}"


def subscription_key(domain_id: int, fq_topic: str, msgtype: str, style: str = "rmw_zenoh",
                     bridge_namespace: str = "") -> str:
    """The key to subscribe: rmw_zenoh's with ``*`` for the hash (any publisher's, Humble's too)."""
    if check_style(style) == "ros2dds":
        return _ros2dds_key(fq_topic, bridge_namespace)
    return f"{_key_prefix(domain_id, fq_topic)}/{dds_type_name(msgtype)}/*"


def _ros2dds_key(fq_topic: str, bridge_namespace: str) -> str:
    if not isinstance(fq_topic, str) or not fq_topic.startswith("/"):
        raise Ros2Error(f"topic {fq_topic!r} must be fully qualified (start with '/')")
    parts = _check_tokens(bridge_namespace, "bridge namespace") + _check_tokens(fq_topic, "topic")
    return "/".join(parts)


def _key_prefix(domain_id: int, fq_topic: str) -> str:
    check_domain(domain_id)
    if not isinstance(fq_topic, str) or not fq_topic.startswith("/"):
        raise Ros2Error(f"topic {fq_topic!r} must be fully qualified (start with '/')")
    _check_tokens(fq_topic, "topic")
    # rmw_zenoh strips one leading and one trailing '/'; inner '/' stay key separators.
    return f"{domain_id}/{fq_topic.strip('/')}"


def parse_topic_key(key: str) -> tuple[int, str, str, str]:
    """'0/robot_3/odom/nav_msgs::msg::dds_::Odometry_/RIHS01_..' -> (0, '/robot_3/odom', dds type, hash)."""
    parts = key.split("/") if isinstance(key, str) else []
    if len(parts) < 4 or not parts[0].isdigit():
        raise Ros2Error(f"key {key!r} is not an rmw_zenoh topic key")
    domain = check_domain(int(parts[0]))
    fq = "/" + "/".join(parts[1:-2])
    _check_tokens(fq, "topic")
    hash_ok = _HASH.fullmatch(parts[-1]) or parts[-1] == HASH_NOT_SUPPORTED
    if not re.fullmatch(r"[A-Za-z0-9_]+::msg::dds_::[A-Za-z0-9_]+_", parts[-2]) or not hash_ok:
        raise Ros2Error(f"key {key!r} has no valid type name and hash")
    return domain, fq, parts[-2], parts[-1]


# --- the attachment ---------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Attachment:
    """What rmw_zenoh attaches to every sample (and drops samples without)."""

    sequence_number: int
    """Per publisher, from 1 [int64]."""
    source_timestamp: int
    """Publication time [ns since the UNIX epoch; the publisher's system clock] [int64]."""
    source_gid: bytes
    """Publisher GID, 16 bytes."""


_I64 = struct.Struct("<q")
_LEGACY_KEYS = (b"sequence_number", b"source_timestamp", b"source_gid")


def _check_i64(v: int, what: str) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or not -(1 << 63) <= v < (1 << 63):
        raise Ros2Error(f"attachment {what} {v!r} must fit int64")
    return v


def _gid(gid: bytes) -> bytes:
    gid = bytes(gid)
    if len(gid) not in GID_SIZES:
        raise Ros2Error(f"source gid must be {GID_SIZE} bytes (Humble: {GID_SIZE_HUMBLE}), not {len(gid)}")
    return gid


def _zstr(text: bytes) -> bytes:
    return bytes([len(text)]) + text  # LEB128 of a length < 128 is one byte


def encode_attachment(a: Attachment, layout: str = "compact") -> bytes:
    """The attachment in rmw_zenoh's ``compact`` layout (rmw_zenoh#601) or the older ``named`` one."""
    gid = _gid(a.source_gid)
    seq = _I64.pack(_check_i64(a.sequence_number, "sequence number"))
    ts = _I64.pack(_check_i64(a.source_timestamp, "source timestamp"))
    if layout == "compact":
        return seq + ts + bytes([len(gid)]) + gid
    if layout == "named":
        k = _LEGACY_KEYS
        return _zstr(k[0]) + seq + _zstr(k[1]) + ts + _zstr(k[2]) + bytes([len(gid)]) + gid
    raise Ros2Error(f"attachment layout {layout!r}: use compact or named")


def _leb128(data: bytes, pos: int) -> tuple[int, int]:
    value = shift = 0
    while True:
        if pos >= len(data) or shift > 63:
            raise Ros2Error("attachment: truncated or oversized length")
        b = data[pos]
        pos += 1
        value |= (b & 0x7F) << shift
        shift += 7
        if not b & 0x80:
            return value, pos


def decode_attachment(data: bytes | None) -> Attachment:
    """Read an attachment as rmw_zenoh does: either layout, a 16- or a 24-byte (Humble) GID."""
    if data is None:
        raise Ros2Error("sample has no attachment (rmw_zenoh subscribers drop such samples)")
    data = bytes(data)
    if len(data) >= 17 and data[16] in GID_SIZES and len(data) == 17 + data[16]:
        seq, = _I64.unpack_from(data, 0)
        ts, = _I64.unpack_from(data, 8)
        return Attachment(seq, ts, data[17:])
    if data[:1] == bytes([len(_LEGACY_KEYS[0])]) and data[1:16] == _LEGACY_KEYS[0]:
        return _decode_legacy(data)
    raise Ros2Error(f"attachment of {len(data)} bytes is not rmw_zenoh's (33, or 41 with Humble's GID)")


def _decode_legacy(data: bytes) -> Attachment:
    pos = 0
    vals: list[Any] = []
    for i, name in enumerate(_LEGACY_KEYS):
        n, pos = _leb128(data, pos)
        if data[pos:pos + n] != name:
            raise Ros2Error(f"legacy attachment: expected key {name.decode()}")
        pos += n
        if i < 2:
            if pos + 8 > len(data):
                raise Ros2Error("legacy attachment: truncated")
            vals.append(_I64.unpack_from(data, pos)[0])
            pos += 8
        else:
            n, pos = _leb128(data, pos)
            if n not in GID_SIZES or pos + n != len(data):
                raise Ros2Error(f"legacy attachment: gid of {n} bytes, or trailing bytes")
            vals.append(data[pos:pos + n])
    return Attachment(vals[0], vals[1], vals[2])


class Publication:
    """One publisher's state: its key, type, GID, sequence counter and attachment layout.

    Time is an argument. ``layout="none"`` (zenoh-bridge-ros2dds) attaches nothing.
    """

    def __init__(self, key: str, msgtype: str, gid: bytes, layout: str = "compact") -> None:
        if layout not in ATTACHMENT_LAYOUTS:
            raise Ros2Error(f"attachment layout {layout!r}: use one of {', '.join(ATTACHMENT_LAYOUTS)}")
        self.key = key
        self.msgtype = msgtype
        self.gid = _gid(gid)
        self.layout = layout
        self.seq = 0

    def attach(self, now_ns: int) -> bytes | None:
        """The attachment of the next sample (sequence number + 1, stamped ``now_ns``), or None."""
        self.seq += 1
        if self.layout == "none":
            return None
        return encode_attachment(Attachment(self.seq, int(now_ns), self.gid), self.layout)

    def message(self, msg: Any, now_ns: int) -> tuple[bytes, bytes | None]:
        """(payload, attachment) for the next sample of a rosbags message object."""
        return serialize(msg, self.msgtype), self.attach(now_ns)


def make_gid(text: str, size: int = GID_SIZE) -> bytes:
    """A GID from a unique text (rmw_zenoh hashes its liveliness key; we hash ours)."""
    import hashlib

    if size not in GID_SIZES:
        raise Ros2Error(f"gid size {size}: use {GID_SIZE} or {GID_SIZE_HUMBLE}")
    return hashlib.blake2b(text.encode(), digest_size=size).digest()

