"""Convergence figures of an r_error series: r_error itself, t_conv, t_settle, and the beta check.

The definitions are world/metrics.py's (its docstring); Metrics applies them tick by tick to
the whole swarm, Convergence to the honest robots of a run with adversaries, and the functions
here to a series after the fact (tests, the ROS 2 face).
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np

MIN_ROBOTS_FOR_R_ERROR = 2
"""r_error needs a shared frame: at least two robots in it."""


def r_error_of(gt: np.ndarray, p_robot: np.ndarray) -> float:
    """mean_i |o_i - mean_j o_j| with o = gt - p_robot; rows are robots. NaN for fewer than two."""
    if len(gt) < MIN_ROBOTS_FOR_R_ERROR:
        return math.nan
    o = gt - p_robot
    d = o - o.mean(axis=0)
    return float(np.sqrt((d * d).sum(axis=1)).mean())


def t_conv_of(r_error: Iterable[float], dt: float, threshold: float, ticks: int) -> float | None:
    """Time of the tick on which r_error has been below threshold on `ticks` ticks in total."""
    count = 0
    for k, r in enumerate(r_error):
        if r < threshold:
            count += 1
            if count >= ticks:
                return k * dt
    return None


def t_settle_of(r_error: Iterable[float], dt: float, threshold: float, seconds: float) -> float | None:
    """Start of the first run of consecutive below-threshold ticks lasting `seconds`."""
    need = max(1, round(seconds / dt))
    start, run = 0, 0
    for k, r in enumerate(r_error):
        if r < threshold:
            if run == 0:
                start = k
            run += 1
            if run >= need:
                return start * dt
        else:
            run = 0
    return None


def proxy_after_conv_fraction(t_met_half: Iterable[float | None], beta: float, t_conv: float | None) -> float | None:
    """Fraction of robots with beta * t_met_half > t_conv (never met half: counts as exceeding)."""
    vals = list(t_met_half)
    if t_conv is None or not vals:
        return None
    ok = sum(1 for t in vals if t is None or beta * t > t_conv)
    return ok / len(vals)


class Convergence:
    """t_conv and t_settle of one r_error series, fed tick by tick (the honest robots')."""

    def __init__(self, threshold: float, conv_ticks: int, settle_ticks: int, hz: float) -> None:
        self.threshold, self.conv_ticks, self.settle_ticks, self.hz = threshold, conv_ticks, settle_ticks, hz
        self.t_conv: float | None = None
        self.t_settle: float | None = None
        self.n = self._below = self._run = self._run_start = 0
        self.last = self.min = math.inf

    def add(self, tick: int, r: float) -> None:
        if not math.isfinite(r):
            r = math.inf
        self.n += 1
        self.last = r
        self.min = min(self.min, r)
        if r < self.threshold:
            self._below += 1
            if self.t_conv is None and self._below >= self.conv_ticks:
                self.t_conv = tick / self.hz
            if self._run == 0:
                self._run_start = tick
            self._run += 1
            if self.t_settle is None and self._run >= self.settle_ticks:
                self.t_settle = self._run_start / self.hz
        else:
            self._run = 0
