"""Fig. shape: shape formation (`dsa experiment shapes`): 150 robots in a 7.5 m arena switching
DSA-SF shapes every 60 s.

What is judged is enrichment, not a fraction: the in-shape fraction of the robots' true
positions in the swarm's frame divided by the shape's area share of the arena, the fraction a
uniform scatter gives (1 = nothing formed; world/shape_metrics.py, docs/decisions.md#d98).
A shape is scored in every seed at its first occurrence that begins with every robot
converged (only converged robots switch from DSA-RW to DSA-SF); it has formed when its
enrichment reaches 3 and holds it for 5 s within the 60 s. The PNG shows each shape at +0,
+20 and +40 s with its outline (seed 1), and the enrichment over time of every seed; the
snapshots' CSV holds the positions behind it.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from dsa.experiments import stats
from dsa.experiments.experiment import STATUS_OK, Experiment, Grid, Row, seed_range, verdict
from dsa.experiments.plotting import new_figure, save_figure
from dsa.experiments.rows import base_row, fmt, num
from dsa.protocol import paper
from dsa.protocol import shapes as shape_lib

ENRICHMENT_LEVEL = 3.0
"""The enrichment a shape must reach (and hold 5 s) within its interval to count as formed."""
FORMED_SHARE = 0.8
"""Every shape must form in at least this share of the seeds (8 of 10)."""
SHAPE_FORM_TEST_S = 1.5 * paper.CLAIM_SHAPE_FORM_S
"""'About 40 s' (paper), tested as: the median time to the level is under 1.5 times that."""
SNAPSHOTS_S = (0.0, 20.0, 40.0)
"""Moments of a shape shown in the figure and the snapshots' CSV [s after its start]."""


TIMESERIES = ("t", "r_error", "converged_fraction", "n_alive", "shape_index", "in_shape_fraction",
              "shape_random_fraction")
"""The time-series columns a shapes run keeps (1 s apart): the enrichment curves are drawn from them."""
READINGS: Mapping[str, str] = {"sf_aggregate": "in_shape", "sf_alone": "walk", "physics": "paper"}
"""Settings a grid may fix to compare readings (`--set sf_aggregate=all`; docs/decisions.md#d99),
with the defaults their absence means; a spec names them only when the grid does."""


def shape_specs(grid: Grid) -> list[dict]:
    """The shapes runs of a grid (also `dsa bench apps`, so both share one cache)."""
    return [{"scenario": "shapes", "seed": s, "duration": float(grid["duration"]), "robots": int(grid["robots"]),
             "arena": float(grid["arena"]), "shapes": ",".join(grid["shapes"]),
             "shape_interval": float(grid["shape_interval"]), "rows_every_s": float(grid["rows_every_s"]),
             "timeseries": {"every_s": 1.0, "columns": list(TIMESERIES)},
             **{k: grid[k] for k in READINGS if k in grid}}
            for s in seed_range(grid)]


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


def _spec_shapes(spec: Mapping[str, Any]) -> list[str]:
    return [s for s in str(spec["shapes"]).split(",") if s]


def scored_occurrences(result: Mapping[str, Any]) -> dict[str, Mapping[str, Any]]:
    """Shape name -> its first complete occurrence that began with every robot converged
    (the world's shape_formation record, world/metrics.py), in schedule order."""
    out: dict[str, Mapping[str, Any]] = {}
    for occ in result.get("shape_formation") or []:
        if (isinstance(occ, Mapping) and occ.get("complete") and occ.get("converged_start")
                and occ.get("share") is not None and occ["name"] not in out):
            out[occ["name"]] = occ
    return out


def _shape_names(shapes: Sequence[str]) -> list[str]:
    """The schedule's shape names, once each, in order, without their parameters."""
    return list(dict.fromkeys(n.split(":")[0] for n in shapes))


def _formed(occ: Mapping[str, Any]) -> bool:
    """Reached the level within the occurrence (enrichment_of looks at no sample after its end)."""
    return num(occ.get("t_enriched_s")) is not None


