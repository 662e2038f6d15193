"""Where a tick of the in-process runner goes: building the frames, the firmware, the world step.

Why: the in-process real-time factor is the sum of three parts, and only this split says
which one to work on. Same loop as deploy/inprocess.run_inprocess, timed per part with
perf_counter (the timer costs ~0.1 us a call, three calls a tick).

    python bench/inprocess_split.py                      # 10 robots, 5 m arena, 180 s
    python bench/inprocess_split.py --robots 150 --arena 7.5 --duration 30
    python bench/inprocess_split.py --robots 1000 --arena 50 --duration 5
    python bench/inprocess_split.py --robots 1000 --arena 50 --duration 5 --batched

--batched steps the robots as the runner does for swarms of 20 or more: one
`Swarm.step_batch` a tick on the world's FrameBatch (agent/swarm.py), the world stepping the
CommandBatch; the default each robot's Firmware.step. --parts also times the parts of the
batched step and of the world's step (a timer around each call: about 0.2 us a call):

    python bench/inprocess_split.py --robots 1000 --arena 50 --duration 10 --batched --parts
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

from dsa.agent import graph_arrays, radio_intake
from dsa.agent import tick_kernels as TK
from dsa.agent.firmware import Firmware
from dsa.agent.swarm import Swarm
from dsa.protocol import gcpolicy
from dsa.settings import make_settings
from dsa.world.core import World

PARTS = {
    "swarm": ("TK.odometry", "TK.meet", "Swarm._boundary", "radio_intake.intake", "TK.iterate", "Swarm._ask",
              "TK.estimate", "Walk.steer"),
    "world": ("World._take_batch", "World._take_commands", "Metrics.record", "Arena.step", "World._sense"),
}
"""The calls --parts times, by the part of the tick they are in."""


def _time_calls(parts: dict[str, float], owner: object, name: str, label: str) -> Callable:
    """Put a timer around owner.name; returns the call it wraps."""
    fn = getattr(owner, name)

    def timed(*args: object, **kw: object) -> object:
        t0 = time.perf_counter()
        try:
            return fn(*args, **kw)
        finally:
            parts[label] += time.perf_counter() - t0
    parts[label] = 0.0
    setattr(owner, name, timed)
    return fn


def _install(parts: dict[str, float], w: World, swarm: Swarm | None) -> Callable[[], None]:
    """Timers on the calls of PARTS (the module functions the batched step calls by module,
    the methods on the objects themselves); returns what takes the module ones off again."""
    owners = {"TK": TK, "radio_intake": radio_intake, "Swarm": swarm, "Walk": swarm.walk if swarm else None,
              "World": w, "Metrics": w._metrics, "Arena": w._arena}
    saved = []
    for label in (PARTS["swarm"] if swarm is not None else ()) + PARTS["world"]:
        owner, name = label.split(".")
        fn = _time_calls(parts, owners[owner], name, label)
        if owner in ("TK", "radio_intake"):  # modules outlive the run: their calls go back
            saved.append((owners[owner], name, fn))

    def remove() -> None:
        for mod, name, fn in saved:
            setattr(mod, name, fn)
    return remove


def split(robots: int, arena: float, duration: float, seed: int, batched: bool = False,
          parts: dict[str, float] | None = None) -> dict:
    s = make_settings(seed=seed, duration=duration, robots=robots, arena=arena)
    w = World(s.world, s.seed)
    graph_arrays.warm()  # compiled before the timer starts, as the runner does
    fws = {i: Firmware(i, s.seed, s.firmware) for i in w.robot_ids}
    swarm = Swarm(w.robot_ids, s.seed, s.firmware) if batched else None
    remove = _install(parts, w, swarm) if parts is not None else None
    pc = time.perf_counter
    t_frames = t_fw = t_world = 0.0
    commands: object
    try:
        with gcpolicy.run_loop():  # as deploy/runners/inprocess.py
            for _ in range(s.n_ticks):
                t0 = pc()
                if swarm is not None:
                    fb = w.frames_batch()
                    t1 = pc()
                    commands = swarm.step_batch(fb)
                else:
                    frames = w.frames()
                    t1 = pc()
                    commands = {f.robot_id: fws[f.robot_id].step(f) for f in frames}
                t2 = pc()
                w.step(commands)  # type: ignore[arg-type]  # either form (World.step)
                t3 = pc()
                t_frames += t1 - t0
                t_fw += t2 - t1
                t_world += t3 - t2
    finally:
        if remove is not None:
            remove()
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
    ap.add_argument("--batched", action="store_true", help="one Swarm.step_batch a tick for every robot")
    ap.add_argument("--parts", action="store_true", help="time the parts of the batched step and the world step too")
    a = ap.parse_args(argv)
    parts: dict[str, float] | None = {} if a.parts else None
    r = split(a.robots, a.arena, a.duration, a.seed, a.batched, parts)
    print(f"in-process, {a.robots} robots, {a.arena:g} m arena, {a.duration:g} s ({r['ticks']} ticks): "
          f"{r['total_us']:.0f} us per tick = {r['rtf']:.1f}x real time")
    step = "firmware: one Swarm.step_batch" if a.batched else "firmware: every robot's step"
    for k, label, inside in (("frames_us", "world: build the frames", ()), ("firmware_us", step, PARTS["swarm"]),
                             ("world_step_us", "world: commands, radio, metrics, physics, sensing", PARTS["world"])):
        print(f"  {label:52s} {r[k]:7.1f} us  ({r[k] / r['total_us'] * 100:4.1f} %)")
        for part in inside:
            if parts and parts.get(part):
                us = parts[part] / r["ticks"] * 1e6
                print(f"    {part:50s} {us:7.1f} us  ({us / r['total_us'] * 100:4.1f} %)")
    print(f"  100x real time needs {1e6 / 60 / 100:.0f} us per tick")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
