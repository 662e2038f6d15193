"""The shared neighbour query (world/neighbours.py) and the placement grid against brute force.

The KD-tree path must give the dense path's pairs and differences bit for bit, whatever the
positions: the results of a 1000-robot run are only trustworthy if they are those of the
plain O(n^2) rule. Positions include exact-boundary cases (pairs at r_link on a grid).
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from dsa.shells.recorder import sighting_pairs
from dsa.world.arena import _PLACE_BATCH, place_robots
from dsa.world.neighbours import DENSE_MAX, neighbours
from dsa.world.world_params import WorldParams

R_LINK = 0.625


def _brute(z: np.ndarray, r: float) -> tuple[list[tuple[int, int]], list[complex]]:
    """Every ordered pair i != j with |z_j - z_i| <= r, in (i, j) order, by plain Python loops."""
    pairs, rel = [], []
    for i in range(len(z)):
        for j in range(len(z)):
            if i != j and abs(z[j] - z[i]) <= r:
                pairs.append((i, j))
                rel.append(z[j] - z[i])
    return pairs, rel


positions = st.one_of(
    # uniform in a square: sparse to crowded
    st.tuples(st.integers(2, 150), st.floats(0.5, 12.0), st.integers(0, 2**32 - 1)).map(
        lambda a: np.random.default_rng(a[2]).uniform(-a[1] / 2, a[1] / 2, (a[0], 2))),
    # a lattice of pitch r_link: many pairs exactly at the boundary
    st.tuples(st.integers(2, 9), st.integers(2, 9), st.floats(-3.0, 3.0)).map(
        lambda a: np.array([[a[2] + R_LINK * i, -a[2] + R_LINK * j] for i in range(a[0]) for j in range(a[1])])),
)


@settings(max_examples=60, deadline=None)
@given(positions)
def test_kdtree_and_dense_paths_are_the_brute_force_rule(pos):
    z = np.ascontiguousarray(pos).view(np.complex128)[:, 0]
    pairs, rel = _brute(z.tolist(), R_LINK)
    for dense in (True, False):
        links, r = neighbours(z, R_LINK, dense=dense)
        assert list(zip(links.obs.tolist(), links.tgt.tolist())) == pairs
        assert r.tobytes() == np.array(rel, dtype=np.complex128).tobytes()
        assert links.start.tolist() == np.searchsorted(links.obs, np.arange(len(z) + 1)).tolist()
        m = links.dense()
        assert np.array_equal(m, m.T) and not m.diagonal().any()
        for i in range(0, len(z), max(1, len(z) // 7)):  # rows and entries as the radios read them
            assert np.array_equal(links[i], m[i])
            assert all(bool(links[i, j]) == bool(m[i, j]) for j in range(len(z)))
        alive = np.random.default_rng(len(z)).random(len(z)) < 0.7
        made = m & alive[:, None]
        i, j = np.nonzero(made | made.T)
        assert sighting_pairs(links, alive).tolist() == [[a, b] for a, b in zip(i, j) if a < b]


def test_default_path_switches_at_dense_max():
    rng = np.random.default_rng(3)
    for n in (DENSE_MAX, DENSE_MAX + 1):
        z = rng.uniform(-2, 2, (n, 2)).view(np.complex128)[:, 0]
        links, _ = neighbours(z, R_LINK)
        assert (links._matrix is not None) == (n <= DENSE_MAX)


def _place_brute(p: WorldParams, rng: np.random.Generator) -> np.ndarray:
    """place_robots as first written: every candidate against every placed robot."""
    n, r, gap = p.n_robots, p.robot_radius, p.placement_gap
    half = 0.5 * p.arena - r - gap
    min_d2 = (2 * r + gap) ** 2
    pts = np.empty((n, 2))
    for i in range(n):
        while True:
            cand = rng.uniform(-half, half, size=(_PLACE_BATCH, 2))
            if i == 0:
                pts[0] = cand[0]
                break
            dx = cand[:, 0, None] - pts[None, :i, 0]
            dy = cand[:, 1, None] - pts[None, :i, 1]
            ok = np.flatnonzero(((dx * dx + dy * dy) >= min_d2).all(axis=1))
            if ok.size:
                pts[i] = cand[ok[0]]
                break
    return pts


@settings(max_examples=15, deadline=None)
@given(st.integers(2, 120), st.floats(0.4, 4.0), st.integers(0, 2**32 - 1))
def test_placement_grid_places_what_the_all_pairs_test_places(n, density, seed):
    arena = max(1.0, round(math.sqrt(n / density), 2))
    p = WorldParams(n_robots=n, arena=arena)
    a = place_robots(p, np.random.default_rng(seed))
    b = _place_brute(p, np.random.default_rng(seed))
    assert a.tobytes() == b.tobytes()
