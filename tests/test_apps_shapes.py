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


def test_enrichment_is_the_fraction_over_the_shapes_share_and_its_level_must_hold():
    t = np.arange(0, 1200) / 10.0  # 120 s at 10 Hz, two 60 s shapes
    share = 0.15
    frac = np.full_like(t, share)
    rise = (t >= 5) & (t < 60)
    frac[rise] = np.minimum(share * (1 + 0.2 * (t[rise] - 5)), 0.6)  # x1 at 5 s, x3 at 15 s, x4 from 20 s
    frac[(t >= 12) & (t < 12.05)] = 0.5  # a single sample over x3 before the climb gets there
    frac[(t >= 60) & (t < 63)] = 0.5  # the second shape: x3.3 for 3 s only, then back to x1
    ts = {"t": t, "in_shape_fraction": frac, "shape_random_fraction": np.full_like(t, share),
          "n_alive": np.full_like(t, 150.0)}
    first, second = shape_formation_of(ts, (("circle", ()), ("cross", ())), 60.0, 0.8, 0.0, 120.0, 3.0)
    assert first["share"] == pytest.approx(share)
    assert first["enrichment_at"]["0"] == pytest.approx(1.0)
    assert first["enrichment_at"]["20"] == pytest.approx(4.0)
    assert first["enrichment_final"] == pytest.approx(4.0)
    # x3 is first held for 5 s from 15 s (the lone sample at 12 s is not a formation)
    assert first["t_enriched_s"] == pytest.approx(15.0, abs=0.11)
    assert first["converged_start"] and second["converged_start"]
    # 3 s over the level is not 5 s: the second shape never formed, though it touched x3.3
    assert second["t_enriched_s"] is None and second["enrichment_at"]["0"] == pytest.approx(0.5 / share)
    # a swarm that converged at 30 s: the first occurrence did not start converged, the second did
    late = shape_formation_of(ts, (("circle", ()), ("cross", ())), 60.0, 0.8, 30.0, 120.0, 3.0)
    assert [o["converged_start"] for o in late] == [False, True]


def test_time_to_level_needs_the_whole_hold_inside_the_series():
    from dsa.world.shape_metrics import time_to_level

    t = np.arange(0.0, 10.0)
    assert time_to_level(t, np.array([1, 1, 3, 3, 3, 3, 3, 3, 1, 1.0]), 3.0, 5.0) == 2.0
    assert time_to_level(t, np.array([1, 1, 3, 3, 3, 3, 3, np.nan, 3, 3.0]), 3.0, 5.0) is None
    assert time_to_level(t, np.array([1, 1, 1, 1, 1, 1, 3, 3, 3, 3.0]), 3.0, 5.0) is None  # runs out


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


def _shapes_record(seed: int, formed: set[str], t_all: float = 60.0) -> dict:
    """A shapes run's record as the sweep caches it: circle then cross, every robot converged at
    t_all; each shape after 60 s climbs from x1 to x4 in 20 s if it is in `formed`, else stays x1."""
    t = np.arange(0.0, 180.0)
    share = 0.2
    names = ["circle", "cross", "circle"]
    frac = np.full_like(t, share)
    for k, name in enumerate(names):
        w = (t >= 60 * k) & (t < 60 * (k + 1))
        if k and name in formed:
            frac[w] = share * np.minimum(1 + 0.15 * (t[w] - 60 * k), 4.0)
    ts = {"t": t, "in_shape_fraction": frac, "shape_random_fraction": np.full_like(t, share),
          "n_alive": np.full_like(t, 150.0)}
    occ = shape_formation_of(ts, (("circle", ()), ("cross", ())), 60.0, 0.8, t_all, 180.0, 3.0)
    spec = {"scenario": "shapes", "seed": seed, "robots": 150, "arena": 7.5, "shapes": "circle,cross",
            "shape_interval": 60.0, "duration": 180.0}
    return {"spec": spec, "result": {"t_conv_s": 30.0, "t_all_converged_s": t_all, "simulated_s": 180.0,
                                     "shape_formation": occ, "timeseries": {k: list(v) for k, v in ts.items()}}}


