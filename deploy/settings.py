"""One run's settings, built once from the CLI and handed, unchanged, to every backend.

`dsa sim` (in-process) and `dsa run` (Zenoh) take the same options (RunOptions: their flags
are deploy/cli/run_flags.py's, tests and sweeps name them as make_settings' keywords), and a
RunSettings travels to the world and agent processes as JSON
(`to_dict` / `from_dict`), so a sweep, a lockstep run over Zenoh and the in-process runner
of the same seed are configured identically. Impossible settings fail here, at start, with
one line that says what to change.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from dsa.agent.adversaries import parse_adversary
from dsa.agent.behaviours import BEHAVIOURS
from dsa.agent.firmware_params import FirmwareParams
from dsa.protocol import paper, shapes
from dsa.protocol.errors import SettingsError
from dsa.protocol.wire import MAX_ID
from dsa.world.scenario import get_scenario
from dsa.world.world_params import RadioParams, WorldParams

PHYSICS: dict[str, dict[str, Any]] = {
    "paper": {},
    "authors": {"robot_mass": paper.AUTHORS_ROBOT_MASS, "friction": 0.0},
}
"""Robot body presets (world settings): 'paper' is the paper's text (a 2 kg disk sliding with
friction); 'authors' is the authors' code (0.049 kg, no floor friction), for comparison only."""


def physics_name(w: WorldParams) -> str:
    """The PHYSICS preset a world's settings match, or 'custom'."""
    base = WorldParams()
    for name, over in PHYSICS.items():
        ref = {"robot_mass": base.robot_mass, "friction": base.friction, **over}
        if all(getattr(w, k) == v for k, v in ref.items()):
            return name
    return "custom"


@dataclass(frozen=True)
class RunSettings:
    scenario: str
    seed: int
    duration: float
    """Simulated seconds to run."""
    world: WorldParams
    firmware: FirmwareParams

    @property
    def n_ticks(self) -> int:
        return round(self.duration * self.world.physics_hz)

    def header(self) -> dict[str, Any]:
        """The settings every result reports, in the --json field names."""
        f, w = self.firmware, self.world
        return {
            "scenario": self.scenario,
            "behaviour": f.behaviour,
            "robots": w.n_robots,
            "arena_m": w.arena,
            "duration_s": self.duration,
            "seed": self.seed,
            "t_message_s": f.t_message,
            "comms_dwell_s": f.comms_dwell,
            "eager": f.eager,
            "first_message": f.first_message,
            "sigma_standin_m": f.sigma_standin,
            "reanchor": f.reanchor,
            "rw_collision": f.rw_collision,
            "velocity_sensor": w.velocity_sensor,
            "physics": physics_name(w),
            "carriers": w.n_carriers,
            "carrier_v_agg_m_s": w.carrier_v_agg,
            **({"shapes": [name for name, _ in w.shapes], "shape_interval_s": w.shape_interval} if w.shapes else {}),
            **({"radio_settings": w.radio.changed()} if not w.radio.perfect else {}),
            **({"adversaries": [f"{i}:{kind}" for i, kind in w.adversaries]} if w.adversaries else {}),
            **({"defence": f.defence} if f.defence != "none" else {}),
        }

    def to_dict(self) -> dict[str, Any]:
        return {"scenario": self.scenario, "seed": self.seed, "duration": self.duration,
                "world": self.world.to_dict(), "firmware": _jsonable(self.firmware.to_dict())}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> RunSettings:
        fw = dict(d["firmware"])
        fw["shapes"] = tuple((n, tuple((k, v) for k, v in kv)) for n, kv in fw.get("shapes", ()))
        return cls(d["scenario"], int(d["seed"]), float(d["duration"]),
                   WorldParams.from_dict(d["world"]), FirmwareParams.from_dict(fw))


def _jsonable(x: Any) -> Any:
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    return x


@dataclass(frozen=True)
class RunOptions:
    """One run as `dsa sim` and `dsa run` take it, before any check: the fields are their flags'
    dests and make_settings' keywords; :func:`settings_from_options` checks them and makes the
    RunSettings. The defaults are the flags' (but for ``duration``: each command has its own)."""

    scenario: str = "convergence"
    robots: int = paper.DEFAULT_ROBOTS
    arena: float = paper.DEFAULT_ARENA
    duration: float = 60.0
    """Simulated seconds."""
    seed: int = 1
    behaviour: str | None = None
    """rw, sf or ke; None: the scenario's."""
    t_message: float = paper.T_MESSAGE
    t_node: float = paper.T_NODE
    n_window: int = paper.N_WINDOW
    comms_dwell: float = 0.0
    eager: bool = False
    reanchor: str = "marginal"
    first_message: str = "creation"
    standin: float | None = None
    """Sigma [m] of a new outward factor's stand-in message; None: none (the paper's)."""
    rw_collision: str = FirmwareParams.rw_collision
    velocity_sensor: str = "moved"
    physics: str = "paper"
    """A PHYSICS preset."""
    carriers: int | None = None
    """None: the scenario's."""
    v_agg: float = 0.0
    shapes: str = ""
    """A DSA-SF schedule (protocol/shapes.py); "": the default one."""
    shape_interval: float = 60.0
    radio: Mapping[str, float] = field(default_factory=dict)
    """RadioParams settings by field name; the others are the paper's perfect radio's."""
    adversary: Sequence[str] = ()
    """ID:KIND[:ARG] items (agent/adversaries.py)."""
    defence: str = "none"


