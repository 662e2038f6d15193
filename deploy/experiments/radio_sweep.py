"""The radio sweeps (`radio-loss`, `radio-latency`, `radio-budget`): the paper's convergence run
with one radio setting changed per grid point (beyond_paper.py's rules), and the figures
they share: t_conv (censored medians), final r_error, bandwidth and flops per level.

A grid names its axes by the keys it has (loss, burst_s, latency, budget); the experiments
differ only in their presets (radio_loss.py, radio_latency.py, radio_budget.py). A grid with
bursts and `burst_matched` 1 also runs, for each burst length, independent loss at the
per-packet loss those bursts realise (`burst_packet_loss`): the fair comparison, since bursts
that keep a link bad 20 % of the time lose far fewer than 20 % of the exchange's packets
(docs/decisions.md#d53).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from dsa.experiments.beyond_paper import BASE, CENSORED, censored_median_ci, censored_t_conv, fmt_t, sign_test
from dsa.experiments.experiment import STATUS_OK, Experiment, Grid, Row, seed_range
from dsa.experiments.plotting import new_figure, save_figure
from dsa.experiments.rows import base_row, fmt, num
from dsa.experiments.stats import Equivalence, equivalence, mean_ci
from dsa.protocol import paper
from dsa.world.radio import TYPE_NAMES

RADIO_BASE = {"robots": 10, "arena": 5.0, "duration": 600.0}
"""The paper's convergence run as the radio presets write it (600 s cap)."""

_EXCHANGE_TYPES = tuple(name for name in TYPE_NAMES if name != "malformed")
"""The message types of the exchange; a malformed packet has no type to lose."""


def burst_packet_loss(fraction: float, burst_s: float, hz: float = paper.PHYSICS_HZ) -> float:
    """The per-packet channel loss the GBP exchange realises under Gilbert-Elliott bursts that
    lose every packet sent while bad (burst_loss 1), rounded to 4 decimals (it is a spec value).

    A request goes out on the firmware's schedule, whatever the link's state: lost with
    `fraction`, the bad-time fraction. An answer goes back one tick after its request got
    through, over a link good a tick earlier: lost with p_gb = fraction / ((1 - fraction) *
    burst_s * hz). Per request sent, 1 - fraction answers are sent, so the loss per packet is
    (fraction + (1 - fraction) p_gb) / (2 - fraction): 0.130 at 0.1-s bursts, 0.111 at 5 s, for
    a bad-time fraction of 0.2 (measured: docs/decisions.md#d53)."""
    p_gb = fraction / ((1.0 - fraction) * burst_s * hz)
    return round((fraction + (1.0 - fraction) * p_gb) / (2.0 - fraction), 4)


def _radio_spec(grid: Grid, seed: int, radio: Mapping[str, float]) -> dict:
    spec = {**BASE, "robots": int(grid["robots"]), "arena": float(grid["arena"]), "seed": seed,
            "duration": float(grid["duration"]), "stop": "conv"}
    spec.update({k: float(v) for k, v in radio.items() if v})
    return spec


def _axes(grid: Grid) -> list[tuple[str, str, float, dict]]:
    """(axis, label, x, radio settings) for every grid point, level 0 first on each axis."""
    burst = f"burst length [s] (Gilbert-Elliott, bad {100 * grid.get('burst_rate', 0.0):g} % of the time)"
    return [
        *(("loss", "independent loss [%]", 100 * float(p), {"radio_loss": p}) for p in grid.get("loss", [])),
        *(("burst", burst, float(b), {"radio_burst_fraction": grid["burst_rate"], "radio_burst_s": b})
          for b in grid.get("burst_s", [])),
        *(("matched", "independent loss at the bursts' realised loss, by burst length [s]", float(b),
           {"radio_loss": burst_packet_loss(float(grid["burst_rate"]), float(b))})
          for b in (grid.get("burst_s", []) if grid.get("burst_matched") else [])),
        *(("latency", "extra one-way latency [ms]", 1000 * float(lat), {"radio_latency": lat})
          for lat in grid.get("latency", [])),
        *(("budget", "send budget [B/s per robot] (0 = unlimited)", float(b), {"radio_budget": b})
          for b in grid.get("budget", [])),
    ]