def _shown(records: Sequence[dict], names: Sequence[str]) -> dict[str, tuple[dict, Mapping[str, Any]] | None]:
    """Per shape, the (record, occurrence) the snapshots show: the lowest seed that scored it
    (a seed whose swarm converged late may miss a shape)."""
    ordered = sorted(records, key=lambda r: r["spec"]["seed"])
    scored = [(rec, scored_occurrences(rec["result"])) for rec in ordered]
    return {name: next(((rec, occ[name]) for rec, occ in scored if name in occ), None) for name in names}


def enrichment_curve(result: Mapping[str, Any], occ: Mapping[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """(seconds since the occurrence's start, enrichment) from the run's 1-s time series."""
    ts = result.get("timeseries") or {}
    t = np.asarray(ts.get("t", []), dtype=float)
    f = np.asarray(ts.get("in_shape_fraction", []), dtype=float)
    if not len(t) or len(f) != len(t):
        return np.array([]), np.array([])
    m = (t >= occ["t_start_s"]) & (t < occ["t_end_s"])
    return t[m] - occ["t_start_s"], f[m] / float(occ["share"])


class Shapes(Experiment):
    name = "shapes"
    figure = "Fig. shape"
    help = "shape formation: 150 robots in a 7.5 m arena switching DSA-SF shapes, judged by enrichment"
    claim = "150 robots in a 7.5 m arena: after convergence each shape emerges in about 40 s."
    presets: ClassVar[Mapping[str, Grid]] = {
        "smoke": {"robots": 12, "arena": 3.0, "shapes": ["circle", "horizontal_bar"], "shape_interval": 3.0,
                  "duration": 6.0, "rows_every_s": 1.0, "seeds": 1},
        # seed 1 of the full sweep: the same runs, one cache
        "quick": {"robots": 150, "arena": 7.5, "shapes": list(shape_lib.DEFAULT_SCHEDULE), "shape_interval": 60.0,
                  "duration": 1500.0, "rows_every_s": 1.0, "seeds": 1},
        # 1500 s: 150 robots all claim convergence at 750-1150 s (median 812 s over the first 6
        # seeds), and each of the six shapes should come round at least once after that; a seed
        # that converges after 1140 s misses the horizontal bar's last complete occurrence
        "full": {"robots": 150, "arena": 7.5, "shapes": list(shape_lib.DEFAULT_SCHEDULE), "shape_interval": 60.0,
                 "duration": 1500.0, "rows_every_s": 1.0, "seeds": 10},
    }

    optional: ClassVar[Mapping[str, Any]] = READINGS

    def specs(self, grid: Grid) -> list[dict]:
        return shape_specs(grid)

    def rows(self, records: Sequence[dict]) -> list[Row]:
        rows = []
        for rec in records:
            row = base_row(rec)
            if row["status"] == STATUS_OK:
                r = rec["result"]
                row["t_conv_s"] = r.get("t_conv_s")
                row["t_all_converged_s"] = r.get("t_all_converged_s")
                row["simulated_s"] = r.get("simulated_s")
                row["wall_s"] = r.get("wall_s")
                occs = scored_occurrences(r)
                for name in _shape_names(_spec_shapes(rec["spec"])):
                    occ = occs.get(name)
                    row[f"start_s_{name}"] = None if occ is None else occ["t_start_s"]
                    row[f"share_{name}"] = None if occ is None else occ["share"]
                    for dt in SNAPSHOTS_S:
                        row[f"enrichment_{dt:g}s_{name}"] = None if occ is None else occ["enrichment_at"].get(f"{dt:g}")
                    row[f"enrichment_end_{name}"] = None if occ is None else occ["enrichment_final"]
                    row[f"t_enriched_s_{name}"] = None if occ is None else occ["t_enriched_s"]
                    row[f"formed_{name}"] = None if occ is None else _formed(occ)
                row["shapes_scored"] = len(occs)
                row["shapes_formed"] = sum(_formed(o) for o in occs.values())
                if r.get("t_conv_s") is None:
                    row["status"] = "not converged"
            rows.append(row)
        return rows

    def plot(self, rows: Sequence[Row], grid: Grid, path: Path, records: Sequence[dict] = ()) -> None:
        ok = [r for r in records if "result" in r and "robot_rows" in r["result"]]
        if not ok:
            fig, _ = new_figure()
            save_figure(fig, path)
            return
        ok = sorted(ok, key=lambda r: r["spec"]["seed"])
        rec = ok[0]
        g = {"shapes": _spec_shapes(rec["spec"]), "shape_interval": rec["spec"]["shape_interval"]}
        names = _shape_names(g["shapes"])
        sched = dict(_schedule(g))
        shown = _shown(ok, names)
        frames_of: dict[int, dict] = {}
        half = float(rec["spec"]["arena"]) / 2
        fig, axes = new_figure(ncols=len(SNAPSHOTS_S) + 1, nrows=len(names), w=1.9, h=1.9)
        xx, yy = np.meshgrid(np.linspace(-half, half, 240), np.linspace(-half, half, 240))
        interval = float(g["shape_interval"])
        for i, name in enumerate(names):
            fn = shape_lib.shape_function(name, sched.get(name, {}))
            mask = fn(xx, yy).astype(float)
            pick = shown[name]
            occ, frames = None, {}
            if pick is not None:
                seed_rec, occ = pick
                seed = seed_rec["spec"]["seed"]
                if seed not in frames_of:
                    frames_of[seed] = _swarm_frame(seed_rec["result"]["robot_rows"])
                frames = frames_of[seed]
            for j, dt in enumerate(SNAPSHOTS_S):
                ax = axes[i, j]
                ax.grid(False)
                ax.contourf(xx, yy, mask, levels=[0.5, 1.5], colors=["#d9e8f5"])
                ax.contour(xx, yy, mask, levels=[0.5], colors=["#3b6e99"], linewidths=0.6)
                if occ is not None and frames:
                    tk = min(frames, key=lambda t: abs(t - (occ["t_start_s"] + dt)))
                    _, pos = frames[tk]
                    inside = fn(pos[:, 0], pos[:, 1])
                    frac = float(inside.mean())
                    ax.scatter(pos[:, 0], pos[:, 1], s=3, c=np.where(inside, "C0", "C3"), lw=0)
                    ax.set_title(f"{name} +{tk - occ['t_start_s']:.0f} s (seed {seed}): {100 * frac:.0f} % in, "
                                 f"x{frac / occ['share']:.1f}", fontsize=6)
                else:
                    ax.set_title(f"{name}: no converged occurrence", fontsize=6)
                ax.set_xlim(-half, half)
                ax.set_ylim(-half, half)
                ax.set_aspect("equal")
                ax.set_xticks([])
                ax.set_yticks([])
                if j == 0:
                    ax.set_ylabel(f"y [m], {2 * half:g} m box", fontsize=6)
                if i == len(names) - 1:
                    ax.set_xlabel("x [m] (swarm frame)", fontsize=6)
            ax = axes[i, len(SNAPSHOTS_S)]
            curves = []
            for other in ok:
                o = scored_occurrences(other["result"]).get(name)
                if o is not None:
                    t, e = enrichment_curve(other["result"], o)
                    if len(t):
                        ax.plot(t, e, color="0.6", lw=0.5)
                        curves.append(np.interp(np.arange(interval), t, e))
            if curves:
                ax.plot(np.arange(interval), np.median(curves, axis=0), color="C0", lw=1.2, label="median")
            ax.axhline(ENRICHMENT_LEVEL, color="C2", ls="--", lw=0.8)
            ax.axhline(1.0, color="0.3", ls=":", lw=0.8)
            ax.set_ylim(0, None)
            ax.set_xlim(0, interval)
            ax.tick_params(labelsize=5)
            ax.set_title(f"{name}: enrichment, {len(curves)} seeds", fontsize=6)
            if i == len(names) - 1:
                ax.set_xlabel("s into the shape", fontsize=6)
        fig.suptitle(f"{rec['spec']['robots']} robots, {2 * half:g} m arena, each shape's first occurrence after every "
                     f"robot converged: true positions in the swarm frame, blue = in the shape (outlined)\n"
                     f"x = enrichment, the in-shape fraction over the shape's area share (1: a uniform scatter; "
                     f"dashed: {ENRICHMENT_LEVEL:g}); right: every seed (grey) and their median", fontsize=7)
        save_figure(fig, path)

    def summarise(self, rows: Sequence[Row], grid: Grid) -> tuple[str, str]:
        ok = [r for r in rows if r["status"] == STATUS_OK]
        if not ok:
            nc = sum(r["status"] == "not converged" for r in rows)
            return f"{len(rows)} runs, {nc} not converged: no shape scored", "no verdict"
        names = _shape_names(grid["shapes"])
        interval = float(grid["shape_interval"])
        parts: list[str] = []
        tests: list[tuple[bool | None, str]] = []
        times: list[float] = []
        all_formed = True
        for name in names:
            scored = [r for r in ok if r.get(f"formed_{name}") is not None]
            formed = sum(bool(r[f"formed_{name}"]) for r in scored)
            # a seed that never scored the shape (its swarm converged after the shape's last
            # complete occurrence) counts against it: "in 8 of 10 seeds" means of all the seeds
            share = stats.proportion_ci(formed, len(ok))
            e40 = stats.median_ci([r.get(f"enrichment_40s_{name}") for r in scored])
            tl = [v for v in (num(r.get(f"t_enriched_s_{name}")) for r in scored if r.get(f"formed_{name}"))
                  if v is not None]
            times += tl
            unscored = len(ok) - len(scored)
            parts.append(f"{name}: formed in {formed} of {len(ok)} seeds "
                         f"({share.format('{:.0f}', scale=100, unit=' %')}"
                         f"{f'; {unscored} converged too late to score it' if unscored else ''}), "
                         f"x{fmt(e40.estimate, '{:.1f}')} "
                         f"[{fmt(e40.low, '{:.1f}')}, {fmt(e40.high, '{:.1f}')}] at +40 s, "
                         f"median {fmt(float(np.median(tl)) if tl else None, '{:.0f}')} s to x{ENRICHMENT_LEVEL:g}")
            all_formed &= formed >= FORMED_SHARE * len(ok)
        conv = stats.median_ci([r.get("t_all_converged_s") for r in ok])
        text = (f"{len(ok)} run(s), every robot converged at {conv.format('{:.0f}', unit=' s')} (median); "
                f"per shape, its first occurrence after that, enrichment = in-shape fraction / area share "
                f"(1 = a uniform scatter): " + "; ".join(parts))
        tests.append((all_formed, f"every shape reaches x{ENRICHMENT_LEVEL:g} (held 5 s) within {interval:g} s in at "
                      f"least {100 * FORMED_SHARE:.0f} % of the seeds"))
        tci = stats.median_ci(times)
        tests.append((tci.below(SHAPE_FORM_TEST_S) if times else False,
                      f"median time to x{ENRICHMENT_LEVEL:g} {tci.format('{:.0f}', unit=' s')} over {len(times)} "
                      f"formations (paper: about {paper.CLAIM_SHAPE_FORM_S:g} s; test: under {SHAPE_FORM_TEST_S:g} s)"))
        return text, verdict(tests)

    def extra_outputs(self, records: Sequence[dict], grid: Grid, out_dir: Path, preset: str) -> list[Path]:
        """The snapshot rows behind the PNG: t, id, x, y in the swarm frame, in_shape, shape."""
        ok = [r for r in records if "result" in r and "robot_rows" in r["result"]]
        if not ok:
            return []
        g = {"shapes": _spec_shapes(ok[0]["spec"]), "shape_interval": ok[0]["spec"]["shape_interval"]}
        names = _shape_names(g["shapes"])
        sched = dict(_schedule(g))
        path = out_dir / f"{preset}-snapshots.csv"
        buf = io.StringIO()
        w = csv.writer(buf)
        w.writerow(["seed", "t", "shape", "dt_in_shape", "share", "id", "x_swarm", "y_swarm", "in_shape"])
        for name, pick in _shown(ok, names).items():
            if pick is None:
                continue
            rec, occ = pick
            frames = _swarm_frame(rec["result"]["robot_rows"])
            fn = shape_lib.shape_function(name, sched.get(name, {}))
            for dt in SNAPSHOTS_S:
                tk = min(frames, key=lambda t: abs(t - (occ["t_start_s"] + dt)))
                ids, pos = frames[tk]
                inside = fn(pos[:, 0], pos[:, 1])
                for rid, (x, y), ins in zip(ids.tolist(), pos.tolist(), inside.tolist()):
                    w.writerow([rec["spec"]["seed"], tk, name, round(tk - occ["t_start_s"], 3),
                                round(float(occ["share"]), 5), rid, round(x, 4), round(y, 4), int(ins)])
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(buf.getvalue())
        tmp.replace(path)
        return [path]
