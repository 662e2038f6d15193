"""Why shapes form or do not: DSA-SF's readings measured without the estimator in the way.

Two measurements (docs/decisions.md#d99 has the figures and what was decided from them):

- ``stopping``: the distance and time a robot needs to slow from v_fast to v_slow, on the
  paper's body (2 kg, floor friction) and the authors' (0.049 kg, none), with the world's
  drive (world/arena.py). If it were longer than a bar is wide (1.2 m), robots would cross
  the bar before they slowed down.
- ``ideal``: DSA-SF itself (agent/behaviours.py, unchanged) on the real arena, but fed the
  robots' true positions as p_robot and converged from the start, so estimation error plays
  no part. Each shape starts from a uniform scatter and runs 60 s; per shape and reading it
  prints the enrichment (in-shape fraction / the shape's area share; 1 = nothing formed) at
  +20, +40 and +59 s (median over seeds) and in how many seeds it reached 3 and held it 5 s
  within the 60 s (world/shape_metrics.time_to_level). The readings are the differences from
  the authors' code, alone and together: sf_alone (walk / keep), sf_aggregate (all /
  in_shape), and the body.

    python bench/shape_formation.py stopping
    python bench/shape_formation.py ideal --seeds 10 [--shapes circle,...] [--workers 2] [--json]
    python bench/shape_formation.py dwell --seeds 10 [--shape horizontal_bar]

``dwell`` runs the same harness on one shape and prints how long a robot stays in the shape
once it has entered (robot-seconds in the shape per exit: stays still open at 60 s are
censored), what share of an in-shape robot's neighbours are in the shape too, and how often
the point it aggregates towards lies outside the shape.

Neighbours are the robots whose centre is within r_link (r_sense plus a radius), exactly, with
no sensor noise: the point is the controller and the body, not the sensors.
"""

from __future__ import annotations

import argparse
import json
import sys
from concurrent.futures import ProcessPoolExecutor
from itertools import product

import numpy as np

from dsa.agent.behaviours import Senses, make_behaviour
from dsa.agent.firmware_params import FirmwareParams
from dsa.agent.knowledge import KnowledgeTable
from dsa.protocol import paper, shapes
from dsa.world.arena import Arena
from dsa.world.shape_metrics import SHAPE_GRID, time_to_level
from dsa.world.world_params import WorldParams

BODIES = {"paper": {}, "authors": {"robot_mass": paper.AUTHORS_ROBOT_MASS, "friction": 0.0}}
READINGS = {
    "literal": {"sf_alone": "walk", "sf_aggregate": "all"},
    "keep": {"sf_alone": "keep", "sf_aggregate": "all"},
    "in_shape": {"sf_alone": "walk", "sf_aggregate": "in_shape"},
    "keep+in_shape": {"sf_alone": "keep", "sf_aggregate": "in_shape"},
}
LEVEL = 3.0
SHAPE_S = 60.0


def stopping(body: str) -> dict[str, float]:
    """Slow one robot from v_fast to v_slow: distance and time until |v| <= 1.05 v_slow."""
    w = WorldParams(n_robots=1, arena=40.0, **BODIES[body])
    ar = Arena(w, np.random.default_rng(0))
    ar.teleport(np.array([[-15.0, 0.0]]), np.array([[paper.V_FAST, 0.0]]))
    ar.set_command(0, paper.V_FAST, 0.0)
    for _ in range(int(w.physics_hz)):
        ar.step()
    x0 = float(ar.pos[0, 0])
    ar.set_command(0, paper.V_SLOW, 0.0)
    k = 0
    while float(np.hypot(*ar.vel[0])) > 1.05 * paper.V_SLOW and k < 10 * w.physics_hz:
        ar.step()
        k += 1
    return {"distance_m": float(ar.pos[0, 0]) - x0, "time_s": k / w.physics_hz}


