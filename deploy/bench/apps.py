"""`dsa bench apps`: the paper's two applications over seeds (in-process, parallel, cached).

Shapes (paper: "150 robots, 7.5 m arena, each shape forms in about 40 s"): DSA-SF with the
default schedule, one shape every --shape-interval seconds on the shared clock; for every shape
occurrence that starts after the whole swarm reports `converged` and runs its full interval,
the world's time to form it (the rise time of the true in-shape fraction from the random-
placement level to 80 % of the way to its steady level; docs/decisions.md#d25). Logistics
(paper: "s_error about 0.04 m with static carriers; DSA-KE beats DSA-RW, by 38 % at 10 carriers
and 0.01 m/s"): 10 robots in the 5 m arena with 10 carriers, DSA-RW and DSA-KE at v_agg 0 and
0.01 m/s; s_error is the mean after the warm-up (the later of t_conv and every robot
converged). Same seed = same placement and the same carrier moves for rw and ke, so the ke/rw
ratio is also taken per seed. Prints medians and [p25, p75].

Cost (in-process runner, one core per run). 150 robots converge slowly: in a 7.5 m arena
r_error falls below 0.1 m only after about 240 s and the robots' proxy flags (3 x t_met_half,
meeting 76 robots) take 400-700 s, so a shapes run must be long and only the shape
occurrences after that are scored. A 150-robot run does 1-3x real time per core (0.7x on a
2-core machine loaded by other sweeps); 10-robot logistics runs 15-35x.
--quick: 2 shape seeds x 900 s, 6 logistics seeds x 600 s x 4 variants: measured 50 min wall
with --workers 2 on a shared, loaded 2-core machine; the whole swarm was converged only at
about 816 s, so a 900 s run scores one or two shape occurrences. Full (default): 5 shape
seeds x 1500 s (the runs of `dsa experiment shapes --preset full`, shared through the cache;
5-12 scored occurrences each) and 20 logistics seeds: about 3 CPU-hours.
"""

from __future__ import annotations

import json
import tempfile
from typing import Any

from dsa.bench import Flags
from dsa.experiments import shapes as shape_experiment
from dsa.experiments.sweep import median_spread, results_only, run_sweep
from dsa.protocol import shapes as shape_lib
from dsa.protocol.errors import SettingsError

PRESETS: dict[str, dict[str, Any]] = {
    # shape seeds, shapes, shape duration [s], logistics seeds, logistics duration [s]
    "quick": {"shape_seeds": 2, "shapes": ",".join(shape_lib.DEFAULT_SCHEDULE), "shape_duration": 1500.0,
              "logistics_seeds": 6, "logistics_duration": 600.0},
    "full": {"shape_seeds": 10, "shapes": ",".join(shape_lib.DEFAULT_SCHEDULE), "shape_duration": 1500.0,
             "logistics_seeds": 20, "logistics_duration": 600.0},
}


_stats = median_spread  # median and 25-75 % spread


def _cfg(args: Flags) -> dict:
    c = dict(PRESETS["quick" if args.quick else "full"])
    for k in ("shapes", "shape_duration", "logistics_duration"):
        if getattr(args, k) is not None:
            c[k] = getattr(args, k)
    for k in ("shape_seeds", "logistics_seeds"):
        v = getattr(args, k) if getattr(args, k) is not None else args.seeds
        if v is not None:
            c[k] = v
    shape_lib.parse_schedule(c["shapes"])  # fail at start on a bad schedule
    return c


def shape_specs(c: dict, args: Flags) -> list[dict]:
    """The same runs as `dsa experiment shapes` for the same settings: one cache serves both."""
    grid = {"robots": args.shape_robots, "arena": args.shape_arena, "shapes": c["shapes"].split(","),
            "shape_interval": args.shape_interval, "duration": c["shape_duration"], "rows_every_s": 1.0,
            "seeds": c["shape_seeds"]}
    return shape_experiment.shape_specs(grid)


def logistics_specs(c: dict, args: Flags, speeds: list[float]) -> list[dict]:
    return [{"scenario": "logistics", "seed": s, "duration": c["logistics_duration"], "behaviour": b,
             "carriers": args.carriers, "v_agg": v}
            for v in speeds for b in ("rw", "ke") for s in range(1, c["logistics_seeds"] + 1)]


def summarise_shapes(results: list[dict]) -> dict:
    """Per shape name: its enrichment over the occurrences that began with every robot converged
    and ran their full interval (world/shape_metrics.py), and how many reached the level."""
    by: dict[str, dict] = {}
    for r in results:
        for o in r.get("shape_formation") or []:
            d = by.setdefault(o["name"], {"t_level": [], "e40": [], "end": [], "scored": 0, "formed": 0})
            if not o["complete"] or not o.get("converged_start") or o.get("share") is None:
                continue
            d["scored"] += 1
            d["e40"].append((o.get("enrichment_at") or {}).get("40"))
            d["end"].append(o.get("enrichment_final"))
            if o.get("t_enriched_s") is not None:
                d["formed"] += 1
                d["t_level"].append(o["t_enriched_s"])
    out = {name: {"t_enriched_s": _stats(d["t_level"]), "enrichment_40s": _stats(d["e40"]),
                  "enrichment_final": _stats(d["end"]), "scored": d["scored"], "formed": d["formed"]}
           for name, d in by.items()}
    out["_runs"] = {"runs": len(results), "t_all_converged_s": _stats([r.get("t_all_converged_s") for r in results]),
                    "t_conv_s": _stats([r.get("t_conv_s") for r in results]),
                    "rtf": _stats([r.get("rtf") for r in results])}
    return out


