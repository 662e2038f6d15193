"""Controllers: DSA-RW, DSA-SF, DSA-KE (paper, Methods and Algorithms 1-2), picked by name.

A behaviour turns this tick's senses into a commanded velocity. It sees only what the
robot knows (its estimate p_robot in the swarm frame, its neighbours, its carrier table),
never ground truth; its randomness is the firmware's generator.

Behaviours are plugins (protocol/plugins.py, entry-point group ``dsa.behaviours``): the three
of the paper register in dsa-swarm's pyproject.toml exactly as another distribution registers
its own (docs/plugins.md). The contract every one keeps is :class:`BehaviourProtocol`.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar, Protocol

import msgspec
import numpy as np

from dsa.protocol import shapes
from dsa.protocol.errors import PluginError, SettingsError
from dsa.protocol.plugins import Registry

from .firmware_params import FirmwareParams
from .knowledge import KnowledgeTable


class Senses(msgspec.Struct):
    """What a behaviour may use this tick (the paper's Table 1).

    Built fresh every tick and read only by the behaviour. A msgspec Struct like the frames
    (one C call to build, where a slotted dataclass runs a Python __init__), but not a frame:
    it never leaves the firmware, so it is neither frozen nor validated.
    """

    t: float
    """Shared time [s]."""
    p_robot: tuple[float, float]
    """Own position estimate [m; swarm frame]."""
    converged: bool
    v_sense: tuple[float, float]
    """Sensed own velocity [m/s; world-aligned]: shows when a collision blocks the walk."""
    neighbours: tuple[tuple[float, float], ...]
    """Relative positions of robots in range [m; world-aligned axes]."""
    carriers_in_view: frozenset[int]
    knowledge: KnowledgeTable
    contact: tuple[float, float] | None = None
    """Unit normal of a contact that began this tick, pointing from the obstacle to the robot
    [world-aligned], or None: the simulator's contact sense (TickFrame.contact)."""


class BehaviourProtocol(Protocol):
    """The behaviour contract: what a behaviour plugin is, may do and must not do.

    A behaviour is built once per robot, when its Firmware is, by the object its entry point
    names: ``factory(params, rng)``, a class or any callable (:class:`BehaviourFactory`).

    - ``params`` is the robot's FirmwareParams: the speeds (v_fast, v_slow, v_max [m/s]), the
      random walk's settings, the swarm size, and ``extra``, a mapping for settings of its own.
    - ``rng`` is the firmware's numpy Generator, seeded from (run seed, robot id). It is the
      behaviour's only source of randomness, shared with the estimator: what it draws, and
      when, is part of the run, so the same seed gives the same run in `dsa sim`, `dsa run`
      and on a robot.

    Every tick the firmware calls ``command(senses)`` once (:class:`Senses`: the robot's own
    knowledge, never ground truth) and drives the robot at the velocity it returns.

    Must:
    - return ``(vx, vy)`` [m/s; world-aligned axes, the axes of Senses.neighbours and
      v_sense]: two finite numbers (Python floats; numpy scalars are turned into floats)
      whose norm is at most ``params.v_max``, the robot's top speed (the firmware scales a
      norm above it by float rounding, up to 1e-6, back to v_max). A non-finite or faster
      velocity is a PluginError naming the behaviour, the robot and the tick, and so is
      an exception raised by ``command``: the run stops, and what it has is kept.
    - keep ``state``, a short text (at most 256 characters) for telemetry and views:
      "walk", "converged", "seek", ...
    - be deterministic: the result may depend only on the params, the senses so far and the
      numbers drawn from ``rng``.
    - compute in float32 where it feeds the firmware: the estimator's numbers are float32
      (agent/gaussian.py); a behaviour that hands a number back into the firmware's state
      (the built-ins never do) hands a float32. The velocity itself may be float64.
    - return well within the shells' per-step budget (``--plugin-timeout``, 1 s by default,
      for the whole Firmware.step; a step takes tens of microseconds).

    Must not: do I/O (files, sockets, printing, logging), read a clock (time is
    ``senses.t``, the shared clock), read the environment, start threads or processes, use
    global random state (the ``random`` module, numpy's legacy global generator), or change
    the Senses, the knowledge table or anything else of the firmware's. It runs on a robot
    too (agent/dots_core.py): what it imports must be importable there (agent/ imports only
    numpy, msgspec and dsa.protocol).
    """

    state: str
    """What the behaviour is doing, for telemetry and views."""

    def command(self, s: Senses) -> tuple[float, float]:
        """This tick's commanded velocity [m/s; world-aligned], finite, norm <= v_max."""
        ...


class BehaviourFactory(Protocol):
    """What a ``dsa.behaviours`` entry point names: ``factory(params, rng) -> behaviour``."""

    def __call__(self, p: FirmwareParams, rng: np.random.Generator) -> BehaviourProtocol: ...


class RandomWalk:
    """DSA-RW: a random direction for max(0.1, N(2, 1)) s, then a new one.

    "Collisions are treated as ballistic" (paper); three readings, rw_collision:
    - 'contact': in the tick a contact begins (the simulator's contact sense, as the
      authors' Box2D robots had it), the heading is reflected specularly about the contact
      normal n, u' = u - 2 (u.n) n, if it points into the obstacle (u.n < 0); the leg's timer
      runs on. A frame without a contact sense (a real robot) never reflects.
    - 'reflect': a robot that its own velocity sensor shows to be blocked reflects its
      heading: the blocked component of the command is reversed, new direction =
      2 v_sense - v_cmd, and the leg's timer runs on. Blocked = the sensed velocity misses the
      command by more than rw_blocked_fraction of the speed on rw_blocked_ticks ticks in a
      row (the sensor noise is redrawn every tick, so a run of ticks is a collision, not
      noise), judged only once the drive has had rw_settle seconds to reach a new command.
      Glancing contacts that do not block the robot slide.
    - 'push': the robot keeps pushing (sliding along walls) until the leg ends.
    docs/decisions.md and docs/convergence.md give the measured effect of the readings.
    """

    def __init__(self, p: FirmwareParams, rng: np.random.Generator) -> None:
        self.p = p
        self.rng = rng
        self.heading = 0.0
        self.leg_end = -math.inf
        self.settled_at = -math.inf
        self.speed = 0.0
        self.blocked_ticks = 0
        self.reflections = 0
        self._reflect = p.rw_collision == "reflect"
        self._contact = p.rw_collision == "contact"
        self._unit = (1.0, 0.0)

    def direction(self, t: float, v_sense: tuple[float, float] = (0.0, 0.0), speed: float = 0.0,
                  contact: tuple[float, float] | None = None) -> tuple[float, float]:
        p = self.p
        if contact is not None and self._contact and t < self.leg_end:
            ux, uy = self._unit
            nx, ny = contact
            un = ux * nx + uy * ny
            if un < 0.0:  # heading into the obstacle: specular reflection about the normal
                self._turn(math.atan2(uy - 2.0 * un * ny, ux - 2.0 * un * nx))
                self.reflections += 1
        if t >= self.leg_end:
            self._turn(float(self.rng.uniform(-math.pi, math.pi)))
            dur = max(p.rw_duration_min, float(self.rng.normal(p.rw_duration_mean, p.rw_duration_sd)))
            self.leg_end = t + dur
            self._settle(t)
        elif speed != self.speed:
            self._settle(t)
        elif self._reflect and speed > 0 and t >= self.settled_at:
            ux, uy = self._unit
            cx, cy = speed * ux, speed * uy
            dx, dy = cx - v_sense[0], cy - v_sense[1]
            if dx * dx + dy * dy > (p.rw_blocked_fraction * speed) ** 2:
                self.blocked_ticks += 1
                if self.blocked_ticks >= p.rw_blocked_ticks:
                    rx, ry = 2.0 * v_sense[0] - cx, 2.0 * v_sense[1] - cy
                    if rx * rx + ry * ry > 1e-12:
                        self._turn(math.atan2(ry, rx))
                        self.reflections += 1
                    self._settle(t)
            else:
                self.blocked_ticks = 0
        self.speed = speed
        return self._unit

    def _turn(self, heading: float) -> None:
        """New heading; its unit vector is kept, since a leg lasts about 120 ticks."""
        self.heading = heading
        self._unit = (math.cos(heading), math.sin(heading))

    def _settle(self, t: float) -> None:
        self.settled_at = t + self.p.rw_settle
        self.blocked_ticks = 0


class Behaviour:
    """A base for behaviours (the built-ins and plugins alike): the random walk, and the state."""

    name: ClassVar[str] = "base"

    def __init__(self, p: FirmwareParams, rng: np.random.Generator) -> None:
        self.p = p
        self.rng = rng
        self.walk = RandomWalk(p, rng)
        self.state = "walk"

    def command(self, s: Senses) -> tuple[float, float]:
        raise NotImplementedError

    def _walk(self, s: Senses, speed: float) -> tuple[float, float]:
        dx, dy = self.walk.direction(s.t, s.v_sense, speed, s.contact)
        return speed * dx, speed * dy


class DsaRW(Behaviour):
    """Baseline: random walk at v_fast, always."""

    name = "rw"

    def command(self, s: Senses) -> tuple[float, float]:
        self.state = "converged" if s.converged else "walk"
        speed = self.p.v_fast  # self._walk(s, v_fast), written out: this runs every tick
        dx, dy = self.walk.direction(s.t, s.v_sense, speed, s.contact)
        return speed * dx, speed * dy


class DsaSF(Behaviour):
    """Shape formation (Algorithm 1): outside the shape walk at v_fast; inside, v_slow towards
    the neighbours' mean direction (with a little heading noise), or, with no neighbour in
    view, on at v_slow (sf_alone: a random walk, or the current heading kept). sf_aggregate
    picks the neighbours aggregated towards (all in view, or only those in the shape).
    Only after `converged`: before that p_robot means nothing shared."""

    name = "sf"

    def __init__(self, p: FirmwareParams, rng: np.random.Generator) -> None:
        super().__init__(p, rng)
        self.schedule = shapes.schedule_or_default(p.shapes)
        self.fns = [shapes.shape_function(n, dict(kv)) for n, kv in self.schedule]
        self._keep = p.sf_alone == "keep"
        self._in_shape_only = p.sf_aggregate == "in_shape"
        self._heading: tuple[float, float] | None = None
        """The unit heading last commanded in the shape (sf_alone 'keep'); None outside it."""

    def command(self, s: Senses) -> tuple[float, float]:
        if not s.converged:
            self.state = "walk"
            self._heading = None
            return self._walk(s, self.p.v_fast)
        fn = self.fns[shapes.shape_at(self.schedule, self.p.shape_interval, s.t)]
        px, py = s.p_robot
        if not bool(fn(px, py)):
            self.state = "converged"
            self._heading = None
            return self._walk(s, self.p.v_fast)
        self.state = "in_shape"
        nbs = s.neighbours
        if nbs and self._in_shape_only:
            nbs = tuple(n for n in nbs if bool(fn(px + n[0], py + n[1])))
        if nbs:
            mx = sum(n[0] for n in nbs) / len(nbs)
            my = sum(n[1] for n in nbs) / len(nbs)
            heading = math.atan2(my, mx) + float(self.rng.normal(0.0, self.p.shape_heading_noise))
            ux, uy = math.cos(heading), math.sin(heading)
        elif self._keep:
            if self._heading is None:  # just entered the shape: the heading it came in on
                self._heading = self.walk._unit
            ux, uy = self._heading
        else:
            return self._walk(s, self.p.v_slow)
        self._heading = (ux, uy)
        return self.p.v_slow * ux, self.p.v_slow * uy


class DsaKE(Behaviour):
    """Knowledge enhancement (Algorithm 2): walk until every carrier is known, then head at
    v_fast for the carrier whose knowledge is oldest. Only after `converged`."""

    name = "ke"

    def __init__(self, p: FirmwareParams, rng: np.random.Generator) -> None:
        super().__init__(p, rng)
        self.missing: tuple[int, float] | None = None
        """(carrier, t_observed) of a target found missing at its estimated position."""

    def command(self, s: Senses) -> tuple[float, float]:
        target = s.knowledge.oldest() if s.converged else None
        if target is None:
            self.state = "converged" if s.converged else "walk"
            return self._walk(s, self.p.v_fast)
        e = s.knowledge.entries[target]
        assert e is not None
        if self.missing == (target, e.t_observed):
            self.state = "search"
            return self._walk(s, self.p.v_fast)
        dx, dy = e.mean[0] - s.p_robot[0], e.mean[1] - s.p_robot[1]
        d = math.hypot(dx, dy)
        if d < self.p.ke_verify_range and target not in s.carriers_in_view:
            # Close enough to see it, and it is not there: it has moved. Walk randomly until the
            # knowledge of it changes (a newer observation arrives) or another carrier is oldest.
            self.missing = (target, e.t_observed)
            self.state = "search"
            return self._walk(s, self.p.v_fast)
        if d < 1e-9:  # on top of the (visible) target: no direction to head in
            self.state = "seek"
            return 0.0, 0.0
        self.state = "seek"
        return self.p.v_fast * dx / d, self.p.v_fast * dy / d


def _check_factory(obj: Any) -> str | None:
    return None if callable(obj) else "is not a behaviour: it must be a class or callable (params, rng) -> behaviour"


BEHAVIOURS: Registry[BehaviourFactory] = Registry("behaviour", _check_factory)
"""Behaviour factories by name: the ``dsa.behaviours`` entry points (rw, sf, ke and every
installed plugin's). ``name in BEHAVIOURS`` reads names only; ``BEHAVIOURS.load(name)`` imports."""


def make_behaviour(p: FirmwareParams, rng: np.random.Generator) -> BehaviourProtocol:
    """The behaviour p.behaviour names, built for one robot; SettingsError for an unknown name,
    PluginError for one that does not import or cannot be built."""
    factory = BEHAVIOURS.load(p.behaviour)
    try:
        b = factory(p, rng)
    except (SettingsError, PluginError):  # its settings are impossible (an unknown shape), or a plugin of its failed
        raise
    except Exception as exc:  # a plugin's failure is named in one line
        raise PluginError(BEHAVIOURS.label(p.behaviour), f"raised {type(exc).__name__} when built: {exc}") from exc
    if not callable(getattr(b, "command", None)) or not isinstance(getattr(b, "state", None), str):
        raise PluginError(BEHAVIOURS.label(p.behaviour), "built an object without command(senses) and a str state")
    return b
