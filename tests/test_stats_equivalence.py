"""deploy/experiments/stats.py, rule 6: paired differences and the equivalence test (TOST) that
"as fast" and "the same" rest on (docs/decisions.md#d97)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as hs

from dsa.experiments import stats as st

N = 20  # seeds per level in the radio sweeps


def _t_conv_like(rng: np.random.Generator, median: float = 60.0, n: int = N) -> np.ndarray:
    """Right-skewed like t_conv over seeds: lognormal, sigma 0.35 (seeds differ by tens of seconds)."""
    return rng.lognormal(math.log(median), 0.35, n)


def test_a_one_percent_shift_with_small_noise_is_equivalent_within_ten_percent() -> None:
    rng = np.random.default_rng(1)
    ref = _t_conv_like(rng)
    e = st.equivalence(ref, ref * 1.01 + rng.normal(0.0, 0.3, N), words=("later", "earlier"))
    assert e.kind == "equivalent" and e.equivalent
    assert e.margin == pytest.approx(0.1 * float(np.median(ref)))
    assert -e.margin < e.effect.low <= e.effect.high < e.margin
    assert e.effect.confidence == pytest.approx(0.90) and e.effect95.confidence == pytest.approx(0.95)
    assert e.verdict.startswith(f"equivalent within ±{e.margin:.2g}")
    # pairing is what makes it so: the seeds spread more than the margin, the pairs do not
    assert float(np.std(ref)) > e.margin


def test_the_pairs_are_matched_by_key_not_by_order() -> None:
    rng = np.random.default_rng(2)
    ref = _t_conv_like(rng)
    a = {seed: float(v) for seed, v in zip(range(1, N + 1), ref)}
    b = {seed: a[seed] + 0.1 for seed in reversed(range(1, N + 1))}  # another insertion order
    b[99] = 1e6  # a seed only one side has is left out
    e = st.equivalence(a, b)
    assert e.effect95.n == (N,) and e.effect95.estimate == pytest.approx(0.1) and e.equivalent
    shuffled = list(ref[::-1] + 0.1)  # by position, the same values misaligned: no longer equivalent
    assert not st.equivalence(list(ref), shuffled).equivalent


def test_a_twenty_percent_shift_is_later_not_equivalent() -> None:
    rng = np.random.default_rng(3)
    ref = _t_conv_like(rng)
    later = st.equivalence(ref, ref * 1.2 + rng.normal(0.0, 0.3, N), words=("later", "earlier"))
    assert later.kind == "higher" and later.verdict == "later" and later.effect95.low > 0
    earlier = st.equivalence(ref, ref * 0.8 + rng.normal(0.0, 0.3, N), words=("later", "earlier"))
    assert earlier.kind == "lower" and earlier.verdict == "earlier" and earlier.effect95.high < 0


def test_tiny_samples_with_big_noise_are_undecided_whatever_their_medians() -> None:
    rng = np.random.default_rng(4)
    for n in (2, 3, 5):  # fewer than MIN_PAIRS: no interval at all
        ref = _t_conv_like(rng, n=n)
        e = st.equivalence(ref, ref + rng.normal(0.0, 30.0, n))
        assert e.kind == "undecided" and math.isnan(e.effect.low) and e.effect95.n == (n,)
        assert "too few for an interval" in e.format()
    ref = _t_conv_like(rng, n=8)
    e = st.equivalence(ref, ref + rng.normal(0.0, 30.0, 8))  # a test would not reject; that is not equality
    assert e.kind == "undecided" and not e.equivalent
    assert e.effect.low < -e.margin or e.effect.high > e.margin


def test_an_estimate_inside_the_margin_is_not_enough() -> None:
    """Equivalence needs the whole 90 % interval inside the margin, not the point estimate."""
    ref = np.full(N, 60.0)
    d = np.linspace(-2.0, 12.0, N)  # median 5 s, margin 6 s, the interval reaching past it
    e = st.equivalence(ref, ref + d)
    assert abs(e.effect.estimate) < e.margin and e.effect.high > e.margin
    assert e.kind != "equivalent"


def test_a_stated_margin_overrides_ten_percent() -> None:
    rng = np.random.default_rng(6)
    ref = _t_conv_like(rng)
    tgt = ref + 2.0 + rng.normal(0.0, 0.3, N)
    assert st.equivalence(ref, tgt, margin=5.0).equivalent
    narrow = st.equivalence(ref, tgt, margin=1.0, words=("later", "earlier"))
    assert narrow.kind == "higher" and narrow.margin == 1.0
    both = st.equivalence(ref, tgt, margin=5.0, words=("later", "earlier"))
    assert both.verdict == "equivalent within ±5, though later"  # small, but detectably later


def test_boundary_shift_is_declared_equivalent_at_most_about_five_percent_of_the_time() -> None:
    """The TOST's error rate: a true shift of exactly the margin is 'equivalent' rarely."""
    rng = np.random.default_rng(7)
    hits, reps = 0, 150
    for _ in range(reps):
        ref = _t_conv_like(rng)
        hits += st.equivalence(ref, ref + 6.0 + rng.normal(0.0, 4.0, N), margin=6.0, n_resamples=999).equivalent
    assert hits / reps <= 0.12


