"""DSA-SF: the shape functions, the world's shape metrics, and a short shape-formation run."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dsa.protocol import shapes
from dsa.protocol.errors import SettingsError
from dsa.protocol.frames import Command, Telemetry
from dsa.runners.inprocess import run_inprocess
from dsa.settings import make_settings
from dsa.world.core import World
from dsa.world.shape_metrics import shape_formation_of
from dsa.world.world_params import WorldParams

# (x, y) inside / outside each default shape, worked out by hand from docs/design.md section 6.
POINTS = {
    "circle": ([(2.0, 0.0), (0.0, -2.4), (1.5, 1.5)], [(0.0, 0.0), (0.0, 2.6), (1.0, 1.0), (1.65, 0.0)]),
    "horizontal_bar": ([(0.0, 0.0), (2.9, 0.5), (-2.9, -0.5)], [(0.0, 0.7), (3.1, 0.0), (0.0, -0.65)]),
    "vertical_bar": ([(0.0, 0.0), (0.5, 2.9), (-0.5, -2.9)], [(0.7, 0.0), (0.0, 3.1), (-0.65, 0.0)]),
    # x = 0: bands 1.5 < y < 2.5 and -1.5 < y < -0.5; x = pi/2 (cos = -1): 0.5 < y < 1.5, -2.5 < y < -1.5
    "wavy": ([(0.0, 2.0), (0.0, -1.0), (math.pi / 2, 1.0), (-math.pi / 2, -2.0)],
             [(0.0, 0.0), (0.0, 1.2), (math.pi / 2, 2.0), (2.1, 2.0), (0.0, -2.0)]),
    "cross": ([(1.0, 1.0), (1.0, -1.0), (-1.6, 1.6), (0.3, 0.0)], [(1.5, 0.0), (2.0, 2.0), (0.0, 2.0)]),
    "square_ring": ([(1.5, 0.0), (0.0, -1.9), (1.9, 1.9), (-1.2, 1.0)], [(0.0, 0.0), (2.1, 0.0), (0.9, 0.5)]),
}


@pytest.mark.parametrize("name", shapes.DEFAULT_SCHEDULE)
def test_default_shapes_contain_the_points_they_should(name):
    fn = shapes.shape_function(name)
    inside, outside = POINTS[name]
    for x, y in inside:
        assert bool(fn(x, y)), (name, x, y)
    for x, y in outside:
        assert not bool(fn(x, y)), (name, x, y)
    # vectorised on arrays, as the world uses them, agrees point by point
    pts = np.array(inside + outside)
    assert fn(pts[:, 0], pts[:, 1]).tolist() == [True] * len(inside) + [False] * len(outside)


def test_shape_parameters_and_schedule():
    assert shapes.parse_schedule("circle:r_in=1:r_out=1.5, cross") == (
        ("circle", (("r_in", 1.0), ("r_out", 1.5))), ("cross", ()))
    fn = shapes.shape_function("circle", {"r_in": 1.0, "r_out": 1.5})
    assert fn(1.2, 0.0) and not fn(2.0, 0.0)
    with pytest.raises(SettingsError, match="no parameter"):
        shapes.parse_schedule("circle:radius=2")
    with pytest.raises(SettingsError, match="unknown shape 'blob'"):
        shapes.parse_schedule("blob")
    sched = shapes.schedule_or_default(())
    assert [n for n, _ in sched] == list(shapes.DEFAULT_SCHEDULE)
    assert [shapes.shape_at(sched, 60.0, t) for t in (0.0, 59.9, 60.0, 359.9, 360.0)] == [0, 0, 1, 5, 0]


# --- the world's shape metric -----------------------------------------------------------------


def _tel(p_robot, converged=True) -> Telemetry:
    return Telemetry(p_robot=tuple(map(float, p_robot)), sigma=0.05, converged=converged, n_met=0,
                     t_met_half=1.0, flops=0, damping_ops=0, n_variables=1, n_factors=1, state="walk")


def test_world_maps_ground_truth_through_the_swarms_mean_origin():
    p = WorldParams(n_robots=4, arena=7.5, shapes=(("circle", ()),))
    w = World(p, 0)
    gt = np.array([[2.0, 0.0], [-2.0, 0.0], [0.0, 0.0], [0.0, 3.0]])
    w.teleport(gt)
    off = np.array([0.3, -0.2])  # a common frame offset: every robot agrees, the swarm frame is fine
    est = gt - off
    est[1] = est[1] + [4.0, 0.0]  # ... except robot 1, which believes it is at (2.3, 0.2) - inside
    w.frames()
    w.step({i: Command(i, 0, (0.0, 0.0), (), _tel(est[i])) for i in range(4)})
    ts = w.timeseries()
    # mean origin = off + (-1, 0): q = gt - mean origin = (3.7, .2), (-0.3, .2), (0.7, .2), (0.7, 3.2)
    assert ts["in_shape_fraction"][0] == 0.0
    # what the robots believe: robot 0 (2.3, .2) and robot 1 (2.3, .2) inside
    assert ts["shape_believed_fraction"][0] == 0.5
    assert ts["shape_index"][0] == 0
    # the reachable arena in the shared frame: the annulus is wholly inside it
    area = math.pi * (2.5 ** 2 - 1.7 ** 2) / (7.5 - 0.25) ** 2
    assert ts["shape_random_fraction"][0] == pytest.approx(area, abs=0.005)
    assert w.results()["shape_formation"][0]["name"] == "circle"


def test_no_shape_columns_without_a_schedule():
    w = World(WorldParams(n_robots=2), 0)
    w.frames()
    w.step({})
    assert math.isnan(w.timeseries()["in_shape_fraction"][0])
    assert "shape_formation" not in w.results()


def test_time_to_form_is_the_rise_to_the_steady_level_above_random():
    t = np.arange(0, 1200) / 10.0  # 120 s at 10 Hz, two 60 s shapes
    frac = np.full_like(t, 0.2)
    ramp = (t >= 10) & (t < 60)
    frac[ramp] = np.minimum(0.2 + 0.02 * (t[ramp] - 10), 0.6)  # 0.2 -> 0.6 between 10 s and 30 s
    ts = {"t": t, "in_shape_fraction": frac, "shape_random_fraction": np.full_like(t, 0.2),
          "n_alive": np.full_like(t, 150.0)}
    sched = (("circle", ()), ("cross", ()))
    first, second = shape_formation_of(ts, sched, 60.0, 0.8, 10.0, 120.0)
    # threshold 0.2 + 0.8 * (0.6 - 0.2) = 0.52, reached 16 s after the swarm converged at 10 s
    assert first["t_from_s"] == 10.0 and first["threshold"] == pytest.approx(0.52)
    assert first["t_form_s"] == pytest.approx(16.0, abs=0.11)
    assert first["fraction_steady"] == pytest.approx(0.6) and first["complete"]
    # the second shape stays at the random level: not formed
    assert second["name"] == "cross" and second["t_from_s"] == 60.0 and second["t_form_s"] is None
    # nobody converged: no formation time at all
    assert all(o["t_from_s"] is None for o in shape_formation_of(ts, sched, 60.0, 0.8, None, 120.0))


# --- end to end -------------------------------------------------------------------------------


def test_a_short_shapes_run_rises_above_the_random_level_after_convergence():
    """12 robots in a 4 m arena, one horizontal bar for the whole run. While the robots walk
    (not converged) the true in-shape fraction is about what random placement gives; once the
    frame has converged and the robots use it, those that believe they are in the bar slow
    down and aggregate, and the true fraction climbs well above random."""
    s = make_settings("shapes", seed=3, duration=90, robots=12, arena=4.0,
                      shapes="horizontal_bar:half_width=0.4", shape_interval=1000.0)
    r = run_inprocess(s)
    res = r.summary()
    ts = r.world.timeseries()
    t, frac, rand = ts["t"], ts["in_shape_fraction"], ts["shape_random_fraction"]
    assert res["t_conv_s"] is not None and res["t_conv_s"] < 60
    assert np.mean(rand) == pytest.approx(0.8 / 3.75, abs=0.02)  # the bar's share of the reachable arena
    nobody = ts["converged_fraction"] == 0
    assert np.mean(frac[nobody]) < np.mean(rand) + 0.1
    late = t >= 75
    assert np.all(ts["converged_fraction"][late] >= 0.5)
    assert np.mean(frac[late]) > np.mean(rand[late]) + 0.12
    (occ,) = res["shape_formation"]
    assert occ["name"] == "horizontal_bar" and not occ["complete"]
