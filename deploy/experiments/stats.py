"""Intervals and tests behind the experiments' verdicts: a claimed difference carries either.

Rules:
1. Intervals are scipy.stats.bootstrap intervals (BCa, 9999 resamples, 95 %) drawn from a
   generator with a fixed seed, so the same runs always give the same interval and a
   regenerated results row changes only when the runs do.
2. Two samples are resampled independently (unpaired): the experiments' rows are whole runs,
   and a run that failed or never converged leaves one side short, so seeds do not always
   pair up. Unpaired intervals are the wider, safer ones. (A claim of equivalence between two
   conditions on the same seeds is paired: rule 6.)
3. Values that are not finite numbers (None, NaN, a run that never converged) are dropped
   before anything is computed; the counts that remain are reported with the interval.
4. An interval needs at least two values per sample; with fewer, its ends are NaN and a
   verdict built on it says "undecided" instead of guessing.
5. Two-sample location tests are Mann-Whitney U (no normality assumed: t_conv is skewed);
   shares of runs get an exact Clopper-Pearson interval.
6. "As fast", "the same", "no difference" between two conditions run on the same seeds is a
   paired equivalence test (docs/decisions.md#d97), never a test that failed to reject. The
   effect is the median over seeds of the paired difference treatment - reference, with the
   seeded percentile bootstrap interval over seeds (rule 1's generator; percentile, not BCa,
   so that swapping the two sides exactly negates the interval). Only seeds present on both
   sides pair. A run that never converged is passed as +inf (later than anything): its pair's
   difference is +inf (or -inf if only the reference never converged), which the median and
   the percentile interval rank like any value; a pair where both never converged has no known
   order and is dropped, and counted. TOST: equivalent within +-margin when the 90 % interval
   lies strictly inside (-margin, +margin), i.e. both one-sided tests at 5 % reject; the margin
   is 10 % of the reference's median unless the caller states another. Not equivalent, the
   95 % interval says higher (later) when it lies above 0, lower (earlier) when below, and
   undecided otherwise. Fewer than MIN_PAIRS pairs give no interval (the bootstrap of a median
   of so few values claims more than it knows), so the verdict is undecided.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from scipy import stats

CONFIDENCE = 0.95
"""Two-sided confidence level of every interval."""
N_RESAMPLES = 9999
"""Bootstrap resamples (scipy's default; the interval's ends move by well under 1 % between seeds)."""
SEED = 20261216
"""Seed of the bootstrap's generator (rule 1)."""
ALPHA = 0.05
"""Significance level of the tests."""

Alternative = Literal["two-sided", "less", "greater"]
Statistic = Callable[..., Any]
"""statistic(*samples, axis=-1) -> array: vectorised over resamples, as scipy.stats.bootstrap calls it."""


@dataclass(frozen=True)
class Interval:
    """A point estimate with its confidence interval [low, high]."""

    estimate: float
    low: float
    high: float
    n: tuple[int, ...]
    """Finite values per sample that went in (rule 3)."""
    confidence: float = CONFIDENCE

    @property
    def known(self) -> bool:
        """Whether both ends are numbers (rule 4)."""
        return math.isfinite(self.low) and math.isfinite(self.high)

    def below(self, value: float) -> bool | None:
        """True if the whole interval lies below value, False if it lies at or above it, None if it
        straddles value (or is unknown): the three answers a verdict can give about 'x < value'."""
        if not self.known:
            return None
        if self.high < value:
            return True
        if self.low >= value:
            return False
        return None

    def above(self, value: float) -> bool | None:
        """True if the whole interval lies above value, False if at or below it, None if it straddles."""
        if not self.known:
            return None
        if self.low > value:
            return True
        if self.high <= value:
            return False
        return None

    def contains(self, value: float) -> bool:
        return self.known and self.low <= value <= self.high

    def format(self, fmt: str = "{:.1f}", scale: float = 1.0, unit: str = "") -> str:
        """E.g. ``88.5 s [95 % CI 81.0, 97.2]``; scale=100 with unit " %" for fractions."""
        est = fmt.format(self.estimate * scale) if math.isfinite(self.estimate) else "-"
        if not self.known:
            return f"{est}{unit} (no interval: n = {_counts(self.n)})"
        lo, hi = fmt.format(self.low * scale), fmt.format(self.high * scale)
        return f"{est}{unit} [{100 * self.confidence:.0f} % CI {lo}, {hi}]"


@dataclass(frozen=True)
class MannWhitney:
    """The result of a two-sample Mann-Whitney U test."""

    statistic: float
    p: float
    n: tuple[int, int]
    alternative: Alternative

    @property
    def significant(self) -> bool:
        return math.isfinite(self.p) and self.p < ALPHA

    def format(self) -> str:
        """E.g. ``Mann-Whitney p = 0.0012``."""
        if not math.isfinite(self.p):
            return f"Mann-Whitney: no test (n = {_counts(self.n)})"
        return f"Mann-Whitney p = {self.p:.2g}" if self.p >= 1e-4 else "Mann-Whitney p < 0.0001"