def test_never_converged_counts_as_later_than_anything() -> None:
    ref = {s: 50.0 + s for s in range(1, N + 1)}
    never = dict.fromkeys(ref, math.inf)
    e = st.equivalence(ref, never, words=("later", "earlier"))
    assert e.kind == "higher" and e.effect95.estimate == math.inf and e.effect95.low == math.inf
    assert "+inf" in e.format()
    mostly = {s: (math.inf if s <= 14 else v + 1.0) for s, v in ref.items()}
    assert st.equivalence(ref, mostly, words=("later", "earlier")).kind == "higher"
    # only the reference never converged: earlier
    assert st.equivalence(never, ref, margin=5.0).kind == "lower"
    # both never converged: no order, left out and counted; missing runs (None) are not pairs
    both = {**dict.fromkeys(range(1, 6), math.inf), **{s: 60.0 + 0.01 * s for s in range(6, N + 1)}}
    other = {**dict.fromkeys(range(1, 6), math.inf), **{s: 60.0 + 0.01 * s for s in range(6, N + 1)}, 7: None}
    e = st.equivalence(both, other, margin=6.0)
    assert e.dropped == 5 and e.effect95.n == (N - 5 - 1,) and e.equivalent
    assert "5 with neither converged left out" in e.format()


def test_no_margin_without_a_finite_reference_median() -> None:
    never = [math.inf] * N
    e = st.equivalence(never, never)
    assert math.isnan(e.margin) and e.kind == "undecided" and e.dropped == N


def test_the_same_pairs_give_the_same_verdict_and_mixed_pairings_are_refused() -> None:
    rng = np.random.default_rng(8)
    ref = _t_conv_like(rng)
    tgt = ref + rng.normal(0.0, 2.0, N)
    assert st.equivalence(ref, tgt) == st.equivalence(list(ref), list(tgt))
    with pytest.raises(TypeError):
        st.equivalence(dict(enumerate(ref)), list(tgt))
    with pytest.raises(ValueError):
        st.equivalence(list(ref), list(tgt[:-1]))


@settings(max_examples=40, deadline=None)
@given(shift=hs.floats(-15.0, 15.0), noise=hs.floats(0.05, 10.0), n=hs.integers(6, 30), seed=hs.integers(0, 2**16))
def test_swapping_the_sides_negates_the_effect_and_mirrors_the_verdict(shift: float, noise: float, n: int,
                                                                       seed: int) -> None:
    rng = np.random.default_rng(seed)
    a = _t_conv_like(rng, n=n)
    b = a + shift + rng.normal(0.0, noise, n)
    ab = st.equivalence(a, b, margin=6.0, n_resamples=999)
    ba = st.equivalence(b, a, margin=6.0, n_resamples=999)
    for x, y in ((ab.effect, ba.effect), (ab.effect95, ba.effect95)):
        assert x.estimate == pytest.approx(-y.estimate, abs=1e-9)
        assert x.low == pytest.approx(-y.high, abs=1e-9) and x.high == pytest.approx(-y.low, abs=1e-9)
    mirror = {"equivalent": "equivalent", "higher": "lower", "lower": "higher", "undecided": "undecided"}
    assert ba.kind == mirror[ab.kind]
    assert ab.effect95.low <= ab.effect.low <= ab.effect.estimate <= ab.effect.high <= ab.effect95.high


def _dots_rows(sim_t: list[float | None], ros_t: list[float | None]) -> dict[int, dict]:
    def run(t: float | None, i: int, ros: bool) -> dict:
        k = i * (1 + ros) + 1
        r = {"t_conv_s": t, "r_error_last10_m": 0.01 + 0.01 * ros + 1e-4 * k, "r_error_end_m": 0.01 + 0.01 * ros + 1e-4 * k,
             "wire_bps": 1000.0 + 10.0 * k, "message_bps": 1100.0 if ros else None}
        return {**r, "rtf": 0.25, "wall_s": 120.0} if ros else r
    return {i + 1: {"sim": run(a, i, False), "ros": run(b, i, True)} for i, (a, b) in enumerate(zip(sim_t, ros_t))}


def test_the_dots_bench_states_the_paired_difference_and_its_equivalence() -> None:
    """bench/dots_e2e.py's summary: ROS 2 - sim by seed, judged within 10 % of sim's median t_conv."""
    from bench.dots_e2e import format_equivalence, summary

    sim = [2.35, 3.1, 1.33, 10.0, 3.0, 4.2, 2.8, 3.5]
    close = summary(_dots_rows(sim, [t + 0.01 * (i % 3) for i, t in enumerate(sim)]), 20.0)["t_conv_s"]["equivalence"]
    assert close["verdict"] == "equivalent" and close["margin"] == pytest.approx(0.1 * float(np.median(sim)))
    assert close["median"] == pytest.approx(0.01) and close["pairs"] == 8
    assert format_equivalence(close, "{:.3g}").startswith("+0.01 [+0, +0.02]: equivalent within ±0.3")
    ros = [1.82, 3.52, 5.0, 2.2, None, 3.3, 2.1, 6.0]  # spread like the recorded runs, one never converged
    wide = summary(_dots_rows(sim, ros), 20.0)["t_conv_s"]
    assert wide["equivalence"]["verdict"] == "undecided" and "wilcoxon_p" in wide
    assert wide["equivalence"]["pairs"] == 8  # the run that never converged pairs, as later than any
    r_err = summary(_dots_rows(sim, ros), 20.0)["r_error_end_m"]["equivalence"]
    assert r_err["verdict"] == "higher" and r_err["text"] == "higher"
