"""The per-step budget of the firmware and its plugins: a watchdog thread that names a step
that runs too long (docs/plugins.md, "Bad plugins").

The firmware is pure and cannot read a clock (CONTRIBUTING.md section 4.2), so the shells
time it: the in-process runner (deploy/runners/inprocess.py) and the agent process
(deploy/shells/agent_process.py) step every robot under a StepWatch.

Rules:
1. The stepping thread marks the frame it steps (``watch.stepping = frame``, None after):
   two attribute stores per step, no clock read on its side.
2. A daemon thread looks every budget / 4 s. A frame it sees in progress on two looks at
   least ``budget`` apart has taken at least that long: it is late, at most budget * 1.25
   after the step began. A step shorter than the budget is never late.
3. What is done then is the shell's (``on_late(frame, seconds)``, on the watch's thread):
   the in-process runner interrupts its main thread and stops the run with a PluginError;
   an agent process prints the PluginError's line and exits 1 (its stuck step cannot be
   stopped, and the world sees the robot go).
4. The error names the robot's plugin (step_label): the adversary kind if the robot runs
   one that is not a built-in, else its behaviour.
"""

from __future__ import annotations

import os
import sys
import threading
import time
from collections.abc import Callable
from typing import Any

from dsa.agent.adversaries import ADVERSARIES, Adversary
from dsa.agent.behaviours import BEHAVIOURS
from dsa.protocol.errors import PluginError
from dsa.protocol.plugins import HOME, check_installed

DEFAULT_PLUGIN_TIMEOUT = 1.0
"""Per-step budget [s] (--plugin-timeout): a step takes tens of microseconds; one that takes a
second is stuck, not slow. 0 turns the watch off."""


class StepWatch:
    """Rules 1-3. ``with StepWatch(budget, on_late) as w: ... w.stepping = frame ...``"""

    def __init__(self, budget: float, on_late: Callable[[Any, float], None]) -> None:
        if not budget > 0:
            raise ValueError(f"a step budget must be > 0 s, not {budget}")
        self.budget = float(budget)
        self.on_late = on_late
        self.stepping: Any = None
        """The frame being stepped, or None (rule 1)."""
        self.late: Any = None
        """The frame found late (rule 2), or None."""
        self.late_s = 0.0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="dsa-step-watch", daemon=True)

    def start(self) -> StepWatch:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()

    def __enter__(self) -> StepWatch:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _run(self) -> None:
        period = max(self.budget / 4, 0.001)
        seen: Any = None
        since = 0.0
        while not self._stop.wait(period):
            f = self.stepping
            now = time.monotonic()
            if f is None or f is not seen:
                seen, since = f, now
                continue
            if now - since >= self.budget and self.late is None:
                self.late, self.late_s = f, now - since
                self.on_late(f, now - since)


def step_label(fw: Any) -> str:
    """The plugin a robot's firmware runs (rule 4), as PluginError names it."""
    kind = getattr(fw, "kind", "")
    if isinstance(fw, Adversary) and kind in ADVERSARIES and ADVERSARIES.info(kind).distribution != HOME:
        return ADVERSARIES.label(kind)
    return BEHAVIOURS.label(fw.p.behaviour)


def late_error(fw: Any, frame: Any, budget: float) -> PluginError:
    """The PluginError of a step found late."""
    return PluginError(step_label(fw), f"took longer than the {budget:g} s step budget (--plugin-timeout)",
                       frame.robot_id, frame.tick)


def timed_step(watch: StepWatch | None, fw: Any, frame: Any) -> Any:
    """``fw.step(frame)`` under ``watch`` (rule 1); the agent process steps this way."""
    if watch is None:
        return fw.step(frame)
    watch.stepping = frame
    try:
        return fw.step(frame)
    finally:
        watch.stepping = None


def agent_watch(node: Any, cfg: dict) -> StepWatch | None:
    """An agent robot's start (deploy/shells/agent_process.py): the plugins the run config
    names checked against this machine's (SettingsError in one line: protocol/plugins.py
    check_installed), then its step watch (rule 3), or None without a budget."""
    check_installed(cfg.get("plugins", ()), robots=[node.id])
    budget = float(cfg.get("plugin_timeout", DEFAULT_PLUGIN_TIMEOUT) or 0.0)
    if budget <= 0:
        return None

    def on_late(frame: Any, seconds: float) -> None:  # the stuck step cannot be stopped: say which, and go
        print(f"agent: {late_error(node.firmware, frame, budget)}", file=sys.stderr, flush=True)
        os._exit(1)

    return StepWatch(budget, on_late).start()
