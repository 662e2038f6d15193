"""Beyond the paper: how DSA degrades on a radio that drops, delays and caps, and with robots
that lie (issue 19). Registered beside the paper's figures (deploy/experiments/figures.py).

Experiments:
    radio-loss       t_conv, final r_error, bandwidth and flops against independent loss
                     0-50 %, and against the burst length of Gilbert-Elliott loss at 20 %
    radio-latency    the same against an extra one-way latency of 0-500 ms
    radio-budget     the same against a per-robot send budget, unlimited down to 50 B/s
    adversaries      spoof / replay / silent / noisy robots, 1 and 2 in 10, without and with
                     the defence: drag of the honest frame, honest r_error, detection and
                     false alarms; and the defence's cost when nobody lies (t_conv, flops)

Rules (beside figures.py's):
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
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from deploy.experiments.figures import (
    STATUS_OK,
    Experiment,
    Grid,
    Row,
    _base_row,
    _figure,
    _fmt,
    _num,
    _save,
    _seeds,
    register,
)
from world.radio import TYPE_NAMES

BASE = {"scenario": "convergence", "robots": 10, "arena": 5.0, "t_message": 0.1}
"""The paper's setting; the arena and t_message as conv-vs-tmessage writes them."""
CENSORED = math.inf


# --- statistics ----------------------------------------------------------------------------


def median_ci(values: Sequence[float], level: float = 0.95) -> tuple[float, float, float]:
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


def _fmt_t(x: float) -> str:
    return "never" if x == math.inf else ("-" if not math.isfinite(x) else f"{x:.0f}")


# --- the radio sweeps ----------------------------------------------------------------------


def _radio_spec(grid: Grid, seed: int, radio: Mapping[str, float]) -> dict:
    spec = {**BASE, "robots": int(grid["robots"]), "arena": float(grid["arena"]), "seed": seed,
            "duration": float(grid["duration"]), "stop": "conv"}
    spec.update({k: float(v) for k, v in radio.items() if v})
    return spec


def _axes(grid: Grid) -> list[tuple[str, str, float, dict]]:
    """(axis, label, x, radio settings) for every grid point, level 0 first on each axis."""
    burst = f"burst length [s] (Gilbert-Elliott, {100 * grid.get('burst_rate', 0.0):g} % loss)"
    return [
        *(("loss", "independent loss [%]", 100 * float(p), {"radio_loss": p}) for p in grid.get("loss", [])),
        *(("burst", burst, float(b), {"radio_burst_fraction": grid["burst_rate"], "radio_burst_s": b})
          for b in grid.get("burst_s", [])),
        *(("latency", "extra one-way latency [ms]", 1000 * float(lat), {"radio_latency": lat})
          for lat in grid.get("latency", [])),
        *(("budget", "send budget [B/s per robot] (0 = unlimited)", float(b), {"radio_budget": b})
          for b in grid.get("budget", [])),
    ]


def _radio_specs(grid: Grid) -> list[dict]:
    return [_radio_spec(grid, s, radio) for *_, radio in _axes(grid) for s in _seeds(grid)]


def _radio_rows(recs: Sequence[dict]) -> list[Row]:
    rows = []
    for rec in recs:
        row = _base_row(rec)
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
            for cause, n in (radio.get("dropped_packets_by_cause") or {}).items():
                row[f"dropped_{cause}"] = n
            row.update(_lost_by_type(r))
            row["simulated_s"] = r.get("simulated_s")
            row["wall_s"] = r.get("wall_s")
            if r.get("t_conv_s") is None:
                row["status"] = "not converged"
        rows.append(row)
    return rows


_EXCHANGE_TYPES = tuple(name for name in TYPE_NAMES if name != "malformed")
"""The message types of the exchange; a malformed packet has no type to lose."""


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


def _t_conv(r: Row) -> float:
    """A run's t_conv [s], CENSORED unless it converged (a converged row holds a finite one)."""
    if r["status"] != STATUS_OK:
        return CENSORED
    t = _num(r.get("t_conv_s"))
    assert t is not None, f"seed {r.get('seed')}: converged without a t_conv"
    return t


