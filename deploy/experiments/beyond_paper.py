"""Beyond the paper: how DSA degrades on a radio that drops, delays and caps, and with robots
that lie (issue 19); what those experiments share. Registered beside the paper's figures
(registry.py).

Experiments:
    radio-loss       t_conv, final r_error, bandwidth and flops against independent loss
                     0-50 %, and against the burst length of Gilbert-Elliott loss at 20 %
    radio-latency    the same against an extra one-way latency of 0-500 ms
    radio-budget     the same against a per-robot send budget, unlimited down to 50 B/s
                     (the three: radio_sweep.py, and one module each for its presets)
    adversaries      spoof / replay / silent / noisy robots, 1 and 2 in 10, without and with
                     the defence: drag of the honest frame, honest r_error, detection and
                     false alarms; and the defence's cost when nobody lies (t_conv, flops)

Rules (beside experiment.py's):
1. Every run is the paper's convergence run (10 robots, 5 m, t_message 0.1 s) with one thing
   changed, so the level 0 of each sweep is the very spec of `conv-vs-tmessage` (its cached
   runs are reused) and the seeds pair up: DSA-RW's motion does not depend on the radio or
   on what robots say, so seed s moves the robots identically at every level.
2. A run that has not converged by the cap is censored, not dropped: medians count it as
   infinitely late (the median swarm "stops converging" at the first level whose median
   t_conv is beyond the cap), with a distribution-free 95 % interval from the binomial
   order statistics; a level is compared with level 0 by a paired sign test (scipy.stats.binomtest)
   over the seeds whose order is known.
3. Drag (adversaries): |mean honest origin - the same robots' mean origin in the run of the
   same seed and defence without adversaries|, at the end of the run. The defence's cost is
   measured apart, on the paper's convergence runs (stop at t_conv, 600 s cap, 40 seeds:
   conv-vs-tmessage's runs for the paper's algorithm, the same specs with the defence).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from dsa.experiments.experiment import STATUS_OK, Row
from dsa.experiments.rows import num

BASE = {"scenario": "convergence", "robots": 10, "arena": 5.0, "t_message": 0.1}
"""The paper's setting; the arena and t_message as conv-vs-tmessage writes them."""
CENSORED = math.inf
"""The t_conv of a run that did not converge by the cap (rule 2)."""


def censored_median_ci(values: Sequence[float], level: float = 0.95) -> tuple[float, float, float]:
    """(median, low, high) of values where inf stands for 'beyond the cap': the median and its
    distribution-free interval from binomial order statistics (inf where it falls among the
    censored). NaN for no values."""
    from scipy import stats

    x = np.sort(np.asarray(values, dtype=float))
    n = len(x)
    if n == 0:
        return math.nan, math.nan, math.nan
    med = float(np.median(x)) if np.isfinite(np.median(x)) or n % 2 else float(x[n // 2])
    if n % 2 == 0 and not np.isfinite(x[n // 2]):
        med = math.inf
    lo_k = int(stats.binom.ppf((1 - level) / 2, n, 0.5))
    hi_k = int(stats.binom.isf((1 - level) / 2, n, 0.5))
    lo = float(x[max(lo_k - 1, 0)])
    hi = float(x[min(hi_k, n - 1)])
    return med, lo, hi


def sign_test(a: Sequence[float], b: Sequence[float]) -> tuple[int, int, float]:
    """Paired sign test of b against a (same seeds): (b later, b earlier, two-sided p)."""
    from scipy import stats

    later = sum(1 for x, y in zip(a, b) if y > x)
    earlier = sum(1 for x, y in zip(a, b) if y < x)
    if later + earlier == 0:
        return 0, 0, 1.0
    return later, earlier, float(stats.binomtest(later, later + earlier, 0.5).pvalue)


def fmt_t(x: float) -> str:
    return "never" if x == math.inf else ("-" if not math.isfinite(x) else f"{x:.0f}")


def censored_t_conv(r: Row) -> float:
    """A run's t_conv [s], CENSORED unless it converged (a converged row holds a finite one)."""
    if r["status"] != STATUS_OK:
        return CENSORED
    t = num(r.get("t_conv_s"))
    assert t is not None, f"seed {r.get('seed')}: converged without a t_conv"
    return t
