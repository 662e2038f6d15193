"""Errors every package can raise and every shell can report in one line."""

from __future__ import annotations


class SettingsError(ValueError):
    """Impossible or unknown settings, found before a run starts.

    The message is one line that says what to change, e.g. "10 robots do not fit a 0.5 m
    arena: use --arena 1.4 or more". The CLI prints it and exits non-zero.
    """


class PluginError(RuntimeError):
    """A plugin (protocol/plugins.py) that failed: it would not import, raised, returned a
    non-finite or over-speed velocity, or took longer than the shell's per-step budget.

    The message is one line naming the plugin, the robot and the tick, e.g. "plugin behaviour
    'spin' (dsa-spin 0.1.0), robot 3, tick 120: returned a non-finite velocity (nan, 0.0)".
    The shells stop the run, write what they have marked partial, and exit 1. It is raised
    where the plugin's output enters our code; robot and tick are None where there is none
    (a failed import before the run, a world-side plugin) and are filled in by
    :meth:`at` where a caller knows them.
    """

    def __init__(self, plugin: str, problem: str, robot: int | None = None, tick: int | None = None) -> None:
        super().__init__(plugin, problem, robot, tick)  # args: what pickle rebuilds it from (sweep workers)
        self.plugin = plugin
        """Which plugin: its kind, name and distribution, e.g. "behaviour 'spin' (dsa-spin 0.1.0)"."""
        self.problem = " ".join(str(problem).splitlines())  # one line, whatever the plugin's own message
        self.robot = robot
        self.tick = tick

    def __str__(self) -> str:
        where = "".join(f", {k} {v}" for k, v in (("robot", self.robot), ("tick", self.tick)) if v is not None)
        return f"plugin {self.plugin}{where}: {self.problem}"

    def at(self, robot: int | None = None, tick: int | None = None) -> PluginError:
        """This error with the robot and the tick filled in where they were unknown."""
        if (self.robot is not None or robot is None) and (self.tick is not None or tick is None):
            return self
        out = PluginError(self.plugin, self.problem, self.robot if self.robot is not None else robot,
                          self.tick if self.tick is not None else tick)
        out.__cause__ = self.__cause__
        return out

    @classmethod
    def from_line(cls, line: str) -> PluginError | None:
        """The error of a line that a shell printed (str(error), behind a "what: " prefix such
        as "dsa agent: "), or None if the line is not one."""
        import re

        m = re.search(r"plugin (.+?'[^']*'(?: \([^()]*\))?)(?:, robot (\d+))?(?:, tick (\d+))?: (.+)$", line)
        if m is None:
            return None
        return cls(m.group(1), m.group(4), None if m.group(2) is None else int(m.group(2)),
                   None if m.group(3) is None else int(m.group(3)))


class Interrupted(KeyboardInterrupt):
    """A run stopped by a signal (SIGINT or SIGTERM): shells write what they have, marked
    partial, and exit 128 + signum (130 for SIGINT, 143 for SIGTERM)."""

    def __init__(self, signum: int = 2) -> None:
        super().__init__(signum)
        self.signum = signum

    @property
    def name(self) -> str:
        return {2: "SIGINT", 15: "SIGTERM"}.get(self.signum, f"signal {self.signum}")


def exit_code_of(exc: BaseException) -> int:
    """128 + the signal number for an interrupt (130 for a plain KeyboardInterrupt)."""
    return 128 + getattr(exc, "signum", 2)
