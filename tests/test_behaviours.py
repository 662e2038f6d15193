"""DSA-RW's readings of "collisions are treated as ballistic" (agent/behaviours.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dsa.agent.behaviours import RandomWalk
from dsa.agent.firmware_params import FirmwareParams


def _walker(mode: str, heading: float) -> RandomWalk:
    w = RandomWalk(FirmwareParams(rw_collision=mode), np.random.default_rng(0))
    w.direction(0.0, (0.0, 0.0), 0.5)  # first leg
    w.leg_end = 100.0
    w._turn(heading)
    return w


@pytest.mark.parametrize("heading, normal, expect", [
    (0.0, (-1.0, 0.0), math.pi),                             # head-on into a wall: straight back
    (math.radians(30), (-1.0, 0.0), math.radians(150)),     # slanted: angle of incidence kept
    (math.radians(-90), (0.0, 1.0), math.radians(90)),       # into a floor-side wall
    (math.radians(45), (-math.sqrt(0.5), -math.sqrt(0.5)), math.radians(-135)),
])
def test_contact_reflects_the_heading_specularly(heading, normal, expect):
    w = _walker("contact", heading)
    ux, uy = w.direction(1.0, (0.0, 0.0), 0.5, normal)
    assert math.atan2(uy, ux) == pytest.approx(math.atan2(math.sin(expect), math.cos(expect)), abs=1e-9)
    assert w.reflections == 1 and w.leg_end == 100.0  # the leg's timer runs on


def test_contact_from_behind_does_not_turn_the_walker():
    w = _walker("contact", 0.0)
    assert w.direction(1.0, (0.5, 0.0), 0.5, (1.0, 0.0)) == pytest.approx((1.0, 0.0))  # pushed from behind
    assert w.reflections == 0


def test_other_readings_ignore_the_contact_sense():
    for mode in ("reflect", "push"):
        w = _walker(mode, 0.0)
        assert w.direction(1.0, (0.5, 0.0), 0.5, (-1.0, 0.0)) == pytest.approx((1.0, 0.0))
        assert w.reflections == 0


def test_contact_reflection_in_a_whole_run_keeps_walkers_off_the_walls():
    """10 walkers, 60 s: with reflection on contact they spend less time pressed against a
    wall than walkers that keep pushing (the 'ballistic' reading's purpose)."""
    from dsa.runners.inprocess import run_inprocess
    from dsa.settings import make_settings

    def wall_time(mode: str) -> float:
        s = make_settings(duration=60.0, seed=2, rw_collision=mode)
        res = run_inprocess(s)
        pos = res.world.robot_rows()
        gt = np.column_stack([pos["gt_x"], pos["gt_y"]])
        near = np.abs(gt).max(axis=1) > 2.5 - 0.125 - 0.01
        if mode == "contact":
            assert sum(fw.behaviour.walk.reflections for fw in res.firmware.values()) > 10
        return float(near.mean())

    assert wall_time("contact") < 0.5 * wall_time("push")
