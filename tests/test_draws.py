"""agent/draws.py: the firmware's bounded draws are numpy's Generator.integers, bit for bit."""

from __future__ import annotations

import random

import numpy as np
import pytest

from dsa.agent.draws import BoundedDraws

BOUNDS = [1, 2, 3, 5, 7, 10, 40, 1000, 65_537, 2**31 + 11, 2**32 - 1, 2**32, 2**32 + 1, 2**40]


@pytest.mark.parametrize("seed", range(40))
def test_same_values_and_same_stream_as_numpy(seed):
    """Interleaved with the 64-bit draws the behaviours make (uniform, normal): the same
    numbers, and the generators stay in step (checked by a final draw of each kind)."""
    ours, ref = np.random.default_rng([seed, 3]), np.random.default_rng([seed, 3])
    d = BoundedDraws(ours)
    plan = random.Random(seed)
    for _ in range(400):
        op = plan.random()
        if op < 0.6:
            n = plan.choice(BOUNDS)
            assert d.below(n) == int(ref.integers(n)), n
        elif op < 0.8:
            assert ours.uniform(-3.0, 3.0) == ref.uniform(-3.0, 3.0)
        else:
            assert ours.normal(2.0, 1.0) == ref.normal(2.0, 1.0)
    assert d.below(40) == int(ref.integers(40)) and ours.random() == ref.random()


def test_rejection_path_is_taken_and_matches():
    """n close to 2**32 rejects about half of all draws: the loop must match numpy's."""
    ours, ref = np.random.default_rng(7), np.random.default_rng(7)
    d = BoundedDraws(ours)
    n = 2**31 + 1
    assert [d.below(n) for _ in range(2000)] == [int(ref.integers(n)) for _ in range(2000)]


def test_other_bit_generators_and_bad_bounds_go_to_numpy():
    ours, ref = np.random.Generator(np.random.MT19937(5)), np.random.Generator(np.random.MT19937(5))
    d = BoundedDraws(ours)
    assert [d.below(9) for _ in range(50)] == [int(ref.integers(9)) for _ in range(50)]
    with pytest.raises(ValueError):
        BoundedDraws(np.random.default_rng(1)).below(0)
