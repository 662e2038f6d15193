"""The paper's figures as registered experiments: grid -> sweep -> CSV, PNG, results.md row.

Rules:
1. One Experiment per figure of the paper, registered by name (STYLE.md 4); an unknown name
   is a one-line SettingsError listing the known ones.
2. An experiment is a *grid* (a dict of parameters, lists where swept) plus four pure
   steps: `specs(grid)` -> sweep specs (deploy/experiments/sweep.py), `rows(records)` -> one CSV row per
   run (the spec's columns, a status, the figures), `plot(rows, grid, path)` -> the PNG, and
   `summarise(rows, grid)` -> (our headline numbers, verdict) for docs/results.md.
3. Presets: `smoke` (seconds; tests only), `quick` (a few minutes on 2 cores), `full` (the
   paper's grid and 50 seeds). `--seeds` and `--set key=v1,v2` override a preset's grid.
   A quick grid is a subset of its full grid with the same durations, so the quick runs
   are cached runs of the full sweep (seeds 1..k are shared).
4. Figures are styled like the paper's: the mean over seeds as a line, +-1 sigma shaded,
   axis labels with units. Runs that did not converge are left out of t_conv means and
   counted in the legend (they are in the CSV with status 'not converged').
5. The verdict compares our numbers with the paper's claim by a stated test on an interval
   or a significance test (deploy/experiments/stats.py): a claim holds ("yes") when the whole
   95 % interval is on its side of the threshold, fails ("NO") when the whole interval is on
   the other side, and is "undecided" when the interval straddles it. The reasons for a
   mismatch are argued in docs/results.md by hand, outside the generated rows.
"""

from __future__ import annotations

import csv
import io
import itertools
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from deploy.experiments import stats
from protocol import paper
from protocol import shapes as shape_lib
from protocol.errors import SettingsError

Grid = dict[str, Any]
Row = dict[str, Any]

STATUS_OK = "ok"
PAPER_SEEDS = 50
"""Seeds per data point in the paper (Results section); the shape figure is a single run."""


# --- shared helpers ----------------------------------------------------------------------


def _num(x: Any) -> float | None:
    try:
        f = float(x)
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None


def _mean_sd(xs: Sequence[Any]) -> tuple[float, float, int]:
    a = np.array([v for v in (_num(x) for x in xs) if v is not None], dtype=float)
    if len(a) == 0:
        return math.nan, math.nan, 0
    return float(a.mean()), float(a.std(ddof=1)) if len(a) > 1 else 0.0, len(a)


def _seeds(grid: Grid) -> list[int]:
    return list(range(1, int(grid["seeds"]) + 1))


def _listify(x: Any) -> list:
    return list(x) if isinstance(x, (list, tuple)) else [x]


def _status(rec: Mapping[str, Any]) -> str:
    if "error" in rec:
        return "failed"
    if "skipped" in rec["result"]:
        return "skipped"
    return STATUS_OK


def _base_row(rec: Mapping[str, Any]) -> Row:
    """The spec's scalar settings as columns, then the status (and the reason if not ok)."""
    row: Row = {k: v for k, v in rec["spec"].items() if not isinstance(v, (dict, list))}
    row["status"] = _status(rec)
    if row["status"] == "failed":
        row["note"] = rec["error"]
    elif row["status"] == "skipped":
        row["note"] = rec["result"]["skipped"]
    return row


CONV_FIELDS = (
    ("t_conv_s", "t_conv_s"), ("t_settle_s", "t_settle_s"), ("r_error_m", "r_error_final_m"),
    ("bandwidth_bytes_per_s_per_robot", "bandwidth_B_per_s_per_robot"),
    ("flops_per_s_per_robot", "flops_per_s_per_robot"),
    ("proxy_after_conv_fraction", "proxy_after_conv_fraction"),
    ("simulated_s", "simulated_s"), ("stopped_early", "stopped_early"), ("wall_s", "wall_s"),
)


def _conv_row(rec: Mapping[str, Any]) -> Row:
    row = _base_row(rec)
    if row["status"] != STATUS_OK:
        return row
    r = rec["result"]
    for src, dst in CONV_FIELDS:
        row[dst] = r.get(src)
    th = [t for t in r.get("t_met_half_s", []) if t is not None]
    row["t_met_half_mean_s"] = float(np.mean(th)) if th else None
    row["t_met_half_median_s"] = float(np.median(th)) if th else None
    row["robots_met_half"] = len(th)
    if r.get("t_conv_s") is None:
        row["status"] = "not converged"
    return row


def _band(ax, x: Sequence[float], groups: Sequence[Sequence[Any]], label: str, color=None, marker="o"):
    """The paper's style: mean line with a shaded +-1 sigma band; x where a group is empty is skipped."""
    pts = [(xi, *_mean_sd(g)) for xi, g in zip(x, groups)]
    pts = [p for p in pts if p[3] > 0]
    if not pts:
        return None
    xs, m, s, _ = (np.array(v, dtype=float) for v in zip(*pts))
    (line,) = ax.plot(xs, m, marker=marker, ms=4, lw=1.6, label=label, color=color)
    ax.fill_between(xs, m - s, m + s, color=line.get_color(), alpha=0.2, lw=0)
    _ZERO_BASED.add(id(ax))  # every banded figure here is a time, a rate or a distance: y from 0
    return line


def _figure(ncols: int = 1, nrows: int = 1, w: float = 5.0, h: float = 3.6):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(nrows, ncols, figsize=(w * ncols, h * nrows), squeeze=False)
    for ax in axes.flat:
        ax.grid(True, alpha=0.3)
    return fig, axes


_ZERO_BASED: set[int] = set()


def _save(fig, path: Path) -> None:
    for ax in fig.axes:
        if id(ax) in _ZERO_BASED:
            ax.set_ylim(bottom=0)
            _ZERO_BASED.discard(id(ax))
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    tmp = path.with_name(path.name + ".tmp")
    fig.savefig(tmp, dpi=120, format=path.suffix.lstrip(".") or "png")
    tmp.replace(path)  # atomic: a reader never sees half a figure
    import matplotlib.pyplot as plt

    plt.close(fig)


def _fmt(x: Any, f: str = "{:.1f}") -> str:
    v = _num(x)
    return "-" if v is None else f.format(v)


def _group(rows: Sequence[Row], key: Callable[[Row], Any], value: str) -> dict[Any, list]:
    out: dict[Any, list] = {}
    for r in rows:
        if r["status"] == STATUS_OK or (r["status"] == "not converged" and value != "t_conv_s"):
            out.setdefault(key(r), []).append(r.get(value))
    return out


# --- the registry ------------------------------------------------------------------------


