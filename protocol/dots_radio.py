"""Keys and the time exchange of a DOTS deployment (robots talk directly). Sans-IO.

Rule 1: on DOTS there is no world between robots. A robot's radio packets (the naive wire
protocol of protocol/wire.py, unchanged) go straight to the destination robot's inbox; the
sender's id is the last chunk of the key, as the world's radio sets ``Packet.src``. Nothing
authenticates it: the firmware checks it against the payload header and counts and drops a
mismatch.

Rule 2: the time service is a Zenoh queryable that answers with the responder's system clock
and the epoch it uses. The arena (or the emulator's ROS 2 face) answers on ``time/arena``,
every robot shell on ``time/robot/<id>``; a shell asks ``time/**`` at start, estimates its
offset to every responder from the round trip (NTP's rule: the sample with the smallest
round trip), and warns when the offset is too large for t_node (docs/dots.md, "Time").

Layout (``<id>``: a robot id, decimal, as in protocol/keys.py)::

    dsa/<swarm>/radio/<dst>/<src>   robot src -> robot dst: one wire-protocol payload
    dsa/<swarm>/time/arena          queryable of the arena: TimeReply
    dsa/<swarm>/time/robot/<id>     queryable of robot shell <id>: TimeReply
"""

from __future__ import annotations

import math
import re
import struct
from collections.abc import Iterable
from dataclasses import dataclass

from dsa.protocol.keys import KeyExprError, check_id, prefix
from dsa.protocol.wire import ProtocolError

_ID_RE = re.compile(r"0|[1-9][0-9]{0,4}")


def radio_key(swarm: str, dst: int, src: int) -> str:
    return f"{prefix(swarm)}/radio/{check_id(dst)}/{check_id(src)}"


def radio_inbox(swarm: str, dst: int) -> str:
    """What robot ``dst`` subscribes to: every sender's packets for it."""
    return f"{prefix(swarm)}/radio/{check_id(dst)}/*"


def radio_outbox(swarm: str, src: int) -> str:
    """Every key robot ``src`` sends on (one per destination)."""
    return f"{prefix(swarm)}/radio/*/{check_id(src)}"


def radio_all(swarm: str) -> str:
    """Every radio packet of the swarm (the emulator's byte counter)."""
    return f"{prefix(swarm)}/radio/**"


def parse_radio_key(swarm: str, key: str) -> tuple[int, int]:
    """``(dst, src)`` of a concrete radio key, or raise KeyExprError."""
    pre = f"{prefix(swarm)}/radio/"
    if not isinstance(key, str) or not key.startswith(pre):
        raise KeyExprError(f"key {key!r} is not a radio key of swarm {swarm!r}")
    parts = key[len(pre):].split("/")
    if len(parts) != 2 or not all(_ID_RE.fullmatch(p) for p in parts):
        raise KeyExprError(f"key {key!r} is not dsa/<swarm>/radio/<dst>/<src>")
    dst, src = int(parts[0]), int(parts[1])
    return check_id(dst), check_id(src)


def time_arena(swarm: str) -> str:
    return f"{prefix(swarm)}/time/arena"


def time_robot(swarm: str, robot_id: int) -> str:
    return f"{prefix(swarm)}/time/robot/{check_id(robot_id)}"


def time_all(swarm: str) -> str:
    return f"{prefix(swarm)}/time/**"


# --- the time exchange --------------------------------------------------------------------

_TIME = struct.Struct("<4sBqq")
_MAGIC = b"DSAT"
TIME_VERSION = 1
TIME_REPLY_SIZE = _TIME.size  # 21


@dataclass(frozen=True, slots=True)
class TimeReply:
    now_ns: int
    """The responder's system clock when it answered [ns since the UNIX epoch]."""
    epoch_ns: int
    """The epoch the responder's firmware counts t from [ns since the UNIX epoch]; 0 = none."""


def encode_time_reply(r: TimeReply) -> bytes:
    for v in (r.now_ns, r.epoch_ns):
        if not 0 <= int(v) < (1 << 63):
            raise ProtocolError(f"time {v!r} must be 0 <= t < 2^63 ns")
    return _TIME.pack(_MAGIC, TIME_VERSION, int(r.now_ns), int(r.epoch_ns))


