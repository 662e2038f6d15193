"""WorldParams: every setting of the world, under the paper's names and in SI units.

Source: Jones & Hauert, "Distributed Spatial Awareness for Robot Swarms", Table 2 and the
Methods section; the numbers themselves live once in protocol/paper.py. The settings the
paper does not fix (ground friction, controller gains, placement gap, metrics sample rate)
are ours and are documented here.

Rule: unknown settings are errors. `WorldParams.from_dict` raises SettingsError naming the
first unknown key; impossible values raise SettingsError from the constructor.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

from dsa.protocol import paper
from dsa.protocol import plugins as _plugins
from dsa.protocol import shapes as _shapes
from dsa.protocol.errors import SettingsError

VELOCITY_SENSORS = ("moved", "post_step")
"""world setting velocity_sensor: see WorldParams.velocity_sensor."""
GRAVITY = 9.81
"""Gravity used for the top-down friction limit [m/s^2]."""

# --- the radio (one block: RadioParams and its checks) -------------------------------------


MAX_ARENA = 10_000.0
"""Largest arena side [m]. Why a bound: no swarm of 0xFFFF robots needs more (at the paper's
density they fill a 405 m square), and a setting of 1e8 m is a typo to be told about, not a
world to build."""


@dataclass(frozen=True, slots=True)
class RadioParams:
    """The ether between robots. Every default is the paper's perfect radio: each packet to a
    robot in range arrives in the next tick's frame, and nothing draws a random number.

    Causes act in this order on every packet a robot sends (world/radio.py):
    send budget -> range gate (send time) -> channel loss (independent, Gilbert-Elliott
    burst, range edge) -> delay (latency, jitter, reordering) -> duplication.
    """

    loss: float = 0.0
    """Independent loss: probability that a packet in range is lost, per packet."""
    burst_fraction: float = 0.0
    """Gilbert-Elliott bursty loss: long-run fraction of the time a link (a pair of robots,
    both directions) spends in its bad state, from the link's first use on. 0 = no bursts.
    A packet sent at a time independent of the link's state is lost with burst_fraction *
    burst_loss; an answer to a request that got through far less often, so a run's
    per-packet loss is lower (world/radio.py rule 7)."""
    burst_s: float = 0.5
    """Gilbert-Elliott: mean duration of a bad state [s] (geometric in ticks)."""
    burst_loss: float = 1.0
    """Gilbert-Elliott: loss probability of a packet sent while its link is bad."""
    edge_loss: float = 0.0
    """Distance-dependent loss: probability of loss at the range limit r_link..."""
    edge_width: float = 0.1
    """... falling linearly to 0 at r_link - edge_width [m]."""
    latency_s: float = 0.0
    """Extra one-way delay beyond the one tick of the paper's radio [s], rounded to ticks."""
    jitter_s: float = 0.0
    """Random extra delay, uniform in [0, jitter_s) [s], drawn per packet (so packets on one
    link can overtake each other)."""
    reorder: float = 0.0
    """Probability that a packet is held back by reorder_s, so that later ones overtake it."""
    reorder_s: float = 0.2
    """Hold-back of a reordered packet [s] (two exchange periods at the paper's t_message)."""
    duplicate: float = 0.0
    """Probability that a delivered packet is delivered a second time (its own delay draw)."""
    budget_bps: float = 0.0
    """Per-robot send budget [bytes/s], a Bluetooth-like cap; 0 = unlimited. A token bucket:
    a packet larger than the tokens left is not sent (dropped and counted)."""
    budget_burst_s: float = 1.0
    """Depth of the send budget's bucket, in seconds of budget (it starts full)."""
    model: str = ""
    """A radio model by name (protocol/plugins.py, group dsa.radio_models; world/radio.py
    make_radio), given these settings; "": the perfect radio for the defaults, else 'model'."""

    def __post_init__(self) -> None:
        if not isinstance(self.model, str):
            raise SettingsError(f"radio setting model must be a radio model's name, not {self.model!r}")
        if self.model:
            _plugins.registry("radio_model").check_name(self.model)
        for name in ("loss", "burst_fraction", "burst_loss", "edge_loss", "reorder", "duplicate"):
            _check_radio_float(self, name, hi=1.0)
        for name in ("edge_width", "burst_s", "budget_burst_s", "reorder_s"):
            _check_radio_float(self, name, positive=True)
        for name in ("latency_s", "jitter_s", "budget_bps"):
            _check_radio_float(self, name)
        if self.loss >= 1.0 or self.burst_fraction >= 1.0:
            raise SettingsError("radio loss and burst_fraction must be below 1 (nothing would ever arrive)")

    @property
    def perfect(self) -> bool:
        """True for the paper's radio: no loss, no delay beyond one tick, no cap."""
        return self == _PERFECT

    def changed(self) -> dict[str, float]:
        """The settings that differ from the perfect radio (for headers and labels)."""
        return {f.name: getattr(self, f.name) for f in fields(self)
                if getattr(self, f.name) != getattr(_PERFECT, f.name)}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> RadioParams:
        known = {f.name for f in fields(cls)}
        for key in d:
            if key not in known:
                raise SettingsError(f"unknown radio setting '{key}': known are {', '.join(sorted(known))}")
        return cls(**dict(d))


