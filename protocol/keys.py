"""Zenoh key expressions of one swarm: pure string functions, no zenoh import.

Rule 1: every key of a swarm lives under ``dsa/<swarm>/``, so two swarms on one router (or one
network) never see each other's traffic. A swarm name is 1-64 characters of ``[A-Za-z0-9_-]``
(no ``/``, no wildcards), checked by :func:`check_swarm`.

Rule 2: the world is the only publisher of ``tick/<id>`` and ``control``; agent ``<id>`` is the
only publisher of ``cmd/<id>`` and the only holder of the liveliness token ``alive/<id>``.
Nothing authenticates this: a receiver validates every payload and counts and drops what is
malformed.

Layout (``<id>`` is a robot id, a decimal integer 0..65535 without leading zeros)::

    dsa/<swarm>/tick/<id>      world -> agent   TickFrame (protocol/framecodec.py)
    dsa/<swarm>/cmd/<id>       agent -> world   Command
    dsa/<swarm>/control        world -> agents  Control (run ended, ...)
    dsa/<swarm>/alive/<id>     liveliness token of agent <id>
    dsa/<swarm>/world          liveliness token of the world process
    dsa/<swarm>/config         queryable of the world: the run config (seed, firmware settings)

Batching agent hosts (one process running robots a..b, ``--batch``): each robot keeps its own
session and ``alive/<id>`` token; in addition the host holds the liveliness token
``host/<a>/<a>-<b>`` and the world sends the frames of all its robots as one message::

    dsa/<swarm>/host/<a>/<a>-<b>   liveliness token of the host (its robots: a..b)
    dsa/<swarm>/htick/<a>          world -> host    the TickFrames of its robots, one message
    dsa/<swarm>/hcmd/<a>           host -> world    their Commands, one message
"""

from __future__ import annotations

import re

from dsa.protocol.wire import MAX_ID, ProtocolError

ROOT = "dsa"
DEFAULT_SWARM = "default"

_SWARM_RE = re.compile(r"[A-Za-z0-9_\-]{1,64}")
_ID_RE = re.compile(r"0|[1-9][0-9]{0,4}")


class KeyExprError(ProtocolError):
    """A swarm name, robot id or key expression is not valid."""


def check_swarm(swarm: str) -> str:
    """Return ``swarm`` if it is a valid swarm name, else raise :class:`KeyExprError`."""
    if not isinstance(swarm, str) or not _SWARM_RE.fullmatch(swarm):
        raise KeyExprError(f"swarm name {swarm!r} must be 1-64 characters of A-Z a-z 0-9 _ -")
    return swarm


def check_id(robot_id: int) -> int:
    if isinstance(robot_id, bool) or not isinstance(robot_id, int) or not 0 <= robot_id <= MAX_ID:
        raise KeyExprError(f"robot id {robot_id!r} must be an integer 0..{MAX_ID}")
    return robot_id


def prefix(swarm: str) -> str:
    return f"{ROOT}/{check_swarm(swarm)}"


def all_keys(swarm: str) -> str:
    """Every key of the swarm (for a catch-all subscriber)."""
    return f"{prefix(swarm)}/**"


def tick(swarm: str, robot_id: int) -> str:
    return f"{prefix(swarm)}/tick/{check_id(robot_id)}"


def tick_all(swarm: str) -> str:
    """Every robot's tick key (what the world publishes on)."""
    return f"{prefix(swarm)}/tick/*"


def cmd(swarm: str, robot_id: int) -> str:
    return f"{prefix(swarm)}/cmd/{check_id(robot_id)}"


def cmd_all(swarm: str) -> str:
    return f"{prefix(swarm)}/cmd/*"


def alive(swarm: str, robot_id: int) -> str:
    return f"{prefix(swarm)}/alive/{check_id(robot_id)}"


def alive_all(swarm: str) -> str:
    return f"{prefix(swarm)}/alive/*"


def world_alive(swarm: str) -> str:
    return f"{prefix(swarm)}/world"


def control(swarm: str) -> str:
    return f"{prefix(swarm)}/control"


def config(swarm: str) -> str:
    return f"{prefix(swarm)}/config"


def refused(swarm: str, robot_id: int) -> str:
    """The world's word to a second agent claiming a live robot (payload: its incarnation)."""
    return f"{prefix(swarm)}/refused/{check_id(robot_id)}"


def refused_all(swarm: str) -> str:
    return f"{prefix(swarm)}/refused/*"


def parse(swarm: str, key: str) -> tuple[str, int | None]:
    """Classify a concrete key of ``swarm``: ``(kind, robot_id)``.

    kind is one of ``tick``, ``cmd``, ``alive``, ``htick``, ``hcmd``, ``refused`` (with an id), ``control``, ``world``,
    ``config`` (id None). Anything else, including keys of another swarm or a malformed id,
    raises :class:`KeyExprError`.
    """
    pre = prefix(swarm) + "/"
    if not isinstance(key, str) or not key.startswith(pre):
        raise KeyExprError(f"key {key!r} is not in swarm {swarm!r}")
    rest = key[len(pre):].split("/")
    if len(rest) == 1 and rest[0] in ("control", "world", "config"):
        return rest[0], None
    if len(rest) == 2 and rest[0] in ("tick", "cmd", "alive", "htick", "hcmd", "refused") and _ID_RE.fullmatch(rest[1]):
        rid = int(rest[1])
        if rid <= MAX_ID:
            return rest[0], rid
    raise KeyExprError(f"key {key!r} is not a key of the swarm protocol")


def robot_of(swarm: str, key: str, kind: str) -> int:
    """The robot id of a ``kind`` key (``tick``, ``cmd`` or ``alive``), or raise KeyExprError."""
    k, rid = parse(swarm, key)
    if k != kind or rid is None:
        raise KeyExprError(f"key {key!r} is not a {kind} key")
    return rid


def host_alive(swarm: str, first: int, last: int) -> str:
    check_id(first)
    check_id(last)
    if last < first:
        raise KeyExprError(f"host range {first}-{last} is empty")
    return f"{prefix(swarm)}/host/{first}/{first}-{last}"


def host_alive_all(swarm: str) -> str:
    return f"{prefix(swarm)}/host/*/*"


def host_tick(swarm: str, first: int) -> str:
    return f"{prefix(swarm)}/htick/{check_id(first)}"


def host_cmd(swarm: str, first: int) -> str:
    return f"{prefix(swarm)}/hcmd/{check_id(first)}"


def parse_host(swarm: str, key: str) -> tuple[int, int, int]:
    """``dsa/<swarm>/host/<a>/<a>-<b>`` -> (a, a, b); raises KeyExprError otherwise."""
    pre = prefix(swarm) + "/host/"
    if not isinstance(key, str) or not key.startswith(pre):
        raise KeyExprError(f"key {key!r} is not a host token of swarm {swarm!r}")
    parts = key[len(pre):].split("/")
    if len(parts) == 2:
        lo, sep, hi = parts[1].partition("-")
        if sep and all(_ID_RE.fullmatch(x) for x in (parts[0], lo, hi)):
            h, a, b = int(parts[0]), int(lo), int(hi)
            if h == a <= b <= MAX_ID:
                return h, a, b
    raise KeyExprError(f"key {key!r} is not a valid host token")
