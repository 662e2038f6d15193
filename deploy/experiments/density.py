"""Fig. conv (right): computation, t_conv and bandwidth against robot density at 25 m^2 and
t_message 0.1 s (`dsa experiment density`).

The verdict tests "a few hundred" flops and bytes per second per robot at 0.4 /m^2, and that
bandwidth grows strongly with density and computation weakly.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import ClassVar

from dsa.experiments import stats
from dsa.experiments.experiment import Experiment, Grid, Row, seed_range, verdict
from dsa.experiments.plotting import band, new_figure, save_figure
from dsa.experiments.rows import conv_row, fmt, group, mean_sd

FEW_HUNDRED = (100.0, 1000.0)
"""'A few hundred' per second per robot (paper), tested as [100, 1000)."""


def _density(r: Row) -> float:
    return round(r["robots"] / float(r["arena"]) ** 2, 3)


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


class Density(Experiment):
    name = "density"
    figure = "Fig. conv (right)"
    help = "computation, t_conv and bandwidth against robot density at 25 m^2 and t_message 0.1 s"
    claim = ("At 25 m^2 and 0.1 s: a few hundred flops and bytes per second per robot; bandwidth depends "
             "strongly on density, computation weakly.")
    presets: ClassVar[Mapping[str, Grid]] = {
        "smoke": {"robots": [4, 8], "arena": 5.0, "t_message": 0.1, "duration": 4.0, "seeds": 1},
        "quick": {"robots": [5, 10, 20], "arena": 5.0, "t_message": 0.1, "duration": 300.0, "seeds": 3},
        "full": {"robots": [5, 10, 15, 20, 30, 40], "arena": 5.0, "t_message": 0.1, "duration": 300.0,
                 "seeds": 50},
    }

    def specs(self, grid: Grid) -> list[dict]:
        return [{"scenario": "convergence", "seed": s, "duration": float(grid["duration"]), "robots": int(n),
                 "arena": float(grid["arena"]), "t_message": float(grid["t_message"])}
                for n in grid["robots"] for s in seed_range(grid)]

    def rows(self, records: Sequence[dict]) -> list[Row]:
        return [conv_row(r) for r in records]

    def plot(self, rows: Sequence[Row], grid: Grid, path: Path, records: Sequence[dict] = ()) -> None:
        fig, axes = new_figure(ncols=3, w=4.0, h=3.4)
        dens = sorted({_density(r) for r in rows})
        for ax, key, label, color in (
                (axes[0, 0], "flops_per_s_per_robot", "computation [flops s$^{-1}$ robot$^{-1}$]", "C0"),
                (axes[0, 1], "t_conv_s", "convergence time $t_{conv}$ [s]", "C1"),
                (axes[0, 2], "bandwidth_B_per_s_per_robot", "bandwidth [B s$^{-1}$ robot$^{-1}$]", "C2")):
            g = group(rows, _density, key)
            band(ax, dens, [g.get(d, []) for d in dens], key, color=color)
            ax.set_xlabel("robot density [m$^{-2}$]")
            ax.set_ylabel(label)
        area = float(grid["arena"]) ** 2
        fig.suptitle(f"{area:g} m$^2$ arena, $t_{{message}}$ = {grid['t_message']:g} s, {grid['seeds']} seeds, "
                     f"{grid['duration']:g} s runs", fontsize=10)
        save_figure(fig, path)

    def summarise(self, rows: Sequence[Row], grid: Grid) -> tuple[str, str]:
        dens = sorted({_density(r) for r in rows})
        if not dens:
            return "no runs", "no verdict"
        fl = group(rows, _density, "flops_per_s_per_robot")
        bw = group(rows, _density, "bandwidth_B_per_s_per_robot")
        tc = group(rows, _density, "t_conv_s")
        d0 = min(dens, key=lambda d: abs(d - 0.4))
        f0, b0, t0 = mean_sd(fl.get(d0, []))[0], mean_sd(bw.get(d0, []))[0], mean_sd(tc.get(d0, []))
        lo, hi = dens[0], dens[-1]
        fr = mean_sd(fl[hi])[0] / mean_sd(fl[lo])[0]
        br = mean_sd(bw[hi])[0] / mean_sd(bw[lo])[0]
        tlo, thi = mean_sd(tc.get(lo, []))[0], mean_sd(tc.get(hi, []))[0]
        nc = sum(1 for r in rows if r["status"] == "not converged")
        text = (f"at {d0:g} /m^2: {f0:.0f} flops/s/robot, {b0:.0f} B/s/robot, t_conv {fmt(t0[0])} +- {fmt(t0[1])} s "
                f"({t0[2]} conv.). From {lo:g} to {hi:g} /m^2 bandwidth x{br:.1f}, computation x{fr:.2f}, "
                f"t_conv {fmt(tlo)} -> {fmt(thi)} s; {nc} runs not converged in {grid['duration']:g} s.")
        f_ci, b_ci = stats.median_ci(fl.get(d0, [])), stats.median_ci(bw.get(d0, []))
        br_ci, fr_ci = stats.ratio_ci(bw[lo], bw[hi]), stats.ratio_ci(fl[lo], fl[hi])
        tests = [(_within(f_ci, *FEW_HUNDRED), f"a few hundred flops/s/robot at {d0:g} /m^2 "
                                               f"(median {f_ci.format('{:.0f}')})"),
                 (_within(b_ci, *FEW_HUNDRED), f"a few hundred B/s/robot at {d0:g} /m^2 (median {b_ci.format('{:.0f}')})"),
                 (_strongly_weakly(br_ci, fr_ci), f"bandwidth grows strongly (x{br_ci.format('{:.1f}')}), computation "
                                                  f"weakly (x{fr_ci.format('{:.2f}')}; medians; test: bandwidth's "
                                                  f"growth above 2 and above twice the computation's)")]
        return text, verdict(tests)
