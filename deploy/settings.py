"""One run's settings, built once from the CLI and handed, unchanged, to every backend.

`dsa sim` (in-process) and `dsa run` (Zenoh) take the same options (RunOptions: their flags
are deploy/cli/run_flags.py's, tests and sweeps name them as make_settings' keywords), and a
RunSettings travels to the world and agent processes as JSON
(`to_dict` / `from_dict`), so a sweep, a lockstep run over Zenoh and the in-process runner
of the same seed are configured identically. Impossible settings fail here, at start, with
one line that says what to change.

Rule 1: the keyword names (SETTING_NAMES: RunOptions' fields, the radio ones as the flags'
dests radio_loss, ...) are the one vocabulary of a run's setup: make_settings' and
dsa.settings' keywords, the keys of a run file (TOML) and of metrics.json's "config", and
the sweeps' spec keys. A value is checked against its field's type (check_setting) and an
unknown name is a one-line SettingsError naming the closest known one.
Rule 2: :func:`options_of` writes RunSettings back as those keywords; when they would not
rebuild the very same settings (params changed by hand beyond the options), it says so.
Rule 3: this module is callable: `dsa.settings(**kw)` is keyword_settings (see _CallableModule).
"""

from __future__ import annotations

import dataclasses
import difflib
import numbers
import sys
import types
import typing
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
            **({"sf_alone": f.sf_alone, "sf_aggregate": f.sf_aggregate} if f.behaviour == "sf" else {}),
            **({"radio_settings": w.radio.changed()} if not w.radio.perfect else {}),
            **({"adversaries": [f"{i}:{kind}" for i, kind in w.adversaries]} if w.adversaries else {}),
            **({"defence": f.defence} if f.defence != "none" else {}),
            **({"metrics": list(w.metrics)} if w.metrics else {}),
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
    sf_alone: str = FirmwareParams.sf_alone
    sf_aggregate: str = FirmwareParams.sf_aggregate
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
    radio_model: str = ""
    """A radio-model plugin by name (RadioParams.model, world/radio.py); "": by the radio settings."""
    metric: Sequence[str] = ()
    """Per-tick metric plugins by name (WorldParams.metrics, world/tick_metrics.py)."""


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


RUN_DURATION = 180.0
"""`dsa sim`'s and `dsa run`'s default duration [s], and dsa.settings' (long enough for the default
seed to converge; make_settings keeps 60 s for tests and sweeps)."""


def run_options(**kw: Any) -> RunOptions:
    """RunOptions from keywords named like the flags' dests (radio_loss, ... for the radio
    settings), each checked against its type (check_setting); an unknown one is a SettingsError
    naming the closest known one (rule 1)."""
    plain: dict[str, Any] = {}
    radio: dict[str, Any] = {}
    for k, v in kw.items():
        v = check_setting(k, v)
        if k in RADIO_DESTS:
            radio[RADIO_DESTS[k]] = v
        else:
            plain[k] = v
    return RunOptions(**plain, radio=radio)


def flag_of(name: str) -> str:
    """A setting's command-line flag: t_message -> --t-message, radio_budget -> --radio-budget."""
    return "--" + name.replace("_", "-")


def closest_setting(name: str, names: Sequence[str] | None = None) -> str | None:
    """The known setting name nearest to ``name`` (a flag spelling, --t-message, finds t_message)."""
    names = list(SETTING_NAMES if names is None else names)
    plain = str(name).lstrip("-").replace("-", "_")
    if plain in names:
        return plain
    close = difflib.get_close_matches(plain, names, n=1, cutoff=0.6)
    return close[0] if close else None


def unknown_setting(name: str, where: str = "") -> str:
    """The one-line message for an unknown setting name (``where``: e.g. " in run.toml")."""
    near = closest_setting(name)
    hint = f": did you mean '{near}'?" if near else " (the settings are `dsa sim --help`'s options by their dest names)"
    return f"unknown setting '{name}'{where}{hint}"


def _kinds() -> dict[str, tuple[type, bool]]:
    """Setting name -> (value type, whether None is allowed), from RunOptions' annotations."""
    hints = typing.get_type_hints(RunOptions)
    out: dict[str, tuple[type, bool]] = {}
    for f in dataclasses.fields(RunOptions):
        if f.name == "radio":
            continue
        hint = hints[f.name]
        args = typing.get_args(hint)
        optional = type(None) in args
        base = next(a for a in args if a is not type(None)) if optional else hint
        out[f.name] = (list if typing.get_origin(base) is not None else base, optional)
    out.update(dict.fromkeys(RADIO_DESTS, (float, False)))
    return out


def check_setting(name: str, v: Any) -> Any:
    """A setting's value checked against its type, the way argparse types the flag: an int is a
    float where a float is wanted, a whole float an int; a bool is never a number; a repeatable
    flag's setting (``adversary``, ``metric``) takes one string or a list of them. SettingsError
    in one line, naming the flag."""
    if name not in _KINDS:
        raise SettingsError(unknown_setting(name))
    kind, optional = _KINDS[name]
    flag = flag_of(name)
    if v is None:
        if optional:
            return None
        raise SettingsError(f"{flag} needs a value (None is only for {', '.join(k for k, (_, o) in _KINDS.items() if o)})")
    if kind is bool:
        if isinstance(v, bool) or type(v).__name__ == "bool_":  # numpy's bool_ too
            return bool(v)
        raise SettingsError(f"{flag} must be true or false, not {v!r}")
    if kind is int:
        if not isinstance(v, bool) and isinstance(v, numbers.Integral):
            return int(v)
        if not isinstance(v, bool) and isinstance(v, numbers.Real) and float(v).is_integer():
            return int(float(v))
        raise SettingsError(f"{flag} must be a whole number, not {v!r}")
    if kind is float:
        if not isinstance(v, bool) and isinstance(v, numbers.Real):
            return float(v)
        raise SettingsError(f"{flag} must be a number, not {v!r}")
    if kind is str:
        if isinstance(v, str):
            return v
        raise SettingsError(f"{flag} must be a string, not {v!r}")
    items = [v] if isinstance(v, str) else v
    if isinstance(items, (list, tuple)) and all(isinstance(x, str) for x in items):
        return list(items)
    what = "ID:KIND[:ARG] strings" if name == "adversary" else "names"
    raise SettingsError(f"{flag} must be a list of {what}, not {v!r}")


