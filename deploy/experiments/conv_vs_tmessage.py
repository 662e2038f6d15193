"""Fig. conv (left): t_conv against the update period t_message for several arena areas at
density 0.4 /m^2 (`dsa experiment conv-vs-tmessage`).

Each area's runs stop at t_conv (or the cap); the verdict tests the 25 m^2 median against
the paper's 60 s, the gain below 0.1 s against "minimal", and that t_conv grows with the area.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import ClassVar

import numpy as np

from dsa.experiments import stats
from dsa.experiments.experiment import STATUS_OK, Experiment, Grid, Row, seed_range, verdict
from dsa.experiments.plotting import band, new_figure, save_figure
from dsa.experiments.rows import conv_row, fmt, group, mean_sd
from dsa.protocol import paper

T_CONV_GAIN_TEST = 0.25
"""'Reduction is minimal below 0.1 s' (paper), tested as: the median t_conv shortens by less than this."""
MONOTONE_ALPHA = stats.ALPHA
"""Each step to a larger area must lengthen t_conv significantly (one-sided Mann-Whitney)."""


def _area(r: Row) -> float:
    return round(float(r["arena"]) ** 2, 1)


def _conv_times(rows, n, tm) -> tuple[list[float], int]:
    """t_conv of the converged runs at (robots, t_message), and how many runs there were."""
    sel = [r for r in rows if r["robots"] == n and abs(float(r["t_message"]) - tm) < 1e-9]
    return [r.get("t_conv_s") for r in sel if r["status"] == STATUS_OK], len(sel)


def _conv_stats(rows, n, tm):
    times, tot = _conv_times(rows, n, tm)
    m, s, k = mean_sd(times)
    return m, s, k, tot


class ConvVsTmessage(Experiment):
    name = "conv-vs-tmessage"
    figure = "Fig. conv (left)"
    help = "t_conv against the update period t_message for several arena areas at density 0.4 /m^2"
    claim = ("Convergence time grows with arena area; reduction is minimal below a 0.1 s update period; "
             "25 m^2 converges in under 60 s.")
    presets: ClassVar[Mapping[str, Grid]] = {
        "smoke": {"robots": [4], "density": 0.4, "t_message": [0.1, 0.5], "duration": 4.0, "seeds": 1},
        "quick": {"robots": [4, 10, 20], "density": 0.4, "t_message": [0.05, 0.1, 0.5], "duration": 600.0,
                  "seeds": 3},
        "full": {"robots": [4, 10, 20, 40], "density": 0.4, "t_message": [0.05, 0.1, 0.2, 0.5, 1.0],
                 "duration": 600.0, "seeds": 50},
    }

    def specs(self, grid: Grid) -> list[dict]:
        out = []
        for n in grid["robots"]:
            side = round(math.sqrt(n / grid["density"]), 4)
            for tm in grid["t_message"]:
                for s in seed_range(grid):
                    out.append({"scenario": "convergence", "seed": s, "duration": float(grid["duration"]),
                                "robots": int(n), "arena": side, "t_message": float(tm), "stop": "conv"})
        return out

    def rows(self, records: Sequence[dict]) -> list[Row]:
        return [conv_row(r) for r in records]

    def plot(self, rows: Sequence[Row], grid: Grid, path: Path, records: Sequence[dict] = ()) -> None:
        fig, axes = new_figure(w=7.2)
        ax = axes[0, 0]
        tms = sorted({float(t) for t in grid["t_message"]})
        for j, n in enumerate(grid["robots"]):
            sel = [r for r in rows if r["robots"] == n]
            if not sel:
                continue
            g = group(sel, lambda r: float(r["t_message"]), "t_conv_s")
            conv = sum(1 for r in sel if r["status"] == STATUS_OK)
            line = band(ax, tms, [g.get(t, []) for t in tms], f"{_area(sel[0]):g} m$^2$ ({n} robots; {conv}/{len(sel)} conv.)")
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
        save_figure(fig, path)

    def summarise(self, rows: Sequence[Row], grid: Grid) -> tuple[str, str]:
        tms = sorted(float(t) for t in grid["t_message"])
        ref = 0.1 if 0.1 in tms else tms[len(tms) // 2]
        parts, tests = [], []
        at_ref = []
        for n in grid["robots"]:
            m, s, k, tot = _conv_stats(rows, n, ref)
            area = n / grid["density"]
            med = stats.median_ci(_conv_times(rows, n, ref)[0])
            at_ref.append((area, n, med))
            parts.append(f"{area:g} m^2: median {med.format('{:.0f}', unit=' s')}, mean {fmt(m)} +- {fmt(s)} s "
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
        return text + ".", verdict(tests)
