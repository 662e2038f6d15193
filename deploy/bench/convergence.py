"""`dsa bench convergence`: t_conv, bandwidth and computation over seeds (in-process runner).

The paper's headline setting: 10 robots, 5 m arena (25 m^2, density 0.4 /m^2), t_message
0.1 s, 300 s runs. Each variant is a set of settings; its runs go through the sweep runner
(cached under --cache), so a variant equal to the defaults shares its runs with the
`density` experiment's 10-robot column. For every variant the bench prints the median
t_conv with a 95 % bootstrap interval (scipy.stats.bootstrap) and the means of bandwidth and
computation per robot with theirs; with a reference variant (`--against`, default the
defaults) each other variant's difference comes with its interval and two tests on the
same seeds (Mann-Whitney U as two samples, Wilcoxon signed-rank as pairs: a seed fixes the
start positions and the sensing noise streams).

The variants isolate what docs/convergence.md discusses: the four fidelity switches (the
outward factor's first message, the stand-in message, the velocity sensor's tick, how a
random walker treats a collision), each alone from the earlier reading and all together,
plus the schedule variants (comms_dwell 1 s, eager) and the authors' physics.
"""

from __future__ import annotations

import json
import tempfile
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from dsa.bench import Flags
from dsa.experiments.sweep import median_spread, results_only, run_sweep

EARLIER: dict[str, Any] = {"first_message": "fired", "standin": 0.3, "velocity_sensor": "post_step",
                           "rw_collision": "reflect"}
"""The reading before the fidelity work: first outward message when fired at random, a
0.3 m stand-in, the post-step velocity (one tick ahead), reflection when the velocity
sensor shows the robot blocked."""

VARIANTS: dict[str, dict[str, Any]] = {
    "defaults": {},
    "earlier": EARLIER,
    "earlier+first_message": {**EARLIER, "first_message": "creation"},
    "earlier-standin": {**EARLIER, "standin": None},
    "earlier+velocity": {**EARLIER, "velocity_sensor": "moved"},
    "earlier+contact": {**EARLIER, "rw_collision": "contact"},
    "items1-3+reflect": {"first_message": "creation", "standin": None, "velocity_sensor": "moved",
                         "rw_collision": "reflect"},
    "items1-3+contact": {"first_message": "creation", "standin": None, "velocity_sensor": "moved",
                         "rw_collision": "contact"},
    "fired": {"first_message": "fired"},
    "push": {"rw_collision": "push"},
    "comms_dwell=1s": {"comms_dwell": 1.0},
    "eager": {"eager": True},
    "authors-physics": {"physics": "authors"},
}
DEFAULT_VARIANTS = ("defaults", "earlier", "earlier+first_message", "earlier-standin", "earlier+velocity",
                    "earlier+contact", "items1-3+reflect", "items1-3+contact")


def _defaults() -> dict[str, Any]:
    """The CLI defaults of every setting a variant may name (make_settings' keywords)."""
    from dsa.settings import setting_defaults

    return setting_defaults(duration=300.0)