def _counts(n: Sequence[int]) -> str:
    return " / ".join(str(k) for k in n)


def finite(values: Iterable[Any]) -> np.ndarray:
    """The values that are finite numbers, as float64 (rule 3)."""
    out = []
    for v in values:
        try:
            f = float(v)
        except (TypeError, ValueError):
            continue
        if math.isfinite(f):
            out.append(f)
    return np.asarray(out, dtype=float)


def bootstrap_ci(samples: Sequence[Iterable[Any]], statistic: Statistic, *, confidence: float = CONFIDENCE,
                 n_resamples: int = N_RESAMPLES, seed: int = SEED) -> Interval:
    """The seeded bootstrap interval of statistic(*samples) (rules 1-4).

    BCa, which corrects for the bias and skew of a statistic like the median of a skewed
    sample; where BCa is undefined (e.g. all values tied, so the jackknife has no spread) the
    percentile interval is used.
    """
    data = [finite(s) for s in samples]
    n = tuple(len(d) for d in data)
    if any(k == 0 for k in n):
        return Interval(math.nan, math.nan, math.nan, n, confidence)
    estimate = float(statistic(*data, axis=-1))
    if any(k < 2 for k in n):
        return Interval(estimate, math.nan, math.nan, n, confidence)
    low = high = math.nan
    for method in ("BCa", "percentile"):
        with warnings.catch_warnings(), np.errstate(all="ignore"):
            warnings.simplefilter("ignore")  # DegenerateDataWarning etc.: handled by the fallback
            res = stats.bootstrap(tuple(data), statistic, n_resamples=n_resamples, vectorized=True, paired=False,
                                  confidence_level=confidence, method=method, rng=np.random.default_rng(seed))
        low, high = float(res.confidence_interval.low), float(res.confidence_interval.high)
        if math.isfinite(low) and math.isfinite(high):
            break
    return Interval(estimate, low, high, n, confidence)


def _median(x: np.ndarray, axis: int = -1) -> np.ndarray:
    return np.median(x, axis=axis)


def _mean(x: np.ndarray, axis: int = -1) -> np.ndarray:
    return np.mean(x, axis=axis)


CENTRES: dict[str, Statistic] = {"median": _median, "mean": _mean}


def median_ci(x: Iterable[Any], **kw: Any) -> Interval:
    """The median of x with its bootstrap interval."""
    return bootstrap_ci([x], _median, **kw)


def mean_ci(x: Iterable[Any], **kw: Any) -> Interval:
    """The mean of x with its bootstrap interval."""
    return bootstrap_ci([x], _mean, **kw)


def relative_reduction_ci(baseline: Iterable[Any], treatment: Iterable[Any], centre: str = "median",
                          **kw: Any) -> Interval:
    """1 - centre(treatment) / centre(baseline) with its interval: 0.46 reads "46 % lower than
    the baseline" (e.g. DSA-KE's s_error against DSA-RW's)."""
    c = CENTRES[centre]

    def stat(b: np.ndarray, t: np.ndarray, axis: int = -1) -> np.ndarray:
        return 1.0 - c(t, axis=axis) / c(b, axis=axis)

    return bootstrap_ci([baseline, treatment], stat, **kw)


def ratio_ci(baseline: Iterable[Any], other: Iterable[Any], centre: str = "median", **kw: Any) -> Interval:
    """centre(other) / centre(baseline) with its interval: 4.0 reads "4.0 times the baseline"."""
    c = CENTRES[centre]

    def stat(b: np.ndarray, o: np.ndarray, axis: int = -1) -> np.ndarray:
        return c(o, axis=axis) / c(b, axis=axis)

    return bootstrap_ci([baseline, other], stat, **kw)


def mean_relative_reduction_ci(pairs: Sequence[tuple[Iterable[Any], Iterable[Any]]], centre: str = "median",
                               **kw: Any) -> Interval:
    """The mean over pairs (baseline_k, treatment_k) of 1 - centre(treatment_k) / centre(baseline_k),
    with its interval: one figure for a change measured in several settings (e.g. the gain from
    a shorter t_message, averaged over arena sizes). All 2k samples are resampled independently."""
    c = CENTRES[centre]
    k = len(pairs)

    def stat(*s: np.ndarray, axis: int = -1) -> np.ndarray:
        return np.mean([1.0 - c(s[2 * i + 1], axis=axis) / c(s[2 * i], axis=axis) for i in range(k)], axis=0)

    return bootstrap_ci([x for pair in pairs for x in pair], stat, **kw)


