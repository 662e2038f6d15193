"""A lone robot's tick two ways: its Firmware.step, and a Swarm of one robot (the batched step).

Why: a lone agent process and the DOTS node step one robot, and the issue's design asks
whether they could run the batched step's code at batch 1. The batched step pays a fixed
cost a tick (a few dozen NumPy and kernel calls over arrays of one row) that `Firmware.step`,
written for one robot in Python scalars, does not. This steps a 10-robot world with each
robot's Firmware, and gives the same frames to ten Swarms of one robot each, checks the
Commands are the same, and reports both costs per robot-tick.

    python bench/swarm_of_one.py
    python bench/swarm_of_one.py --duration 120 --seed 1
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


def swarm_of_one(duration: float, seed: int) -> dict:
    s = make_settings(seed=seed, duration=duration, robots=10, arena=5.0)
    w = World(s.world, s.seed)
    graph_arrays.warm()
    fws = {i: Firmware(i, s.seed, s.firmware) for i in w.robot_ids}
    ones = {i: Swarm([i], s.seed, s.firmware) for i in w.robot_ids}
    tt = time.thread_time
    t_fw = t_one = 0.0
    calls = 0
    with gcpolicy.run_loop():
        for _ in range(s.n_ticks):
            frames = w.frames()
            c0 = tt()
            cmds = {f.robot_id: fws[f.robot_id].step(f) for f in frames}
            c1 = tt()
            alone = {f.robot_id: ones[f.robot_id].step([f])[f.robot_id] for f in frames}
            c2 = tt()
            if alone != cmds:
                raise SystemExit("swarm_of_one: a Swarm of one gave other Commands than Firmware.step")
            t_fw += c1 - c0
            t_one += c2 - c1
            calls += len(frames)
            w.step(cmds)
    return {"firmware_us": t_fw / calls * 1e6, "swarm_of_one_us": t_one / calls * 1e6, "ratio": t_one / t_fw}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--seed", type=int, default=3)
    a = ap.parse_args(argv)
    r = swarm_of_one(a.duration, a.seed)
    print(f"one robot's tick: Firmware.step {r['firmware_us']:.2f} us, a Swarm of one {r['swarm_of_one_us']:.2f} us "
          f"of CPU ({r['ratio']:.2f}x)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