@dataclass(frozen=True)
class Experiment:
    name: str
    figure: str
    """Which figure of the paper this reproduces."""
    help: str
    claim: str
    """The paper's claim, as docs/results.md quotes it."""
    presets: Mapping[str, Grid]
    specs: Callable[[Grid], list[dict]]
    rows: Callable[[Sequence[dict]], list[Row]]
    plot: Callable[[Sequence[Row], Grid, Path, Sequence[dict]], None]
    """plot(rows, grid, png_path, records): most plots need only the rows."""
    summarise: Callable[[Sequence[Row], Grid], tuple[str, str]]
    extra_outputs: Callable[[Sequence[dict], Grid, Path, str], list[Path]] | None = field(default=None)
    """Optional: more files from the records (e.g. the shape snapshots' CSV)."""

    def grid(self, preset: str, overrides: Mapping[str, Any] | None = None) -> Grid:
        if preset not in self.presets:
            raise SettingsError(f"experiment '{self.name}' has no preset '{preset}': choose from {', '.join(self.presets)}")
        g = dict(self.presets[preset])
        for k, v in (overrides or {}).items():
            if k not in g:
                raise SettingsError(f"experiment '{self.name}' has no grid parameter '{k}': use {', '.join(sorted(g))}")
            g[k] = type(g[k])(v) if not isinstance(g[k], (list, tuple)) else list(_listify(v))
        return g


EXPERIMENTS: dict[str, Experiment] = {}


def register(e: Experiment) -> Experiment:
    EXPERIMENTS[e.name] = e
    return e


def get_experiment(name: str) -> Experiment:
    try:
        return EXPERIMENTS[name]
    except KeyError:
        raise SettingsError(f"unknown experiment '{name}': choose from {', '.join(EXPERIMENTS)}") from None


def parse_set(items: Sequence[str], grid: Grid) -> dict[str, Any]:
    """['t_message=0.05,0.1', 'duration=300'] -> typed overrides (lists where the grid sweeps)."""
    out: dict[str, Any] = {}
    for it in items:
        if "=" not in it:
            raise SettingsError(f"--set wants key=value[,value...], not '{it}'")
        k, v = it.split("=", 1)
        k = k.strip().replace("-", "_")
        if k not in grid:
            raise SettingsError(f"no grid parameter '{k}': use {', '.join(sorted(grid))}")
        cur = grid[k]
        elem = cur[0] if isinstance(cur, (list, tuple)) and cur else cur
        is_int = isinstance(elem, int) and not isinstance(elem, bool)
        conv = (lambda s: s) if isinstance(elem, str) else (int if is_int else float)
        vals = [conv(s.strip()) for s in v.split(",") if s.strip()]
        out[k] = vals if isinstance(cur, (list, tuple)) else vals[0]
    return out


# --- Fig. conv, left: t_conv against t_message for several areas at density 0.4 ---------


def _conv_specs(grid: Grid) -> list[dict]:
    out = []
    for n in grid["robots"]:
        side = round(math.sqrt(n / grid["density"]), 4)
        for tm in grid["t_message"]:
            for s in _seeds(grid):
                out.append({"scenario": "convergence", "seed": s, "duration": float(grid["duration"]),
                            "robots": int(n), "arena": side, "t_message": float(tm), "stop": "conv"})
    return out


def _area(r: Row) -> float:
    return round(float(r["arena"]) ** 2, 1)


def _conv_plot(rows, grid, path, records=()):
    fig, axes = _figure(w=7.2)
    ax = axes[0, 0]
    tms = sorted({float(t) for t in grid["t_message"]})
    for j, n in enumerate(grid["robots"]):
        sel = [r for r in rows if r["robots"] == n]
        if not sel:
            continue
        g = _group(sel, lambda r: float(r["t_message"]), "t_conv_s")
        conv = sum(1 for r in sel if r["status"] == STATUS_OK)
        line = _band(ax, tms, [g.get(t, []) for t in tms], f"{_area(sel[0]):g} m$^2$ ({n} robots; {conv}/{len(sel)} conv.)")
        # runs that never converged: an open triangle at the cap, with the count
        color = line.get_color() if line is not None else None
        for t in tms:
            nc = sum(1 for r in sel if r["status"] == "not converged" and abs(float(r["t_message"]) - t) < 1e-9)
            if nc:
                xt = t * (1 + 0.08 * (j - (len(grid["robots"]) - 1) / 2))  # side by side, not on top
                (m,) = ax.plot([xt], [float(grid["duration"])], marker="^", mfc="none", ms=7, ls="none", color=color)
                color = m.get_color()
    ax.set_xscale("log")
    ax.set_xticks(tms)
    ax.set_xticklabels([f"{t:g}" for t in tms])
    ax.minorticks_off()
    if any(r["status"] == "not converged" for r in rows):
        ax.plot([], [], marker="^", mfc="none", ls="none", color="gray",
                label=f"some runs not converged\nby {float(grid['duration']):g} s (cap)")
    ax.set_xlabel("update period $t_{message}$ [s]")
    ax.set_ylabel("convergence time $t_{conv}$ [s]")
    ax.set_title(f"density {grid['density']:g} m$^{{-2}}$, {grid['seeds']} seeds; mean of the converged runs "
                 f"$\\pm\\sigma$", fontsize=9)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.02, 1.0))
    _save(fig, path)


def _conv_times(rows, n, tm) -> tuple[list[float], int]:
    """t_conv of the converged runs at (robots, t_message), and how many runs there were."""
    sel = [r for r in rows if r["robots"] == n and abs(float(r["t_message"]) - tm) < 1e-9]
    return [r.get("t_conv_s") for r in sel if r["status"] == STATUS_OK], len(sel)


def _conv_stats(rows, n, tm):
    times, tot = _conv_times(rows, n, tm)
    m, s, k = _mean_sd(times)
    return m, s, k, tot


T_CONV_GAIN_TEST = 0.25
"""'Reduction is minimal below 0.1 s' (paper), tested as: the median t_conv shortens by less than this."""
MONOTONE_ALPHA = stats.ALPHA
"""Each step to a larger area must lengthen t_conv significantly (one-sided Mann-Whitney)."""