_PERFECT_RADIO = RadioParams()
RADIO_OPTIONS: tuple[tuple[str, str, str, str], ...] = (
    ("loss", "--radio-loss", "P", "independent loss probability per packet"),
    ("burst_fraction", "--radio-burst-fraction", "F",
     "bursty (Gilbert-Elliott) loss: fraction of time a link is in its bad state"),
    ("burst_s", "--radio-burst-s", "S", "mean duration of a bad state [s]"),
    ("burst_loss", "--radio-burst-loss", "P", "loss probability in the bad state"),
    ("edge_loss", "--radio-edge-loss", "P", "loss probability at the range limit (linear ramp)"),
    ("edge_width", "--radio-edge-width", "M", "width of that ramp inside the range [m]"),
    ("latency_s", "--radio-latency", "S", "extra one-way delay beyond one tick [s]"),
    ("jitter_s", "--radio-jitter", "S", "random extra delay, uniform in [0, S) [s]"),
    ("reorder", "--radio-reorder", "P", "probability a packet is held back so later ones overtake it"),
    ("reorder_s", "--radio-reorder-s", "S", "hold-back of a reordered packet [s]"),
    ("duplicate", "--radio-duplicate", "P", "probability a packet is delivered twice"),
    ("budget_bps", "--radio-budget", "B", "per-robot send budget [bytes/s], 0 = unlimited"),
    ("budget_burst_s", "--radio-budget-burst", "S", "depth of the budget's token bucket [s of budget]"),
)
"""(RadioParams field, flag, metavar, help): the CLI's radio options; make_settings' keywords
and sweep spec keys are the flags' dests (radio_loss, radio_latency, radio_budget, ...)."""


def radio_dest(flag: str) -> str:
    """A radio flag's dest: --radio-loss -> radio_loss."""
    return flag.lstrip("-").replace("-", "_")


RADIO_DESTS: dict[str, str] = {radio_dest(flag): name for name, flag, *_ in RADIO_OPTIONS}
"""make_settings' radio keywords -> RadioParams fields."""


def run_options(**kw: Any) -> RunOptions:
    """RunOptions from keywords named like the flags' dests (radio_loss, ... for the radio
    settings); an unknown one is a SettingsError."""
    known = {f.name for f in dataclasses.fields(RunOptions)} - {"radio"}
    plain: dict[str, Any] = {}
    radio: dict[str, Any] = {}
    for k, v in kw.items():
        if k in RADIO_DESTS:
            radio[RADIO_DESTS[k]] = v
        elif k in known:
            plain[k] = v
        else:
            raise SettingsError(f"unknown setting '{k}'")
    return RunOptions(**plain, radio=radio)


def setting_defaults(duration: float = RunOptions.duration) -> dict[str, Any]:
    """Every make_settings keyword with its default (a radio keyword's is the perfect radio's)."""
    o = RunOptions(duration=duration)
    d = {f.name: getattr(o, f.name) for f in dataclasses.fields(RunOptions) if f.name != "radio"}
    return {**d, **{dest: getattr(_PERFECT_RADIO, name) for dest, name in RADIO_DESTS.items()}}


def settings_from_options(o: RunOptions) -> RunSettings:
    """The RunSettings of these options; SettingsError, in one line naming the flag, if one is impossible."""
    scen = get_scenario(o.scenario)
    from dsa.shells.server_settings import check_duration

    check_duration(o.duration)
    if not 1 <= o.robots <= MAX_ID + 1:
        raise SettingsError(f"--robots must be from 1 to {MAX_ID + 1} (ids fit the wire's 16-bit field), "
                            f"not {o.robots}")
    if o.seed < 0:
        raise SettingsError(f"--seed must be >= 0, not {o.seed}")
    behaviour = o.behaviour or scen.behaviour
    if behaviour not in BEHAVIOURS:
        raise SettingsError(f"unknown behaviour '{behaviour}': choose from {', '.join(BEHAVIOURS)}")
    schedule = shapes.parse_schedule(o.shapes)
    if o.physics not in PHYSICS:
        raise SettingsError(f"unknown physics '{o.physics}': choose from {', '.join(PHYSICS)}")
    overrides: dict[str, Any] = {"n_robots": o.robots, "arena": o.arena, "carrier_v_agg": o.v_agg,
                                 "shape_interval": o.shape_interval, "velocity_sensor": o.velocity_sensor,
                                 **PHYSICS[o.physics]}
    if o.carriers is not None:
        overrides["n_carriers"] = o.carriers
    if o.scenario == "shapes" or behaviour == "sf":  # the world scores what the robots form
        overrides["shapes"] = shapes.schedule_or_default(schedule)
    radio = RadioParams.from_dict(o.radio)
    if not radio.perfect:
        overrides["radio"] = radio
    adversaries = [parse_adversary(a) for a in o.adversary]
    if adversaries:
        overrides["adversaries"] = tuple(adversaries)
    world = scen.params(overrides)
    firmware = FirmwareParams(
        n_robots=o.robots, t_message=o.t_message, t_node=o.t_node, n_window=o.n_window,
        comms_dwell=o.comms_dwell, eager=o.eager, reanchor=o.reanchor, behaviour=behaviour,
        rw_collision=o.rw_collision, first_message=o.first_message, sigma_standin=o.standin,
        n_carriers=world.n_carriers, shapes=schedule,
        shape_interval=o.shape_interval, defence=o.defence,
    )
    return RunSettings(o.scenario, o.seed, float(o.duration), world, firmware)


def make_settings(scenario: str = "convergence", seed: int = 1, duration: float = 60.0,
                  **kw: Any) -> RunSettings:
    """Settings from keyword arguments named like the CLI options (for tests and sweeps)."""
    return settings_from_options(run_options(scenario=scenario, seed=seed, duration=duration, **kw))


def replace_firmware(s: RunSettings, **kw: Any) -> RunSettings:
    return dataclasses.replace(s, firmware=dataclasses.replace(s.firmware, **kw))