def _level_stats(rows: Sequence[Row], grid: Grid) -> list[dict]:
    """Per grid point: the rows' t_conv (inf = censored) by seed, and the medians."""
    out = []
    for axis, label, x, radio in _axes(grid):
        sel = [r for r in rows if _matches(r, radio) and r["status"] in (STATUS_OK, "not converged")]
        by_seed = {int(r["seed"]): _t_conv(r) for r in sel}
        med, lo, hi = median_ci(list(by_seed.values()))
        def vals(key: str, sel=sel) -> list[float]:
            return [v for v in (_num(r.get(key)) for r in sel) if v is not None]

        out.append({"axis": axis, "label": label, "x": x, "radio": radio, "n": len(sel), "by_seed": by_seed,
                    "conv": sum(1 for v in by_seed.values() if v != CENSORED),
                    "t_med": med, "t_lo": lo, "t_hi": hi,
                    "r_err": float(np.median(vals("r_error_final_m"))) if vals("r_error_final_m") else math.nan,
                    "bw": float(np.mean(vals("bandwidth_B_per_s_per_robot"))) if sel else math.nan,
                    "sent": float(np.mean(vals("sent_B_per_s_per_robot"))) if sel else math.nan,
                    "flops": float(np.mean(vals("flops_per_s_per_robot"))) if sel else math.nan})
    return out


def _radio_plot(rows, grid, path, records=()):
    stats_ = _level_stats(rows, grid)
    axes_names = list(dict.fromkeys(s["axis"] for s in stats_))
    fig, axes = _figure(ncols=4, nrows=len(axes_names), w=3.6, h=3.0)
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
    _save(fig, path)


def _radio_summary(rows, grid):
    stats_ = _level_stats(rows, grid)
    parts, tests = [], []
    cap = float(grid["duration"])
    for name in dict.fromkeys(s["axis"] for s in stats_):
        pts = [s for s in stats_ if s["axis"] == name and s["n"]]
        if not pts:
            continue
        ref = pts[0]
        cells = []
        for s in pts:
            cell = (f"{s['x']:g}: {_fmt_t(s['t_med'])} s [{_fmt_t(s['t_lo'])}, {_fmt_t(s['t_hi'])}] "
                    f"({s['conv']}/{s['n']} conv.)")
            if s is not ref:
                seeds = sorted(set(ref["by_seed"]) & set(s["by_seed"]))
                later, earlier, p = sign_test([ref["by_seed"][k] for k in seeds], [s["by_seed"][k] for k in seeds])
                cell += f" later in {later}/{later + earlier} seeds, p={p:.2g}"
            cells.append(cell)
        stop = next((s for s in pts if s["t_med"] == CENSORED), None)
        unit = pts[0]["label"]
        parts.append(f"median t_conv by {unit}: " + "; ".join(cells) + ". "
                     + (f"The median swarm stops converging within {cap:g} s at {stop['x']:g}"
                        if stop else f"the median swarm converges within {cap:g} s at every level")
                     + f"; delivered bandwidth {_fmt(ref['bw'], '{:.0f}')} -> {_fmt(pts[-1]['bw'], '{:.0f}')} "
                     "B/s/robot, "
                     f"flops {_fmt(ref['flops'], '{:.0f}')} -> {_fmt(pts[-1]['flops'], '{:.0f}')} /s/robot")
        tests.append((True, f"{name}: median stops converging at {stop['x']:g}" if stop
                      else f"{name}: the median converges at every level"))
    return " ".join(parts), "**beyond the paper** (its radio is perfect): " + "; ".join(t[1] for t in tests)


_RADIO_BASE = {"robots": 10, "arena": 5.0, "duration": 600.0}

register(Experiment(
    name="radio-loss",
    figure="Beyond the paper: radio loss",
    help="t_conv, final r_error, bandwidth and flops against packet loss 0-50 % and the burst length of bursty loss",
    claim="Not in the paper (its radio is perfect). Where does DSA stop converging as packets are lost, "
          "independently or in bursts?",
    presets={
        "smoke": {"robots": 4, "arena": 3.2, "duration": 4.0, "loss": [0.0, 0.3], "burst_s": [0.5], "burst_rate": 0.2,
                  "seeds": 1},
        "quick": {**_RADIO_BASE, "loss": [0.0, 0.2, 0.4], "burst_s": [0.5, 5.0], "burst_rate": 0.2, "seeds": 3},
        "full": {**_RADIO_BASE, "loss": [0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 0.95, 0.98],
                 "burst_s": [0.1, 0.5, 2.0, 5.0],
                 "burst_rate": 0.2, "seeds": 20},
    },
    specs=_radio_specs,
    rows=_radio_rows,
    plot=_radio_plot,
    summarise=_radio_summary,
))