def _lost_by_type(result: Mapping[str, Any]) -> dict[str, float | None]:
    """lost_<type>_fraction: the share of each message type's sent bytes that was not delivered.

    Why: a radio's losses fall unevenly on the exchange's two halves (bursty loss spares the
    answer to a request that got through; a send budget drops the long answers first), and
    the totals cannot show it. None for a type that was never sent.
    """
    sent = result.get("sent_by_type") or {}
    delivered = result.get("bandwidth_by_type") or {}
    return {f"lost_{name}_fraction": (1.0 - delivered.get(name, 0.0) / b if b else None)
            for name, b in sent.items() if name in _EXCHANGE_TYPES}


def _matches(row: Row, radio: Mapping[str, float]) -> bool:
    keys = {"radio_loss": "loss", "radio_burst_fraction": "burst_fraction", "radio_burst_s": "burst_s",
            "radio_latency": "latency_s", "radio_budget": "budget_B_per_s"}
    want = dict.fromkeys(keys.values(), 0.0)
    for k, v in radio.items():
        want[keys[k]] = float(v)
    return all(abs(float(row.get(c) or 0.0) - v) < 1e-12 for c, v in want.items())


def _level_stats(rows: Sequence[Row], grid: Grid) -> list[dict]:
    """Per grid point: the rows' t_conv (inf = censored) by seed, and the medians."""
    out = []
    for axis, label, x, radio in _axes(grid):
        sel = [r for r in rows if _matches(r, radio) and r["status"] in (STATUS_OK, "not converged")]
        by_seed = {int(r["seed"]): censored_t_conv(r) for r in sel}
        realised = {int(r["seed"]): v for r in sel if (v := num(r.get("channel_loss_fraction"))) is not None}
        med, lo, hi = censored_median_ci(list(by_seed.values()))
        def vals(key: str, sel=sel) -> list[float]:
            return [v for v in (num(r.get(key)) for r in sel) if v is not None]

        out.append({"axis": axis, "label": label, "x": x, "radio": radio, "n": len(sel), "by_seed": by_seed,
                    "realised": realised,
                    "conv": sum(1 for v in by_seed.values() if v != CENSORED),
                    "t_med": med, "t_lo": lo, "t_hi": hi,
                    "r_err": float(np.median(vals("r_error_final_m"))) if vals("r_error_final_m") else math.nan,
                    "bw": float(np.mean(vals("bandwidth_B_per_s_per_robot"))) if sel else math.nan,
                    "sent": float(np.mean(vals("sent_B_per_s_per_robot"))) if sel else math.nan,
                    "flops": float(np.mean(vals("flops_per_s_per_robot"))) if sel else math.nan})
    return out


def against(ref: Mapping[str, Any], level: Mapping[str, Any]) -> Equivalence:
    """A level's t_conv against the reference's, paired by seed: the median paired difference
    (level - reference) and the equivalence test within 10 % of the reference's median t_conv,
    a run that did not converge counting as later than any (stats.py rule 6, docs/decisions.md#d97)."""
    return equivalence(ref["by_seed"], level["by_seed"], words=("later", "earlier"), unit=" s")


def _against_matched(burst: Mapping[str, Any], indep: Mapping[str, Any]) -> str:
    """A burst level against independent loss at its realised loss, seed by seed: both realised
    losses (means over seeds, bootstrap intervals) and the paired t_conv difference, bursty
    minus independent, with its equivalence test (against()) and the sign test."""
    real_b, real_i = mean_ci(list(burst["realised"].values())), mean_ci(list(indep["realised"].values()))
    seeds = sorted(set(burst["by_seed"]) & set(indep["by_seed"]))
    pairs = [(burst["by_seed"][k], indep["by_seed"][k]) for k in seeds]
    diff = against(indep, burst)
    later, earlier, p = sign_test([i for _, i in pairs], [b for b, _ in pairs])

    def pct(iv) -> str:
        return f"{fmt(100 * iv.estimate)} % [{fmt(100 * iv.low)}, {fmt(100 * iv.high)}]"

    return (f"realised loss {pct(real_b)}, against independent loss {100 * indep['radio']['radio_loss']:.2f} % "
            f"(realised {pct(real_i)}): {fmt_t(indep['t_med'])} s [{fmt_t(indep['t_lo'])}, {fmt_t(indep['t_hi'])}] "
            f"({indep['conv']}/{indep['n']} conv.), paired difference bursty - independent "
            f"{diff.format('{:.1f}', ' s')}, bursty later in {later}/{later + earlier} seeds, p={p:.2g}")


