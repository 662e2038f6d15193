"""dsa bench convergence: variants name only what they change; the intervals and tests."""

from __future__ import annotations

import numpy as np

from dsa.bench import convergence as bc


def test_a_variant_spec_names_only_what_differs_from_the_defaults():
    assert bc.variant_spec(bc.VARIANTS["defaults"]) == {}
    assert bc.variant_spec(bc.VARIANTS["items1-3+contact"]) == {}  # the defaults, spelt out
    assert bc.variant_spec(bc.VARIANTS["earlier"]) == {"first_message": "fired", "standin": 0.3,
                                                       "velocity_sensor": "post_step", "rw_collision": "reflect"}
    assert bc.variant_spec(bc.VARIANTS["earlier-standin"]) == {"first_message": "fired",
                                                               "velocity_sensor": "post_step",
                                                               "rw_collision": "reflect"}


def test_difference_finds_a_shift_and_not_noise():
    rng = np.random.default_rng(1)
    a = rng.normal(80, 20, 40)
    shifted = bc.difference(a - 15, a + rng.normal(0, 5, 40))
    assert shifted["hi"] < 0 and shifted["p_wilcoxon"] < 1e-3
    same = bc.difference(rng.permutation(a), a)
    assert same["lo"] < 0 < same["hi"] and same["p_mannwhitney"] > 0.5


def test_a_run_that_never_converged_counts_above_every_other():
    rs = [{"t_conv_s": 50.0}, {"t_conv_s": None}, {"t_conv_s": 70.0}]
    v = bc._values(rs, "t_conv_s", 300.0)
    assert v[1] == np.inf and bc.interval(v, "median")["median"] == 70.0