register(Experiment(
    name="radio-latency",
    figure="Beyond the paper: radio latency",
    help="t_conv, final r_error, bandwidth and flops against an extra one-way latency of 0-500 ms",
    claim="Not in the paper (its radio delivers on the next tick). How much latency does DSA tolerate?",
    presets={
        "smoke": {"robots": 4, "arena": 3.2, "duration": 4.0, "latency": [0.0, 0.2], "seeds": 1},
        "quick": {**_RADIO_BASE, "latency": [0.0, 0.2, 0.5], "seeds": 3},
        "full": {**_RADIO_BASE, "latency": [0.0, 0.05, 0.1, 0.2, 0.3, 0.5, 1.0, 2.0], "seeds": 20},
    },
    specs=_radio_specs,
    rows=_radio_rows,
    plot=_radio_plot,
    summarise=_radio_summary,
))

register(Experiment(
    name="radio-budget",
    figure="Beyond the paper: send budget",
    help="t_conv, final r_error, bandwidth and flops against a per-robot send budget, unlimited down to 50 B/s",
    claim="Not in the paper (its radio has no cap; it reports a few hundred B/s per robot). How small a "
          "Bluetooth-like budget still converges?",
    presets={
        "smoke": {"robots": 4, "arena": 3.2, "duration": 4.0, "budget": [0.0, 100.0], "seeds": 1},
        "quick": {**_RADIO_BASE, "budget": [0.0, 300.0, 100.0], "seeds": 3},
        "full": {**_RADIO_BASE, "budget": [0.0, 500.0, 300.0, 200.0, 100.0, 50.0, 20.0], "seeds": 20},
    },
    specs=_radio_specs,
    rows=_radio_rows,
    plot=_radio_plot,
    summarise=_radio_summary,
))


# --- adversaries -------------------------------------------------------------------------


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


def _adv_specs(grid: Grid) -> list[dict]:
    out = []
    for d in grid["defence"]:
        out += [_cost_spec(grid, s, d) for s in range(1, int(grid["cost_seeds"]) + 1)]
        out += [_adv_spec(grid, s, None, 0, d) for s in _seeds(grid)]
        for kind in grid["kinds"]:
            for c in grid["counts"]:
                out += [_adv_spec(grid, s, kind, int(c), d) for s in _seeds(grid)]
    return out


def _named(susp: Mapping[str, Any], robot: int, key: str) -> set[int]:
    v = (susp or {}).get(key, {}).get(str(robot), [])
    return {int(p) for p in v}


def _adv_rows(recs: Sequence[dict]) -> list[Row]:
    base: dict[tuple[int, str], dict] = {}
    for rec in recs:
        sp = rec["spec"]
        if "result" in rec and not sp.get("adversary") and sp.get("stop") != "conv":
            base[(int(sp["seed"]), sp.get("defence", "none"))] = rec["result"]
    rows = []
    for rec in recs:
        row = _base_row(rec)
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


def _sel(rows, kind, count, defence):
    return [r for r in rows if r["kind"] == kind and int(r["adversaries"]) == count and r["defence"] == defence
            and r["status"] in (STATUS_OK, "not converged")]


def _med_iqr(xs: Sequence[Any], f: str = "{:.2f}") -> str:
    a = np.array([v for v in (_num(x) for x in xs) if v is not None])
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
    return out


def defence_cost(rows: Sequence[Row], grid: Grid) -> dict:
    """t_conv and flops of the runs without adversaries, by defence, paired by seed."""
    from scipy import stats

    by: dict[str, dict[int, Row]] = {}
    for d in grid["defence"]:
        by[d] = {int(r["seed"]): r for r in _sel(rows, "cost", 0, d)}
    out: dict[str, Any] = {}
    for d, rs in by.items():
        t = [_t_conv(r) for r in rs.values()]
        out[d] = {"n": len(rs), "t_conv": median_ci(t), "conv": sum(1 for x in t if x != CENSORED),
                  "flops": float(np.mean([r["flops_per_s_per_robot"] for r in rs.values()])) if rs else math.nan,
                  "false_alarm": float(np.mean([r.get("false_alarm_fraction") or 0.0 for r in rs.values()]))
                  if rs else math.nan}
    if len(by) == 2:
        a, b = by.values()
        seeds = sorted(set(a) & set(b))
        ta = [_t_conv(a[s]) for s in seeds]
        tb = [_t_conv(b[s]) for s in seeds]
        out["t_sign"] = sign_test(ta, tb)
        both = [(x, y) for x, y in zip(ta, tb) if x != CENSORED and y != CENSORED]
        if len(both) >= 5:
            out["t_wilcoxon_p"] = float(stats.wilcoxon([x for x, _ in both], [y for _, y in both]).pvalue)
            out["t_diff_median"] = float(np.median([y - x for x, y in both]))
        fa = [a[s]["flops_per_s_per_robot"] for s in seeds]
        fb = [b[s]["flops_per_s_per_robot"] for s in seeds]
        if fa:
            ratio = np.array(fb) / np.array(fa)
            out["flops_ratio"] = (float(np.median(ratio)), float(ratio.min()), float(ratio.max()))
    return out


