"""Fig. error: s_error of DSA-RW and DSA-KE in the logistics scenario, the sweep that
`logistics-velocity` (against the carriers' velocity) and `logistics-carriers` (against
their number) share; each of the two adds its x axis and the test of its own claim.
"""

from __future__ import annotations

import math
from abc import abstractmethod
from collections.abc import Sequence
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from dsa.experiments import stats
from dsa.experiments.experiment import STATUS_OK, Experiment, Grid, Row, listify, seed_range, verdict
from dsa.experiments.plotting import band, new_figure, save_figure
from dsa.experiments.rows import base_row, fmt, group, mean_sd, num

LOG_METRIC = "s_error_mean_m"
"""The plotted s_error: the world's run mean from the warm-up end on (the later of t_conv and
the moment every robot claims convergence; world/metrics.py). None when the warm-up never
ends: such runs are counted, not averaged (docs/sweeps.md, "Logistics s_error")."""

LOG_BASE = {"robots": 10, "arena": 5.0, "behaviours": ["rw", "ke"]}
"""The grid parameters both figures share (10 robots, 5 m arena, both behaviours)."""
WARMUP_FRACTION = 0.5
"""s_error_late_m averages the time series from this share of the duration on."""


class Logistics(Experiment):
    """The logistics sweep over behaviours x carriers x v_agg x seeds; the x axis is `xkey`."""

    xkey: ClassVar[str]
    """The swept grid parameter the figure plots against: v_agg or carriers."""
    xlabel: ClassVar[str]
    unit: ClassVar[str]
    """After each x value in the summary, e.g. " m/s"."""

    @abstractmethod
    def fixed_label(self, grid: Grid) -> str:
        """The title's note of the parameter held fixed."""

    @abstractmethod
    def claim_tests(self, g: dict[str, dict[Any, list]], xs: list[float], grid: Grid) -> list[tuple[bool | None, str]]:
        """The tests of the figure's own claim, after DSA-KE-below-DSA-RW; g: behaviour -> x -> s_error values."""

    def specs(self, grid: Grid) -> list[dict]:
        out = []
        for b in grid["behaviours"]:
            for c in listify(grid["carriers"]):
                for v in listify(grid["v_agg"]):
                    for s in seed_range(grid):
                        out.append({"scenario": "logistics", "seed": s, "duration": float(grid["duration"]),
                                    "robots": int(grid["robots"]), "arena": float(grid["arena"]), "behaviour": b,
                                    "carriers": int(c), "v_agg": float(v),
                                    "timeseries": {"every_s": 1.0, "columns": ["t", "s_error", "s_coverage", "r_error"]}})
        return out

    def rows(self, records: Sequence[dict]) -> list[Row]:
        out = []
        for rec in records:
            row = base_row(rec)
            if row["status"] == STATUS_OK:
                r = rec["result"]
                row["s_error_mean_m"] = r.get("s_error_mean_m")
                row["s_error_mean_all_m"] = r.get("s_error_mean_all_m")
                row["t_all_converged_s"] = r.get("t_all_converged_s")
                row["s_error_final_m"] = r.get("s_error_m")
                ts = r.get("timeseries") or {}
                t = np.asarray(ts.get("t", []), dtype=float)
                se = np.array([np.nan if v is None else v for v in ts.get("s_error", [])], dtype=float)
                late = (t >= WARMUP_FRACTION * float(rec["spec"]["duration"])) & np.isfinite(se)
                row["s_error_late_m"] = float(se[late].mean()) if late.any() else None
                row["s_coverage_final"] = r.get("s_coverage")
                row["t_conv_s"] = r.get("t_conv_s")
                row["carrier_moves"] = r.get("carrier_moves")
                row["wall_s"] = r.get("wall_s")
            out.append(row)
        return out

    def plot(self, rows: Sequence[Row], grid: Grid, path: Path, records: Sequence[dict] = ()) -> None:
        xkey = self.xkey
        fig, axes = new_figure()
        ax = axes[0, 0]
        xs = sorted({float(r[xkey]) for r in rows})
        for b, lab in (("rw", "DSA-RW"), ("ke", "DSA-KE")):
            if b not in grid["behaviours"]:
                continue
            g = group([r for r in rows if r["behaviour"] == b], lambda r: float(r[xkey]), LOG_METRIC)
            band(ax, xs, [g.get(x, []) for x in xs], lab)
        ax.set_xlabel(self.xlabel)
        ax.set_ylabel("$s_{error}$ [m]")
        ax.set_title(f"{grid['robots']} robots, {grid['arena']:g} m arena, {self.fixed_label(grid)}, {grid['seeds']} seeds",
                     fontsize=9)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8)
        save_figure(fig, path)

    def summarise(self, rows: Sequence[Row], grid: Grid) -> tuple[str, str]:
        xkey = self.xkey
        xs = sorted({float(r[xkey]) for r in rows})
        g = {b: group([r for r in rows if r["behaviour"] == b], lambda r: float(r[xkey]), LOG_METRIC)
             for b in ("rw", "ke")}
        parts, better, worse, points = [], [], [], 0
        for x in xs:
            rw_x, ke_x = g["rw"].get(x, []), g["ke"].get(x, [])
            rw, ke = mean_sd(rw_x)[0], mean_sd(ke_x)[0]
            imp = (1 - ke / rw) * 100 if math.isfinite(rw) and math.isfinite(ke) and rw > 0 else math.nan
            mw = stats.mann_whitney(ke_x, rw_x, "less")
            parts.append(f"{x:g}{self.unit}: rw {fmt(rw, '{:.3f}')} / ke {fmt(ke, '{:.3f}')} m ({fmt(imp, '{:+.0f}')} %, "
                         f"{mw.format()})")
            if math.isfinite(imp):
                points += 1
                better.append(imp > 0 and mw.significant)
                worse.append(stats.mann_whitney(ke_x, rw_x, "greater").significant)
        failed = sum(r["status"] != STATUS_OK for r in rows)
        unset = sum(r["status"] == STATUS_OK and num(r.get(LOG_METRIC)) is None for r in rows)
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
        tests += self.claim_tests(g, xs, grid)
        return text + ".", verdict(tests)