def _conv_summary(rows, grid):
    tms = sorted(float(t) for t in grid["t_message"])
    ref = 0.1 if 0.1 in tms else tms[len(tms) // 2]
    parts, tests = [], []
    at_ref = []
    for n in grid["robots"]:
        m, s, k, tot = _conv_stats(rows, n, ref)
        area = n / grid["density"]
        med = stats.median_ci(_conv_times(rows, n, ref)[0])
        at_ref.append((area, n, med))
        parts.append(f"{area:g} m^2: median {med.format('{:.0f}', unit=' s')}, mean {_fmt(m)} +- {_fmt(s)} s "
                     f"({k}/{tot} conv.)")
    text = f"t_conv at t_message {ref:g} s: " + "; ".join(parts)
    m25 = next((med for a, _, med in at_ref if abs(a - 25) < 0.5), None)
    claim = paper.CLAIM_T_CONV_25M2
    if m25 is not None and math.isfinite(m25.estimate):
        tests.append((m25.below(claim), f"25 m^2: median t_conv {m25.format('{:.0f}', unit=' s')} "
                                        f"(paper: under {claim:g} s)"))
    lo = tms[0]
    if lo < ref:
        pairs = [(_conv_times(rows, n, ref)[0], _conv_times(rows, n, lo)[0]) for n in grid["robots"]]
        pairs = [p for p in pairs if len(stats.finite(p[0])) and len(stats.finite(p[1]))]
        if pairs:
            g = stats.mean_relative_reduction_ci(pairs)
            text += (f". Going from {ref:g} s to {lo:g} s shortens the median t_conv by "
                     f"{g.format('{:.0f}', 100, ' %')} on average over the areas")
            tests.append((g.below(T_CONV_GAIN_TEST),
                          f"gain below {ref:g} s is {g.format('{:.0f}', 100, ' %')} (paper: minimal; "
                          f"test: under {100 * T_CONV_GAIN_TEST:.0f} %)"))
    hi = tms[-1]
    if hi > ref:
        slows = [stats.ratio_ci(_conv_times(rows, n, ref)[0], _conv_times(rows, n, hi)[0]) for n in grid["robots"]]
        slows = [s for s in slows if math.isfinite(s.estimate)]
        if slows:
            text += f"; {hi:g} s makes it {np.mean([s.estimate for s in slows]):.1f}x slower (median, mean over areas)"
    fin = [(a, n, med) for a, n, med in at_ref if math.isfinite(med.estimate)]
    if len(fin) >= 2:
        steps = [(a, b, stats.mann_whitney(_conv_times(rows, a[1], ref)[0], _conv_times(rows, b[1], ref)[0], "less"),
                  stats.mann_whitney(_conv_times(rows, a[1], ref)[0], _conv_times(rows, b[1], ref)[0], "greater"))
                 for a, b in itertools.pairwise(fin)]
        grows = all(b[2].estimate > a[2].estimate for a, b, _, _ in steps)
        worst = max((lt.p for _, _, lt, _ in steps), default=math.nan)
        if grows and all(lt.significant for _, _, lt, _ in steps):
            tests.append((True, f"t_conv grows with arena area (each step: one-sided Mann-Whitney p <= {worst:.2g})"))
        elif any(gt.significant for _, _, _, gt in steps):
            tests.append((False, "t_conv shrinks significantly from one area to the next larger one"))
        else:
            tests.append((None, f"t_conv grows with area by median{'' if grows else ' not at every step'}, but not "
                                f"significantly at every step (largest one-sided Mann-Whitney p = {worst:.2g})"))
    return text + ".", _verdict(tests)


def _verdict(tests: Sequence[tuple[bool | None, str]]) -> str:
    """yes / NO / undecided per test (rule 5), summed up as match, no match, undecided or partial."""
    if not tests:
        return "no verdict (too few converged runs)"
    oks = [t[0] for t in tests]
    if all(ok is True for ok in oks):
        return "**match**: " + "; ".join(t[1] for t in tests)
    if all(ok is False for ok in oks):
        return "**no match**: " + "; ".join(t[1] for t in tests)
    if all(ok is None for ok in oks):
        return "**undecided** (the intervals include the paper's figures): " + "; ".join(t[1] for t in tests)
    label = {True: "yes: ", False: "NO: ", None: "undecided: "}
    return "**partial**: " + "; ".join(label[t[0]] + t[1] for t in tests)


register(Experiment(
    name="conv-vs-tmessage",
    figure="Fig. conv (left)",
    help="t_conv against the update period t_message for several arena areas at density 0.4 /m^2",
    claim="Convergence time grows with arena area; reduction is minimal below a 0.1 s update period; "
          "25 m^2 converges in under 60 s.",
    presets={
        "smoke": {"robots": [4], "density": 0.4, "t_message": [0.1, 0.5], "duration": 4.0, "seeds": 1},
        "quick": {"robots": [4, 10, 20], "density": 0.4, "t_message": [0.05, 0.1, 0.5], "duration": 600.0,
                  "seeds": 3},
        "full": {"robots": [4, 10, 20, 40], "density": 0.4, "t_message": [0.05, 0.1, 0.2, 0.5, 1.0],
                 "duration": 600.0, "seeds": 50},
    },
    specs=_conv_specs,
    rows=lambda recs: [_conv_row(r) for r in recs],
    plot=_conv_plot,
    summarise=_conv_summary,
))


# --- Fig. conv, right: computation, t_conv and bandwidth against density at 25 m^2 -------


def _density_specs(grid: Grid) -> list[dict]:
    return [{"scenario": "convergence", "seed": s, "duration": float(grid["duration"]), "robots": int(n),
             "arena": float(grid["arena"]), "t_message": float(grid["t_message"])}
            for n in grid["robots"] for s in _seeds(grid)]


def _density(r: Row) -> float:
    return round(r["robots"] / float(r["arena"]) ** 2, 3)


def _density_plot(rows, grid, path, records=()):
    fig, axes = _figure(ncols=3, w=4.0, h=3.4)
    dens = sorted({_density(r) for r in rows})
    for ax, key, label, color in (
            (axes[0, 0], "flops_per_s_per_robot", "computation [flops s$^{-1}$ robot$^{-1}$]", "C0"),
            (axes[0, 1], "t_conv_s", "convergence time $t_{conv}$ [s]", "C1"),
            (axes[0, 2], "bandwidth_B_per_s_per_robot", "bandwidth [B s$^{-1}$ robot$^{-1}$]", "C2")):
        g = _group(rows, _density, key)
        _band(ax, dens, [g.get(d, []) for d in dens], key, color=color)
        ax.set_xlabel("robot density [m$^{-2}$]")
        ax.set_ylabel(label)
    area = float(grid["arena"]) ** 2
    fig.suptitle(f"{area:g} m$^2$ arena, $t_{{message}}$ = {grid['t_message']:g} s, {grid['seeds']} seeds, "
                 f"{grid['duration']:g} s runs", fontsize=10)
    _save(fig, path)


def _density_summary(rows, grid):
    dens = sorted({_density(r) for r in rows})
    if not dens:
        return "no runs", "no verdict"
    fl = _group(rows, _density, "flops_per_s_per_robot")
    bw = _group(rows, _density, "bandwidth_B_per_s_per_robot")
    tc = _group(rows, _density, "t_conv_s")
    d0 = min(dens, key=lambda d: abs(d - 0.4))
    f0, b0, t0 = _mean_sd(fl.get(d0, []))[0], _mean_sd(bw.get(d0, []))[0], _mean_sd(tc.get(d0, []))
    lo, hi = dens[0], dens[-1]
    fr = _mean_sd(fl[hi])[0] / _mean_sd(fl[lo])[0]
    br = _mean_sd(bw[hi])[0] / _mean_sd(bw[lo])[0]
    tlo, thi = _mean_sd(tc.get(lo, []))[0], _mean_sd(tc.get(hi, []))[0]
    nc = sum(1 for r in rows if r["status"] == "not converged")
    text = (f"at {d0:g} /m^2: {f0:.0f} flops/s/robot, {b0:.0f} B/s/robot, t_conv {_fmt(t0[0])} +- {_fmt(t0[1])} s "
            f"({t0[2]} conv.). From {lo:g} to {hi:g} /m^2 bandwidth x{br:.1f}, computation x{fr:.2f}, "
            f"t_conv {_fmt(tlo)} -> {_fmt(thi)} s; {nc} runs not converged in {grid['duration']:g} s.")
    f_ci, b_ci = stats.median_ci(fl.get(d0, [])), stats.median_ci(bw.get(d0, []))
    br_ci, fr_ci = stats.ratio_ci(bw[lo], bw[hi]), stats.ratio_ci(fl[lo], fl[hi])
    tests = [(_within(f_ci, *FEW_HUNDRED), f"a few hundred flops/s/robot at {d0:g} /m^2 "
                                           f"(median {f_ci.format('{:.0f}')})"),
             (_within(b_ci, *FEW_HUNDRED), f"a few hundred B/s/robot at {d0:g} /m^2 (median {b_ci.format('{:.0f}')})"),
             (_strongly_weakly(br_ci, fr_ci), f"bandwidth grows strongly (x{br_ci.format('{:.1f}')}), computation "
                                              f"weakly (x{fr_ci.format('{:.2f}')}; medians; test: bandwidth's "
                                              f"growth above 2 and above twice the computation's)")]
    return text, _verdict(tests)


FEW_HUNDRED = (100.0, 1000.0)
"""'A few hundred' per second per robot (paper), tested as [100, 1000)."""


def _within(iv: stats.Interval, lo: float, hi: float) -> bool | None:
    """Whether the interval lies inside [lo, hi) (True), wholly outside it (False), or straddles an end."""
    if not iv.known:
        return None
    if lo <= iv.low and iv.high < hi:
        return True
    if iv.high < lo or iv.low >= hi:
        return False
    return None


def _strongly_weakly(bw: stats.Interval, fl: stats.Interval) -> bool | None:
    """Bandwidth grows strongly, computation weakly: bandwidth's ratio above 2 and above twice computation's."""
    if not (bw.known and fl.known):
        return None
    if bw.low > 2 and bw.low > 2 * fl.high:
        return True
    if bw.high <= 2 or bw.high <= 2 * fl.low:
        return False
    return None


register(Experiment(
    name="density",
    figure="Fig. conv (right)",
    help="computation, t_conv and bandwidth against robot density at 25 m^2 and t_message 0.1 s",
    claim="At 25 m^2 and 0.1 s: a few hundred flops and bytes per second per robot; bandwidth depends "
          "strongly on density, computation weakly.",
    presets={
        "smoke": {"robots": [4, 8], "arena": 5.0, "t_message": 0.1, "duration": 4.0, "seeds": 1},
        "quick": {"robots": [5, 10, 20], "arena": 5.0, "t_message": 0.1, "duration": 300.0, "seeds": 3},
        "full": {"robots": [5, 10, 15, 20, 30, 40], "arena": 5.0, "t_message": 0.1, "duration": 300.0,
                 "seeds": 50},
    },
    specs=_density_specs,
    rows=lambda recs: [_conv_row(r) for r in recs],
    plot=_density_plot,
    summarise=_density_summary,
))


# --- Fig. char: the beta calibration --------------------------------------------------------


def _beta_specs(grid: Grid) -> list[dict]:
    out = []
    for n in grid["robots"]:
        for a in grid["areas"]:
            for s in _seeds(grid):
                out.append({"scenario": "convergence", "seed": s, "duration": float(grid["duration"]),
                            "robots": int(n), "arena": round(math.sqrt(a), 4), "t_message": float(grid["t_message"]),
                            "stop": "conv_met_half", "skip_impossible": True})
    return out


def _beta_rows(recs):
    rows = []
    for rec in recs:
        row = _conv_row(rec)
        row["area_m2"] = round(float(rec["spec"]["arena"]) ** 2, 1)
        if row["status"] == STATUS_OK and row.get("t_met_half_mean_s"):
            row["beta_needed"] = row["t_conv_s"] / row["t_met_half_mean_s"]
        rows.append(row)
    return rows


def _beta_plot(rows, grid, path, records=()):
    beta = float(grid["beta"])
    ok = [r for r in rows if r["status"] == STATUS_OK and r.get("t_met_half_mean_s")]
    fig, axes = _figure(ncols=2, w=4.6, h=3.6)
    ax = axes[0, 0]
    th = [r["t_met_half_mean_s"] for r in ok]
    if th:
        ax.hist(th, bins=min(30, max(5, len(th) // 3)), color="C0", alpha=0.8)
    ax.set_xlabel("$t_{met\\_half}$, mean over robots [s]")
    ax.set_ylabel("simulations")
    ax.set_title(f"{len(ok)} converged runs", fontsize=10)
    ax = axes[0, 1]
    if ok:
        import matplotlib.colors as mcolors

        areas = np.array([r["area_m2"] for r in ok])
        sc = ax.scatter([r["t_met_half_mean_s"] for r in ok], [r["t_conv_s"] for r in ok], c=areas, s=14,
                        cmap="viridis", norm=mcolors.LogNorm(vmin=max(1.0, areas.min()), vmax=max(areas.max(), 2.0)))
        fig.colorbar(sc, ax=ax, label="arena area [m$^2$]")
        xmax = max(th) * 1.05
        ax.plot([0, xmax], [0, beta * xmax], "k--", lw=1, label=f"$t_{{conv}} = {beta:g}\\,t_{{met\\_half}}$")
        ax.legend(fontsize=8)
    ax.set_xlabel("$t_{met\\_half}$, mean over robots [s]")
    ax.set_ylabel("$t_{conv}$ [s]")
    _save(fig, path)


def _beta_summary(rows, grid):
    beta = float(grid["beta"])
    total = len(rows)
    skipped = sum(r["status"] == "skipped" for r in rows)
    ok = [r for r in rows if r["status"] == STATUS_OK and r.get("t_met_half_mean_s")]
    nc = sum(r["status"] == "not converged" for r in rows)
    if not ok:
        return f"{total} runs, {skipped} skipped (robots do not fit), {nc} not converged, none usable", "no verdict"
    run_pass = np.mean([beta * r["t_met_half_mean_s"] > r["t_conv_s"] for r in ok])
    robot_frac = np.mean([r["proxy_after_conv_fraction"] for r in ok if r.get("proxy_after_conv_fraction") is not None])
    b95 = float(np.percentile([r["beta_needed"] for r in ok], 95))
    by_area = []
    for a in sorted({r["area_m2"] for r in ok}):
        sel = [r for r in ok if r["area_m2"] == a]
        npass = sum(beta * r["t_met_half_mean_s"] > r["t_conv_s"] for r in sel)
        by_area.append(f"{a:g} m^2 {npass}/{len(sel)}")
    text = (f"{total} runs: {skipped} skipped (robots do not fit), {nc} not converged in {grid['duration']:g} s, "
            f"{len(ok)} used. beta = {beta:g}: t_proxyconv (mean t_met_half) > t_conv in {100 * run_pass:.0f} % "
            f"of runs (by area: {', '.join(by_area)}); {100 * robot_frac:.0f} % of robots' own t_proxyconv "
            f"exceed t_conv; the beta that covers 95 % of runs is {b95:.1f}.")
    share = stats.proportion_ci(sum(beta * r["t_met_half_mean_s"] > r["t_conv_s"] for r in ok), len(ok))
    claim = paper.CLAIM_BETA_PASS
    return text, _verdict([(share.above(claim), f"{share.format('{:.0f}', 100, ' %')} of {len(ok)} runs "
                                               f"(Clopper-Pearson; paper: more than {100 * claim:.0f} % "
                                               f"of {paper.CLAIM_BETA_RUNS})")])


register(Experiment(
    name="beta",
    figure="Fig. char",
    help="the beta calibration: t_met_half and t_conv over 5..100 robots and 4..100 m^2 (1000 s runs)",
    claim="Over 2886 runs (5..100 robots, 4..100 m^2, of 4200; the rest did not fit or did not converge "
          "in 1000 s), beta = 3 makes t_proxyconv exceed t_conv in more than 95 % of runs.",
    presets={
        "smoke": {"robots": [5, 40], "areas": [4.0], "t_message": 0.1, "duration": 5.0, "seeds": 1,
                  "beta": 3.0},
        "quick": {"robots": [5, 10, 20], "areas": [4.0, 16.0, 36.0], "t_message": 0.1, "duration": 1000.0,
                  "seeds": 2, "beta": 3.0},
        # The paper's grid within about ten minutes of one unloaded core: its smaller swarms and
        # arenas, 10 seeds (a seed of the full grid is about 1450 CPU-s compiled; docs/results.md).
        # Quick's runs are in it.
        "subgrid": {"robots": [5, 10, 20], "areas": [4.0, 9.0, 16.0, 36.0], "t_message": 0.1,
                    "duration": 1000.0, "seeds": 10, "beta": 3.0},
        "full": {"robots": [5, 10, 15, 20, 30, 40, 50, 60, 70, 80, 90, 100],
                 "areas": [4.0, 9.0, 16.0, 25.0, 36.0, 64.0, 100.0], "t_message": 0.1, "duration": 1000.0,
                 "seeds": 50, "beta": 3.0},
    },
    specs=_beta_specs,
    rows=_beta_rows,
    plot=_beta_plot,
    summarise=_beta_summary,
))


# --- Fig. shape: shape-formation snapshots ---------------------------------------------------


def shape_specs(grid: Grid) -> list[dict]:
    """The shapes runs of a grid (also `dsa bench apps`, so both share one cache)."""
    return [{"scenario": "shapes", "seed": s, "duration": float(grid["duration"]), "robots": int(grid["robots"]),
             "arena": float(grid["arena"]), "shapes": ",".join(grid["shapes"]),
             "shape_interval": float(grid["shape_interval"]), "rows_every_s": float(grid["rows_every_s"]),
             "timeseries": {"every_s": 1.0, "columns": ["t", "r_error", "converged_fraction"]}}
            for s in _seeds(grid)]


def _swarm_frame(rows: Mapping[str, list]) -> dict[float, tuple[np.ndarray, np.ndarray]]:
    """t -> (ids, positions (n, 2) of the robots' true positions in the swarm frame).

    The swarm frame is the robots' consensus: robot i's frame origin in world coordinates is
    o_i = gt_i - est_i, and the swarm's is their mean, so a robot stands at gt_i - mean(o).
    """
    t = np.asarray(rows["t"], dtype=float)
    ids = np.asarray(rows["id"])
    gt = np.column_stack([rows["gt_x"], rows["gt_y"]]).astype(float)
    est = np.column_stack([rows["est_x"], rows["est_y"]]).astype(float)
    out = {}
    for tk in np.unique(t):
        m = (t == tk) & np.isfinite(est).all(axis=1)
        if not m.any():
            continue
        o = gt[m] - est[m]
        out[round(float(tk), 3)] = (ids[m], gt[m] - o.mean(axis=0))
    return out


def _schedule(grid: Grid):
    return [(name, dict(kv)) for name, kv in shape_lib.parse_schedule(",".join(grid["shapes"]))]


def _shape_intervals(result: Mapping[str, Any], grid: Grid, converged_only: bool = True):
    """Per whole shape interval (after t_conv unless not converged_only): (k, name, start, [(dt, f)]).

    f is the in-shape fraction of the robots' true positions in the swarm frame."""
    sched = _schedule(grid)
    T = float(grid["shape_interval"])
    frames = _swarm_frame(result["robot_rows"])
    t_conv = result.get("t_conv_s")
    ts = result.get("timeseries") or {}
    cf = dict(zip(ts.get("t", []), ts.get("converged_fraction", [])))
    out = []
    k = 0
    while (k + 1) * T <= float(result["simulated_s"]) + 1e-6:
        start = k * T
        name, params = sched[k % len(sched)]
        ready = (t_conv is not None and t_conv <= start
                 and (cf.get(round(start, 3), cf.get(float(round(start)), 1.0)) or 0.0) >= SHAPE_READY)
        if not converged_only or ready:
            fn = shape_lib.shape_function(name, params)
            series = []
            for tk, (_, pos) in frames.items():
                if start <= tk < start + T:
                    series.append((tk - start, float(np.mean(fn(pos[:, 0], pos[:, 1])))))
            out.append((k, name, start, sorted(series)))
        k += 1
    return out


SHAPE_READY = 0.9
"""A shape interval is scored when it starts after t_conv and with this share of the robots
claiming convergence (only those switch from DSA-RW to DSA-SF)."""


def _formation_time(series: Sequence[tuple[float, float]], n: int, level: float = 0.8) -> float | None:
    """First time the in-shape fraction climbs `level` of the way from its start to its final level.

    None when the climb is not significant: less than 3 binomial standard deviations of the
    final level over n robots (the shape did not form, the fraction only fluctuated)."""
    if len(series) < 5:
        return None
    f = np.array([v for _, v in series])
    f0 = f[0]
    f_end = float(np.mean(f[-max(2, len(f) // 6):]))
    if f_end - f0 <= 3.0 * math.sqrt(max(f_end * (1 - f_end), 1e-9) / max(n, 1)):
        return None
    target = f0 + level * (f_end - f0)
    for dt, v in series:
        if v >= target:
            return dt
    return None


def _shape_rows(recs):
    rows = []
    for rec in recs:
        row = _base_row(rec)
        if row["status"] == STATUS_OK:
            r = rec["result"]
            row["t_conv_s"] = r.get("t_conv_s")
            row["simulated_s"] = r.get("simulated_s")
            row["wall_s"] = r.get("wall_s")
            grid = {"shapes": _spec_shapes(rec["spec"]), "shape_interval": rec["spec"]["shape_interval"]}
            ivs = _shape_intervals(r, grid)
            times = []
            for k, name, _start, series in ivs:
                tf = _formation_time(series, int(rec["spec"]["robots"]))
                times.append(tf)
                row[f"form_s_{k}_{name}"] = tf
                row[f"in_shape_end_{k}_{name}"] = series[-1][1] if series else None
            row["shapes_scored"] = len(ivs)
            row["form_s_mean"] = _mean_sd(times)[0] if any(t is not None for t in times) else None
            sf = r.get("shape_formation")
            if isinstance(sf, list):  # the world's own scoring (world/metrics.py), beside ours
                wt = []
                for occ in sf:
                    if isinstance(occ, Mapping) and occ.get("complete") and occ.get("t_from_s") is not None:
                        row[f"world_form_s_{occ['occurrence']}_{occ['name']}"] = occ.get("t_form_s")
                        wt.append(occ.get("t_form_s"))
                row["world_form_s_mean"] = _mean_sd(wt)[0] if any(_num(v) is not None for v in wt) else None
                row["world_shapes_formed"] = sum(_num(v) is not None for v in wt)
                row["world_shapes_scored"] = len(wt)
            if r.get("t_conv_s") is None:
                row["status"] = "not converged"
        rows.append(row)
    return rows


def _spec_shapes(spec: Mapping[str, Any]) -> list[str]:
    return [s for s in str(spec["shapes"]).split(",") if s]


def _shape_moments(T: float) -> list[float]:
    return [0.0, round(T / 6), round(T / 3), round(2 * T / 3), T - 1.0]


def _shape_plot(rows: Sequence[Row], grid: Grid, path: Path, recs: Sequence[dict]) -> None:
    ok = [r for r in recs if "result" in r and "robot_rows" in r["result"]]
    fig, axes = _figure()
    if not ok:
        _save(fig, path)
        return
    rec = ok[0]
    r = rec["result"]
    g = {"shapes": _spec_shapes(rec["spec"]), "shape_interval": rec["spec"]["shape_interval"]}
    T = float(g["shape_interval"])
    ivs = _shape_intervals(r, g) or _shape_intervals(r, g, converged_only=False)  # never converged: show it
    latest: dict[str, tuple] = {}
    for k, name, start, series in ivs:
        latest[name] = (k, start, series)  # the last full occurrence of each shape
    frames = _swarm_frame(r["robot_rows"])
    names = [n for n in g["shapes"] if n.split(":")[0] in latest] or g["shapes"]
    moments = _shape_moments(T)
    import matplotlib.pyplot as plt

    plt.close(fig)
    fig, axes = _figure(ncols=len(moments), nrows=max(1, len(names)), w=1.9, h=1.9)
    half = float(rec["spec"]["arena"]) / 2
    xx, yy = np.meshgrid(np.linspace(-half, half, 120), np.linspace(-half, half, 120))
    sched = dict(_schedule(g))
    for i, full in enumerate(names):
        name = full.split(":")[0]
        fn = shape_lib.shape_function(name, sched.get(name, {}))
        mask = fn(xx, yy)
        k, start, series = latest.get(name, (None, None, []))
        for j, dt in enumerate(moments):
            ax = axes[i, j]
            ax.grid(False)
            ax.contourf(xx, yy, mask.astype(float), levels=[0.5, 1.5], colors=["#d9e8f5"])
            if start is not None:
                tk = min(frames, key=lambda t: abs(t - (start + dt)))
                _, pos = frames[tk]
                inside = fn(pos[:, 0], pos[:, 1])
                ax.scatter(pos[:, 0], pos[:, 1], s=3, c=np.where(inside, "C0", "C3"), lw=0)
                ax.set_title(f"{name} +{tk - start:.0f} s ({100 * inside.mean():.0f} %)", fontsize=6)
            ax.set_xlim(-half, half)
            ax.set_ylim(-half, half)
            ax.set_aspect("equal")
            ax.set_xticks([])
            ax.set_yticks([])
            if j == 0:
                ax.set_ylabel(f"y [m], {2 * half:g} m box", fontsize=6)
            if i == len(names) - 1:
                ax.set_xlabel("x [m] (swarm frame)", fontsize=6)
    fig.suptitle(f"{rec['spec']['robots']} robots, {2 * half:g} m arena, seed {rec['spec']['seed']}: true positions "
                 f"in the swarm frame; blue = in shape; t_conv {_fmt(r.get('t_conv_s'))} s", fontsize=8)
    _save(fig, path)


def _shape_summary(rows, grid):
    ok = [r for r in rows if r["status"] == STATUS_OK]
    if not ok:
        nc = sum(r["status"] == "not converged" for r in rows)
        return f"{len(rows)} runs, {nc} not converged: no shape scored", "no verdict"
    by_shape: dict[str, list] = {}
    ends: dict[str, list] = {}
    for r in ok:
        for k, v in r.items():
            if k.startswith("form_s_") and k != "form_s_mean" and not k.startswith("world_"):
                by_shape.setdefault(k.split("_", 3)[3], []).append(v)
            if k.startswith("in_shape_end_"):
                ends.setdefault(k.split("_", 4)[4], []).append(v)
    parts = []
    allt = []
    for name, vs in by_shape.items():
        m, _, n = _mean_sd(vs)
        e = _mean_sd(ends.get(name, []))[0]
        parts.append(f"{name} {_fmt(m, '{:.0f}')} s ({100 * e:.0f} % in shape at the end)" if n
                     else f"{name} did not form ({100 * e:.0f} % in shape at the end)")
        allt += [v for v in vs if v is not None]
    conv = _mean_sd([r["t_conv_s"] for r in ok])[0]
    mean = float(np.mean(allt)) if allt else math.nan
    text = (f"{len(ok)} run(s), t_conv {conv:.0f} s; time to 80 % of the final in-shape fraction: "
            + "; ".join(parts) + f"; mean {_fmt(mean, '{:.0f}')} s")
    wm = [r.get("world_form_s_mean") for r in ok if "world_form_s_mean" in r]
    if wm:
        formed = sum(int(r.get("world_shapes_formed") or 0) for r in ok)
        scored = sum(int(r.get("world_shapes_scored") or 0) for r in ok)
        if scored:
            text += (f". The world's shape_formation metric: {formed}/{scored} occurrences formed, "
                     f"mean {_fmt(_mean_sd(wm)[0], '{:.0f}')} s")
        else:
            text += (". The world's shape_formation metric scores no occurrence (it starts when every robot "
                     "claims convergence, which no complete shape followed)")
    formed = sum(1 for vs in by_shape.values() if any(v is not None for v in vs))
    mean_ci = stats.mean_ci(allt)
    tests = [(mean_ci.below(SHAPE_FORM_TEST_S) if allt else False,
              f"shapes form in {mean_ci.format('{:.0f}', unit=' s')} on average over {len(allt)} formations "
              f"(paper: about {paper.CLAIM_SHAPE_FORM_S:g} s; test: under {SHAPE_FORM_TEST_S:g} s)"),
             (formed == len(by_shape), f"{formed} of {len(by_shape)} shapes form")]
    return text, _verdict(tests)


SHAPE_FORM_TEST_S = 1.5 * paper.CLAIM_SHAPE_FORM_S
"""'About 40 s' (paper), tested as: the mean formation time is under 1.5 times that."""


def _shape_extra(recs, grid, out_dir: Path, preset: str) -> list[Path]:
    """The snapshot rows behind the PNG: t, id, x, y in the swarm frame, in_shape, shape."""
    ok = [r for r in recs if "result" in r and "robot_rows" in r["result"]]
    if not ok:
        return []
    rec = ok[0]
    r = rec["result"]
    g = {"shapes": _spec_shapes(rec["spec"]), "shape_interval": rec["spec"]["shape_interval"]}
    T = float(g["shape_interval"])
    frames = _swarm_frame(r["robot_rows"])
    sched = _schedule(g)
    path = out_dir / f"{preset}-snapshots.csv"
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(["t", "shape", "dt_in_shape", "id", "x_swarm", "y_swarm", "in_shape"])
    for k, name, start, _ in _shape_intervals(r, g) or _shape_intervals(r, g, converged_only=False):
        fn = shape_lib.shape_function(name, dict(sched[k % len(sched)][1]))
        for dt in _shape_moments(T):
            tk = min(frames, key=lambda t: abs(t - (start + dt)))
            ids, pos = frames[tk]
            inside = fn(pos[:, 0], pos[:, 1])
            for rid, (x, y), ins in zip(ids.tolist(), pos.tolist(), inside.tolist()):
                w.writerow([tk, name, round(tk - start, 3), rid, round(x, 4), round(y, 4), int(ins)])
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(buf.getvalue())
    tmp.replace(path)
    return [path]


register(Experiment(
    name="shapes",
    figure="Fig. shape",
    help="shape-formation snapshots: 150 robots in a 7.5 m arena switching DSA-SF shapes",
    claim="150 robots in a 7.5 m arena: after convergence each shape emerges in about 40 s.",
    presets={
        "smoke": {"robots": 12, "arena": 3.0, "shapes": ["circle", "horizontal_bar"], "shape_interval": 3.0,
                  "duration": 6.0, "rows_every_s": 1.0, "seeds": 1},
        "quick": {"robots": 150, "arena": 7.5, "shapes": list(shape_lib.DEFAULT_SCHEDULE), "shape_interval": 40.0,
                  "duration": 720.0, "rows_every_s": 2.0, "seeds": 1},
        # 1500 s: 150 robots all claim convergence only at 550-800 s, and each of the six shapes
        # should come round at least once after that
        "full": {"robots": 150, "arena": 7.5, "shapes": list(shape_lib.DEFAULT_SCHEDULE), "shape_interval": 60.0,
                 "duration": 1500.0, "rows_every_s": 1.0, "seeds": 3},
    },
    specs=shape_specs,
    rows=_shape_rows,
    plot=_shape_plot,
    summarise=_shape_summary,
    extra_outputs=_shape_extra,
))


# --- Fig. error: s_error against carrier velocity and against the number of carriers -------


def _log_specs(grid: Grid) -> list[dict]:
    out = []
    for b in grid["behaviours"]:
        for c in _listify(grid["carriers"]):
            for v in _listify(grid["v_agg"]):
                for s in _seeds(grid):
                    out.append({"scenario": "logistics", "seed": s, "duration": float(grid["duration"]),
                                "robots": int(grid["robots"]), "arena": float(grid["arena"]), "behaviour": b,
                                "carriers": int(c), "v_agg": float(v),
                                "timeseries": {"every_s": 1.0, "columns": ["t", "s_error", "s_coverage", "r_error"]}})
    return out


def _log_rows_for(warmup_frac: float):
    def rows(recs):
        out = []
        for rec in recs:
            row = _base_row(rec)
            if row["status"] == STATUS_OK:
                r = rec["result"]
                row["s_error_mean_m"] = r.get("s_error_mean_m")
                row["s_error_mean_all_m"] = r.get("s_error_mean_all_m")
                row["t_all_converged_s"] = r.get("t_all_converged_s")
                row["s_error_final_m"] = r.get("s_error_m")
                ts = r.get("timeseries") or {}
                t = np.asarray(ts.get("t", []), dtype=float)
                se = np.array([np.nan if v is None else v for v in ts.get("s_error", [])], dtype=float)
                late = (t >= warmup_frac * float(rec["spec"]["duration"])) & np.isfinite(se)
                row["s_error_late_m"] = float(se[late].mean()) if late.any() else None
                row["s_coverage_final"] = r.get("s_coverage")
                row["t_conv_s"] = r.get("t_conv_s")
                row["carrier_moves"] = r.get("carrier_moves")
                row["wall_s"] = r.get("wall_s")
            out.append(row)
        return out
    return rows


LOG_METRIC = "s_error_mean_m"
"""The plotted s_error: the world's run mean from the warm-up end on (the later of t_conv and
the moment every robot claims convergence; world/metrics.py). None when the warm-up never
ends: such runs are counted, not averaged (docs/sweeps.md, "Logistics s_error")."""


def _log_plot_for(xkey: str, xlabel: str):
    def plot(rows, grid, path, records=()):
        fig, axes = _figure()
        ax = axes[0, 0]
        xs = sorted({float(r[xkey]) for r in rows})
        for b, lab in (("rw", "DSA-RW"), ("ke", "DSA-KE")):
            if b not in grid["behaviours"]:
                continue
            g = _group([r for r in rows if r["behaviour"] == b], lambda r: float(r[xkey]), LOG_METRIC)
            _band(ax, xs, [g.get(x, []) for x in xs], lab)
        ax.set_xlabel(xlabel)
        ax.set_ylabel("$s_{error}$ [m]")
        fixed = f"{grid['carriers']} carriers" if xkey == "v_agg" else f"$v_{{c\\_agg}}$ = {grid['v_agg']:g} m/s"
        ax.set_title(f"{grid['robots']} robots, {grid['arena']:g} m arena, {fixed}, {grid['seeds']} seeds", fontsize=9)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8)
        _save(fig, path)
    return plot


def _log_summary_for(xkey: str, unit: str):
    def summary(rows, grid):
        xs = sorted({float(r[xkey]) for r in rows})
        g = {b: _group([r for r in rows if r["behaviour"] == b], lambda r: float(r[xkey]), LOG_METRIC)
             for b in ("rw", "ke")}
        parts, better, worse, points = [], [], [], 0
        for x in xs:
            rw_x, ke_x = g["rw"].get(x, []), g["ke"].get(x, [])
            rw, ke = _mean_sd(rw_x)[0], _mean_sd(ke_x)[0]
            imp = (1 - ke / rw) * 100 if math.isfinite(rw) and math.isfinite(ke) and rw > 0 else math.nan
            mw = stats.mann_whitney(ke_x, rw_x, "less")
            parts.append(f"{x:g}{unit}: rw {_fmt(rw, '{:.3f}')} / ke {_fmt(ke, '{:.3f}')} m ({_fmt(imp, '{:+.0f}')} %, "
                         f"{mw.format()})")
            if math.isfinite(imp):
                points += 1
                better.append(imp > 0 and mw.significant)
                worse.append(stats.mann_whitney(ke_x, rw_x, "greater").significant)
        failed = sum(r["status"] != STATUS_OK for r in rows)
        unset = sum(r["status"] == STATUS_OK and _num(r.get(LOG_METRIC)) is None for r in rows)
        text = "s_error (run mean after the warm-up), rw / ke (ke's improvement): " + "; ".join(parts)
        if unset:
            text += f"; {unset} of {len(rows)} runs never ended their warm-up (not averaged)"
        if failed:
            text += f"; {failed} runs failed"
        below = f"DSA-KE below DSA-RW at {sum(better)}/{points} points (one-sided Mann-Whitney p < {stats.ALPHA:g})"
        tests: list[tuple[bool | None, str]]
        if points and all(better):
            tests = [(True, below)]
        elif any(worse):
            tests = [(False, below + f"; DSA-KE significantly above at {sum(worse)}")]
        else:
            tests = [(None if points else False, below)]
        if xkey == "v_agg" and 0.0 in xs:
            best = min(("rw", "ke"), key=lambda b: _mean_sd(g[b].get(0.0, []))[0])
            s0 = stats.mean_ci(g[best].get(0.0, []))
            tests.append((s0.below(S_ERROR_STATIC_TEST_M),
                          f"static carriers: s_error {s0.format('{:.3f}', unit=' m')} ({best}; paper: about "
                          f"{paper.CLAIM_S_ERROR_STATIC:g} m; test: under {S_ERROR_STATIC_TEST_M:g} m)"))
        if xkey == "carriers" and 10.0 in xs and abs(float(grid["v_agg"]) - 0.01) < 1e-9:
            rw_x, ke_x = g["rw"].get(10.0, []), g["ke"].get(10.0, [])
            gain = stats.relative_reduction_ci(rw_x, ke_x, centre="mean")
            claim = paper.CLAIM_KE_GAIN
            inside = "inside" if gain.contains(claim) else "outside"
            tests.append((gain.above(KE_GAIN_TEST) if gain.known else None,
                          f"at 10 carriers and 0.01 m/s ke is {gain.format('{:.0f}', 100, ' %')} better "
                          f"({stats.mann_whitney(ke_x, rw_x, 'less').format()}; paper: {100 * claim:.0f} %, "
                          f"{inside} the interval; test: more than {100 * KE_GAIN_TEST:.0f} %)"))
        return text + ".", _verdict(tests)
    return summary


S_ERROR_STATIC_TEST_M = 2 * paper.CLAIM_S_ERROR_STATIC
"""'About 0.04 m' with static carriers (paper), tested as: the mean s_error is under twice that."""
KE_GAIN_TEST = paper.CLAIM_KE_GAIN / 2
"""'38 % better' (paper), tested as: DSA-KE's gain is more than half of it."""

_LOG_BASE = {"robots": 10, "arena": 5.0, "behaviours": ["rw", "ke"]}

register(Experiment(
    name="logistics-velocity",
    figure="Fig. error (left)",
    help="s_error against the aggregate carrier velocity for DSA-RW and DSA-KE (10 robots)",
    claim="s_error about 0.04 m with static carriers, rising with carrier velocity; DSA-KE below DSA-RW everywhere.",
    presets={
        "smoke": {**_LOG_BASE, "robots": 4, "arena": 3.0, "carriers": 2, "v_agg": [0.0, 0.05], "duration": 5.0,
                  "seeds": 1},
        "quick": {**_LOG_BASE, "carriers": 5, "v_agg": [0.0, 0.01, 0.05], "duration": 400.0, "seeds": 3},
        "full": {**_LOG_BASE, "carriers": 5, "v_agg": [0.0, 0.005, 0.01, 0.02, 0.03, 0.05], "duration": 400.0,
                 "seeds": 50},
    },
    specs=_log_specs,
    rows=_log_rows_for(0.5),
    plot=_log_plot_for("v_agg", "mean carrier velocity $v_{c\\_agg}$ [m/s]"),
    summarise=_log_summary_for("v_agg", " m/s"),
))

register(Experiment(
    name="logistics-carriers",
    figure="Fig. error (right)",
    help="s_error against the number of carriers for DSA-RW and DSA-KE (10 robots, 0.01 m/s)",
    claim="DSA-RW roughly constant over the number of carriers, DSA-KE much lower, especially with few "
          "carriers; 38 % better at 10 carriers and 0.01 m/s.",
    presets={
        "smoke": {**_LOG_BASE, "robots": 4, "arena": 3.0, "carriers": [1, 2], "v_agg": 0.01, "duration": 5.0,
                  "seeds": 1},
        "quick": {**_LOG_BASE, "carriers": [2, 5, 10], "v_agg": 0.01, "duration": 400.0, "seeds": 3},
        "full": {**_LOG_BASE, "carriers": [1, 2, 5, 8, 10], "v_agg": 0.01, "duration": 400.0, "seeds": 50},
    },
    specs=_log_specs,
    rows=_log_rows_for(0.5),
    plot=_log_plot_for("carriers", "number of carriers"),
    summarise=_log_summary_for("carriers", " carriers"),
))


# --- outputs -----------------------------------------------------------------------------


def write_rows_csv(path: Path, rows: Sequence[Row]) -> None:
    """One row per run; the columns are the union over rows, in first-seen order."""
    cols: list[str] = []
    for r in rows:
        for k in r:
            if k not in cols:
                cols.append(k)
    path.parent.mkdir(parents=True, exist_ok=True)
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=cols, extrasaction="ignore")
    w.writeheader()
    for r in rows:
        w.writerow({k: ("" if r.get(k) is None else r.get(k)) for k in cols})
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(buf.getvalue())
    tmp.replace(path)


RESULTS_TABLE_HEAD = (
    "## The paper's figures, reproduced (`dsa experiment`)\n\n"
    "Generated rows: `dsa experiment NAME` rewrites its own row (tagged with an HTML comment) in this "
    "page and leaves every other line of it alone.\n\n"
    "| figure | paper's claim | ours | match? | command and files |\n"
    "| --- | --- | --- | --- | --- |\n"
)


def results_row(e: Experiment, preset: str, grid: Grid, ours: str, verdict: str, command: str,
                files: Sequence[str], runs: tuple[int, int] | None = None) -> str:
    tag = f"<!-- dsa-experiment:{e.name}:{preset} -->"
    links = ", ".join(f"[{Path(f).suffix[1:].upper() if not f.endswith('-snapshots.csv') else 'snapshots'}]({f})"
                      for f in files)

    def cell(s: str) -> str:
        return s.replace("|", "\\|").replace("\n", " ")

    done = "" if runs is None or runs[0] == runs[1] else f" (only {runs[0]} of {runs[1]} runs finished)"
    if preset == "full" and e.presets.get("full", {}).get("seeds") == PAPER_SEEDS \
            and int(grid.get("seeds", 0)) < PAPER_SEEDS:
        done += f" (the paper: {PAPER_SEEDS})"
    return (f"| {e.figure}: `{e.name}`, {preset} preset, {grid.get('seeds')} seeds{done} | {cell(e.claim)} | {cell(ours)} | "
            f"{cell(verdict)} | `{command}`; {links} {tag} |")


def upsert_results_md(path: Path, row: str) -> None:
    """Replace the line carrying the row's tag, or append it to the generated table."""
    tag = row[row.rindex("<!-- dsa-experiment:"):]
    text = path.read_text() if path.exists() else "# Results\n"
    lines = text.splitlines()
    for i, line in enumerate(lines):
        if tag in line:
            lines[i] = row
            break
    else:
        idx = [i for i, line in enumerate(lines) if "<!-- dsa-experiment:" in line]
        if idx:
            lines.insert(idx[-1] + 1, row)
        else:
            if lines and lines[-1].strip():
                lines.append("")
            lines += RESULTS_TABLE_HEAD.rstrip("\n").split("\n")
            lines.append(row)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".md.tmp")
    tmp.write_text("\n".join(lines) + "\n")
    tmp.replace(path)
