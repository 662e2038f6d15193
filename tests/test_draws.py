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


def _kernel_draws(seed: int) -> None:
    """The kernel `below` and BoundedDraws on one generator, interleaved with its 64-bit
    draws, against numpy on another: one stream, the kept 32-bit half shared (rule 1)."""
    from dsa.agent import draws

    ours, ref = np.random.default_rng([seed, 5]), np.random.default_rng([seed, 5])
    fn, state = draws.stream(ours)
    d = BoundedDraws(ours)
    plan = random.Random(seed)
    for _ in range(300):
        op, n = plan.random(), plan.choice(BOUNDS[:-2])
        if op < 0.4:
            assert int(draws.below(fn, state, n)) == int(ref.integers(n)), n
        elif op < 0.8:
            assert d.below(n) == int(ref.integers(n)), n
        else:
            assert ours.uniform(-1.0, 1.0) == ref.uniform(-1.0, 1.0)
    assert ours.bit_generator.state == ref.bit_generator.state


def test_kernel_draws_share_the_stream_compiled() -> None:
    from dsa.agent import graph_arrays

    graph_arrays.warm()
    for seed in range(10):
        _kernel_draws(seed)


def test_kernel_draws_share_the_stream_interpreted() -> None:
    """The kernel's Python form (NUMBA_DISABLE_JIT=1: ctypes calls) gives the same."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    code = (f"import sys; sys.path.insert(0, {str(Path(__file__).parent)!r})\n"
            "from dsa.agent import graph_arrays\nassert not graph_arrays.warm()\n"
            "from test_draws import _kernel_draws\nfor s in range(10): _kernel_draws(s)\nprint('same')")
    out = subprocess.run([sys.executable, "-c", code], env={**os.environ, "NUMBA_DISABLE_JIT": "1"},
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip() == "same"


def test_stream_is_none_for_other_bit_generators() -> None:
    from dsa.agent import draws

    assert draws.stream(np.random.Generator(np.random.MT19937(1))) is None
    fn, state = draws.stream(np.random.default_rng(1))
    assert fn and state


def test_a_copy_draws_from_the_copied_generator() -> None:
    """deepcopy and pickle (a Firmware copied whole: tests/test_gtsam_oracle.py) give draws on
    the copy's own stream: the numbers of a fresh generator of that seed, and the original's
    stream untouched."""
    import copy
    import pickle

    rng = np.random.default_rng(3)
    holder = (rng, BoundedDraws(rng))
    before = rng.bit_generator.state
    for twin in (copy.deepcopy(holder), pickle.loads(pickle.dumps(holder))):
        r2, d2 = twin
        assert d2._rng is r2 and r2 is not rng
        ref = np.random.default_rng(3)
        assert [d2.below(7) for _ in range(20)] == [int(ref.integers(7)) for _ in range(20)]
    assert rng.bit_generator.state == before
