"""Camera tag detections <-> the firmware's sightings: the geometry both sides agree on. Sans-IO.

A DOTS robot sees other robots and carriers through fiducial tags on their sides, one
camera at a time (``camN_tags``). The firmware wants, per tick, each object within r_sense
as (kind, id, relative position of its *centre* in world-aligned axes). The tag node
(deploy/ros2/dsa_dots) turns one into the other with :func:`sightings_from_tags`; the
emulator's ROS 2 face (deploy/shells/ros_face.py) makes detections from its sightings with the
inverse, :func:`tags_from_sighting`, so that the round trip is exact.

The mapping, step by step (each a stated assumption that a robot's URDF and tag layout
settle; docs/dots.md lists them under "what only a robot can show"):

1. Optical frame -> body frame. A camera is level, at ``(x, y)`` in the body frame
   (REP 103 base_link: x forward, y left) with its optical axis at ``yaw``. A point
   (ox, oy, oz) in its optical frame (x right, y down, z forward) is forward ``oz``, left
   ``-ox`` of the camera; height is dropped.
2. Tag -> object centre. A tag sits on the object's outline with its face (its z axis)
   pointing out; the centre is ``offset`` behind the face, along the face normal projected
   on the floor (``offset`` = the robot radius, 0.125 m, or half the carrier side,
   0.175 m). A detection whose normal is near vertical uses the viewing ray instead.
3. Body -> world-aligned axes: rotate by the compass heading (0 = the arena's +x axis,
   counter-clockwise).
4. Tag id -> object: ids below ``carrier_base`` (100) are robot ids, ``carrier_base + k`` is
   carrier k. Own tags (seen in a mirror, or a misread) are dropped.
5. Range cut, as the world's sensor: a robot when its centre is within r_sense + its
   radius, a carrier when the distance to its (world-aligned, square) outline is within
   r_sense. An object seen by two cameras at once is reported once, at the mean position.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

from dsa.protocol import paper
from dsa.protocol.frames import ObjectKind, Sighting


@dataclass(frozen=True)
class Camera:
    """One level camera on the robot body."""

    name: str
    """Its tag topic in the robot's namespace, e.g. ``cam0_tags``; also the optical frame id."""
    x: float
    y: float
    """Optical centre [m; body frame, x forward, y left]."""
    yaw: float
    """Direction of the optical axis [rad; body frame, counter-clockwise from forward]."""
    hfov: float = math.pi / 2
    """Horizontal field of view [rad] (used only to simulate detections)."""


def default_cameras(n: int = 4, radius: float = 0.1) -> tuple[Camera, ...]:
    """``n`` cameras around the body looking outward, ``cam0`` forward, fields of view overlapping by half."""
    out = []
    for k in range(n):
        a = 2 * math.pi * k / n
        out.append(Camera(f"cam{k}_tags", radius * math.cos(a), radius * math.sin(a), a, 1.5 * 2 * math.pi / n))
    return tuple(out)


@dataclass(frozen=True)
class TagParams:
    """How tags map to the firmware's objects (module docstring, steps 2, 4 and 5)."""

    cameras: tuple[Camera, ...] = field(default_factory=default_cameras)
    carrier_base: int = 100
    """Tag ``carrier_base + k`` is carrier k; smaller ids are robot ids."""
    robot_offset: float = paper.ROBOT_DIAMETER / 2
    """From a robot's tag face to its centre [m]."""
    carrier_offset: float = paper.CARRIER_SIZE / 2
    """From a carrier's tag face to its centre [m]."""
    r_sense: float = paper.R_SENSE
    robot_radius: float = paper.ROBOT_DIAMETER / 2
    carrier_half_size: float = paper.CARRIER_SIZE / 2

    def camera(self, name: str) -> Camera | None:
        for c in self.cameras:
            if c.name == name or c.name.removesuffix("_tags") == name:
                return c
        return None

    def object_of(self, tag_id: int) -> tuple[ObjectKind, int]:
        if tag_id >= self.carrier_base:
            return ObjectKind.CARRIER, tag_id - self.carrier_base
        return ObjectKind.ROBOT, tag_id

    def tag_of(self, kind: ObjectKind, obj_id: int) -> int:
        return obj_id + self.carrier_base if kind == ObjectKind.CARRIER else obj_id

    def offset(self, kind: ObjectKind) -> float:
        return self.carrier_offset if kind == ObjectKind.CARRIER else self.robot_offset

    def in_range(self, kind: ObjectKind, rel: tuple[float, float]) -> bool:
        """The world's sensing rule (world/sensors.py) on a world-aligned relative position."""
        if kind == ObjectKind.CARRIER:
            h = self.carrier_half_size
            return math.hypot(max(abs(rel[0]) - h, 0.0), max(abs(rel[1]) - h, 0.0)) <= self.r_sense
        return math.hypot(*rel) <= self.r_sense + self.robot_radius