def _check_radio_float(p: RadioParams, name: str, positive: bool = False, hi: float | None = None) -> None:
    v = getattr(p, name)
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise SettingsError(f"radio setting {name} must be a number, not {v!r}")
    v = float(v)
    object.__setattr__(p, name, v)
    if not math.isfinite(v) or (v <= 0 if positive else v < 0) or (hi is not None and v > hi):
        rng = f"in [0, {hi:g}]" if hi is not None else ("> 0" if positive else ">= 0")
        raise SettingsError(f"radio setting {name}={v:g} must be {rng}")


_PERFECT = RadioParams()


def _check_radio_and_adversaries(p: WorldParams) -> None:
    """Normalise radio (a mapping becomes RadioParams) and adversaries (JSON lists become
    tuples); the ids are checked against n_robots in WorldParams' own checks."""
    r = p.radio
    if isinstance(r, Mapping):
        object.__setattr__(p, "radio", RadioParams.from_dict(r))
    elif not isinstance(r, RadioParams):
        raise SettingsError(f"world setting radio must be radio settings, not {r!r}")
    try:
        adv = tuple((int(i), str(kind)) for i, kind in p.adversaries)
    except (TypeError, ValueError):
        raise SettingsError(
            f"world setting adversaries must be ((robot id, kind), ...), not {p.adversaries!r}") from None
    ids = [i for i, _ in adv]
    if len(set(ids)) != len(ids):
        raise SettingsError(f"adversaries name a robot twice: {sorted(ids)}")
    n = p.n_robots if isinstance(p.n_robots, int) else 0
    bad = [i for i in ids if not 0 <= i < n]
    if bad:
        raise SettingsError(f"adversary id {bad[0]} is not a robot of this swarm (ids 0..{n - 1})")
    object.__setattr__(p, "adversaries", tuple(sorted(adv)))