def decode_time_reply(data: bytes) -> TimeReply:
    data = bytes(data)
    if len(data) != TIME_REPLY_SIZE:
        raise ProtocolError(f"time reply of {len(data)} bytes (want {TIME_REPLY_SIZE})")
    magic, version, now, epoch = _TIME.unpack(data)
    if magic != _MAGIC or version != TIME_VERSION:
        raise ProtocolError("not a time reply of this protocol version")
    if now <= 0 or epoch < 0:
        raise ProtocolError("time reply with a negative clock")
    return TimeReply(now, epoch)


@dataclass(frozen=True, slots=True)
class ClockSample:
    """One query: sent at t0 and answered at t1 by our clock, stamped t_remote by theirs [ns]."""

    t0_ns: int
    t_remote_ns: int
    t1_ns: int

    @property
    def rtt_s(self) -> float:
        return (self.t1_ns - self.t0_ns) * 1e-9

    @property
    def offset_s(self) -> float:
        """Their clock minus ours [s], assuming a symmetric path."""
        return (self.t_remote_ns - (self.t0_ns + self.t1_ns) / 2) * 1e-9


@dataclass(frozen=True, slots=True)
class OffsetEstimate:
    responder: str
    offset_s: float
    """Responder's clock minus ours [s]."""
    uncertainty_s: float
    """Half the smallest round trip [s]: |true offset - offset_s| <= this."""
    samples: int

    @property
    def at_least_s(self) -> float:
        """The smallest |offset| consistent with the measurement [s]."""
        return max(0.0, abs(self.offset_s) - self.uncertainty_s)


def estimate_offset(responder: str, samples: Iterable[ClockSample]) -> OffsetEstimate:
    """NTP's clock filter in its simplest form: trust the sample with the smallest round trip."""
    good = [s for s in samples if s.t1_ns >= s.t0_ns]
    if not good:
        raise ValueError(f"no usable clock sample from {responder}")
    best = min(good, key=lambda s: s.t1_ns - s.t0_ns)
    return OffsetEstimate(responder, best.offset_s, best.rtt_s / 2, len(good))


def max_offset_for(t_node: float, sigma_position: float, v_fast: float) -> float:
    """The largest clock offset the firmware tolerates [s].

    Two robots whose clocks differ by d create x_ts d apart; an observation factor then
    measures a robot that has already moved v * d. Keeping that below sigma_position gives
    d <= sigma_position / v_fast (0.04 s at the paper's 0.02 m and 0.5 m/s), and never more
    than a tenth of t_node.
    """
    if not (t_node > 0 and sigma_position > 0 and v_fast > 0):
        return math.inf
    return min(sigma_position / v_fast, 0.1 * t_node)


def clock_warnings(estimates: Iterable[OffsetEstimate], max_offset_s: float) -> list[str]:
    """One line per responder whose clock is certainly further than ``max_offset_s`` from ours."""
    return [f"clock offset to {e.responder} is {e.offset_s * 1e3:+.1f} ms "
            f"(+-{e.uncertainty_s * 1e3:.1f} ms), more than {max_offset_s * 1e3:.0f} ms: "
            f"synchronise the clocks (chrony) or timesteps will not line up"
            for e in estimates if e.at_least_s > max_offset_s]


def parse_setting(text: str) -> tuple[str, object]:
    """--set NAME=VALUE on both DOTS sides: the value as JSON, else a string (ValueError if no NAME=).

    The command lines (deploy/cli) wrap it as an argparse type."""
    import json

    name, sep, value = text.partition("=")
    if not sep or not name:
        raise ValueError(f"{text!r}: use NAME=VALUE")
    try:
        return name, json.loads(value)
    except json.JSONDecodeError:
        return name, value


# --- the same over ROS 2 topics (the ROS 2 node, deploy/ros2/dsa_dots) ----------------------

_ROS_TOKEN = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


def _ros_swarm(swarm: str) -> str:
    if not isinstance(swarm, str) or not _ROS_TOKEN.fullmatch(swarm):
        raise KeyExprError(f"swarm name {swarm!r} must be a ROS name token (A-Z a-z 0-9 _, not starting "
                           "with a digit) to name ROS 2 topics")
    return swarm


def ros_radio_topic(swarm: str, dst: int) -> str:
    """Robot ``dst``'s radio inbox: dsa_msgs/Packet from every robot that talks to it."""
    return f"/dsa/{_ros_swarm(swarm)}/radio/robot_{check_id(dst)}"


def ros_epoch_topic(swarm: str) -> str:
    """The run's epoch, std_msgs/Float64 [UNIX s], latched (transient local) by the arena."""
    return f"/dsa/{_ros_swarm(swarm)}/epoch"
