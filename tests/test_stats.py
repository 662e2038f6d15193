"""deploy/experiments/stats.py: intervals that cover at their stated rate, tests with known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dsa.experiments import stats as st

N = 40  # seeds per sample where t_conv is compared (house rule)


def _t_conv_like(rng: np.random.Generator, median: float, n: int = N) -> np.ndarray:
    """Right-skewed like t_conv over seeds (lognormal, sigma 0.35: 25-75 % at about 0.8-1.3 x median)."""
    return rng.lognormal(math.log(median), 0.35, n)


def test_median_interval_covers_the_true_median_at_about_95_percent() -> None:
    rng = np.random.default_rng(7)
    reps, hits, widths = 200, 0, []
    for _ in range(reps):
        ci = st.median_ci(_t_conv_like(rng, 80.0), n_resamples=999)
        hits += ci.low <= 80.0 <= ci.high
        widths.append(ci.high - ci.low)
    assert 0.89 <= hits / reps <= 0.99
    # about 2 x 1.96 x 1.2533 x sigma / sqrt(n) for the median of a near-normal sample (sigma ~ 0.36 x 80)
    expected = 2 * 1.96 * 1.2533 * 80 * math.sqrt(math.exp(0.35**2) - 1) * math.exp(0.35**2 / 2) / math.sqrt(N)
    assert 0.7 * expected < float(np.median(widths)) < 1.3 * expected


def test_relative_reduction_finds_a_46_percent_gain_and_no_gain_where_there_is_none() -> None:
    rng = np.random.default_rng(11)
    rw, ke = _t_conv_like(rng, 0.30), _t_conv_like(rng, 0.30 * 0.54)
    ci = st.relative_reduction_ci(rw, ke, centre="mean")
    assert ci.contains(0.46) and ci.above(0.0) is True and ci.low > 0.3
    assert ci.estimate == pytest.approx(1 - ke.mean() / rw.mean())
    covered = 0
    for _ in range(100):  # same distribution: the interval holds 0 about 95 % of the time
        ci = st.relative_reduction_ci(_t_conv_like(rng, 1.0), _t_conv_like(rng, 1.0), n_resamples=999)
        covered += ci.contains(0.0)
    assert covered >= 88


def test_ratio_and_mean_of_reductions() -> None:
    rng = np.random.default_rng(3)
    a = _t_conv_like(rng, 100.0)
    r = st.ratio_ci(a, _t_conv_like(rng, 400.0))
    assert r.contains(4.0) and r.above(2.0) is True and r.high < 6.0
    b = _t_conv_like(rng, 100.0)
    m = st.mean_relative_reduction_ci([(a, 0.8 * _t_conv_like(rng, 100.0)), (b, 0.6 * _t_conv_like(rng, 100.0))])
    assert m.n == (N, N, N, N) and m.contains(0.3) and m.high - m.low < 0.3


def test_the_same_runs_give_the_same_interval() -> None:
    x = _t_conv_like(np.random.default_rng(5), 88.0)
    assert st.median_ci(x) == st.median_ci(list(x))
    other = st.median_ci(x, seed=st.SEED + 1)
    assert other != st.median_ci(x)
    assert abs(other.low - st.median_ci(x).low) < 0.02 * 88  # the seed moves the ends a little only


def test_missing_values_are_dropped_and_too_few_give_no_interval() -> None:
    ci = st.median_ci([3.0, None, float("nan"), "x", 5.0, float("inf"), 4.0])
    assert ci.n == (3,) and ci.estimate == 4.0 and ci.known
    one = st.median_ci([88.0])
    assert one.estimate == 88.0 and not one.known
    assert one.below(60.0) is None and one.above(60.0) is None
    assert "no interval: n = 1" in one.format()
    none = st.median_ci([None])
    assert math.isnan(none.estimate) and none.n == (0,)
    tied = st.median_ci([5.0] * 6)  # BCa is undefined here; the percentile interval is the point
    assert (tied.low, tied.high) == (5.0, 5.0)


def test_three_answers_about_a_threshold() -> None:
    iv = st.Interval(88.0, 80.0, 97.0, (40,))
    assert iv.below(60.0) is False and iv.below(100.0) is True and iv.below(90.0) is None
    assert iv.above(60.0) is True and iv.above(97.0) is False and iv.above(85.0) is None
    assert iv.format("{:.0f}", unit=" s") == "88 s [95 % CI 80, 97]"
    share = st.Interval(0.46, 0.30, 0.58, (50, 50))
    assert share.format("{:.0f}", 100, " %") == "46 % [95 % CI 30, 58]"


def test_mann_whitney_exact_small_samples_and_direction() -> None:
    two = st.mann_whitney([1, 2, 3], [4, 5, 6])
    assert two.p == pytest.approx(0.1) and two.statistic == 0.0 and not two.significant
    assert st.mann_whitney([1, 2, 3], [4, 5, 6], "less").p == pytest.approx(0.05)
    assert st.mann_whitney([1, 2, 3], [4, 5, 6], "greater").p == pytest.approx(1.0)
    rng = np.random.default_rng(2)
    fast, slow = _t_conv_like(rng, 60.0), _t_conv_like(rng, 90.0)
    assert st.mann_whitney(fast, slow, "less").significant
    assert not st.mann_whitney(slow, fast, "less").significant
    assert st.mann_whitney(fast, slow, "less").format().startswith("Mann-Whitney p ")
    assert math.isnan(st.mann_whitney([], [1.0]).p) and math.isnan(st.mann_whitney([2.0, 2.0], [2.0]).p)


def test_proportion_interval_is_clopper_pearson() -> None:
    none = st.proportion_ci(0, 10)
    assert none.estimate == 0.0 and none.low == 0.0
    assert none.high == pytest.approx(1 - 0.025 ** (1 / 10))  # the exact upper end for 0 of n
    most = st.proportion_ci(2800, 2886)
    assert most.above(0.95) is True and most.contains(2800 / 2886)
    few = st.proportion_ci(18, 18)
    assert few.high == 1.0 and few.above(0.95) is None  # 18 of 18 cannot show "more than 95 %"
    assert not st.proportion_ci(0, 0).known