def variant_spec(variant: Mapping[str, Any], defaults: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The variant's settings less those equal to the defaults: a spec that names only what it
    changes, so runs of identical settings share one cache entry whatever the variant is called."""
    d = _defaults() if defaults is None else defaults
    unknown = sorted(set(variant) - set(d))
    if unknown:
        from dsa.protocol.errors import SettingsError
        raise SettingsError(f"unknown setting(s) {', '.join(unknown)} in a variant")
    return {k: v for k, v in variant.items() if d[k] != v}


FIGURES = (
    ("t_conv_s", "t_conv [s]"),
    ("t_settle_s", "t_settle [s]"),
    ("bandwidth_bytes_per_s_per_robot", "bandwidth [B/s/robot]"),
    ("flops_per_s_per_robot", "flops [/s/robot]"),
    ("damping_ops_per_s_per_robot", "damping ops [/s/robot]"),
    ("proxy_after_conv_fraction", "t_proxyconv > t_conv"),
    ("t_met_half_median_s", "t_met_half, robot median [s]"),
    ("rtf_cpu", "in-process real-time factor (CPU)"),
)
COMPARED = (("t_conv_s", "median"), ("bandwidth_bytes_per_s_per_robot", "mean"), ("flops_per_s_per_robot", "mean"))
"""The figures compared between variants, and the statistic of each (t_conv is skewed and
may be censored at the run's end: its median; the rates are near-normal: their mean)."""


def _values(rs: Sequence[Mapping[str, Any]], key: str, cap: float) -> np.ndarray:
    """One value per run; a t_conv that never came is censored at +inf (above every other)."""
    out = []
    for r in rs:
        v = r.get(key)
        out.append(np.inf if v is None and key == "t_conv_s" else (np.nan if v is None else float(v)))
    return np.array(out, dtype=float)


def _stat(name: str):
    return np.median if name == "median" else np.mean


def interval(x: np.ndarray, stat: str = "median", seed: int = 0) -> dict[str, float | None]:
    """The statistic and its 95 % bootstrap interval (percentile; 2000 resamples; BCa is
    unstable on the ties of the censored values)."""
    from scipy import stats

    x = x[~np.isnan(x)]
    fn = _stat(stat)
    if len(x) < 3:
        return {stat: float(fn(x)) if len(x) else None, "lo": None, "hi": None, "n": len(x)}
    with np.errstate(invalid="ignore"):  # inf - inf of censored values inside scipy: their interval end is inf
        res = stats.bootstrap((x,), fn, n_resamples=2000, confidence_level=0.95, method="percentile",
                              random_state=np.random.default_rng(seed), vectorized=False)
    lo, hi = res.confidence_interval
    return {stat: float(fn(x)), "lo": _finite(lo), "hi": _finite(hi), "n": len(x)}


def difference(x: np.ndarray, y: np.ndarray, stat: str = "median", seed: int = 0) -> dict[str, float | None]:
    """stat(x) - stat(y) with a 95 % bootstrap interval, Mann-Whitney U (two-sided) and, on
    the seeds both have, the Wilcoxon signed-rank test (two-sided)."""
    from scipy import stats

    fn = _stat(stat)
    both = ~np.isnan(x) & ~np.isnan(y)
    xs, ys = x[~np.isnan(x)], y[~np.isnan(y)]
    out: dict[str, float | None] = {"diff": None, "lo": None, "hi": None, "p_mannwhitney": None, "p_wilcoxon": None}
    if len(xs) < 3 or len(ys) < 3:
        return out
    d = fn(xs) - fn(ys)
    out["diff"] = _finite(d)
    with np.errstate(invalid="ignore"):
        res = stats.bootstrap((xs, ys), lambda a, b: fn(a) - fn(b), n_resamples=2000, confidence_level=0.95,
                              method="percentile", random_state=np.random.default_rng(seed), vectorized=False)
    out["lo"], out["hi"] = _finite(res.confidence_interval[0]), _finite(res.confidence_interval[1])
    out["p_mannwhitney"] = float(stats.mannwhitneyu(xs, ys, alternative="two-sided").pvalue)
    dx = x[both] - y[both]
    dx = dx[np.isfinite(dx)]
    if len(dx) >= 3 and np.any(dx != 0):
        out["p_wilcoxon"] = float(stats.wilcoxon(dx).pvalue)
    return out


def _finite(v: Any) -> float | None:
    v = float(v)
    return v if np.isfinite(v) else None


def run(args: Flags) -> int:
    from dsa.protocol.errors import SettingsError
    from dsa.shells.server_settings import check_duration

    check_duration(args.duration)
    if not 1 <= args.seeds <= 10_000:
        raise SettingsError(f"--seeds must be between 1 and 10000, not {args.seeds}")
    if args.workers is not None and args.workers < 1:
        raise SettingsError(f"--workers must be >= 1, not {args.workers}")
    names = [v.strip() for v in args.variants.split(",") if v.strip()]
    for n in names + [args.against]:
        if n not in VARIANTS:
            raise SettingsError(f"unknown variant '{n}': choose from {', '.join(VARIANTS)}")
    if args.against not in names:
        names.insert(0, args.against)
    cache = args.cache or tempfile.mkdtemp(prefix="dsa-bench-")
    defaults = _defaults()
    base = {"scenario": "convergence", "duration": args.duration, "robots": args.robots, "arena": args.arena,
            "t_message": args.t_message, **({"stop": args.stop} if args.stop else {})}
    specs: dict[str, dict] = {}  # variants of identical settings share their runs
    for s in range(1, args.seeds + 1):  # seed by seed: an interrupted sweep leaves whole seeds
        for n in names:
            spec = {**base, "seed": s, **variant_spec(VARIANTS[n], defaults)}
            specs.setdefault(json.dumps(spec, sort_keys=True), spec)
    records = run_sweep(list(specs.values()), cache, workers=args.workers)
    by_key = {json.dumps(r["spec"], sort_keys=True): r for r in records}
    out: dict[str, Any] = {"settings": {"seeds": args.seeds, "duration_s": args.duration, "robots": args.robots,
                                        "arena_m": args.arena, "t_message_s": args.t_message,
                                        "stop": args.stop, "against": args.against}, "variants": {}}
    runs: dict[str, list[dict]] = {}
    for n in names:
        recs = [by_key.get(json.dumps({**base, "seed": s, **variant_spec(VARIANTS[n], defaults)}, sort_keys=True))
                for s in range(1, args.seeds + 1)]
        rs = results_only([r for r in recs if r is not None])
        for r in rs:
            th = [t for t in r.get("t_met_half_s", []) if t is not None]
            r["t_met_half_median_s"] = float(np.median(th)) if th else None
        runs[n] = rs
        v: dict[str, Any] = {"settings": VARIANTS[n], "runs": len(rs),
                             "never_converged": sum(1 for r in rs if r.get("t_conv_s") is None)}
        v["spread"] = {key: median_spread([r.get(key) for r in rs]) for key, _ in FIGURES}
        for key, stat in COMPARED:
            v[key] = interval(_values(rs, key, args.duration), stat)
        out["variants"][n] = v
    ref = runs[args.against]
    ref_seeds = {r["spec"]["seed"]: r for r in ref}
    for n in names:
        if n == args.against:
            continue
        mine = {r["spec"]["seed"]: r for r in runs[n]}
        seeds = sorted(set(ref_seeds) & set(mine))
        diffs = {}
        for key, stat in COMPARED:
            x = _values([mine[s] for s in seeds], key, args.duration)
            y = _values([ref_seeds[s] for s in seeds], key, args.duration)
            diffs[key] = difference(x, y, stat)
        out["variants"][n]["vs_" + args.against] = diffs
    if args.json:
        print(json.dumps(out))
        return 0
    print(format_table(out))
    return 0


def _ci(d: Mapping[str, Any], stat: str, f: str = "{:.1f}") -> str:
    v = d.get(stat, d.get("diff"))
    if v is None:
        return "-"
    lo, hi = d.get("lo"), d.get("hi")
    span = f" [{f.format(lo) if lo is not None else '-inf'}, {f.format(hi) if hi is not None else 'inf'}]"
    return f.format(v) + span


def format_table(out: Mapping[str, Any]) -> str:
    st = out["settings"]
    lines = [f"convergence: {st['robots']} robots, {st['arena_m']:g} m arena, t_message {st['t_message_s']:g} s, "
             f"{st['duration_s']:g} s{' (stopped at t_conv)' if st.get('stop') else ''}, {st['seeds']} seeds; "
             "95 % bootstrap intervals; "
             f"p: Mann-Whitney U / Wilcoxon signed-rank against '{st['against']}'", ""]
    head = f"  {'variant':24s} {'runs':>4s} {'never':>5s}  {'median t_conv [s]':22s} {'mean B/s/robot':20s} " \
           f"{'mean flops/s/robot':20s}"
    lines.append(head)
    for n, v in out["variants"].items():
        lines.append(f"  {n:24s} {v['runs']:4d} {v['never_converged']:5d}  {_ci(v['t_conv_s'], 'median'):22s} "
                     f"{_ci(v['bandwidth_bytes_per_s_per_robot'], 'mean'):20s} "
                     f"{_ci(v['flops_per_s_per_robot'], 'mean'):20s}")
    lines += ["", f"  differences from '{st['against']}' (variant - reference):"]
    for n, v in out["variants"].items():
        d = v.get("vs_" + st["against"])
        if not d:
            continue
        parts = []
        for key, label in (("t_conv_s", "t_conv"), ("bandwidth_bytes_per_s_per_robot", "B/s"),
                           ("flops_per_s_per_robot", "flops/s")):
            x = d[key]
            p = x.get("p_mannwhitney")
            pw = x.get("p_wilcoxon")
            parts.append(f"{label} {_ci(x, 'diff', '{:+.1f}')} (p {_p(p)} / {_p(pw)})")
        lines.append(f"  {n:24s} " + "; ".join(parts))
    lines += ["", "  spreads (median [p25, p75]):"]
    for n, v in out["variants"].items():
        cells = []
        for key, label in FIGURES:
            s = v["spread"][key]
            if s["median"] is not None:
                cells.append(f"{label} {s['median']:.2f} [{s['p25']:.2f}, {s['p75']:.2f}]")
        lines.append(f"  {n}: " + "; ".join(cells))
    return "\n".join(lines)


def _p(p: float | None) -> str:
    if p is None:
        return "-"
    return f"{p:.2g}" if p >= 1e-4 else "<1e-4"
