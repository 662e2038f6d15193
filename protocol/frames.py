"""The two frames of one tick, shared by every transport.

Rule 1: these are frozen msgspec Structs (https://jcristharif.com/msgspec/structs.html):
built by one C call, read through C-level slots, compared and hashed field by field,
immutable. The in-process runner hands them to the firmware as they are; the Zenoh path
serialises exactly these (protocol/framecodec.py: msgpack arrays, field by field in
declaration order) and hands the decoded copies to the same firmware; the DOTS shell
builds them from ROS 2 topics. So the firmware cannot tell which transport it is on
(docs/design.md section 2).

Rule 2: frames carry sensor readings and radio payloads, never ground truth. Ground truth
stays in the world.

Rule 3: the type of a field is its wire contract. The bounds in the annotations (ids in
0..MAX_ID, finite numbers, non-negative ticks and times, string and array lengths) are what
the codec's decoder enforces, in C, on everything that arrives; constructing a frame in
code checks nothing (msgspec never validates on construction), so a shell that builds
frames from a foreign source validates them through the codec. Telemetry and
CarrierEstimate are only reported, never acted on, so their floats may be non-finite.

Frames: all positions and velocities are in the *world-aligned* axes (robots have a
compass, docs/design.md section 3), relative to the robot itself; the origin of the swarm frame
is each robot's own estimate.

Struct options, the same for every frame (`_Frame`): `array_like` (a frame is a msgpack
array of its fields: positional, no field names on the wire), `forbid_unknown_fields` (an
array longer than the frame is refused), `frozen`, and `gc=False`: frames hold only
numbers, strings, bytes and tuples of other frames, so they can never be part of a
reference cycle and the cycle collector need not track them.
"""

from __future__ import annotations

import sys
from enum import IntEnum
from typing import Annotated

from msgspec import Meta, Struct

from .wire import MAX_ID

MAX_ITEMS = 1 << 16
"""Longest array a frame may carry (sightings, packets, carriers)."""
MAX_STR = 256
"""Longest string a frame may carry [characters]."""

_FMAX = sys.float_info.max

Id = Annotated[int, Meta(ge=0, le=MAX_ID)]
"""A robot or carrier id: the u16 of the naive wire protocol's header."""
Count = Annotated[int, Meta(ge=0)]
"""A tick index or a counter."""
Finite = Annotated[float, Meta(ge=-_FMAX, le=_FMAX)]
"""A finite float: NaN and +-inf are refused (NaN fails every bound)."""
Time = Annotated[float, Meta(ge=0.0, le=_FMAX)]
"""A finite, non-negative time or duration [s]."""
Vec2 = tuple[Finite, Finite]
"""(x, y), finite."""
AnyVec2 = tuple[float, float]
"""(x, y), possibly non-finite (reported values only)."""
Text = Annotated[str, Meta(max_length=MAX_STR)]


class ObjectKind(IntEnum):
    """What a relative-position sighting saw."""

    ROBOT = 0
    CARRIER = 1


class _Frame(Struct, array_like=True, forbid_unknown_fields=True, frozen=True, gc=False):
    """The options every frame shares (module docstring)."""


class Sighting(_Frame, frozen=True):
    """One object within r_sense, as the relative position sensor reports it."""

    kind: ObjectKind
    """Robot or carrier."""
    id: Id
    """Identity of the object (robot id or carrier id): robots and carriers carry tags."""
    rel: Vec2
    """Relative position of the object's centre [m; world-aligned axes, from own centre], noisy."""


class Packet(_Frame, frozen=True):
    """One radio packet: an opaque payload of the naive wire protocol (protocol/wire.py)."""

    src: Id
    """Sending robot id. On receive the radio (world) sets it; a sender's claim is not trusted."""
    dst: Id
    """Destination robot id."""
    payload: bytes
    """Encoded wire message; its length is what the bandwidth figures count."""


class TickFrame(_Frame, frozen=True):
    """World to robot, once per physics tick: everything the robot senses this tick."""

    robot_id: Id
    tick: Count
    """Physics tick index, 0-based."""
    t: Time
    """Shared (synchronised) time [s]; timesteps are floor(t / t_node)."""
    dt: Time
    """Time since the previous frame [s]; the firmware integrates odometry over it."""
    v_sense: Vec2
    """Sensed own velocity [m/s; world-aligned], with multiplicative noise."""
    sightings: Annotated[tuple[Sighting, ...], Meta(max_length=MAX_ITEMS)] = ()
    """Robots and carriers within r_sense this tick."""
    rx: Annotated[tuple[Packet, ...], Meta(max_length=MAX_ITEMS)] = ()
    """Radio packets delivered this tick, in a deterministic order."""
    contact: Vec2 | None = None
    """Unit normal of a contact that began this tick, from the obstacle towards the robot
    [world-aligned], or None. A simulator sense, as the authors' Box2D robots had (their
    random walk reflects on it); a real robot's shell leaves it None."""


class CarrierEstimate(_Frame, frozen=True):
    """A robot's current knowledge of one carrier (DSA-KE table entry), for metrics and views."""

    id: Id
    mean: AnyVec2
    """Estimated carrier position [m; the robot's own swarm frame]."""
    sigma: float
    """Isotropic standard deviation of that estimate [m]."""
    t_observed: float
    """Time of the observation the entry came from [s]."""


class Telemetry(_Frame, frozen=True):
    """What the robot reports about itself: read by metrics and views, never by other robots."""

    p_robot: AnyVec2
    """Own position estimate in the swarm frame [m]: mu(x_ts) + p_odom."""
    sigma: float
    """Isotropic standard deviation of the current variable's belief [m]."""
    converged: bool
    """Proxy convergence flag: elapsed > beta * t_met_half."""
    n_met: int
    """Unique robots ever observed."""
    t_met_half: float | None
    """Time when n_met first exceeded half the swarm [s], or None."""
    flops: int
    """Cumulative floating-point operations, paper's accounting (belief updates + factor messages)."""
    damping_ops: int
    """Cumulative operations spent on damping (reported apart from the paper's figure)."""
    n_variables: int
    n_factors: int
    state: Text
    """Behaviour state for views: 'walk', 'converged', 'in_shape', 'seek', ..."""
    protocol_errors: int = 0
    """Cumulative malformed radio packets counted and dropped by the firmware."""
    carriers: Annotated[tuple[CarrierEstimate, ...], Meta(max_length=MAX_ITEMS)] = ()
    suspicion: Annotated[tuple[tuple[Id, Finite], ...], Meta(max_length=MAX_ITEMS)] = ()
    """The defence's detector (agent/robust.py): (robot id, score) for every robot with a
    score above 0, score 1 = the alarm level (named, its answers ignored). Empty without it."""


class Command(_Frame, frozen=True):
    """Robot to world, once per tick: what to do and what to send."""

    robot_id: Id
    tick: Count
    """The tick of the TickFrame this answers."""
    cmd_vel: Vec2
    """Commanded velocity [m/s; world-aligned], already clamped to v_max."""
    tx: Annotated[tuple[Packet, ...], Meta(max_length=MAX_ITEMS)] = ()
    """Radio packets to send now; the radio delivers them next tick if the destination is in range."""
    telemetry: Telemetry | None = None
