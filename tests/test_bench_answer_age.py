"""bench/answer_age.py measures where answers land; its wrapper must not change what it measures."""

from __future__ import annotations

import collections

import numpy as np
import pytest

from bench.answer_age import one_run
from dsa.agent import exchange


@pytest.fixture(scope="module")
def runs():
    """One short swarm three ways: untraced, traced, and traced with every answer dropped."""
    from dsa.runners.inprocess import run_inprocess
    from dsa.settings import make_settings

    plain = run_inprocess(make_settings(seed=3, duration=12.0, robots=10, arena=5.0))
    plain_pos = np.array([fw._p_robot() for fw in plain.firmware.values()])
    ages: collections.Counter = collections.Counter()
    gone: collections.Counter = collections.Counter()
    traced = one_run(3, 0.0, 12.0, None, ages, gone)
    dropped = one_run(3, 0.0, 12.0, 0, collections.Counter(), collections.Counter())
    return plain_pos, traced, dropped, ages, gone


def test_tracing_is_transparent_and_restores_the_exchange(runs):
    plain_pos, traced, _, _, _ = runs
    assert np.array_equal(plain_pos, traced["p_robot"])  # bit for bit: the wrapper only counts
    assert exchange.apply_flat.__module__ == "dsa.agent.exchange"


def test_ages_are_counted_within_the_window(runs):
    _, _, _, ages, gone = runs
    assert sum(ages.values()) > 100
    assert {kind for kind, _ in ages} == {"belief", "message"}
    assert all(0 <= age < 10 for _, age in ages)  # n_window = 10: a live target is in the window
    # with the perfect radio most items land on the newest variable or the one before
    assert ages[("belief", 0)] > ages[("belief", 5)]
    assert sum(gone.values()) < 0.05 * sum(ages.values())


def test_dropping_every_answer_changes_the_result(runs):
    plain_pos, _, dropped, _, _ = runs
    assert not np.array_equal(plain_pos, dropped["p_robot"])
