"""The in-process runner: the world core and N firmware instances in one Python process.

Same firmware, same world, same frames as the Zenoh path, no network: for fast
deterministic sweeps and for the bit-identity test against `dsa run --clock lockstep`.
Each robot's Firmware gets exactly the TickFrame dataclass the network path would decode,
and its Command goes back to the world as is.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass

from dsa.agent.adversaries import make_firmware
from dsa.agent.firmware import Firmware
from dsa.protocol import gcpolicy
from dsa.protocol.frames import Command
from dsa.settings import RunSettings
from dsa.world.core import World

Progress = Callable[[World], None]
OnTick = Callable[[World, Mapping[int, Command]], None]
"""Called once per tick after the robots answered and before the world steps: the world is
still at tick k and `commands` are the robots' tick-k commands (views and recorders)."""


@dataclass
class RunResult:
    settings: RunSettings
    world: World
    firmware: dict[int, Firmware] | None
    """The robots' firmware (in-process only; None when they ran in other processes)."""
    wall_s: float
    extra: dict
    cpu_s: float | None = None
    """CPU time of the run loop [s]: on a shared, loaded machine rtf_cpu is the fairer speed."""

    def summary(self) -> dict:
        """The result object of --json: settings, world metrics, wall clock."""
        out = dict(self.settings.header())
        res = self.world.results()
        for k in ("seed", "n_robots", "arena_m", "duration_s", "params"):
            res.pop(k, None)
        out.update(res)
        sim_s = self.world.t
        out["simulated_s"] = sim_s
        out["wall_s"] = self.wall_s
        out["rtf"] = sim_s / self.wall_s if self.wall_s > 0 else None
        if self.cpu_s is not None:
            out["cpu_s"] = self.cpu_s
            out["rtf_cpu"] = sim_s / self.cpu_s if self.cpu_s > 0 else None
        out.update(self.extra)
        return out


def run_inprocess(settings: RunSettings, progress: Progress | None = None, progress_every: int = 60,
                  on_tick: OnTick | None = None, prepare: Callable[[World], None] | None = None) -> RunResult:
    """Run a whole scenario; `progress(world)` is called every `progress_every` ticks;
    `prepare(world)` once before tick 0 (output streams, and a handle on the world for a
    partial result when the run is interrupted)."""
    world = World(settings.world, settings.seed, settings.n_ticks)
    if prepare is not None:
        prepare(world)
    adversary = dict(settings.world.adversaries)
    fws = {i: make_firmware(i, settings.seed, settings.firmware, adversary.get(i)) for i in world.robot_ids}
    with gcpolicy.run_loop():
        t0 = time.perf_counter()
        c0 = time.process_time()
        for k in range(settings.n_ticks):
            commands = {f.robot_id: fws[f.robot_id].step(f) for f in world.frames()}
            if on_tick is not None:
                on_tick(world, commands)
            world.step(commands)
            if progress is not None and k % progress_every == 0:
                progress(world)
        wall = time.perf_counter() - t0
        cpu = time.process_time() - c0
    return RunResult(settings, world, fws, wall, {"backend": "inprocess"}, cpu)
