"""ROS 2 parameters of the dsa_dots nodes, and the robot id a namespace implies."""

from __future__ import annotations

import re

_ID_IN_NAME = re.compile(r"(?:^|[^0-9])([0-9]{1,5})$")


def id_from_namespace(namespace: str) -> int | None:
    """``/robot_3`` -> 3 (the digits that end the last name token), or None."""
    last = namespace.rstrip("/").rsplit("/", 1)[-1]
    m = _ID_IN_NAME.search(last)
    return int(m.group(1)) if m else None


def resolve_robot_id(namespace: str, given: int) -> int:
    """The robot id: ``given`` (>= 0) or the namespace's; a mismatch is a one-line ValueError."""
    from_ns = id_from_namespace(namespace)
    if given < 0:
        if from_ns is None:
            raise ValueError(f"namespace {namespace!r} names no robot id: start the node in /robot_<id> "
                             "(launch argument robot_name) or set the robot_id parameter")
        return from_ns
    if from_ns is not None and from_ns != given:
        raise ValueError(f"namespace {namespace!r} is robot {from_ns} but robot_id is {given}: "
                         "fix robot_name or robot_id")
    return given


def parse_settings(text: str) -> dict:
    """``"t_message=0.1,comms_dwell=1"`` -> {name: value}, values as JSON where they parse."""
    import json

    out: dict = {}
    for item in filter(None, (s.strip() for s in text.split(","))):
        name, sep, value = item.partition("=")
        if not sep or not name:
            raise ValueError(f"firmware setting {item!r}: use NAME=VALUE")
        try:
            out[name.strip()] = json.loads(value)
        except json.JSONDecodeError:
            out[name.strip()] = value.strip()
    return out


def msg_classes() -> dict:
    """rclpy's class for every message type the port uses (ImportError if a package is missing)."""
    import importlib

    from dsa.protocol import ros2

    out = {}
    for t in ros2.PORT_TYPES:
        pkg, _, name = t.split("/")
        out[t] = getattr(importlib.import_module(f"{pkg}.msg"), name)
    return out
