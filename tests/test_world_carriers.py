"""Carrier motion model (docs/design.md section 3): one at a time, 1 m, at v_agg * n."""

from __future__ import annotations

import numpy as np
import pytest

from dsa.world.arena import Carriers
from dsa.world.world_params import WorldParams


def make(n: int, v_agg: float, arena: float = 5.0, seed: int = 0) -> Carriers:
    p = WorldParams(n_carriers=n, carrier_v_agg=v_agg, arena=arena)
    return Carriers(p, np.random.default_rng(seed), np.random.default_rng(seed + 1))


def test_static_when_v_agg_is_zero():
    c = make(5, 0.0)
    start = c.pos.copy()
    for _ in range(600):
        c.step(1 / 60)
    assert np.array_equal(c.pos, start)
    assert c.moves_completed == 0


def test_placed_inside_without_overlap():
    c = make(10, 0.0, seed=3)
    assert np.abs(c.pos).max() <= 2.5 - 0.35 / 2
    d = np.maximum(*np.abs(c.pos[:, None, :] - c.pos[None, :, :]).transpose(2, 0, 1))
    np.fill_diagonal(d, np.inf)
    assert d.min() >= 0.35


@pytest.mark.parametrize("n,v_agg", [(5, 0.01), (10, 0.05), (1, 0.2)])
def test_one_carrier_at_a_time_moves_one_metre_at_v_agg_times_n(n, v_agg):
    dt = 1 / 60
    c = make(n, v_agg, seed=n)
    speed = v_agg * n
    prev = c.pos.copy()
    legs = []
    start, mover, ticks = c.pos[c.moving].copy(), c.moving, 0
    bound = 2.5 - 0.35 / 2
    while len(legs) < 6:
        c.step(dt)
        ticks += 1
        moved = np.flatnonzero(np.any(c.pos != prev, axis=1))
        assert len(moved) <= 1 and (len(moved) == 0 or moved[0] == mover)
        step_len = np.hypot(*(c.pos[mover] - prev[mover]))
        assert step_len <= speed * dt + 1e-12
        assert np.abs(c.pos).max() <= bound + 1e-12
        prev = c.pos.copy()
        if c.moving != mover or c.moves_completed > len(legs):
            legs.append((np.hypot(*(c.pos[mover] - start)), ticks))
            start, mover, ticks = c.pos[c.moving].copy(), c.moving, 0
    for dist, ticks in legs:
        assert dist == pytest.approx(1.0, abs=1e-9)
        assert ticks == int(np.ceil(1.0 / (speed * dt) - 1e-9))
    # the mean over carriers is v_agg
    assert 1.0 * len(legs) / (sum(t for _, t in legs) * dt) / n == pytest.approx(v_agg, rel=0.02)


def test_moves_stay_inside_a_tight_arena():
    c = make(3, 0.5, arena=1.8, seed=9)
    for _ in range(3000):
        c.step(1 / 60)
        assert np.abs(c.pos).max() <= 0.9 - 0.35 / 2 + 1e-12
    assert c.moves_completed > 20