@dataclass(frozen=True, slots=True)
class WorldParams:
    """The world's settings. Defaults: the paper's 10 robots in a 5 m arena."""

    # --- swarm and arena ------------------------------------------------------------
    n_robots: int = paper.DEFAULT_ROBOTS
    """Number of robots."""
    arena: float = paper.DEFAULT_ARENA
    """Arena side [m]; the arena is the square [-arena/2, arena/2]^2 in world coordinates."""
    physics_hz: float = paper.PHYSICS_HZ
    """Physics and sensing rate [Hz]; one TickFrame per robot per tick."""

    # --- sensing (Table 2) ------------------------------------------------------------
    r_sense: float = paper.R_SENSE
    """Sense and radio range [m], from own centre to the other body's edge."""
    sigma_velocity: float = paper.SIGMA_VELOCITY
    """Velocity noise: v_sense = v * N(1, sigma_velocity^2) per component per tick."""
    sigma_position: float = paper.SIGMA_POSITION
    """Relative position noise [m]: additive N(0, sigma_position^2) per component."""

    # --- robot body and drive --------------------------------------------------------
    robot_mass: float = paper.ROBOT_MASS
    """Robot mass [kg]."""
    robot_diameter: float = paper.ROBOT_DIAMETER
    """Robot body diameter [m]."""
    v_max: float = paper.V_MAX
    """Commanded speeds are clamped to this [m/s]."""
    friction: float = 0.5
    """Ground friction coefficient mu (ours): friction force limit mu * m * g."""
    k_velocity: float = 10.0
    """Velocity controller gain [1/s] (ours): F = m * k_velocity * (v_cmd - v) + feed-forward."""
    max_drive_force: float = 40.0
    """Drive force limit [N] (ours), above the friction limit (9.81 N at the defaults)."""
    velocity_sensor: str = "moved"
    """What v_sense measures: 'moved' (default), the velocity that moved the robot over the
    last tick, as the paper's Box2D (velocities integrated first) gives it; 'post_step',
    pymunk's velocity after the step, which is the next tick's and so runs p_robot one tick
    ahead of the ground truth (kept only to measure that; world/arena.py rule 5)."""
    collision_slop: float = 0.002
    """pymunk collision slop [m]."""
    solver_iterations: int = 10
    """pymunk solver iterations per step."""
    placement_gap: float = 0.05
    """Minimum free gap between robots, and between a robot and a wall, at start [m]."""
    packing_fraction: float = 0.4
    """Reject up front when robots (each grown by half the gap) would cover more of the arena."""

    # --- carriers (logistics application) -------------------------------------------
    n_carriers: int = 0
    """Number of carriers (squares, sensor-only: robots pass through them)."""
    carrier_size: float = paper.CARRIER_SIZE
    """Carrier side [m]."""
    carrier_v_agg: float = 0.0
    """Aggregate mean carrier speed [m/s]: one carrier at a time moves at v_agg * n_carriers."""
    carrier_move_distance: float = paper.CARRIER_MOVE_DISTANCE
    """Distance of one carrier relocation [m]."""

    # --- shapes (shape-formation application) ----------------------------------------
    shapes: tuple[tuple[str, tuple[tuple[str, float], ...]], ...] = ()
    """DSA-SF schedule the world scores against: ((shape name, ((param, value), ...)), ...),
    the same value the firmware gets (protocol/shapes.py). Empty: no shape metrics."""
    shape_interval: float = 60.0
    """Seconds each shape of the schedule is held [s] (shared clock, as in the firmware)."""
    shape_form_level: float = 0.8
    """A shape is 'formed' when the in-shape fraction first climbs this share of the way from
    the random-placement level to the shape's steady level (docs/decisions.md#d25)."""
    shape_enrichment_level: float = 3.0
    """A shape has formed when its enrichment (in-shape fraction / the shape's area share)
    reaches this and holds it for 5 s (world/shape_metrics.py; docs/decisions.md#d98)."""

    # --- metrics --------------------------------------------------------------------
    metrics_hz: float = 10.0
    """Sample rate of the time series and robot rows [Hz]; r_error is still computed every tick."""
    conv_threshold: float | None = None
    """r_error threshold for t_conv and t_settle [m]; None means 2 * sigma_position."""
    conv_ticks: int = paper.CONV_TICKS
    """t_conv: r_error below the threshold on this many ticks in total."""
    settle_seconds: float = paper.SETTLE_SECONDS
    """t_settle: start of the first stretch of this length that stays below the threshold [s]."""
    beta: float = paper.BETA
    """Proxy convergence constant, for the beta check (the firmware applies it)."""
    metrics: tuple[str, ...] = ()
    """Per-tick metric plugins by name (protocol/plugins.py, group dsa.metrics; world/metrics.py
    TickMetric), sampled with the time series: their columns follow the built-in ones."""

    # --- radio and adversaries (the ether; defaults: the paper's perfect radio) ----------
    radio: RadioParams = RadioParams()
    """The radio model between robots (RadioParams below; a mapping is accepted)."""
    adversaries: tuple[tuple[int, str], ...] = ()
    """Robots whose firmware is an adversary variant (agent/adversaries.py), as (robot id,
    kind) pairs, e.g. ((3, "spoof:1"),). The world treats them like any robot; the metrics
    report the honest robots apart and the recorder marks them."""

    def __post_init__(self) -> None:
        _check_radio_and_adversaries(self)
        _check_int(self, "n_robots", lo=1, hi=0xFFFF)
        _check_int(self, "n_carriers", lo=0, hi=0xFFFF)
        _check_int(self, "solver_iterations", lo=1)
        _check_int(self, "conv_ticks", lo=1)
        for name in ("arena", "physics_hz", "r_sense", "robot_mass", "robot_diameter", "v_max",
                     "k_velocity", "max_drive_force", "collision_slop", "carrier_size",
                     "carrier_move_distance", "metrics_hz", "settle_seconds", "beta"):
            _check_float(self, name, positive=True)
        for name in ("sigma_velocity", "sigma_position", "friction", "placement_gap", "carrier_v_agg"):
            _check_float(self, name, positive=False)
        if self.arena > MAX_ARENA:
            raise SettingsError(f"world setting arena={self.arena:g} m is beyond the {MAX_ARENA:g} m this world "
                                f"simulates: use a smaller --arena")
        _check_float(self, "packing_fraction", positive=True)
        _check_float(self, "shape_interval", positive=True)
        _check_float(self, "shape_form_level", positive=True)
        _check_float(self, "shape_enrichment_level", positive=True)
        if self.shape_form_level >= 1.0:
            raise SettingsError(f"world setting shape_form_level={self.shape_form_level:g} must be below 1")
        object.__setattr__(self, "shapes", _check_schedule(self.shapes))
        if not isinstance(self.metrics, (list, tuple)) or not all(isinstance(m, str) for m in self.metrics):
            raise SettingsError(f"world setting metrics must be metric names, not {self.metrics!r}")
        object.__setattr__(self, "metrics", tuple(_plugins.registry("metric").check_name(m) for m in self.metrics))
        if len(set(self.metrics)) != len(self.metrics):
            raise SettingsError(f"world setting metrics names a metric twice: {', '.join(self.metrics)}")
        if self.velocity_sensor not in VELOCITY_SENSORS:
            raise SettingsError(f"world setting velocity_sensor={self.velocity_sensor!r}: "
                                f"use {' or '.join(VELOCITY_SENSORS)}")
        if self.packing_fraction > 0.9:
            raise SettingsError(
                f"packing_fraction {self.packing_fraction:g} is above 0.9: disks cannot pack so densely")
        if self.conv_threshold is not None:
            _check_float(self, "conv_threshold", positive=True)
        if self.metrics_hz > self.physics_hz:
            raise SettingsError(
                f"metrics_hz {self.metrics_hz:g} exceeds physics_hz {self.physics_hz:g}: use a lower --metrics-hz")
        if self.n_carriers and self.arena - self.carrier_size <= 0:
            raise SettingsError(
                f"carriers of {self.carrier_size:g} m do not fit a {self.arena:g} m arena: use a larger --arena")
        if self.n_carriers and self.carrier_v_agg > 0 and \
                (self.arena - self.carrier_size) * math.sqrt(2) < self.carrier_move_distance:
            need = self.carrier_move_distance / math.sqrt(2) + self.carrier_size
            raise SettingsError(
                f"moving carriers need room for a {self.carrier_move_distance:g} m move: "
                f"use --arena {math.ceil(need * 10) / 10:.1f} or more")

    # --- derived --------------------------------------------------------------------

    @property
    def dt(self) -> float:
        """Physics tick [s]."""
        return 1.0 / self.physics_hz

    @property
    def robot_radius(self) -> float:
        return 0.5 * self.robot_diameter

    @property
    def r_link(self) -> float:
        """Centre-to-centre range for sensing and radio between robots [m]: r_sense + radius."""
        return self.r_sense + self.robot_radius

    @property
    def conv_threshold_m(self) -> float:
        """The t_conv / t_settle threshold [m]: conv_threshold, or 2 * sigma_position."""
        return self.conv_threshold if self.conv_threshold is not None else 2.0 * self.sigma_position

    @property
    def sample_every(self) -> int:
        """Ticks between metrics samples."""
        return max(1, round(self.physics_hz / self.metrics_hz))

    # --- construction ---------------------------------------------------------------

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> WorldParams:
        """Build from a mapping of settings; an unknown key is a SettingsError naming it."""
        known = {f.name for f in fields(cls)}
        for key in d:
            if key not in known:
                raise SettingsError(f"unknown world setting '{key}': known are {', '.join(sorted(known))}")
        return cls(**dict(d))

    def to_dict(self) -> dict[str, Any]:
        """JSON-able settings (round-trips through from_dict)."""
        return dataclasses.asdict(self)

    def replace(self, **changes: Any) -> WorldParams:
        """A copy with some settings changed; unknown names are a SettingsError."""
        return WorldParams.from_dict({**self.to_dict(), **changes})


