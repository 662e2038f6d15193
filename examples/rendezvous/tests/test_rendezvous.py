"""The rendezvous example through the emulator's public API only: it is found by name, it
gathers the swarm where DSA-RW does not, and `dsa run` over Zenoh gives `dsa sim`'s bits."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

import dsa

SPREAD = "rendezvous_spread.spread_m"
WITHIN = "rendezvous_spread.within_0.5m"


def _run(behaviour: str, seed: int, **kw):
    s = dsa.settings(behaviour=behaviour, metric=["rendezvous_spread"], seed=seed, **kw)
    return dsa.simulate(s)


def test_the_plugins_are_listed_by_name():
    out = subprocess.run([sys.executable, "-m", "dsa", "plugins", "--json"], capture_output=True, text=True,
                         check=True, timeout=120).stdout
    rows = {(p["name"], p["kind"]): p for p in json.loads(out)["plugins"]}
    assert rows[("rendezvous", "behaviour")]["distribution"] == "dsa-rendezvous"
    assert rows[("rendezvous_spread", "metric")]["distribution"] == "dsa-rendezvous"


@pytest.fixture(scope="module")
def runs():
    """Two seeds of rendezvous and of DSA-RW, 10 robots in 25 m^2, 200 s (both converge by 100 s)."""
    return {b: [_run(b, seed, duration=200.0) for seed in (1, 2)] for b in ("rendezvous", "rw")}


def test_the_swarm_gathers_after_it_converges(runs):
    for r in runs["rendezvous"]:
        spread = r.timeseries[SPREAD]
        assert math.isfinite(r.t_conv_s)
        before = np.nanmean(spread[r.timeseries["t"] < 10.0])
        assert spread[-1] < 0.7 < before, (spread[-1], before)  # a random scatter in 5 m x 5 m: about 1.9 m
        assert r.timeseries[WITHIN][-1] >= 0.6


def test_a_random_walk_does_not_gather(runs):
    """The same metric on DSA-RW: the effect is the behaviour's, not the metric's."""
    gathered = [r.timeseries[SPREAD][-1] for r in runs["rendezvous"]]
    walked = [r.timeseries[SPREAD][-1] for r in runs["rw"]]
    assert max(gathered) < min(walked), (gathered, walked)


def test_dsa_run_over_zenoh_equals_dsa_sim_bit_for_bit(tmp_path):
    s = dsa.settings(behaviour="rendezvous", metric=["rendezvous_spread"], robots=4, arena=2.5, duration=20.0, seed=5)
    sim = dsa.simulate(s)
    run = dsa.launch(s)
    for name in ("t", "r_error", SPREAD, WITHIN):
        np.testing.assert_array_equal(run.timeseries[name], sim.timeseries[name], err_msg=name)
    for name in sim.robots:
        np.testing.assert_array_equal(run.robots[name], sim.robots[name], err_msg=name)