def ideal(shape: str, reading: str, body: str, seed: int, n: int = 150, arena: float = 7.5,
          stays: dict[str, list[float]] | None = None) -> list[float]:
    """Enrichment every second of a 60 s shape, DSA-SF fed the true positions.

    With ``stays``, also appends to stays["dwell_s"] every finished stay in the shape [s],
    adds the robot-seconds spent in it to stays["in_shape_s"][0], and every second, per
    in-shape robot with a neighbour, appends to stays["neighbours_in"] the share of its
    neighbours in the shape too and to stays["target_out"] whether the point it aggregates
    towards (itself plus the mean offset of the neighbours its reading heads for) is outside."""
    w = WorldParams(n_robots=n, arena=arena, **BODIES[body])
    ar = Arena(w, np.random.default_rng(seed))
    sched = shapes.parse_schedule(shape)
    fp = FirmwareParams(n_robots=n, behaviour="sf", shapes=sched, shape_interval=1e9, **READINGS[reading])
    robots = [make_behaviour(fp, np.random.default_rng([seed, i])) for i in range(n)]
    fn = shapes.shape_function(sched[0][0], dict(sched[0][1]))
    b = 0.5 * arena - w.robot_radius
    g = (np.arange(SHAPE_GRID) + 0.5) / SHAPE_GRID * 2 * b - b  # the world's random-placement grid
    gx, gy = np.meshgrid(g, g)
    share = float(np.mean(fn(gx.ravel(), gy.ravel())))
    knowledge = KnowledgeTable(0)
    hz = int(w.physics_hz)
    out = []
    entered = np.full(n, -1.0)
    for k in range(int(SHAPE_S * hz)):
        pos = ar.pos.copy()
        vs = ar.vel_sensed.copy()
        inside = np.asarray(fn(pos[:, 0], pos[:, 1]), dtype=bool)
        if k % hz == 0:
            out.append(float(np.mean(inside)) / share)
        d = pos[None, :, :] - pos[:, None, :]
        dist = np.hypot(d[..., 0], d[..., 1])
        np.fill_diagonal(dist, np.inf)
        if stays is not None:
            t = k / hz
            left = (entered >= 0) & ~inside
            stays["dwell_s"].extend((t - entered[left]).tolist())
            stays["in_shape_s"][0] += float(np.count_nonzero(inside)) / hz
            entered[left] = -1.0
            entered[(entered < 0) & inside] = t
            if k % hz == 0:
                link = dist <= w.r_link
                only_in = READINGS[reading]["sf_aggregate"] == "in_shape"
                for i in np.flatnonzero(inside):
                    js = np.flatnonzero(link[i])
                    if len(js):
                        stays["neighbours_in"].append(float(np.mean(inside[js])))
                        heads = js[inside[js]] if only_in else js
                        if len(heads):
                            tx, ty = pos[i] + d[i, heads].mean(axis=0)
                            stays["target_out"].append(0.0 if bool(fn(tx, ty)) else 1.0)
        for i in range(n):
            nb = tuple((float(d[i, j, 0]), float(d[i, j, 1])) for j in np.flatnonzero(dist[i] <= w.r_link))
            s = Senses(k / hz, (float(pos[i, 0]), float(pos[i, 1])), True, (float(vs[i, 0]), float(vs[i, 1])),
                       nb, frozenset(), knowledge, ar.contacts.get(i))
            ar.set_command(i, *robots[i].command(s))
        ar.step()
    return out


def _ideal_job(job: tuple[str, str, str, int]) -> tuple[tuple[str, str, str, int], list[float]]:
    return job, ideal(*job)


