"""How long `dsa experiment all --preset full` takes on this machine, projected from a sample.

Why: every paper figure at the paper's seed counts is some 8000 runs and days of CPU; it
cannot be timed whole in a sitting, and it need not be: a run's cost is its robot-ticks times
the CPU one robot-tick takes, and the robot-ticks of nearly every run are known already.

1. The runs: every spec of every experiment's full preset (deploy/experiments/registry.py).
2. Their length: a spec in the sweep cache (--cache) ran for the ticks its record says (a run
   may stop at convergence) and one its record says was skipped (it did not fit the arena)
   costs nothing. The same results come from today's engine (the cache key holds the canary
   digest), so those ticks are today's ticks. A spec not in the cache takes the mean ticks of
   the cached runs of its grid point (the same spec but the seed), or else its whole duration
   (an upper bound; counted and printed as such).
3. The cost of a robot-tick: a sample of specs, a few per experiment at distinct swarm sizes,
   is run here in a fresh process each (`run_one`, as a sweep worker runs them), whole
   (or cut to --cap simulated seconds); a worker's CPU time over its run, per robot-tick. With --ref a
   second tree (a checkout on PYTHONPATH) runs the same sample, alternated with this one, so
   both projections come from one sitting.
   The sample is drawn per experiment: grid points (a spec but its seed) with probability in
   proportion to their robot-ticks, one seed of each.
4. The projection: an experiment's CPU is its robot-ticks times the mean cost per robot-tick
   of its sample (the ratio estimate of a sample drawn in proportion to robot-ticks), with
   the standard error of that mean; the total's 95 % interval is +-1.96 of the errors
   combined. The wall-clock time on --workers cores is that CPU divided by the workers (the
   sweep keeps every core busy, longest runs first) plus a bound on the longest run (the
   pool's tail).

    python bench/experiment_time.py --cache /tmp/cache              # this tree
    python bench/experiment_time.py --cache /tmp/cache --ref /tmp/b33pkg --json
    python bench/experiment_time.py --cache /tmp/cache --preset quick --only conv-vs-tmessage

The last form checks the method: a quick sweep can also be timed whole (`dsa experiment
conv-vs-tmessage --preset quick --cache EMPTY_DIR`) and set against its projection.

Restore the cache first: `mkdir -p C && tar xJf docs/results/runs-cache-v4.tar.xz -C C`.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import random
import subprocess
import sys
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

HZ = 60.0
"""Ticks per simulated second (the paper's physics rate; every preset keeps it)."""

WORKER = """
import json, sys
try:
    from dsa.agent import graph_arrays
    graph_arrays.warm()  # compiled before the run, as a sweep worker does
except (ImportError, AttributeError):  # a tree from before the compiled kernels (an editable
    pass  # install's finder may hand it today's graph_arrays, which needs today's protocol)
from dsa.experiments.sweep import run_one
spec = json.loads(sys.argv[1])
r = run_one(spec)
print(json.dumps({"cpu_s": r.get("cpu_s"), "ticks": r.get("ticks"), "skipped": "skipped" in r}))
"""


def _grid_point(spec: dict) -> str:
    return json.dumps({k: v for k, v in spec.items() if k != "seed"}, sort_keys=True)


def plan(cache: Path, preset: str = "full", only: list[str] | None = None) -> dict[str, list[dict]]:
    """Rules 1-2: every run of the experiments' preset with its robots and estimated ticks."""
    from dsa.experiments.canary import canary_digest
    from dsa.experiments.registry import EXPERIMENTS
    from dsa.experiments.sweep import load_cached

    digest = canary_digest()
    out: dict[str, list[dict]] = {}
    for name, exp in EXPERIMENTS.items():
        if only and name not in only:
            continue
        runs = []
        known: dict[str, list[float]] = defaultdict(list)
        for spec in exp.specs(exp.grid(preset)):
            rec = load_cached(cache, spec, digest=digest)
            res = (rec or {}).get("result")
            run: dict[str, Any] = {"spec": spec, "robots": int(spec.get("robots", 10)), "ticks": None, "source": "none"}
            if isinstance(res, dict) and "skipped" in res:
                run.update(ticks=0, source="skipped")
                known[_grid_point(spec)].append(0.0)
            elif isinstance(res, dict) and res.get("ticks") is not None:
                run.update(ticks=int(res["ticks"]), source="cache")
                known[_grid_point(spec)].append(float(res["ticks"]))
            runs.append(run)
        for run in runs:
            if run["ticks"] is None:
                sib = known.get(_grid_point(run["spec"]))
                if sib:
                    run.update(ticks=sum(sib) / len(sib), source="siblings")
                else:
                    run.update(ticks=float(run["spec"].get("duration", 60.0)) * HZ, source="duration")
        out[name] = runs
    return out


def sample(runs: dict[str, list[dict]], per: dict[str, int], rng: random.Random) -> list[tuple[str, dict]]:
    """Rule 3: for each experiment, `per` grid points drawn with probability proportional to
    their robot-ticks (with replacement), and one seed of each that runs at all."""
    picks = []
    for name, rs in runs.items():
        points: dict[str, list[dict]] = defaultdict(list)
        for r in rs:
            if r["ticks"]:
                points[_grid_point(r["spec"])].append(r)
        keys = sorted(points)
        weights = [sum(r["robots"] * r["ticks"] for r in points[k]) for k in keys]
        for k in rng.choices(keys, weights=weights, k=per.get(name, per["*"])) if keys else ():
            picks.append((name, rng.choice(points[k])))
    return picks


def measure(spec: dict, cap: float, pythonpath: str | None) -> dict:
    """One sampled run in a fresh process (its CPU over the run, as the runner counts it)."""
    s = dict(spec, duration=min(float(spec["duration"]), cap)) if cap > 0 else dict(spec)
    env = dict(os.environ)
    if pythonpath:
        env["PYTHONPATH"] = pythonpath + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    p = subprocess.run([sys.executable, "-c", WORKER, json.dumps(s)], capture_output=True, text=True, env=env,
                       cwd="/" if pythonpath else None, timeout=3600, check=False)
    if p.returncode != 0:
        raise RuntimeError(f"sample run failed: {p.stderr.strip().splitlines()[-1:]}")
    r = json.loads(p.stdout.strip().splitlines()[-1])
    r["us_per_robot_tick"] = r["cpu_s"] / (r["ticks"] * int(spec.get("robots", 10))) * 1e6 if r["ticks"] else None
    return r


def project(runs: dict[str, list[dict]], costs: dict[str, list[float]], workers: int) -> dict:
    """Rule 4: the ratio estimate of each experiment's CPU (its robot-ticks times the mean cost
    per robot-tick of its sample, drawn in proportion to robot-ticks) and its standard error."""
    import statistics

    per_exp = {}
    total = var = 0.0
    for name, rs in runs.items():
        c = costs.get(name) or []
        if not c:
            continue
        rt = sum(r["robots"] * r["ticks"] for r in rs)
        mean = statistics.fmean(c)
        se = statistics.stdev(c) / math.sqrt(len(c)) if len(c) > 1 else mean  # one sample: 100 % error
        cpu, cpu_se = rt * mean * 1e-6, rt * se * 1e-6
        per_exp[name] = {"runs": len(rs), "samples": len(c), "robot_ticks_g": rt / 1e9, "us_per_robot_tick": mean,
                         "cpu_h": cpu / 3600, "cpu_h_se": cpu_se / 3600,
                         "ticks_from": {src: sum(r["source"] == src for r in rs)
                                        for src in ("cache", "skipped", "siblings", "duration")}}
        total += cpu
        var += cpu_se ** 2
    longest = max((r["robots"] * r["ticks"] for rs in runs.values() for r in rs), default=0) * max(
        (e["us_per_robot_tick"] for e in per_exp.values()), default=0.0) * 1e-6
    se = math.sqrt(var)
    return {"experiments": per_exp, "cpu_h": total / 3600, "cpu_h_ci95": [(total - 1.96 * se) / 3600,
                                                                             (total + 1.96 * se) / 3600],
            "workers": workers, "wall_h": (total / workers + longest) / 3600,
            "wall_h_ci95": [((total - 1.96 * se) / workers + longest) / 3600,
                            ((total + 1.96 * se) / workers + longest) / 3600],
            "longest_run_h_bound": longest / 3600}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cache", type=Path, required=True, help="the sweep cache (restored runs-cache archive)")
    ap.add_argument("--preset", default="full", help="the experiments' preset (default: the paper's, full)")
    ap.add_argument("--only", default="", help="these experiments only, comma-separated (default: all)")
    ap.add_argument("--ref", metavar="PYTHONPATH", help="also sample with the tree on this PYTHONPATH (before)")
    ap.add_argument("--per", type=int, default=4, help="sampled runs per experiment")
    ap.add_argument("--per-beta", type=int, default=12, help="sampled runs of beta (two thirds of the robot-ticks)")
    ap.add_argument("--cap", type=float, default=0.0,
                    help="cut sampled runs to this many simulated seconds (0: run them whole, the default)")
    ap.add_argument("--workers", type=int, default=2, help="cores the projection assumes")
    ap.add_argument("--seed", type=int, default=1, help="which runs are sampled")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    a = ap.parse_args(argv)
    if not a.cache.is_dir():
        print(f"experiment_time: no cache directory {a.cache}: restore docs/results/runs-cache-v4.tar.xz into it",
              file=sys.stderr)
        return 2
    runs = plan(a.cache, a.preset, [x for x in a.only.split(",") if x])
    picks = sample(runs, {"*": a.per, "beta": a.per_beta, "shapes": 1}, random.Random(a.seed))
    trees = {"now": None, **({"ref": a.ref} if a.ref else {})}
    costs: dict[str, dict[str, list[float]]] = {t: defaultdict(list) for t in trees}
    samples = []
    t0 = time.monotonic()
    for i, (name, run) in enumerate(picks):
        order = list(trees.items()) if i % 2 == 0 else list(trees.items())[::-1]  # alternated (rule 3)
        row: dict[str, Any] = {"experiment": name, "robots": run["robots"]}
        for tree, path in order:
            r = measure(run["spec"], a.cap, path)
            row[tree] = r["us_per_robot_tick"]
            if r["us_per_robot_tick"] is not None:
                costs[tree][name].append(r["us_per_robot_tick"])
        samples.append(row)
        print(f"[{i + 1}/{len(picks)} {time.monotonic() - t0:.0f} s] {name} N={run['robots']}: "
              + ", ".join(f"{t} {row[t]:.2f} us/robot-tick" for t in trees if row.get(t) is not None),
              file=sys.stderr, flush=True)
    out = {"date": time.strftime("%Y-%m-%d"), "preset": a.preset, "cap_s": a.cap, "samples": samples,
           "projection": {t: project(runs, costs[t], a.workers) for t in trees},
           "load_average": os.getloadavg()[0], "cpus": os.cpu_count()}
    if a.json:
        print(json.dumps(out))
        return 0
    for t, pj in out["projection"].items():
        lo, hi = pj["wall_h_ci95"]
        print(f"{t}: {pj['cpu_h']:.1f} CPU-h; {pj['wall_h']:.1f} h on {pj['workers']} cores (95 % CI {lo:.1f}-{hi:.1f} h)")
        for name, e in pj["experiments"].items():
            src = ", ".join(f"{k} {v}" for k, v in e["ticks_from"].items() if v)
            print(f"  {name:20s} {e['runs']:5d} runs {e['robot_ticks_g']:6.3f} G robot-ticks x "
                  f"{e['us_per_robot_tick']:5.2f} us = {e['cpu_h']:6.2f} +- {e['cpu_h_se']:.2f} CPU-h "
                  f"({e['samples']} samples; ticks: {src})")
    print(f"load average {out['load_average']:.2f} on {out['cpus']} cores, {out['date']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