class RadioSweep(Experiment):
    """The radio sweep over every axis of the grid x seeds, level 0 of each axis first."""

    def specs(self, grid: Grid) -> list[dict]:
        return [_radio_spec(grid, s, radio) for *_, radio in _axes(grid) for s in seed_range(grid)]

    def rows(self, records: Sequence[dict]) -> list[Row]:
        rows = []
        for rec in records:
            row = base_row(rec)
            sp = rec["spec"]
            row["loss"] = sp.get("radio_loss", 0.0)
            row["burst_fraction"] = sp.get("radio_burst_fraction", 0.0)
            row["burst_s"] = sp.get("radio_burst_s", 0.0) if row["burst_fraction"] else 0.0
            row["latency_s"] = sp.get("radio_latency", 0.0)
            row["budget_B_per_s"] = sp.get("radio_budget", 0.0)
            if row["status"] == STATUS_OK:
                r = rec["result"]
                row["t_conv_s"] = r.get("t_conv_s")
                row["r_error_final_m"] = r.get("r_error_m")
                row["bandwidth_B_per_s_per_robot"] = r.get("bandwidth_bytes_per_s_per_robot")
                row["sent_B_per_s_per_robot"] = r.get("sent_bytes_per_s_per_robot")
                row["flops_per_s_per_robot"] = r.get("flops_per_s_per_robot")
                sent = r.get("packets_sent") or 0
                row["dropped_fraction"] = (r.get("packets_dropped") or 0) / sent if sent else None
                radio = r.get("radio") or {}
                row["channel_loss_fraction"] = radio.get("channel_loss_fraction")
                for cause, n in (radio.get("dropped_packets_by_cause") or {}).items():
                    row[f"dropped_{cause}"] = n
                row.update(_lost_by_type(r))
                row["simulated_s"] = r.get("simulated_s")
                row["wall_s"] = r.get("wall_s")
                if r.get("t_conv_s") is None:
                    row["status"] = "not converged"
            rows.append(row)
        return rows

    def plot(self, rows: Sequence[Row], grid: Grid, path: Path, records: Sequence[dict] = ()) -> None:
        stats_ = _level_stats(rows, grid)
        axes_names = list(dict.fromkeys(s["axis"] for s in stats_ if s["axis"] != "matched"))
        fig, axes = new_figure(ncols=4, nrows=len(axes_names), w=3.6, h=3.0)
        cap = float(grid["duration"])
        for i, name in enumerate(axes_names):
            pts = [s for s in stats_ if s["axis"] == name and s["n"]]
            if not pts:
                continue
            x = np.array([s["x"] for s in pts])
            ax = axes[i, 0]
            med = np.array([min(s["t_med"], cap) for s in pts])
            lo = np.array([min(s["t_lo"], cap) for s in pts])
            hi = np.array([min(s["t_hi"], cap) for s in pts])
            ax.plot(x, med, "o-", color="C1", ms=4, label="median (95 % CI)")
            ax.fill_between(x, lo, hi, color="C1", alpha=0.2, lw=0)
            matched = [s for s in stats_ if s["axis"] == "matched" and s["n"]] if name == "burst" else []
            if matched:
                ax.plot([s["x"] for s in matched], [min(s["t_med"], cap) for s in matched], "s--", color="C0", ms=3,
                        label="independent loss at the same realised loss")
                ax.fill_between([s["x"] for s in matched], [min(s["t_lo"], cap) for s in matched],
                                [min(s["t_hi"], cap) for s in matched], color="C0", alpha=0.12, lw=0)
            ax.axhline(cap, color="gray", ls=":", lw=1)
            for s, xm in zip(pts, x):
                ax.annotate(f"{s['conv']}/{s['n']}", (xm, min(s["t_med"], cap)), fontsize=6, xytext=(2, 4),
                            textcoords="offset points")
            ax.set_ylim(0, cap * 1.05)
            ax.set_ylabel("$t_{conv}$ [s] (cap dotted; conv./runs)")
            ax.legend(fontsize=7, loc="upper left")
            ax = axes[i, 1]
            ax.plot(x, [s["r_err"] for s in pts], "o-", color="C3", ms=4)
            ax.set_yscale("log")
            ax.axhline(0.04, color="gray", ls=":", lw=1)
            ax.set_ylabel("final $r_{error}$ [m] (median; 0.04 m dotted)")
            ax = axes[i, 2]
            ax.plot(x, [s["bw"] for s in pts], "o-", color="C2", ms=4, label="delivered")
            ax.plot(x, [s["sent"] for s in pts], "s--", color="C2", ms=3, alpha=0.6, label="sent")
            ax.set_ylim(bottom=0)
            ax.set_ylabel("bandwidth [B s$^{-1}$ robot$^{-1}$]")
            ax.legend(fontsize=7)
            ax = axes[i, 3]
            ax.plot(x, [s["flops"] for s in pts], "o-", color="C0", ms=4)
            ax.set_ylim(bottom=0)
            ax.set_ylabel("computation [flops s$^{-1}$ robot$^{-1}$]")
            for ax in axes[i]:
                ax.set_xlabel(pts[0]["label"], fontsize=8)
        fig.suptitle(f"{grid['robots']} robots, {float(grid['arena']):g} m arena, t_message 0.1 s, {grid['seeds']} seeds, "
                     f"runs end at t_conv or {cap:g} s", fontsize=10)
        save_figure(fig, path)

    def summarise(self, rows: Sequence[Row], grid: Grid) -> tuple[str, str]:
        stats_ = _level_stats(rows, grid)
        parts, tests = [], []
        cap = float(grid["duration"])
        matched = {s["x"]: s for s in stats_ if s["axis"] == "matched" and s["n"]}
        for name in dict.fromkeys(s["axis"] for s in stats_ if s["axis"] != "matched"):
            pts = [s for s in stats_ if s["axis"] == name and s["n"]]
            if not pts:
                continue
            ref = pts[0]
            cells = []
            verdicts: dict[str, list[str]] = {}
            for s in pts:
                cell = (f"{s['x']:g}: {fmt_t(s['t_med'])} s [{fmt_t(s['t_lo'])}, {fmt_t(s['t_hi'])}] "
                        f"({s['conv']}/{s['n']} conv.)")
                if s is not ref:
                    seeds = sorted(set(ref["by_seed"]) & set(s["by_seed"]))
                    later, earlier, p = sign_test([ref["by_seed"][k] for k in seeds], [s["by_seed"][k] for k in seeds])
                    eq = against(ref, s)
                    cell += f" later in {later}/{later + earlier} seeds, p={p:.2g}, paired difference {eq.format('{:.1f}', ' s')}"
                    verdicts.setdefault(eq.verdict if eq.kind != "undecided" else "undecided", []).append(f"{s['x']:g}")
                if name == "burst" and s["x"] in matched:
                    cell += "; " + _against_matched(s, matched[s["x"]])
                cells.append(cell)
            stop = next((s for s in pts if s["t_med"] == CENSORED), None)
            unit = pts[0]["label"]
            parts.append(f"median t_conv by {unit}: " + "; ".join(cells) + ". "
                         + (f"The median swarm stops converging within {cap:g} s at {stop['x']:g}"
                            if stop else f"the median swarm converges within {cap:g} s at every level")
                         + f"; delivered bandwidth {fmt(ref['bw'], '{:.0f}')} -> {fmt(pts[-1]['bw'], '{:.0f}')} "
                         "B/s/robot, "
                         f"flops {fmt(ref['flops'], '{:.0f}')} -> {fmt(pts[-1]['flops'], '{:.0f}')} /s/robot")
            paired = "; ".join(f"{v} at {', '.join(xs)}" for v, xs in verdicts.items())
            tests.append((True, (f"{name}: median stops converging at {stop['x']:g}" if stop
                                 else f"{name}: the median converges at every level")
                          + (f" (against {ref['x']:g}, paired by seed: {paired})" if paired else "")))
        return " ".join(parts), "**beyond the paper** (its radio is perfect): " + "; ".join(t[1] for t in tests)
