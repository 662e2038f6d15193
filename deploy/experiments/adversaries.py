"""Beyond the paper: adversaries (`dsa experiment adversaries`): spoof / replay / silent / noisy
robots, 1 and 2 in 10, without and with the defence (beyond_paper.py's rules).

Per (kind, count, defence): the drag of the honest frame against the same seed without
adversaries, the honest robots' final r_error, detection and false alarms; apart, the
defence's cost when nobody lies, on the paper's convergence runs.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from dsa.experiments.beyond_paper import BASE, CENSORED, censored_median_ci, censored_t_conv, fmt_t, sign_test
from dsa.experiments.experiment import STATUS_OK, Experiment, Grid, Row, seed_range
from dsa.experiments.plotting import new_figure, save_figure
from dsa.experiments.rows import base_row, num
from dsa.experiments.stats import equivalence


def _adv_spec(grid: Grid, seed: int, kind: str | None, count: int, defence: str) -> dict:
    spec = {**BASE, "robots": int(grid["robots"]), "arena": float(grid["arena"]), "seed": seed,
            "duration": float(grid["duration"])}
    if kind:
        spec["adversary"] = [f"{i}:{kind}" for i in range(count)]
    if defence != "none":
        spec["defence"] = defence
    return spec


def _cost_spec(grid: Grid, seed: int, defence: str) -> dict:
    """The paper's convergence run (conv-vs-tmessage's spec: stop at t_conv, 600 s cap), with the defence."""
    spec = {**BASE, "robots": int(grid["robots"]), "arena": float(grid["arena"]), "seed": seed,
            "duration": float(grid["cost_duration"]), "stop": "conv"}
    if defence != "none":
        spec["defence"] = defence
    return spec


def _named(susp: Mapping[str, Any], robot: int, key: str) -> set[int]:
    v = (susp or {}).get(key, {}).get(str(robot), [])
    return {int(p) for p in v}


def _sel(rows, kind, count, defence):
    return [r for r in rows if r["kind"] == kind and int(r["adversaries"]) == count and r["defence"] == defence
            and r["status"] in (STATUS_OK, "not converged")]


def _med_iqr(xs: Sequence[Any], f: str = "{:.2f}") -> str:
    a = np.array([v for v in (num(x) for x in xs) if v is not None])
    if len(a) == 0:
        return "-"
    q1, q2, q3 = np.quantile(a, [0.25, 0.5, 0.75])
    return f"{f.format(q2)} [{f.format(q1)}, {f.format(q3)}]"


def adversary_table(rows: Sequence[Row], grid: Grid) -> list[dict]:
    """One entry per (kind, count): drag, honest r_error, converged, detection, per defence."""
    from scipy import stats

    out = []
    for kind in grid["kinds"]:
        for c in grid["counts"]:
            e: dict[str, Any] = {"kind": kind, "count": int(c)}
            for d in grid["defence"]:
                sel = _sel(rows, kind, int(c), d)
                e[d] = {"n": len(sel), "drag": [r.get("drag_m") for r in sel],
                        "r_err": [r.get("r_error_final_m") for r in sel],
                        "conv": sum(r["status"] == STATUS_OK for r in sel),
                        "detected": [r.get("detected_fraction") for r in sel],
                        "false_alarm": [r.get("false_alarm_fraction") for r in sel],
                        "seeds": {int(r["seed"]): r.get("drag_m") for r in sel}}
            if len(grid["defence"]) == 2:
                a, b = (e[d]["seeds"] for d in grid["defence"])
                common = [s for s in sorted(set(a) & set(b)) if a[s] is not None and b[s] is not None]
                if len(common) >= 5:
                    e["drag_p"] = float(stats.wilcoxon([a[s] for s in common], [b[s] for s in common]).pvalue)
            out.append(e)
    silent = {e["count"]: e for e in out if e["kind"] == "silent"}
    for e in out:  # "drags as a silent robot does": paired by seed, within 10 % of the silent robot's median drag
        if e["kind"] != "silent" and e["count"] in silent:
            for d in grid["defence"]:
                e[d]["vs_silent"] = equivalence(silent[e["count"]][d]["seeds"], e[d]["seeds"], unit=" m")
    return out


def defence_cost(rows: Sequence[Row], grid: Grid) -> dict:
    """t_conv and flops of the runs without adversaries, by defence, paired by seed."""
    from scipy import stats

    by: dict[str, dict[int, Row]] = {}
    for d in grid["defence"]:
        by[d] = {int(r["seed"]): r for r in _sel(rows, "cost", 0, d)}
    out: dict[str, Any] = {}
    for d, rs in by.items():
        t = [censored_t_conv(r) for r in rs.values()]
        out[d] = {"n": len(rs), "t_conv": censored_median_ci(t), "conv": sum(1 for x in t if x != CENSORED),
                  "flops": float(np.mean([r["flops_per_s_per_robot"] for r in rs.values()])) if rs else math.nan,
                  "false_alarm": float(np.mean([r.get("false_alarm_fraction") or 0.0 for r in rs.values()]))
                  if rs else math.nan}
    if len(by) == 2:
        a, b = by.values()
        seeds = sorted(set(a) & set(b))
        ta = [censored_t_conv(a[s]) for s in seeds]
        tb = [censored_t_conv(b[s]) for s in seeds]
        out["t_sign"] = sign_test(ta, tb)
        both = [(x, y) for x, y in zip(ta, tb) if x != CENSORED and y != CENSORED]
        if len(both) >= 5:
            out["t_wilcoxon_p"] = float(stats.wilcoxon([x for x, _ in both], [y for _, y in both]).pvalue)
            out["t_diff_median"] = float(np.median([y - x for x, y in both]))
        # "unchanged": the defended run's t_conv within 10 % of the undefended median (docs/decisions.md#d97)
        out["t_equivalence"] = equivalence(dict(zip(seeds, ta)), dict(zip(seeds, tb)), words=("later", "earlier"),
                                           unit=" s")
        fa = [a[s]["flops_per_s_per_robot"] for s in seeds]
        fb = [b[s]["flops_per_s_per_robot"] for s in seeds]
        if fa:
            ratio = np.array(fb) / np.array(fa)
            out["flops_ratio"] = (float(np.median(ratio)), float(ratio.min()), float(ratio.max()))
    return out


class Adversaries(Experiment):
    name = "adversaries"
    figure = "Beyond the paper: adversaries"
    help = ("spoof/replay/silent/noisy robots (1 and 2 in 10), without and with the defence: drag, honest r_error, "
            "detection; the defence's cost when nobody lies")
    claim = ("Not in the paper. How far do lying robots drag the shared frame, and what does a defence (bounded "
             "precision, Huber factors, a residual detector) save and cost?")
    presets: ClassVar[Mapping[str, Grid]] = {
        "smoke": {"robots": 4, "arena": 3.2, "duration": 4.0, "kinds": ["spoof"], "counts": [1],
                  "defence": ["none", "robust"], "seeds": 1, "cost_seeds": 1, "cost_duration": 4.0},
        "quick": {"robots": 10, "arena": 5.0, "duration": 150.0, "kinds": ["spoof", "silent"], "counts": [1],
                  "defence": ["none", "robust"], "seeds": 3, "cost_seeds": 3, "cost_duration": 600.0},
        "full": {"robots": 10, "arena": 5.0, "duration": 150.0, "kinds": ["spoof", "replay", "silent", "noisy"],
                 "counts": [1, 2], "defence": ["none", "robust"], "seeds": 20, "cost_seeds": 40,
                 "cost_duration": 600.0},
    }

    def specs(self, grid: Grid) -> list[dict]:
        out = []
        for d in grid["defence"]:
            out += [_cost_spec(grid, s, d) for s in range(1, int(grid["cost_seeds"]) + 1)]
            out += [_adv_spec(grid, s, None, 0, d) for s in seed_range(grid)]
            for kind in grid["kinds"]:
                for c in grid["counts"]:
                    out += [_adv_spec(grid, s, kind, int(c), d) for s in seed_range(grid)]
        return out

    def rows(self, records: Sequence[dict]) -> list[Row]:
        base: dict[tuple[int, str], dict] = {}
        for rec in records:
            sp = rec["spec"]
            if "result" in rec and not sp.get("adversary") and sp.get("stop") != "conv":
                base[(int(sp["seed"]), sp.get("defence", "none"))] = rec["result"]
        rows = []
        for rec in records:
            row = base_row(rec)
            sp = rec["spec"]
            adv = sp.get("adversary") or []
            row["kind"] = adv[0].split(":", 1)[1] if adv else ("cost" if sp.get("stop") == "conv" else "none")
            row["adversaries"] = len(adv)
            row["defence"] = sp.get("defence", "none")
            if row["status"] != STATUS_OK:
                rows.append(row)
                continue
            r = rec["result"]
            bad = {int(a.split(":")[0]) for a in adv}
            honest = [i for i in range(int(sp["robots"])) if i not in bad]
            h = r.get("honest") or {}
            row["t_conv_s"] = h.get("t_conv_s") if adv else r.get("t_conv_s")
            row["r_error_final_m"] = h.get("r_error_m") if adv else r.get("r_error_m")
            row["flops_per_s_per_robot"] = r.get("flops_per_s_per_robot")
            row["bandwidth_B_per_s_per_robot"] = r.get("bandwidth_bytes_per_s_per_robot")
            b = base.get((int(sp["seed"]), row["defence"]))
            origins = r.get("origins_m") or []
            if b is not None and origins:
                mine = [origins[i] for i in honest if origins[i] is not None]
                theirs = [b["origins_m"][i] for i in honest if b.get("origins_m") and b["origins_m"][i] is not None]
                if mine and theirs:
                    o1, o0 = np.mean(mine, axis=0), np.mean(theirs, axis=0)
                    row["drag_m"] = float(np.hypot(*(o1 - o0)))
            susp = r.get("suspicion") or {}
            ever = {i: {int(p) for p in (susp.get("named_first_s", {}).get(str(i)) or {})} for i in honest}
            final = {i: _named(susp, i, "named_final") for i in honest}
            if bad:
                row["detected_fraction"] = float(np.mean([bad <= final[i] for i in honest]))
            row["false_alarm_fraction"] = float(np.mean([bool(ever[i] - bad) for i in honest]))
            row["false_alarm_final_fraction"] = float(np.mean([bool(final[i] - bad) for i in honest]))
            if row["t_conv_s"] is None:
                row["status"] = "not converged"
            rows.append(row)
        return rows

    def plot(self, rows: Sequence[Row], grid: Grid, path: Path, records: Sequence[dict] = ()) -> None:
        table = adversary_table(rows, grid)
        fig, axes = new_figure(ncols=2, w=5.4, h=3.6)
        labels = [f"{e['kind']} x{e['count']}" for e in table]
        x = np.arange(len(table))
        width = 0.8 / max(1, len(grid["defence"]))
        for j, d in enumerate(grid["defence"]):
            for ax, key, ylabel in ((axes[0, 0], "drag", "drag of the honest frame [m]"),
                                    (axes[0, 1], "r_err", "honest final $r_{error}$ [m]")):
                data = [[v for v in (num(y) for y in e[d][key]) if v is not None] or [math.nan] for e in table]
                pos = x + (j - (len(grid["defence"]) - 1) / 2) * width
                bp = ax.boxplot(data, positions=pos, widths=width * 0.9, patch_artist=True, showfliers=True,
                                flierprops={"ms": 2})
                for patch in bp["boxes"]:
                    patch.set_facecolor(f"C{j}")
                    patch.set_alpha(0.5)
                ax.plot([], [], "s", color=f"C{j}", alpha=0.5, label=f"defence {d}")
                ax.set_ylabel(ylabel)
        for ax in axes[0]:
            ax.set_yscale("symlog", linthresh=0.1)
            ax.set_xticks(x)
            ax.set_xticklabels(labels, rotation=45, ha="right", fontsize=7)
            ax.legend(fontsize=7)
        axes[0, 1].axhline(0.04, color="gray", ls=":", lw=1)
        fig.suptitle(f"{grid['robots']} robots, {float(grid['arena']):g} m, {float(grid['duration']):g} s runs, "
                     f"{grid['seeds']} seeds; adversaries are robots 0 (and 1)", fontsize=9)
        save_figure(fig, path)

    def summarise(self, rows: Sequence[Row], grid: Grid) -> tuple[str, str]:
        table = adversary_table(rows, grid)
        cost = defence_cost(rows, grid)
        parts = []
        for e in table:
            cells = []
            for d in grid["defence"]:
                s = e[d]
                det = [v for v in s["detected"] if v is not None]
                found = f", detected by {100 * np.mean(det):.0f} %" if det and d != "none" else ""
                vs = (f", drag against silent x{e['count']} paired {s['vs_silent'].format('{:.2f}', ' m')}"
                      if "vs_silent" in s else "")
                cells.append(f"{d}: drag {_med_iqr(s['drag'])} m, honest r_error {_med_iqr(s['r_err'], '{:.3f}')} m, "
                             f"{s['conv']}/{s['n']} conv." + found + vs)
            p = e.get("drag_p")
            wilcoxon = (f" (drag {' against '.join(grid['defence'])}, Wilcoxon p={p:.2g})" if p is not None else "")
            parts.append(f"{e['kind']} x{e['count']}: " + "; ".join(cells) + wilcoxon)
        text = "Median [IQR] over seeds. " + ". ".join(parts)
        if len(cost) >= 2 and all(d in cost for d in grid["defence"]):
            c = []
            for d in grid["defence"]:
                m, lo, hi = cost[d]["t_conv"]
                c.append(f"{d}: median t_conv {fmt_t(m)} s [{fmt_t(lo)}, {fmt_t(hi)}] "
                         f"({cost[d]['conv']}/{cost[d]['n']} conv.), {cost[d]['flops']:.0f} flops/s/robot, "
                         f"false alarms {100 * cost[d]['false_alarm']:.0f} % of robots")
            text += ". Nobody lying, " + "; ".join(c)
            if "t_wilcoxon_p" in cost:
                text += f"; paired t_conv difference {cost['t_diff_median']:+.1f} s (Wilcoxon p={cost['t_wilcoxon_p']:.2g})"
            if "t_equivalence" in cost:
                text += f"; {grid['defence'][1]} - {grid['defence'][0]} by seed {cost['t_equivalence'].format('{:.1f}', ' s')}"
            if "flops_ratio" in cost:
                text += f"; flops x{cost['flops_ratio'][0]:.2f}"
        verdict = "**beyond the paper**: the paper's GBP trusts every answer; see the adversary table"
        extra = []
        for e in table:
            if e["kind"] == "spoof" and e["count"] == 1 and "vs_silent" in e.get(grid["defence"][-1], {}):
                extra.append(f"with the {grid['defence'][-1]} defence one spoofer's drag against one silent robot's: "
                             f"{e[grid['defence'][-1]]['vs_silent'].verdict}")
        if "t_equivalence" in cost:
            extra.append(f"nobody lying, the defence's t_conv: {cost['t_equivalence'].verdict}")
        return text + ".", verdict + ("; " + "; ".join(extra) if extra else "")