def _rot(x: float, y: float, a: float) -> tuple[float, float]:
    c, s = math.cos(a), math.sin(a)
    return c * x - s * y, s * x + c * y


def _quat_z_axis(q: Sequence[float]) -> tuple[float, float, float]:
    """The z axis of a frame rotated by quaternion (x, y, z, w)."""
    x, y, z, w = q
    n = math.sqrt(x * x + y * y + z * z + w * w)
    x, y, z, w = x / n, y / n, z / n, w / n
    return 2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)


def _optical_to_body(cam: Camera, ox: float, oz: float) -> tuple[float, float]:
    """Floor-plane direction or offset in the optical frame -> body frame (no translation)."""
    return _rot(oz, -ox, cam.yaw)


def sightings_from_tags(p: TagParams, own_id: int, heading: float,
                        detections: Iterable[tuple[Camera, Sequence]]) -> tuple[Sighting, ...]:
    """The firmware's sightings from one batch of detections (module docstring, steps 1-5).

    ``detections``: (camera, tags) pairs, tags as :class:`protocol.ros2.TagPose`-like
    objects (``id``, ``position``, ``orientation``). Sorted by (kind, id).
    """
    acc: dict[tuple[ObjectKind, int], list[tuple[float, float]]] = {}
    for cam, tags in detections:
        for t in tags:
            kind, oid = p.object_of(int(t.id))
            if kind == ObjectKind.ROBOT and oid == own_id:
                continue
            ox, _, oz = t.position
            bx, by = _optical_to_body(cam, ox, oz)
            bx, by = bx + cam.x, by + cam.y
            nx, _, nz = _quat_z_axis(t.orientation)
            ux, uy = _optical_to_body(cam, nx, nz)
            norm = math.hypot(ux, uy)
            if norm < 0.1:  # face seen from above or below: use the viewing ray
                ux, uy = bx - cam.x, by - cam.y
                norm = math.hypot(ux, uy)
                if norm == 0.0:
                    continue
                ux, uy = -ux, -uy  # the ray points into the object; the face normal out of it
            off = p.offset(kind)
            cx, cy = bx - off * ux / norm, by - off * uy / norm
            rel = _rot(cx, cy, heading)
            if p.in_range(kind, rel):
                acc.setdefault((kind, oid), []).append(rel)
    out = []
    for (kind, oid), rels in sorted(acc.items()):
        n = len(rels)
        out.append(Sighting(kind, oid, (sum(r[0] for r in rels) / n, sum(r[1] for r in rels) / n)))
    return tuple(out)


def camera_for(p: TagParams, rel_body: tuple[float, float]) -> Camera | None:
    """The camera whose field of view holds a body-frame direction (seen from the camera)."""
    best, best_off = None, math.inf
    for c in p.cameras:
        a = math.atan2(rel_body[1] - c.y, rel_body[0] - c.x) - c.yaw
        off = abs(math.atan2(math.sin(a), math.cos(a)))
        if off <= c.hfov / 2 and off < best_off:
            best, best_off = c, off
    return best


def tags_from_sighting(p: TagParams, heading: float, s: Sighting):
    """The inverse (for simulation): (camera, id, optical position, optical orientation) or None.

    The tag faces the camera: it sits on the object's outline on the line from the object's
    centre to the camera, so :func:`sightings_from_tags` gives back ``s.rel`` exactly.
    """
    cx, cy = _rot(s.rel[0], s.rel[1], -heading)
    cam = camera_for(p, (cx, cy))
    if cam is None:
        return None
    dx, dy = cam.x - cx, cam.y - cy  # from the centre towards the camera: the face normal
    d = math.hypot(dx, dy)
    off = p.offset(s.kind)
    if d <= off:
        return None  # the camera is inside the object's outline: nothing to see
    ux, uy = dx / d, dy / d
    tx, ty = cx + off * ux, cy + off * uy
    # body -> optical: forward f, left l relative to the camera -> (ox, oz) = (-l, f)
    f, left = _rot(tx - cam.x, ty - cam.y, -cam.yaw)
    nf, nl = _rot(ux, uy, -cam.yaw)
    # the tag's z axis in the optical frame is (-nl, 0, nf): a rotation about optical y
    theta = math.atan2(-nl, nf)
    q = (0.0, math.sin(theta / 2), 0.0, math.cos(theta / 2))
    return cam, p.tag_of(s.kind, s.id), (-left, 0.0, f), q
