"""Each robot's Firmware.step against one Swarm.step_batch, timed as pairs on twin worlds.

Why: on a shared machine the same run's speed moves by 1.5x from one minute to the next, so
two runs of different code cannot be compared at 20 %. Here two identical worlds are stepped
tick by tick in one process, the per-robot firmware on one and the batched step on the other,
alternating which goes first, and only the firmware calls' thread CPU time is counted (the
frames built inside the call, as each runner builds them). Both worlds must end with the same
results: the batched step is the same bits (agent/swarm.py).

    python bench/paired_firmware.py --robots 100 --behaviour sf
    python bench/paired_firmware.py --robots 100 --behaviour ke --carriers 10 --arena 15.81
    python bench/paired_firmware.py --robots 100 --defence robust --adversary 3:spoof --runs 3
    python bench/paired_firmware.py --robots 100 --rw-collision reflect
"""

from __future__ import annotations

import argparse
import statistics
import time
from typing import Any

from dsa.agent import graph_arrays
from dsa.agent.adversaries import make_firmware
from dsa.agent.swarm import Swarm
from dsa.protocol import gcpolicy
from dsa.settings import make_settings
from dsa.world.core import World


def paired(**settings: Any) -> dict:
    """One pair of runs: CPU per robot-tick [us] of each form, and their ratio."""
    s = make_settings(**settings)
    adversary = dict(s.world.adversaries)
    graph_arrays.warm()
    wa, wb = World(s.world, s.seed), World(s.world, s.seed)
    fws = {i: make_firmware(i, s.seed, s.firmware, adversary.get(i)) for i in wa.robot_ids}
    swarm = Swarm(wb.robot_ids, s.seed, s.firmware, adversary)
    forms = (lambda: {f.robot_id: fws[f.robot_id].step(f) for f in wa.frames()},
             lambda: swarm.step_batch(wb.frames_batch()))
    worlds = (wa, wb)
    cpu = [0.0, 0.0]
    tt = time.thread_time
    with gcpolicy.run_loop():
        for k in range(s.n_ticks):
            for j in ((0, 1) if k % 2 == 0 else (1, 0)):
                c0 = tt()
                out = forms[j]()
                cpu[j] += tt() - c0
                worlds[j].step(out)
    if wa.results() != wb.results():
        raise SystemExit("paired_firmware: the batched step's results differ from Firmware.step's")
    n = s.n_ticks * len(wa.robot_ids)
    return {"per_robot_us": cpu[0] / n * 1e6, "batched_us": cpu[1] / n * 1e6, "ratio": cpu[1] / cpu[0]}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--robots", type=int, default=100)
    ap.add_argument("--arena", type=float, default=None, help="[m] (default: the paper's density)")
    ap.add_argument("--behaviour", default="rw")
    ap.add_argument("--carriers", type=int, default=0)
    ap.add_argument("--rw-collision", default="contact", help="the random walk's collision reading (default contact)")
    ap.add_argument("--defence", default="none")
    ap.add_argument("--adversary", action="append", default=[], help="ID:KIND[:ARG], repeatable")
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--runs", type=int, default=3, help="pairs; medians are reported (default 3)")
    a = ap.parse_args(argv)
    kw: dict[str, Any] = {"robots": a.robots, "behaviour": a.behaviour, "duration": a.duration, "seed": a.seed,
                          "defence": a.defence, "adversary": a.adversary, "rw_collision": a.rw_collision}
    if a.arena is not None:
        kw["arena"] = a.arena
    if a.carriers:
        kw["carriers"] = a.carriers
    runs = [paired(**kw) for _ in range(a.runs)]
    med = {k: statistics.median(r[k] for r in runs) for k in runs[0]}
    print(f"{a.robots} robots, {a.behaviour} ({a.rw_collision}): Firmware.step {med['per_robot_us']:.2f} us, Swarm.step_batch "
          f"{med['batched_us']:.2f} us CPU per robot-tick; ratio {med['ratio']:.2f} (medians of {a.runs}; ratios "
          + ", ".join(f"{r['ratio']:.2f}" for r in runs) + ")")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
