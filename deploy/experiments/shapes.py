"""Fig. shape: shape-formation snapshots (`dsa experiment shapes`): 150 robots in a 7.5 m arena
switching DSA-SF shapes.

A shape interval is scored once the swarm has converged (SHAPE_READY); its formation time is
when the in-shape fraction of the robots' true positions, in the swarm's own frame, has
climbed 80 % of the way to its final level. The PNG shows the last occurrence of each shape
at five moments; the snapshots' CSV holds the positions behind it.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from dsa.experiments import stats
from dsa.experiments.experiment import STATUS_OK, Experiment, Grid, Row, seed_range, verdict
from dsa.experiments.plotting import new_figure, save_figure
from dsa.experiments.rows import base_row, fmt, mean_sd, num
from dsa.protocol import paper
from dsa.protocol import shapes as shape_lib

SHAPE_READY = 0.9
"""A shape interval is scored when it starts after t_conv and with this share of the robots
claiming convergence (only those switch from DSA-RW to DSA-SF)."""
SHAPE_FORM_TEST_S = 1.5 * paper.CLAIM_SHAPE_FORM_S
"""'About 40 s' (paper), tested as: the mean formation time is under 1.5 times that."""


def shape_specs(grid: Grid) -> list[dict]:
    """The shapes runs of a grid (also `dsa bench apps`, so both share one cache)."""
    return [{"scenario": "shapes", "seed": s, "duration": float(grid["duration"]), "robots": int(grid["robots"]),
             "arena": float(grid["arena"]), "shapes": ",".join(grid["shapes"]),
             "shape_interval": float(grid["shape_interval"]), "rows_every_s": float(grid["rows_every_s"]),
             "timeseries": {"every_s": 1.0, "columns": ["t", "r_error", "converged_fraction"]}}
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


def _spec_shapes(spec: Mapping[str, Any]) -> list[str]:
    return [s for s in str(spec["shapes"]).split(",") if s]


def _shape_moments(T: float) -> list[float]:
    return [0.0, round(T / 6), round(T / 3), round(2 * T / 3), T - 1.0]


class Shapes(Experiment):
    name = "shapes"
    figure = "Fig. shape"
    help = "shape-formation snapshots: 150 robots in a 7.5 m arena switching DSA-SF shapes"
    claim = "150 robots in a 7.5 m arena: after convergence each shape emerges in about 40 s."
    presets: ClassVar[Mapping[str, Grid]] = {
        "smoke": {"robots": 12, "arena": 3.0, "shapes": ["circle", "horizontal_bar"], "shape_interval": 3.0,
                  "duration": 6.0, "rows_every_s": 1.0, "seeds": 1},
        "quick": {"robots": 150, "arena": 7.5, "shapes": list(shape_lib.DEFAULT_SCHEDULE), "shape_interval": 40.0,
                  "duration": 720.0, "rows_every_s": 2.0, "seeds": 1},
        # 1500 s: 150 robots all claim convergence only at 550-800 s, and each of the six shapes
        # should come round at least once after that
        "full": {"robots": 150, "arena": 7.5, "shapes": list(shape_lib.DEFAULT_SCHEDULE), "shape_interval": 60.0,
                 "duration": 1500.0, "rows_every_s": 1.0, "seeds": 3},
    }

    def specs(self, grid: Grid) -> list[dict]:
        return shape_specs(grid)

    def rows(self, records: Sequence[dict]) -> list[Row]:
        rows = []
        for rec in records:
            row = base_row(rec)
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
                row["form_s_mean"] = mean_sd(times)[0] if any(t is not None for t in times) else None
                sf = r.get("shape_formation")
                if isinstance(sf, list):  # the world's own scoring (world/metrics.py), beside ours
                    wt = []
                    for occ in sf:
                        if isinstance(occ, Mapping) and occ.get("complete") and occ.get("t_from_s") is not None:
                            row[f"world_form_s_{occ['occurrence']}_{occ['name']}"] = occ.get("t_form_s")
                            wt.append(occ.get("t_form_s"))
                    row["world_form_s_mean"] = mean_sd(wt)[0] if any(num(v) is not None for v in wt) else None
                    row["world_shapes_formed"] = sum(num(v) is not None for v in wt)
                    row["world_shapes_scored"] = len(wt)
                if r.get("t_conv_s") is None:
                    row["status"] = "not converged"
            rows.append(row)
        return rows

    def plot(self, rows: Sequence[Row], grid: Grid, path: Path, records: Sequence[dict] = ()) -> None:
        ok = [r for r in records if "result" in r and "robot_rows" in r["result"]]
        fig, axes = new_figure()
        if not ok:
            save_figure(fig, path)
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
        fig, axes = new_figure(ncols=len(moments), nrows=max(1, len(names)), w=1.9, h=1.9)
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
                     f"in the swarm frame; blue = in shape; t_conv {fmt(r.get('t_conv_s'))} s", fontsize=8)
        save_figure(fig, path)

    def summarise(self, rows: Sequence[Row], grid: Grid) -> tuple[str, str]:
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
            m, _, n = mean_sd(vs)
            e = mean_sd(ends.get(name, []))[0]
            parts.append(f"{name} {fmt(m, '{:.0f}')} s ({100 * e:.0f} % in shape at the end)" if n
                         else f"{name} did not form ({100 * e:.0f} % in shape at the end)")
            allt += [v for v in vs if v is not None]
        conv = mean_sd([r["t_conv_s"] for r in ok])[0]
        mean = float(np.mean(allt)) if allt else math.nan
        text = (f"{len(ok)} run(s), t_conv {conv:.0f} s; time to 80 % of the final in-shape fraction: "
                + "; ".join(parts) + f"; mean {fmt(mean, '{:.0f}')} s")
        wm = [r.get("world_form_s_mean") for r in ok if "world_form_s_mean" in r]
        if wm:
            formed = sum(int(r.get("world_shapes_formed") or 0) for r in ok)
            scored = sum(int(r.get("world_shapes_scored") or 0) for r in ok)
            if scored:
                text += (f". The world's shape_formation metric: {formed}/{scored} occurrences formed, "
                         f"mean {fmt(mean_sd(wm)[0], '{:.0f}')} s")
            else:
                text += (". The world's shape_formation metric scores no occurrence (it starts when every robot "
                         "claims convergence, which no complete shape followed)")
        formed = sum(1 for vs in by_shape.values() if any(v is not None for v in vs))
        mean_ci = stats.mean_ci(allt)
        tests = [(mean_ci.below(SHAPE_FORM_TEST_S) if allt else False,
                  f"shapes form in {mean_ci.format('{:.0f}', unit=' s')} on average over {len(allt)} formations "
                  f"(paper: about {paper.CLAIM_SHAPE_FORM_S:g} s; test: under {SHAPE_FORM_TEST_S:g} s)"),
                 (formed == len(by_shape), f"{formed} of {len(by_shape)} shapes form")]
        return text, verdict(tests)

    def extra_outputs(self, records: Sequence[dict], grid: Grid, out_dir: Path, preset: str) -> list[Path]:
        """The snapshot rows behind the PNG: t, id, x, y in the swarm frame, in_shape, shape."""
        ok = [r for r in records if "result" in r and "robot_rows" in r["result"]]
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