def _check_schedule(schedule: Any) -> tuple[tuple[str, tuple[tuple[str, float], ...]], ...]:
    """Normalise a shape schedule (tuples or JSON lists) and check every name and parameter."""
    if isinstance(schedule, str):
        return _shapes.parse_schedule(schedule)
    try:
        out = tuple((str(name), tuple((str(k), float(v)) for k, v in kv)) for name, kv in schedule)
    except (TypeError, ValueError):
        raise SettingsError(
            f"world setting shapes must be ((name, ((param, value), ...)), ...), not {schedule!r}") from None
    for name, kv in out:
        _shapes.shape_function(name, dict(kv))
    return out


def _check_int(p: WorldParams, name: str, lo: int, hi: int | None = None) -> None:
    v = getattr(p, name)
    if isinstance(v, bool) or not isinstance(v, int):
        if isinstance(v, float) and v.is_integer():
            object.__setattr__(p, name, int(v))
            v = int(v)
        else:
            raise SettingsError(f"world setting {name} must be an integer, not {v!r}")
    if v < lo or (hi is not None and v > hi):
        rng = f">= {lo}" if hi is None else f"in {lo}..{hi}"
        raise SettingsError(f"world setting {name}={v} must be {rng}")


def _check_float(p: WorldParams, name: str, positive: bool) -> None:
    v = getattr(p, name)
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise SettingsError(f"world setting {name} must be a number, not {v!r}")
    v = float(v)
    object.__setattr__(p, name, v)
    if not math.isfinite(v) or (v <= 0 if positive else v < 0):
        raise SettingsError(f"world setting {name}={v:g} must be {'> 0' if positive else '>= 0'}")
