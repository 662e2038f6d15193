"""The in-process runner: the world core and N firmware instances in one Python process.

Same firmware, same world, same frames as the Zenoh path, no network: for fast
deterministic sweeps and for the bit-identity test against `dsa run --clock lockstep`.
Each robot gets exactly the TickFrame dataclass the network path would decode, and its
Command goes back to the world as is. Where agent/swarm.py supports the settings (a built-in
behaviour, honest robots, no defence) one `Swarm.step` steps every robot, with the same
Commands bit for bit as each robot's `Firmware.step`, which runs everything else.

Bad plugins (docs/plugins.md): a PluginError from a robot's step or the world's (a plugin that
does not import, raises, returns a bad velocity) leaves the loop with the robot and the tick
named, before the world steps that tick; so does a step that runs past ``plugin_timeout``
(deploy/shells/step_watch.py: on the main thread the stuck step is interrupted, elsewhere the
run stops once it returns). The caller writes the partial result: the world is the one given
to ``prepare``, at the tick that failed.
"""

from __future__ import annotations

import signal
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from dsa.agent.adversaries import make_firmware
from dsa.agent.firmware import Firmware
from dsa.agent.swarm import BATCHED_FROM, Swarm
from dsa.protocol import gcpolicy
from dsa.protocol.batches import CommandBatch, CommandsView
from dsa.protocol.errors import PluginError
from dsa.protocol.frames import Command
from dsa.runners.warm import warm_kernels
from dsa.settings import RunSettings
from dsa.shells.step_watch import DEFAULT_PLUGIN_TIMEOUT, StepWatch, late_error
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


class _StepTimeout(BaseException):
    """Raised in the main thread by the watch's signal, inside the late step: a BaseException,
    so that no plugin's ``except Exception`` swallows it."""


_WAKE = signal.SIGUSR1
"""The signal the watch sends the main thread to interrupt a late step (a stuck sleep too)."""


def run_inprocess(settings: RunSettings, progress: Progress | None = None, progress_every: int = 60,
                  on_tick: OnTick | None = None, prepare: Callable[[World], None] | None = None,
                  plugin_timeout: float | None = DEFAULT_PLUGIN_TIMEOUT, batched: bool = True) -> RunResult:
    """Run a whole scenario; `progress(world)` is called every `progress_every` ticks;
    `prepare(world)` once before tick 0 (output streams, and a handle on the world for a
    partial result when the run is interrupted or a plugin fails: PluginError);
    `plugin_timeout` [s] the budget of one robot's step (None or 0: unwatched); `batched`
    steps the swarm in one call where agent/swarm.py supports the settings (False: each
    robot's Firmware.step, the reference the batched step is tested against)."""
    world = World(settings.world, settings.seed, settings.n_ticks)
    if prepare is not None:
        prepare(world)
    adversary = dict(settings.world.adversaries)
    batched = batched and len(world.robot_ids) >= BATCHED_FROM and Swarm.supports(settings.firmware, adversary)
    warm_kernels(batched)  # the compile (or cache load) before the clock starts, not in tick 0
    swarm: Swarm | None = None
    if batched:
        # the whole swarm in one step (agent/swarm.py): built-in code only, so nothing to watch
        swarm = Swarm(world.robot_ids, settings.seed, settings.firmware, adversary)
        fws, plugin_timeout = swarm.firmware, None
    else:
        fws = {i: make_firmware(i, settings.seed, settings.firmware, adversary.get(i)) for i in world.robot_ids}
    watch = StepWatch(plugin_timeout, _interrupt_main).start() if plugin_timeout else None
    armed, old = _arm(watch)
    try:
        with gcpolicy.run_loop():
            t0 = time.perf_counter()
            c0 = time.process_time()
            for k in range(settings.n_ticks):
                commands: Mapping[int, Command] | CommandBatch
                if swarm is not None:  # as arrays both ways (protocol/batches.py)
                    commands = swarm.step_batch(world.frames_batch())
                elif watch is None:
                    commands = {f.robot_id: fws[f.robot_id].step(f) for f in world.frames()}
                else:
                    commands = _watched_steps(watch, fws, world, plugin_timeout or 0.0)
                if on_tick is not None:
                    on_tick(world, CommandsView(commands) if isinstance(commands, CommandBatch) else commands)
                try:
                    world.step(commands)
                except PluginError as exc:  # a world-side plugin (a metric, a radio model, a shape)
                    raise exc.at(tick=world.tick) from exc.__cause__
                if progress is not None and k % progress_every == 0:
                    progress(world)
            wall = time.perf_counter() - t0
            cpu = time.process_time() - c0
    finally:
        if swarm is not None:
            swarm.sync()  # the robots' Firmware objects hold their state again (agent/swarm.py rule 2)
        if watch is not None:
            watch.stop()
        if armed:
            signal.signal(_WAKE, old if old is not None else signal.SIG_DFL)
            _handler_watch.clear()
    return RunResult(settings, world, fws, wall, {"backend": "inprocess"}, cpu)


def _watched_steps(watch: StepWatch, fws: dict[int, Firmware], world: World, budget: float) -> dict[int, Command]:
    """One tick's steps under the watch; PluginError (with robot and tick) when one fails or is late."""
    commands: dict[int, Command] = {}
    f = None
    try:
        for f in world.frames():
            watch.stepping = f
            commands[f.robot_id] = fws[f.robot_id].step(f)
    except _StepTimeout:
        assert f is not None  # raised inside a step
        raise late_error(fws[f.robot_id], f, budget) from None
    except PluginError as exc:
        raise exc.at(f.robot_id if f is not None else None, world.tick) from exc.__cause__
    finally:
        watch.stepping = None
    if watch.late is not None:  # found late off the main thread, or just as it returned
        f = watch.late
        raise late_error(fws[f.robot_id], f, budget)
    return commands


_handler_watch: list[StepWatch] = []


def _arm(watch: StepWatch | None) -> tuple[bool, Any]:
    """Install the main thread's handler for the watch's signal (only the main thread can):
    (installed, the previous handler to restore)."""
    if watch is None or threading.current_thread() is not threading.main_thread():
        return False, None
    _handler_watch[:] = [watch]

    def on_wake(signum: int, frame: object) -> None:
        w = _handler_watch[0] if _handler_watch else None
        if w is not None and w.late is not None and w.stepping is w.late:  # still inside the late step
            raise _StepTimeout
    return True, signal.signal(_WAKE, on_wake)


def _interrupt_main(frame: object, seconds: float) -> None:
    """The watch's on_late (its thread): wake the main thread, whose handler interrupts the step."""
    if _handler_watch and _handler_watch[0].late is frame:
        signal.pthread_kill(threading.main_thread().ident or 0, _WAKE)