def setting_defaults(duration: float = RunOptions.duration) -> dict[str, Any]:
    """Every make_settings keyword with its default (a radio keyword's is the perfect radio's)."""
    o = RunOptions(duration=duration)
    d = {f.name: getattr(o, f.name) for f in dataclasses.fields(RunOptions) if f.name != "radio"}
    return {**d, **{dest: getattr(_PERFECT_RADIO, name) for dest, name in RADIO_DESTS.items()}}


SETTING_NAMES: tuple[str, ...] = tuple(setting_defaults())
"""Every run setting by its keyword name, in RunOptions' order, the radio ones last (rule 1)."""
_KINDS = _kinds()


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
    if o.radio_model:
        overrides["radio"] = dataclasses.replace(radio, model=o.radio_model)
    if o.metric:
        overrides["metrics"] = tuple(o.metric)
    world = scen.params(overrides)
    firmware = FirmwareParams(
        n_robots=o.robots, t_message=o.t_message, t_node=o.t_node, n_window=o.n_window,
        comms_dwell=o.comms_dwell, eager=o.eager, reanchor=o.reanchor, behaviour=behaviour,
        rw_collision=o.rw_collision, first_message=o.first_message, sigma_standin=o.standin,
        sf_alone=o.sf_alone, sf_aggregate=o.sf_aggregate, n_carriers=world.n_carriers, shapes=schedule,
        shape_interval=o.shape_interval, defence=o.defence,
    )
    return RunSettings(o.scenario, o.seed, float(o.duration), world, firmware)


def make_settings(scenario: str = "convergence", seed: int = 1, duration: float = 60.0,
                  **kw: Any) -> RunSettings:
    """Settings from keyword arguments named like the CLI options (for tests and sweeps)."""
    return settings_from_options(run_options(scenario=scenario, seed=seed, duration=duration, **kw))


def keyword_settings(**kw: Any) -> RunSettings:
    """`dsa.settings(**kw)`: RunSettings from setting keywords (SETTING_NAMES), with the defaults of
    `dsa sim` (a duration of RUN_DURATION); the same checks and one-line messages as the CLI's."""
    return settings_from_options(run_options(**{"duration": RUN_DURATION, **kw}))


def replace_firmware(s: RunSettings, **kw: Any) -> RunSettings:
    return dataclasses.replace(s, firmware=dataclasses.replace(s.firmware, **kw))


def _schedule_text(schedule: Sequence[tuple[str, Sequence[tuple[str, float]]]]) -> str:
    """A parsed DSA-SF schedule as --shapes writes it (protocol/shapes.py parse_schedule's inverse)."""
    return ",".join(":".join([name, *(f"{k}={v!r}" for k, v in params)]) for name, params in schedule)


def options_of(s: RunSettings) -> tuple[dict[str, Any], bool]:
    """(every setting of ``s`` by its keyword name, whether those keywords rebuild ``s`` exactly).

    Resolved: the behaviour and the carriers are the ones the run had (the scenario's when
    the options left them unset), so a scenario's later defaults do not change a rerun. Not
    exact when ``s`` was changed beyond what the options can say (rule 2: e.g. a parameter
    replaced by hand); the keywords are then the nearest they can say."""
    f, w = s.firmware, s.world
    values: dict[str, Any] = {
        "scenario": s.scenario, "robots": w.n_robots, "arena": w.arena, "duration": s.duration, "seed": s.seed,
        "behaviour": f.behaviour, "t_message": f.t_message, "t_node": f.t_node, "n_window": f.n_window,
        "comms_dwell": f.comms_dwell, "eager": f.eager, "reanchor": f.reanchor, "first_message": f.first_message,
        "standin": f.sigma_standin, "rw_collision": f.rw_collision, "sf_alone": f.sf_alone,
        "sf_aggregate": f.sf_aggregate, "velocity_sensor": w.velocity_sensor, "physics": physics_name(w),
        "carriers": w.n_carriers, "v_agg": w.carrier_v_agg,
        "shapes": _schedule_text(f.shapes), "shape_interval": f.shape_interval,
        "adversary": [f"{i}:{kind}" for i, kind in w.adversaries], "defence": f.defence,
        "radio_model": w.radio.model, "metric": list(w.metrics),
        **{dest: getattr(w.radio, name) for dest, name in RADIO_DESTS.items()},
    }
    out = {k: values[k] for k in SETTING_NAMES}
    try:
        exact = settings_from_options(run_options(**out)) == s
    except SettingsError:
        exact = False
    return out, exact


class _CallableModule(types.ModuleType):
    """Rule 3. `dsa.settings(**kw)` builds RunSettings (keyword_settings). Why the module itself:
    importing this submodule sets the package's attribute `settings` to it (Python's import
    system does, whatever the package's own `settings` was), so `dsa.settings` is this module
    once anything imported it; calling it must still build settings."""

    def __call__(self, **kw: Any) -> RunSettings:
        return keyword_settings(**kw)


sys.modules[__name__].__class__ = _CallableModule
