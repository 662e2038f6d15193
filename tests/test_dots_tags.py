"""protocol/tags.py: tag detections in a camera's optical frame -> the firmware's sightings."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dsa.protocol import ros2
from dsa.protocol import tags as tg
from dsa.protocol.frames import ObjectKind, Sighting

P = tg.TagParams()


def detect(heading, s):
    d = tg.tags_from_sighting(P, heading, s)
    if d is None:
        return None
    cam, tid, pos, q = d
    return cam, [ros2.TagPose(tid, pos, q)]


def test_a_tag_straight_ahead_of_the_forward_camera():
    # robot 2's tag 0.3 m in front of cam0 (forward, mounted 0.1 m ahead of the centre), facing it
    cam = P.camera("cam0_tags")
    t = ros2.TagPose(2, (0.0, 0.0, 0.3), (0.0, 1.0, 0.0, 0.0))  # tag z axis = optical -z: towards the camera
    (s,) = tg.sightings_from_tags(P, 0, 0.0, [(cam, [t])])
    assert (s.kind, s.id) == (ObjectKind.ROBOT, 2)
    assert s.rel == pytest.approx((0.1 + 0.3 + 0.125, 0.0))  # centre behind the face by the radius
    (s,) = tg.sightings_from_tags(P, 0, math.pi / 2, [(cam, [t])])  # heading +y: world-aligned
    assert s.rel == pytest.approx((0.0, 0.525))


def test_round_trip_ids_range_and_own_tags():
    rng = np.random.default_rng(5)
    for _ in range(500):
        h = rng.uniform(-math.pi, math.pi)
        kind = ObjectKind(int(rng.integers(0, 2)))
        a, r = rng.uniform(-math.pi, math.pi), rng.uniform(0.3, 0.7)
        s = Sighting(kind, int(rng.integers(1, 30)), (r * math.cos(a), r * math.sin(a)))
        d = detect(h, s)
        if d is None:  # a camera inside the other's outline: nothing to see
            assert r < 0.1 + 0.175 + 0.01
            continue
        cam, tl = d
        assert tl[0].id == (s.id + 100 if kind == ObjectKind.CARRIER else s.id)
        out = tg.sightings_from_tags(P, 0, h, [(cam, tl)])
        if P.in_range(kind, s.rel):
            assert len(out) == 1 and (out[0].kind, out[0].id) == (kind, s.id)
            assert out[0].rel == pytest.approx(s.rel, abs=1e-9)
        else:
            assert out == ()
    own = Sighting(ObjectKind.ROBOT, 0, (0.3, 0.0))
    assert tg.sightings_from_tags(P, 0, 0.0, [detect(0.0, own)]) == ()


def test_two_cameras_see_one_robot_once_at_the_mean():
    s = Sighting(ObjectKind.ROBOT, 4, (0.35, 0.0))
    cam, tl = detect(0.0, s)
    t2 = ros2.TagPose(4, (tl[0].position[0] + 0.02, 0.0, tl[0].position[2]), tl[0].orientation)
    (out,) = tg.sightings_from_tags(P, 0, 0.0, [(cam, tl), (cam, [t2])])
    assert out.rel[0] == pytest.approx(0.35) and out.rel[1] == pytest.approx(-0.01)


def test_default_cameras_cover_every_direction():
    for a in np.linspace(-math.pi, math.pi, 73):
        assert tg.camera_for(P, (0.5 * math.cos(a), 0.5 * math.sin(a))) is not None
