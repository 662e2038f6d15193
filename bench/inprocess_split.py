"""Where a tick of the in-process runner goes: building the frames, the firmware, the world step.

Why: the in-process real-time factor is the sum of three parts, and only this split says
which one to work on. Same loop as deploy/inprocess.run_inprocess, timed per part with
perf_counter (the timer costs ~0.1 us a call, three calls a tick).

    python bench/inprocess_split.py                      # 10 robots, 5 m arena, 180 s
    python bench/inprocess_split.py --robots 150 --arena 7.5 --duration 30
    python bench/inprocess_split.py --robots 1000 --arena 50 --duration 5
    python bench/inprocess_split.py --robots 1000 --arena 50 --duration 5 --batched

--batched steps the robots with one Swarm.step a tick (agent/swarm.py, what the runner uses
for DSA-RW swarms of 20 or more), the default each robot's Firmware.step.
"""

from __future__ import annotations

import argparse
import time

from dsa.agent import graph_arrays
from dsa.agent.firmware import Firmware
from dsa.agent.swarm import Swarm
from dsa.protocol import gcpolicy
from dsa.settings import make_settings
from dsa.world.core import World


def split(robots: int, arena: float, duration: float, seed: int, batched: bool = False) -> dict:
    s = make_settings(seed=seed, duration=duration, robots=robots, arena=arena)
    w = World(s.world, s.seed)
    graph_arrays.warm()  # compiled before the timer starts, as the runner does
    fws = {i: Firmware(i, s.seed, s.firmware) for i in w.robot_ids}
    swarm = Swarm(w.robot_ids, s.seed, s.firmware) if batched else None
    pc = time.perf_counter
    t_frames = t_fw = t_world = 0.0
    with gcpolicy.run_loop():  # as deploy/runners/inprocess.py
        for _ in range(s.n_ticks):
            t0 = pc()
            frames = w.frames()
            t1 = pc()
            commands = swarm.step(frames) if swarm else {f.robot_id: fws[f.robot_id].step(f) for f in frames}
            t2 = pc()
            w.step(commands)
            t3 = pc()
            t_frames += t1 - t0
            t_fw += t2 - t1
            t_world += t3 - t2
    n = s.n_ticks
    total = t_frames + t_fw + t_world
    return {"ticks": n, "frames_us": t_frames / n * 1e6, "firmware_us": t_fw / n * 1e6,
            "world_step_us": t_world / n * 1e6, "total_us": total / n * 1e6, "rtf": w.t / total}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--robots", type=int, default=10)
    ap.add_argument("--arena", type=float, default=5.0)
    ap.add_argument("--duration", type=float, default=180.0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--batched", action="store_true", help="one Swarm.step a tick for every robot")
    a = ap.parse_args(argv)
    r = split(a.robots, a.arena, a.duration, a.seed, a.batched)
    print(f"in-process, {a.robots} robots, {a.arena:g} m arena, {a.duration:g} s ({r['ticks']} ticks): "
          f"{r['total_us']:.0f} us per tick = {r['rtf']:.1f}x real time")
    step = "firmware: one Swarm.step" if a.batched else "firmware: every robot's step"
    for k, label in (("frames_us", "world: build the frames"), ("firmware_us", step),
                     ("world_step_us", "world: commands, radio, metrics, physics, sensing")):
        print(f"  {label:52s} {r[k]:7.1f} us  ({r[k] / r['total_us'] * 100:4.1f} %)")
    print(f"  100x real time needs {1e6 / 60 / 100:.0f} us per tick")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