def _adv_plot(rows, grid, path, records=()):
    table = adversary_table(rows, grid)
    fig, axes = _figure(ncols=2, w=5.4, h=3.6)
    labels = [f"{e['kind']} x{e['count']}" for e in table]
    x = np.arange(len(table))
    width = 0.8 / max(1, len(grid["defence"]))
    for j, d in enumerate(grid["defence"]):
        for ax, key, ylabel in ((axes[0, 0], "drag", "drag of the honest frame [m]"),
                                (axes[0, 1], "r_err", "honest final $r_{error}$ [m]")):
            data = [[v for v in (_num(y) for y in e[d][key]) if v is not None] or [math.nan] for e in table]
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
    _save(fig, path)


def _adv_summary(rows, grid):
    table = adversary_table(rows, grid)
    cost = defence_cost(rows, grid)
    parts = []
    for e in table:
        cells = []
        for d in grid["defence"]:
            s = e[d]
            det = [v for v in s["detected"] if v is not None]
            found = f", detected by {100 * np.mean(det):.0f} %" if det and d != "none" else ""
            cells.append(f"{d}: drag {_med_iqr(s['drag'])} m, honest r_error {_med_iqr(s['r_err'], '{:.3f}')} m, "
                         f"{s['conv']}/{s['n']} conv." + found)
        p = e.get("drag_p")
        wilcoxon = f" (drag, Wilcoxon p={p:.2g})" if p is not None else ""
        parts.append(f"{e['kind']} x{e['count']}: " + "; ".join(cells) + wilcoxon)
    text = "Median [IQR] over seeds. " + ". ".join(parts)
    if len(cost) >= 2 and all(d in cost for d in grid["defence"]):
        c = []
        for d in grid["defence"]:
            m, lo, hi = cost[d]["t_conv"]
            c.append(f"{d}: median t_conv {_fmt_t(m)} s [{_fmt_t(lo)}, {_fmt_t(hi)}] "
                     f"({cost[d]['conv']}/{cost[d]['n']} conv.), {cost[d]['flops']:.0f} flops/s/robot, "
                     f"false alarms {100 * cost[d]['false_alarm']:.0f} % of robots")
        text += ". Nobody lying, " + "; ".join(c)
        if "t_wilcoxon_p" in cost:
            text += f"; paired t_conv difference {cost['t_diff_median']:+.1f} s (Wilcoxon p={cost['t_wilcoxon_p']:.2g})"
        if "flops_ratio" in cost:
            text += f"; flops x{cost['flops_ratio'][0]:.2f}"
    return text + ".", "**beyond the paper**: the paper's GBP trusts every answer; see the adversary table"


register(Experiment(
    name="adversaries",
    figure="Beyond the paper: adversaries",
    help="spoof/replay/silent/noisy robots (1 and 2 in 10), without and with the defence: drag, honest r_error, "
         "detection; the defence's cost when nobody lies",
    claim="Not in the paper. How far do lying robots drag the shared frame, and what does a defence (bounded "
          "precision, Huber factors, a residual detector) save and cost?",
    presets={
        "smoke": {"robots": 4, "arena": 3.2, "duration": 4.0, "kinds": ["spoof"], "counts": [1],
                  "defence": ["none", "robust"], "seeds": 1, "cost_seeds": 1, "cost_duration": 4.0},
        "quick": {"robots": 10, "arena": 5.0, "duration": 150.0, "kinds": ["spoof", "silent"], "counts": [1],
                  "defence": ["none", "robust"], "seeds": 3, "cost_seeds": 3, "cost_duration": 600.0},
        "full": {"robots": 10, "arena": 5.0, "duration": 150.0, "kinds": ["spoof", "replay", "silent", "noisy"],
                 "counts": [1, 2], "defence": ["none", "robust"], "seeds": 20, "cost_seeds": 40,
                 "cost_duration": 600.0},
    },
    specs=_adv_specs,
    rows=_adv_rows,
    plot=_adv_plot,
    summarise=_adv_summary,
))