def test_the_shape_verdict_judges_enrichment_in_every_seed():
    from dsa.experiments.shapes import Shapes

    exp = Shapes()
    grid = {"shapes": ["circle", "cross"], "shape_interval": 60.0}
    rows = exp.rows([_shapes_record(s, {"circle", "cross"}) for s in range(1, 11)])
    # the first occurrence after every robot converged is scored: cross at 60 s, circle at 120 s
    assert rows[0]["start_s_cross"] == 60.0 and rows[0]["start_s_circle"] == 120.0
    assert rows[0]["formed_circle"] and rows[0]["t_enriched_s_circle"] == pytest.approx(14.0)
    assert rows[0]["enrichment_40s_cross"] == pytest.approx(4.0)
    text, verdict = exp.summarise(rows, grid)
    assert verdict.startswith("**match**") and "cross: formed in 10 of 10 seeds" in text
    # the cross forms in 7 of 10 seeds only: below 8 of 10, the verdict says so
    rows = exp.rows([_shapes_record(s, {"circle", "cross"} if s <= 7 else {"circle"}) for s in range(1, 11)])
    text, verdict = exp.summarise(rows, grid)
    assert verdict.startswith("**partial**") and "NO: every shape reaches x3" in verdict
    assert "cross: formed in 7 of 10 seeds" in text
    # a seed that converged after the cross's only complete occurrence counts against it
    rows = exp.rows([_shapes_record(s, {"circle", "cross"}, t_all=60.0 if s <= 8 else 100.0) for s in range(1, 11)])
    text, verdict = exp.summarise(rows, grid)
    assert verdict.startswith("**match**") and "cross: formed in 8 of 10 seeds" in text
    assert "2 converged too late to score it" in text
    rows = exp.rows([_shapes_record(s, {"circle", "cross"}, t_all=60.0 if s <= 7 else 100.0) for s in range(1, 11)])
    assert "NO: every shape" in exp.summarise(rows, grid)[1]


# --- DSA-SF's readings (docs/decisions.md#d99) ---------------------------------------------


def _sf(**kw):
    from dsa.agent.behaviours import make_behaviour
    from dsa.agent.firmware_params import FirmwareParams

    p = FirmwareParams(behaviour="sf", shapes=(("horizontal_bar", ()),), shape_heading_noise=1e-9, **kw)
    return make_behaviour(p, np.random.default_rng(1))


def _senses(p_robot, neighbours, t=1.0):
    from dsa.agent.behaviours import Senses
    from dsa.agent.knowledge import KnowledgeTable

    return Senses(t, p_robot, True, (0.0, 0.0), tuple(neighbours), frozenset(), KnowledgeTable(0))


def test_in_shape_aggregation_heads_only_for_neighbours_in_the_shape():
    # at the bar's upper edge (y = 0.5 of 0.6): one neighbour inside to the right, two outside above
    nbs = [(0.3, 0.0), (0.0, 0.4), (-0.1, 0.45)]
    vx, vy = _sf().command(_senses((0.0, 0.5), nbs))
    assert math.hypot(vx, vy) == pytest.approx(0.05) and vx == pytest.approx(0.05, abs=1e-6)  # towards (0.3, 0)
    # Algorithm 1 read literally: towards the mean of all three, up and out of the bar
    vx, vy = _sf(sf_aggregate="all").command(_senses((0.0, 0.5), nbs))
    assert vy > 0.04 and math.hypot(vx, vy) == pytest.approx(0.05)


def test_with_no_neighbour_in_the_shape_it_walks_or_keeps_its_heading():
    outside_only = [(0.0, 0.4)]
    walk, keep = _sf(), _sf(sf_alone="keep")
    # sf_alone walk: DSA-RW's direction at v_slow; the neighbour outside is ignored
    v = walk.command(_senses((0.0, 0.5), outside_only))
    d = walk.walk._unit
    assert v == pytest.approx((0.05 * d[0], 0.05 * d[1]))
    # sf_alone keep: the heading it last had in the shape (here towards the neighbour at +x)
    keep.command(_senses((0.0, 0.5), [(0.3, 0.0)]))
    for t in (1.1, 1.2, 5.0):  # long past a random-walk leg: still the same heading
        assert keep.command(_senses((0.0, 0.5), outside_only, t=t)) == pytest.approx((0.05, 0.0), abs=1e-6)
    # outside the shape, both walk at v_fast
    assert math.hypot(*keep.command(_senses((0.0, 2.0), []))) == pytest.approx(0.5)


def test_unknown_sf_readings_fail_at_start():
    from dsa.agent.firmware_params import FirmwareParams

    with pytest.raises(SettingsError, match="sf_aggregate must be one of all, in_shape"):
        FirmwareParams(sf_aggregate="nearest")
    with pytest.raises(SettingsError, match="sf_alone must be one of walk, keep"):
        FirmwareParams(sf_alone="stop")


def test_the_experiments_reading_defaults_are_the_firmwares():
    from dsa.agent.firmware_params import FirmwareParams
    from dsa.experiments.shapes import READINGS, Shapes

    firmware = {"sf_aggregate": FirmwareParams.sf_aggregate, "sf_alone": FirmwareParams.sf_alone, "physics": "paper"}
    assert firmware == READINGS
    # a preset's specs name no reading, so its cache keys do not depend on them
    specs = Shapes().specs(Shapes().grid("full"))
    assert not set(READINGS) & set(specs[0]) and len(specs) == 10
    assert Shapes().specs(Shapes().grid("full", {"sf_aggregate": "all"}))[0]["sf_aggregate"] == "all"
