"""Shape metrics: how much of the swarm stands inside the shape in force, and whether it formed.

The definitions (in_shape_fraction, shape_believed_fraction, shape_random_fraction,
shape_formation) are world/metrics.py's, under "shapes" in its docstring; Metrics samples
ShapeScore at metrics_hz and calls shape_formation_of for the summary.

Why enrichment: a fraction alone cannot say whether a shape formed, since a uniform scatter
already puts the shape's area share of the swarm inside it (12.8 % for a bar, 20 % for the
ring). Enrichment = in-shape fraction / that share is 1 when nothing formed, and the level a
shape must reach (WorldParams.shape_enrichment_level, 3) is far outside what a random walk
gives (docs/decisions.md#d98).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from dsa.protocol import shapes as _shapes
from dsa.world.world_params import WorldParams

SHAPE_GRID = 80
"""Grid points per side for the random-placement level (cell 0.09 m in a 7.5 m arena)."""
SHAPE_STEADY_SHARE = 0.25
"""The steady level of a shape is the mean in-shape fraction over this last share of it."""
SHAPE_SIGNIFICANCE = 3.0
"""A shape counts as formed only if its steady level beats random by this many binomial sd."""
SHAPE_HOLD_S = 5.0
"""An enrichment level counts as reached when it holds on every sample of this long [s]: one
sample over it is a fluctuation (the fraction of 150 robots has a binomial sd near 4 %)."""
SHAPE_MOMENTS_S = (0.0, 20.0, 40.0)
"""Times into an occurrence [s] at which the enrichment is reported (the paper's snapshots)."""


class ShapeScore:
    """The shape in force and its three fractions, from ground truth and p_robot (world/metrics.py)."""

    def __init__(self, p: WorldParams) -> None:
        self.schedule = p.shapes
        self.interval = p.shape_interval
        self.fns = [_shapes.shape_function(n, dict(kv)) for n, kv in p.shapes]
        b = 0.5 * p.arena - p.robot_radius  # robot centres stay within [-b, b]^2
        g = (np.arange(SHAPE_GRID) + 0.5) / SHAPE_GRID * 2.0 * b - b
        gx, gy = np.meshgrid(g, g)
        self.gx, self.gy = gx.ravel(), gy.ravel()

    def index(self, t: float) -> int:
        return _shapes.shape_at(self.schedule, self.interval, t)

    def sample(self, t: float, gt: np.ndarray, p_robot: np.ndarray) -> tuple[int, float, float, float]:
        """(shape index, in-shape, believed, random) for robots gt (n, 2) with estimates p_robot."""
        k = self.index(t)
        fn = self.fns[k]
        ok = np.isfinite(p_robot).all(axis=1)
        if not ok.any():
            return k, math.nan, math.nan, math.nan
        gt, p_robot = gt[ok], p_robot[ok]
        origin = (gt - p_robot).mean(axis=0)  # the swarm's mean origin in world coordinates
        q = gt - origin
        inside = float(np.count_nonzero(fn(q[:, 0], q[:, 1]))) / len(q)
        believed = float(np.count_nonzero(fn(p_robot[:, 0], p_robot[:, 1]))) / len(q)
        rand = float(np.count_nonzero(fn(self.gx - origin[0], self.gy - origin[1]))) / len(self.gx)
        return k, inside, believed, rand


def time_to_level(t: np.ndarray, e: np.ndarray, level: float, hold_s: float = SHAPE_HOLD_S) -> float | None:
    """The first sample time from which e stays at or above level for hold_s (every sample of
    [t_k, t_k + hold_s] up to the series' end), or None. NaN samples break a hold."""
    ok = np.isfinite(e) & (e >= level)
    for k in np.flatnonzero(ok):
        w = (t >= t[k]) & (t <= t[k] + hold_s)
        if t[k] + hold_s <= t[-1] + 1e-9 and ok[w].all():
            return float(t[k])
    return None


def enrichment_of(ts: Mapping[str, np.ndarray], start: float, end: float, level: float) -> dict[str, Any]:
    """Enrichment (in-shape fraction / the shape's area share) of one occurrence [start, end).

    share is the mean of shape_random_fraction over it; enrichment_at the value at the sample
    nearest each of SHAPE_MOMENTS_S after start; enrichment_final the last sample's;
    t_enriched_s the time from start until level holds for SHAPE_HOLD_S (time_to_level)."""
    t = np.asarray(ts["t"], dtype=float)
    m = (t >= start) & (t < end) & np.isfinite(np.asarray(ts["in_shape_fraction"], dtype=float))
    out: dict[str, Any] = {"share": None, "enrichment_at": {}, "enrichment_final": None,
                           "enrichment_level": level, "t_enriched_s": None}
    if not m.any():
        return out
    tw = t[m]
    share = float(np.mean(np.asarray(ts["shape_random_fraction"], dtype=float)[m]))
    if not share > 0.0:
        return out
    e = np.asarray(ts["in_shape_fraction"], dtype=float)[m] / share
    out["share"] = share
    out["enrichment_at"] = {f"{dt:g}": float(e[int(np.argmin(np.abs(tw - start - dt)))])
                            for dt in SHAPE_MOMENTS_S if start + dt < end}
    out["enrichment_final"] = float(e[-1])
    hit = time_to_level(tw, e, level)
    out["t_enriched_s"] = None if hit is None else hit - start
    return out


def shape_formation_of(ts: Mapping[str, np.ndarray], schedule, interval: float, level: float,
                       t_all_converged: float | None, t_end: float,
                       enrichment_level: float = 3.0) -> list[dict[str, Any]]:
    """Per shape occurrence in [0, t_end): when it formed (world/metrics.py's docstring, "shapes").

    ts needs the columns t, shape_index, in_shape_fraction, shape_random_fraction, n_alive.
    Every occurrence carries its enrichment (enrichment_of); `converged_start` says whether
    the swarm had all converged when it began (the ones a verdict on formation judges).
    """
    t = np.asarray(ts["t"])
    frac = np.asarray(ts["in_shape_fraction"])
    rand = np.asarray(ts["shape_random_fraction"])
    n_alive = np.asarray(ts["n_alive"])
    out: list[dict[str, Any]] = []
    k = 0
    while k * interval < t_end:
        start, end = k * interval, min((k + 1) * interval, t_end)
        name = schedule[k % len(schedule)][0]
        rec: dict[str, Any] = {"occurrence": k, "name": name, "t_start_s": start, "t_end_s": end,
                               "complete": end >= (k + 1) * interval - 1e-9, "t_from_s": None,
                               "t_form_s": None, "fraction_random": None, "fraction_steady": None,
                               "fraction_final": None, "threshold": None}
        rec["converged_start"] = t_all_converged is not None and t_all_converged <= start
        rec.update(enrichment_of(ts, start, end, enrichment_level))
        out.append(rec)
        k += 1
        m = (t >= start) & (t < end) & np.isfinite(frac)
        if m.any():
            rec["fraction_final"] = float(frac[m][-1])
        if t_all_converged is None or t_all_converged >= end:
            continue
        t_from = max(start, t_all_converged)
        rec["t_from_s"] = t_from
        w = m & (t >= t_from)
        if not w.any():
            continue
        tw, fw, rw = t[w], frac[w], rand[w]
        f_rand = float(np.mean(rw))
        last = tw >= end - SHAPE_STEADY_SHARE * (end - t_from)
        last[-1] = True  # a window shorter than one sample still has its last sample
        steady = float(np.mean(fw[last]))
        n = float(np.mean(n_alive[w]))
        rec["fraction_random"] = f_rand
        rec["fraction_steady"] = steady
        sd = math.sqrt(max(f_rand * (1.0 - f_rand), 0.0) / max(n, 1.0))
        if steady - f_rand <= SHAPE_SIGNIFICANCE * sd:
            continue  # no shape to speak of
        thr = f_rand + level * (steady - f_rand)
        rec["threshold"] = thr
        hit = np.flatnonzero(fw >= thr)
        if len(hit):
            rec["t_form_s"] = float(tw[hit[0]] - t_from)
    return out