def mann_whitney(a: Iterable[Any], b: Iterable[Any], alternative: Alternative = "two-sided") -> MannWhitney:
    """Mann-Whitney U test of a against b. alternative "less": a tends to be smaller than b."""
    x, y = finite(a), finite(b)
    n = (len(x), len(y))
    if min(n) == 0 or (np.all(x == x[0]) and np.all(y == x[0])):
        return MannWhitney(math.nan, math.nan, n, alternative)  # nothing to rank
    res = stats.mannwhitneyu(x, y, alternative=alternative)
    return MannWhitney(float(res.statistic), float(res.pvalue), n, alternative)


def proportion_ci(successes: int, trials: int, confidence: float = CONFIDENCE) -> Interval:
    """A share of runs with its exact (Clopper-Pearson) interval."""
    if trials <= 0:
        return Interval(math.nan, math.nan, math.nan, (0,), confidence)
    ci = stats.binomtest(int(successes), int(trials)).proportion_ci(confidence_level=confidence, method="exact")
    return Interval(successes / trials, float(ci.low), float(ci.high), (int(trials),), confidence)


EQUIVALENCE_CONFIDENCE = 1 - 2 * ALPHA
"""The TOST's two-sided interval: 90 %, two one-sided tests at ALPHA each (rule 6)."""
RELATIVE_MARGIN = 0.10
"""The default equivalence margin: this share of the reference's median (docs/decisions.md#d97)."""
MIN_PAIRS = 6
"""Fewest pairs with a paired interval: a distribution-free 95 % interval of a median needs 6
values (all n on one side has probability 2 x 0.5^n, under 0.05 from n = 6) (rule 6)."""
_BEYOND = 1e12
"""Stands in for an infinite paired difference inside the bootstrap, beyond any finite one (rule 6)."""

Verdict = Literal["equivalent", "higher", "lower", "undecided"]


def _value(v: Any) -> float:
    """v as a float; NaN for None or anything that is not a number (a missing run)."""
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def _pairs(reference: Mapping[Any, Any] | Sequence[Any],
           treatment: Mapping[Any, Any] | Sequence[Any]) -> tuple[np.ndarray, np.ndarray]:
    """(reference, treatment) values of the pairs: common keys of two mappings (sorted), or
    two aligned sequences; pairs with a missing side (None, NaN) are dropped."""
    if isinstance(reference, Mapping) and isinstance(treatment, Mapping):
        keys = sorted(set(reference) & set(treatment))
        a = [_value(reference[k]) for k in keys]
        b = [_value(treatment[k]) for k in keys]
    elif isinstance(reference, Mapping) or isinstance(treatment, Mapping):
        raise TypeError("pair two mappings (by key) or two sequences (by position), not one of each")
    else:
        a, b = [_value(v) for v in reference], [_value(v) for v in treatment]
        if len(a) != len(b):
            raise ValueError(f"aligned samples differ in length: {len(a)} and {len(b)}")
    x, y = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    keep = ~(np.isnan(x) | np.isnan(y))
    return x[keep], y[keep]


def paired_differences(reference: Mapping[Any, Any] | Sequence[Any],
                       treatment: Mapping[Any, Any] | Sequence[Any]) -> tuple[np.ndarray, int]:
    """(treatment - reference per pair, pairs dropped because both sides are infinite) (rule 6)."""
    x, y = _pairs(reference, treatment)
    both = np.isinf(x) & np.isinf(y) & (x == y)
    with np.errstate(invalid="ignore"):
        d = y[~both] - x[~both]
    return d, int(both.sum())


def paired_difference_ci(reference: Mapping[Any, Any] | Sequence[Any],
                         treatment: Mapping[Any, Any] | Sequence[Any], *, confidence: float = CONFIDENCE,
                         n_resamples: int = N_RESAMPLES, seed: int = SEED) -> Interval:
    """The median over pairs of treatment - reference with its percentile bootstrap interval
    over the pairs (rule 6). Keys pair two mappings (seed -> value); two sequences pair by
    position. +inf stands for a run that never converged; ends may then be infinite."""
    d, _ = paired_differences(reference, treatment)
    n = (len(d),)
    if len(d) == 0:
        return Interval(math.nan, math.nan, math.nan, n, confidence)
    s = np.clip(d, -_BEYOND, _BEYOND)  # +-inf ranks beyond every finite difference

    def back(v: float) -> float:
        return math.copysign(math.inf, v) if abs(v) >= _BEYOND / 4 else v

    estimate = back(float(np.median(s)))
    if len(d) < MIN_PAIRS:
        return Interval(estimate, math.nan, math.nan, n, confidence)
    if np.all(s == s[0]):  # every resample's median is that value
        return Interval(estimate, estimate, estimate, n, confidence)
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore")
        res = stats.bootstrap((s,), _median, n_resamples=n_resamples, vectorized=True, confidence_level=confidence,
                              method="percentile", rng=np.random.default_rng(seed))
    return Interval(estimate, back(float(res.confidence_interval.low)), back(float(res.confidence_interval.high)), n,
                    confidence)


