"""protocol/frames.py: frozen msgspec Structs with the fields, order, defaults and types of the frames."""

from __future__ import annotations

import copy
import gc
import inspect
import pickle

import msgspec
import pytest

from dsa.protocol.frames import CarrierEstimate, Command, ObjectKind, Packet, Sighting, Telemetry, TickFrame
from dsa.protocol.wire import GbpResponse, WireItem

FIELDS = {
    Sighting: ["kind", "id", "rel"],
    Packet: ["src", "dst", "payload"],
    TickFrame: ["robot_id", "tick", "t", "dt", "v_sense", "sightings", "rx"],
    CarrierEstimate: ["id", "mean", "sigma", "t_observed"],
    Telemetry: ["p_robot", "sigma", "converged", "n_met", "t_met_half", "flops", "damping_ops", "n_variables",
                "n_factors", "state", "protocol_errors", "carriers"],
    Command: ["robot_id", "tick", "cmd_vel", "tx", "telemetry"],
}


def test_fields_order_and_defaults():
    """The positional order is the wire order (array_like) and the firmware's constructor order."""
    for cls, names in FIELDS.items():
        assert list(cls.__struct_fields__[:len(names)]) == names, cls.__name__
        assert list(inspect.signature(cls).parameters)[:len(names)] == names, cls.__name__
    assert TickFrame(1, 2, 0.0, 0.1, (0.0, 0.0)).sightings == () == TickFrame(1, 2, 0.0, 0.1, (0.0, 0.0)).rx
    c = Command(3, 7, (0.1, 0.2))
    assert (c.tx, c.telemetry) == ((), None)
    tel = Telemetry((1.0, 2.0), 0.1, False, 3, None, 9, 1, 4, 5, "walk")
    assert (tel.protocol_errors, tel.carriers) == (0, ())
    assert Packet(src=1, dst=2, payload=b"x") == Packet(1, 2, b"x")
    with pytest.raises(TypeError):
        Packet(1, 2)  # type: ignore[call-arg]
    with pytest.raises(TypeError):
        Packet(1, 2, b"x", nope=3)  # type: ignore[call-arg]


def test_frames_are_frozen_hashable_comparable_and_copyable():
    c = Command(3, 7, (0.1, 0.2))
    with pytest.raises(AttributeError):
        c.tick = 8  # type: ignore[misc]
    with pytest.raises(AttributeError):
        c.other = 1  # type: ignore[attr-defined]
    assert c == Command(3, 7, (0.1, 0.2)) and hash(c) == hash(Command(3, 7, (0.1, 0.2)))
    assert c != Command(3, 8, (0.1, 0.2))
    assert msgspec.structs.replace(c, tick=9) == Command(3, 9, (0.1, 0.2))
    assert repr(c) == "Command(robot_id=3, tick=7, cmd_vel=(0.1, 0.2), tx=(), telemetry=None)"
    assert not hasattr(c, "__dict__")
    tel = Telemetry((1.0, 2.0), 0.1, False, 3, None, 9, 1, 4, 5, "walk")
    nested = Command(1, 2, (0.0, 0.0), (Packet(1, 2, b"ab"),), tel)
    assert pickle.loads(pickle.dumps(nested)) == nested == copy.deepcopy(nested)  # Dask and tests copy frames
    assert msgspec.structs.asdict(Packet(1, 2, b"x")) == {"src": 1, "dst": 2, "payload": b"x"}
    assert msgspec.structs.astuple(Packet(1, 2, b"x")) == (1, 2, b"x")


def test_no_sequence_protocol_and_equal_only_within_a_class():
    """A frame is not a tuple: no iteration, indexing or ordering, and never equal to a tuple
    or to another Struct class that holds the same values."""
    p = Packet(1, 2, b"x")
    for op in (lambda: iter(p), lambda: len(p), lambda: p[0], lambda: 1 in p, lambda: p + p,
               lambda: p < p, lambda: list(p)):
        with pytest.raises(TypeError):
            op()
    assert p != (1, 2, b"x") and not p == (1, 2, b"x")  # noqa: SIM201

    class Other(msgspec.Struct, frozen=True):
        src: int
        dst: int
        payload: bytes

    assert Other(1, 2, b"x") != p and not Other(1, 2, b"x") == p  # noqa: SIM201


def test_frames_and_wire_messages_are_not_tracked_by_the_cycle_collector():
    """gc=False (frames.py): they hold no containers that could close a cycle."""
    frame = TickFrame(1, 2, 0.0, 0.1, (0.0, 0.0), (Sighting(ObjectKind.ROBOT, 3, (0.1, 0.2)),))
    for obj in (frame, frame.sightings[0], Packet(1, 2, b""), Command(1, 2, (0.0, 0.0)),
                WireItem(1, (0.0, 0.0), 1.0), GbpResponse(1, 2, 3, (), ())):
        assert not gc.is_tracked(obj), type(obj).__name__


def test_methods_of_the_class_body_are_kept():
    assert WireItem.invalid(5) == WireItem(5, (0.0, 0.0), 0.0, False)
