"""The `rendezvous_spread` metric: how tightly the swarm has gathered at TARGET, from ground truth.

The swarm's shared frame sits somewhere in the world; robot i's frame origin in world
coordinates is o_i = truth_i - estimate_i, and the frame the swarm agrees on is their mean
(the same o as r_error's). TARGET in the world is then mean(o) + TARGET. The metric follows
the per-tick metric contract (dsa.world.tick_metrics.TickMetric): ground truth only, no
I/O, no randomness; NaN until some robot has reported an estimate.
"""

from __future__ import annotations

import math

import numpy as np

from dsa.world.tick_metrics import TickTruth
from dsa.world.world_params import WorldParams

from . import TARGET

WITHIN_M = 0.5
"""The radius of the within_0.5m column [m]."""


class Spread:
    """Columns: spread_m, the live robots' mean true distance to TARGET [m]; within_0.5m, the
    fraction of them within WITHIN_M of it."""

    columns = ("spread_m", "within_0.5m")

    def __init__(self, params: WorldParams) -> None:
        self.params = params

    def __call__(self, truth: TickTruth) -> tuple[float, float]:
        known = truth.alive & np.isfinite(truth.estimates).all(axis=1)
        if not known.any():
            return math.nan, math.nan
        origin = (truth.positions[known] - truth.estimates[known]).mean(axis=0)
        target = origin + np.asarray(TARGET)
        d = np.hypot(*(truth.positions[truth.alive] - target).T)
        return float(d.mean()), float((d < WITHIN_M).mean())