def _dwell_job(job: tuple[str, str, str, int]) -> tuple[tuple[str, str, str, int], dict[str, list[float]]]:
    stays: dict[str, list[float]] = {"dwell_s": [], "neighbours_in": [], "target_out": [], "in_shape_s": [0.0]}
    ideal(*job, stays=stays)
    return job, stays


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="what", required=True)
    sub.add_parser("stopping", help="stopping distance v_fast -> v_slow per body")
    ip = sub.add_parser("ideal", help="DSA-SF readings with true positions")
    ip.add_argument("--seeds", type=int, default=10)
    ip.add_argument("--shapes", default=",".join(shapes.DEFAULT_SCHEDULE))
    ip.add_argument("--readings", default=",".join(READINGS))
    ip.add_argument("--bodies", default="paper,authors")
    ip.add_argument("--workers", type=int, default=2)
    dp = sub.add_parser("dwell", help="how long robots stay in a shape, and where their neighbours are")
    dp.add_argument("--seeds", type=int, default=10)
    dp.add_argument("--shape", default="horizontal_bar")
    dp.add_argument("--readings", default="literal,in_shape")
    dp.add_argument("--workers", type=int, default=2)
    ap.add_argument("--json", action="store_true", help="one JSON object on stdout")
    a = ap.parse_args(argv)
    if a.what == "stopping":
        res = {body: stopping(body) for body in BODIES}
        if a.json:
            print(json.dumps(res))
        else:
            for body, r in res.items():
                print(f"{body:8s} v_fast -> v_slow in {r['distance_m']:.3f} m, {r['time_s']:.2f} s")
        return 0
    if a.what == "dwell":
        return _dwell(a)
    jobs = list(product(a.shapes.split(","), a.readings.split(","), a.bodies.split(","), range(1, a.seeds + 1)))
    series: dict[tuple[str, str, str], list[list[float]]] = {}
    with ProcessPoolExecutor(a.workers) as ex:
        for i, (job, e) in enumerate(ex.map(_ideal_job, jobs), 1):
            series.setdefault(job[:3], []).append(e)
            print(f"\r{i}/{len(jobs)} runs", end="", file=sys.stderr, flush=True)
    print(file=sys.stderr)
    rows = []
    for (shape, reading, body), runs in series.items():
        arr = np.array(runs)
        t = np.arange(arr.shape[1], dtype=float)
        hits = [time_to_level(t, e, LEVEL) for e in arr]
        rows.append({"shape": shape, "reading": reading, "body": body, "seeds": len(runs),
                     "enrichment_20": float(np.median(arr[:, 20])), "enrichment_40": float(np.median(arr[:, 40])),
                     "enrichment_59": float(np.median(arr[:, -1])),
                     "reached": sum(h is not None for h in hits),
                     "t_level_median_s": float(np.median([h for h in hits if h is not None])) if any(
                         h is not None for h in hits) else None})
    if a.json:
        print(json.dumps({"level": LEVEL, "rows": rows}))
        return 0
    print(f"| shape | reading | body | enrichment +20 / +40 / +59 s (median) | reached {LEVEL:g} (5 s held) | median time |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        tl = "-" if r["t_level_median_s"] is None else f"{r['t_level_median_s']:.0f} s"
        print(f"| {r['shape']} | {r['reading']} | {r['body']} | {r['enrichment_20']:.2f} / {r['enrichment_40']:.2f} / "
              f"{r['enrichment_59']:.2f} | {r['reached']} of {r['seeds']} | {tl} |")
    return 0


def _dwell(a: argparse.Namespace) -> int:
    jobs = [(a.shape, reading, "paper", s) for reading in a.readings.split(",") for s in range(1, a.seeds + 1)]
    pooled: dict[str, dict[str, list[float]]] = {}
    with ProcessPoolExecutor(a.workers) as ex:
        for job, stays in ex.map(_dwell_job, jobs):
            d = pooled.setdefault(job[1], {"dwell_s": [], "neighbours_in": [], "target_out": [], "in_shape_s": []})
            for k, v in stays.items():
                d[k].extend(v)
    # a stay still open at 60 s is censored: the mean stay is the time in the shape per exit
    res = {r: {"exits": len(d["dwell_s"]), "in_shape_robot_s": float(sum(d["in_shape_s"])),
               "mean_stay_s": float(sum(d["in_shape_s"])) / max(1, len(d["dwell_s"])),
               "dwell_median_s": float(np.median(d["dwell_s"])) if d["dwell_s"] else None,
               "neighbours_in_shape": float(np.mean(d["neighbours_in"])),
               "target_outside": float(np.mean(d["target_out"]))} for r, d in pooled.items()}
    if a.json:
        print(json.dumps({"shape": a.shape, "seeds": a.seeds, "readings": res}))
        return 0
    print(f"{a.shape}, {a.seeds} seeds x 60 s from a uniform scatter, true positions, the paper's body")
    for r, v in res.items():
        med = "-" if v["dwell_median_s"] is None else f"{v['dwell_median_s']:.1f} s"
        print(f"  {r:14s} {v['exits']:6d} exits in {v['in_shape_robot_s']:.0f} robot-s in the shape: a stay lasts "
              f"{v['mean_stay_s']:.1f} s on average (finished stays: median {med}); an in-shape robot's neighbours "
              f"are {100 * v['neighbours_in_shape']:.0f} % in the shape, and its aggregation target lies outside the "
              f"shape {100 * v['target_outside']:.0f} % of the time")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
