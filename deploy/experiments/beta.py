"""Fig. char: the beta calibration (`dsa experiment beta`): t_met_half and t_conv over
5..100 robots and 4..100 m^2, 1000 s runs.

A run stops once it converged and every robot met half the swarm; robots that do not fit
the arena are skipped, as in the paper. The verdict tests the share of runs in which
beta * t_met_half exceeds t_conv against the paper's 95 %.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import ClassVar

import numpy as np

from dsa.experiments import stats
from dsa.experiments.experiment import STATUS_OK, Experiment, Grid, Row, seed_range, verdict
from dsa.experiments.plotting import new_figure, save_figure
from dsa.experiments.rows import conv_row
from dsa.protocol import paper


class Beta(Experiment):
    name = "beta"
    figure = "Fig. char"
    help = "the beta calibration: t_met_half and t_conv over 5..100 robots and 4..100 m^2 (1000 s runs)"
    claim = ("Over 2886 runs (5..100 robots, 4..100 m^2, of 4200; the rest did not fit or did not converge "
             "in 1000 s), beta = 3 makes t_proxyconv exceed t_conv in more than 95 % of runs.")
    presets: ClassVar[Mapping[str, Grid]] = {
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
    }

    def specs(self, grid: Grid) -> list[dict]:
        out = []
        for n in grid["robots"]:
            for a in grid["areas"]:
                for s in seed_range(grid):
                    out.append({"scenario": "convergence", "seed": s, "duration": float(grid["duration"]),
                                "robots": int(n), "arena": round(math.sqrt(a), 4), "t_message": float(grid["t_message"]),
                                "stop": "conv_met_half", "skip_impossible": True})
        return out

    def rows(self, records: Sequence[dict]) -> list[Row]:
        rows = []
        for rec in records:
            row = conv_row(rec)
            row["area_m2"] = round(float(rec["spec"]["arena"]) ** 2, 1)
            if row["status"] == STATUS_OK and row.get("t_met_half_mean_s"):
                row["beta_needed"] = row["t_conv_s"] / row["t_met_half_mean_s"]
            rows.append(row)
        return rows

    def plot(self, rows: Sequence[Row], grid: Grid, path: Path, records: Sequence[dict] = ()) -> None:
        beta = float(grid["beta"])
        ok = [r for r in rows if r["status"] == STATUS_OK and r.get("t_met_half_mean_s")]
        fig, axes = new_figure(ncols=2, w=4.6, h=3.6)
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
        save_figure(fig, path)

    def summarise(self, rows: Sequence[Row], grid: Grid) -> tuple[str, str]:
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
        return text, verdict([(share.above(claim), f"{share.format('{:.0f}', 100, ' %')} of {len(ok)} runs "
                                                   f"(Clopper-Pearson; paper: more than {100 * claim:.0f} % "
                                                   f"of {paper.CLAIM_BETA_RUNS})")])
