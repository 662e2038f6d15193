"""agent/behaviour_arrays.py's check of a velocity is Firmware.step's (its rule 4), message and all.

The behaviours on arrays are held to Firmware.step bit for bit by tests/test_swarm_behaviours.py;
here the one piece those runs never reach: a velocity that is not finite or too fast, which the
built-ins never return but an estimate gone wrong could make.
"""

from __future__ import annotations

import math

import pytest

from dsa.agent import behaviours
from dsa.agent.behaviour_arrays import checked_velocity
from dsa.agent.firmware import Firmware
from dsa.agent.firmware_params import FirmwareParams
from dsa.protocol.errors import PluginError
from dsa.protocol.frames import TickFrame


class _Returns(behaviours.Behaviour):
    """Returns the velocity it is given, so Firmware.step's own check judges it."""

    velocity = (0.0, 0.0)

    def command(self, s: behaviours.Senses) -> tuple[float, float]:
        return self.velocity


def _firmware_says(velocity: tuple[float, float]) -> tuple[float, float] | str:
    fw = Firmware(0, 1, FirmwareParams(v_max=1.0, v_fast=1.0, v_slow=0.5))
    fw.behaviour = _Returns(fw.p, fw.rng)
    fw.behaviour.velocity = velocity  # type: ignore[attr-defined]
    try:
        return fw.step(TickFrame(0, 7, 0.0, 1 / 60, (0.0, 0.0))).cmd_vel
    except PluginError as exc:
        return str(exc)


def _arrays_say(velocity: tuple[float, float]) -> tuple[float, float] | str:
    fw = Firmware(0, 1, FirmwareParams(v_max=1.0, v_fast=1.0, v_slow=0.5))
    try:
        return checked_velocity(*velocity, fw, 7)
    except PluginError as exc:
        return str(exc)


@pytest.mark.parametrize("velocity", [(0.3, -0.4), (1.0, 0.0), (0.6, 0.8 * (1 + 5e-7)), (2.0, 0.0), (math.nan, 0.0),
                                      (math.inf, 0.0), (0.0, 0.0)])
def test_checked_velocity_is_firmware_steps_check(velocity: tuple[float, float]) -> None:
    fw_says, arrays_say = _firmware_says(velocity), _arrays_say(velocity)
    if isinstance(fw_says, str):
        assert arrays_say == fw_says  # the same PluginError: behaviour, robot, tick, problem
    else:
        assert arrays_say == fw_says  # the same floats: kept, or scaled back to v_max
    if velocity == (0.6, 0.8 * (1 + 5e-7)):
        assert arrays_say != velocity and math.hypot(*arrays_say) <= 1.0  # within the slack: scaled
