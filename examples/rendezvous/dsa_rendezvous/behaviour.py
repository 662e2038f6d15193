"""The `rendezvous` behaviour: DSA-RW until converged, then drive to TARGET in the shared frame.

It follows the behaviour contract (dsa.agent.behaviours.BehaviourProtocol): built once per
robot as ``Rendezvous(params, rng)``; ``command(senses)`` returns a finite velocity of norm at
most ``params.v_max``; its randomness is the walk's, from the generator it is given; no I/O,
no clock (time is ``senses.t``). It imports only what a robot has (dsa.agent), so the same
code runs in `dsa sim`, in `dsa run` and on a DOTS robot.
"""

from __future__ import annotations

import math

import numpy as np

from dsa.agent.behaviours import Behaviour, Senses
from dsa.agent.firmware_params import FirmwareParams

from . import TARGET

ARRIVED_M = 0.15
"""Closer than this to TARGET [m; swarm frame] a robot stops: the swarm packs around it."""
GAIN_PER_S = 1.0
"""Approach speed per metre of distance [1/s], capped at v_fast: robots slow down as they arrive."""


class Rendezvous(Behaviour):
    """Walk at v_fast while the frame forms; then head for TARGET, slowing down near it."""

    name = "rendezvous"

    def __init__(self, p: FirmwareParams, rng: np.random.Generator) -> None:
        super().__init__(p, rng)

    def command(self, s: Senses) -> tuple[float, float]:
        if not s.converged:  # before convergence p_robot is not yet in a shared frame
            self.state = "walk"
            return self._walk(s, self.p.v_fast)
        dx, dy = TARGET[0] - s.p_robot[0], TARGET[1] - s.p_robot[1]
        dist = math.hypot(dx, dy)
        if dist < ARRIVED_M:
            self.state = "arrived"
            return 0.0, 0.0
        self.state = "seek"
        speed = min(self.p.v_fast, GAIN_PER_S * dist)
        return speed * dx / dist, speed * dy / dist