def summarise_logistics(results: list[dict], speeds: list[float]) -> dict:
    out: dict = {}
    for v in speeds:
        row: dict = {}
        per = {b: {r["spec"]["seed"]: r for r in results
                   if r["spec"]["behaviour"] == b and r["spec"]["v_agg"] == v} for b in ("rw", "ke")}
        for b in ("rw", "ke"):
            rs = list(per[b].values())
            row[b] = {"s_error_m": _stats([r.get("s_error_mean_m") for r in rs]),
                      "warmup_end_s": _stats([r.get("s_error_warmup_end_s") for r in rs]),
                      "no_warmup_end": sum(1 for r in rs if r.get("s_error_mean_m") is None), "runs": len(rs)}
        ratios = [per["ke"][s]["s_error_mean_m"] / per["rw"][s]["s_error_mean_m"] for s in per["ke"]
                  if s in per["rw"] and per["ke"][s].get("s_error_mean_m") and per["rw"][s].get("s_error_mean_m")]
        row["ke_over_rw_per_seed"] = _stats(ratios)
        m_rw, m_ke = row["rw"]["s_error_m"]["median"], row["ke"]["s_error_m"]["median"]
        row["ke_improvement_of_medians"] = None if not (m_rw and m_ke) else 1.0 - m_ke / m_rw
        out[str(v)] = row
    return out


def _fmt(s: dict, unit: str = "", digits: int = 3) -> str:
    if s["median"] is None:
        return "-"
    return f"{s['median']:.{digits}f}{unit} [{s['p25']:.{digits}f}, {s['p75']:.{digits}f}] (n={s['n']})"


def run(args: Flags) -> int:
    parts = [x.strip() for x in args.parts.split(",") if x.strip()]
    for x in parts:
        if x not in ("shapes", "logistics"):
            raise SettingsError(f"unknown part '{x}': choose from shapes, logistics")
    if args.workers < 1:
        raise SettingsError(f"--workers must be >= 1, not {args.workers}")
    try:
        speeds = [float(v) for v in args.v_agg.split(",") if v.strip()]
    except ValueError:
        raise SettingsError(f"--v-agg must be a comma list of numbers, not '{args.v_agg}'") from None
    c = _cfg(args)
    cache = args.cache or tempfile.mkdtemp(prefix="dsa-bench-apps-")  # '' : a fresh one
    out: dict = {"settings": {**c, "shape_interval_s": args.shape_interval, "shape_robots": args.shape_robots,
                              "shape_arena_m": args.shape_arena, "carriers": args.carriers, "v_agg": speeds,
                              "cache": cache}}
    specs: list[dict] = []
    if "shapes" in parts:
        specs += shape_specs(c, args)
    if "logistics" in parts:
        specs += logistics_specs(c, args, speeds)
    records = run_sweep(specs, cache, workers=args.workers)
    failed = [r for r in records if "error" in r]
    results = results_only(records)
    if "shapes" in parts:
        out["shapes"] = summarise_shapes([r for r in results if r["spec"]["scenario"] == "shapes"])
    if "logistics" in parts:
        out["logistics"] = summarise_logistics([r for r in results if r["spec"]["scenario"] == "logistics"], speeds)
    out["failed"] = [{"spec": r["spec"], "error": r["error"]} for r in failed]
    if args.json:
        print(json.dumps(out))
        return 1 if failed else 0
    _print(out, args)
    return 1 if failed else 0


def _print(out: dict, args: Flags) -> None:
    st = out["settings"]
    print("median [p25, p75] (n) over seeds")
    if "shapes" in out:
        sh = out["shapes"]
        meta = sh.pop("_runs")
        print(f"\nshapes: {st['shape_robots']} robots, {st['shape_arena_m']:g} m arena, {st['shape_seeds']} seeds, "
              f"{st['shape_interval_s']:g} s per shape, {st['shape_duration']:g} s runs (paper: about 40 s each)")
        print(f"  swarm all converged at   {_fmt(meta['t_all_converged_s'], ' s', 1)}")
        print(f"  t_conv                   {_fmt(meta['t_conv_s'], ' s', 1)}")
        print(f"  real-time factor         {_fmt(meta['rtf'], 'x', 1)}")
        print(f"  {'shape':16s} {'formed/scored':>13s}  {'time to x3 [s]':32s} {'enrichment +40 s':24s} at the end")
        for name, d in sh.items():
            print(f"  {name:16s} {d['formed']:>6d}/{d['scored']:<6d}  {_fmt(d['t_enriched_s'], '', 1):32s} "
                  f"{_fmt(d['enrichment_40s'], '', 2):24s} {_fmt(d['enrichment_final'], '', 2)}")
        sh["_runs"] = meta
    if "logistics" in out:
        print(f"\nlogistics: 10 robots, 5 m arena, {st['carriers']} carriers, {st['logistics_seeds']} seeds, "
              f"{st['logistics_duration']:g} s runs; s_error mean after warm-up "
              "(paper: about 0.04 m static; ke 38 % below rw at 0.01 m/s)")
        for v, row in out["logistics"].items():
            imp = row["ke_improvement_of_medians"]
            print(f"  v_agg {float(v):g} m/s")
            for b in ("rw", "ke"):
                print(f"    {b}  s_error {_fmt(row[b]['s_error_m'], ' m')}  warm-up ends "
                      f"{_fmt(row[b]['warmup_end_s'], ' s', 0)}"
                      + (f"  ({row[b]['no_warmup_end']} runs never warmed up)" if row[b]["no_warmup_end"] else ""))
            print(f"    ke below rw: {'-' if imp is None else f'{100 * imp:.0f} %'} (medians); "
                  f"ke/rw per seed {_fmt(row['ke_over_rw_per_seed'], '', 2)}")
    if out["failed"]:
        print(f"\n{len(out['failed'])} runs failed, e.g.: {out['failed'][0]['error']}")
    print(f"\ncache: {st['cache']}")