def _signed(x: float, fmt: str) -> str:
    if math.isnan(x):
        return "-"
    if math.isinf(x):
        return "+inf" if x > 0 else "-inf"
    out = fmt.format(x)
    if x != 0 and float(out) == 0:  # e.g. +0.03 where fmt would write it +0.0
        out = f"{x:.2g}"
    return out if out.startswith(("-", "+")) else "+" + out


@dataclass(frozen=True)
class Equivalence:
    """A paired comparison judged against an equivalence margin (rule 6)."""

    effect: Interval
    """Median paired difference treatment - reference, with its 90 % interval: the TOST's."""
    effect95: Interval
    """The same median with its 95 % interval: what a row reports, and what says higher or lower."""
    margin: float
    kind: Verdict
    verdict: str
    """E.g. ``equivalent within ±6.2 s``, ``later``, ``undecided``."""
    dropped: int = 0
    """Pairs where both sides are infinite (both never converged): no order, not counted in n."""

    @property
    def equivalent(self) -> bool:
        return self.kind == "equivalent"

    def format(self, fmt: str = "{:.1f}", unit: str = "") -> str:
        """E.g. ``+0.0 s [95 % CI -0.5, +0.5] (20 pairs): equivalent within ±6.2 s (90 % CI -0.3, +0.4)``;
        the TOST's 90 % interval is shown where it decides (equivalent or undecided)."""
        e, t = self.effect95, self.effect
        ci = f" [95 % CI {_signed(e.low, fmt)}, {_signed(e.high, fmt)}]" if not math.isnan(e.low) else ""
        tost = (f" (90 % CI {_signed(t.low, fmt)}, {_signed(t.high, fmt)})"
                if not math.isnan(t.low) and self.kind in ("equivalent", "undecided") else "")
        gone = f"; {self.dropped} with neither converged left out" if self.dropped else ""
        few = ", too few for an interval" if math.isnan(e.low) and e.n[0] else ""
        return f"{_signed(e.estimate, fmt)}{unit}{ci} ({e.n[0]} pairs{few}{gone}): {self.verdict}{tost}"


def equivalence(reference: Mapping[Any, Any] | Sequence[Any], treatment: Mapping[Any, Any] | Sequence[Any], *,
                margin: float | None = None, relative_margin: float = RELATIVE_MARGIN,
                words: tuple[str, str] = ("higher", "lower"), fmt: str = "{:.2g}", unit: str = "",
                n_resamples: int = N_RESAMPLES, seed: int = SEED) -> Equivalence:
    """TOST of treatment against reference, paired (rule 6).

    margin: the equivalence margin in the values' unit; by default relative_margin times the
    reference's median (over all its values, +inf included; no margin if that is not finite).
    words: what a positive and a negative difference are called ("later", "earlier" for t_conv).
    fmt and unit write the margin into the verdict.
    """
    if margin is None:
        ref = np.asarray([v for v in (_value(x) for x in (reference.values() if isinstance(reference, Mapping)
                                                             else reference)) if not math.isnan(v)], dtype=float)
        centre = float(np.median(np.clip(ref, -_BEYOND, _BEYOND))) if len(ref) else math.nan
        margin = relative_margin * abs(centre) if math.isfinite(centre) and abs(centre) < _BEYOND / 4 else math.nan
    _, dropped = paired_differences(reference, treatment)
    kw = {"n_resamples": n_resamples, "seed": seed}
    e90 = paired_difference_ci(reference, treatment, confidence=EQUIVALENCE_CONFIDENCE, **kw)
    e95 = paired_difference_ci(reference, treatment, confidence=CONFIDENCE, **kw)
    inside = math.isfinite(margin) and margin > 0 and -margin < e90.low and e90.high < margin
    up, down = e95.low > 0, e95.high < 0  # False for NaN ends
    kind: Verdict
    if inside:
        kind = "equivalent"
        verdict = f"equivalent within ±{fmt.format(margin)}{unit}"
        if up or down:
            verdict += f", though {words[0] if up else words[1]}"
    elif up:
        kind, verdict = "higher", words[0]
    elif down:
        kind, verdict = "lower", words[1]
    else:
        kind, verdict = "undecided", "undecided"
        if math.isfinite(margin):
            verdict += f" at ±{fmt.format(margin)}{unit}"
    return Equivalence(e90, e95, float(margin), kind, verdict, dropped)
