"""The run flags of `dsa sim`, `dsa run` and `dsa world`: deploy/settings.py's RunOptions, by
dest name, and the RunSettings they make.

Rule: `--config FILE` (a TOML run file or a metrics.json, deploy/config.py) gives any setting by
its keyword name; a flag given on the command line overrides the file, a flag left at its
default does not (each run flag notes in the namespace that it was given: GIVEN)."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from dsa.agent.adversaries import ADVERSARIES
from dsa.agent.behaviours import BEHAVIOURS
from dsa.agent.firmware_params import FIRST_MESSAGES, RW_COLLISIONS, SF_AGGREGATE, SF_ALONE, FirmwareParams
from dsa.protocol import shapes
from dsa.settings import (
    PHYSICS,
    RADIO_OPTIONS,
    SETTING_NAMES,
    RunOptions,
    RunSettings,
    radio_dest,
    run_options,
    setting_defaults,
    settings_from_options,
)
from dsa.shells.step_watch import DEFAULT_PLUGIN_TIMEOUT
from dsa.world.radio import RADIO_MODELS
from dsa.world.scenario import scenario_names
from dsa.world.tick_metrics import METRICS
from dsa.world.world_params import VELOCITY_SENSORS, RadioParams


def add_run_arguments(p: argparse.ArgumentParser, *, duration: float) -> None:
    """The options shared by `dsa sim` and `dsa run` (RunOptions' fields, with its defaults)."""
    d = RunOptions(duration=duration)
    g = p.add_argument_group("run file")
    g.add_argument("--config", metavar="FILE",
                   help="take the settings from FILE: a TOML run file (keys: the settings' dest names, e.g. robots, "
                   "t_message, radio_loss) or a run's metrics.json (reruns it); options given here override it "
                   "(docs/api.md)")
    g = p.add_argument_group("swarm and scenario")
    g.add_argument("--scenario", default=d.scenario, help=f"one of: {', '.join(scenario_names())}")
    g.add_argument("--robots", type=int, default=d.robots, help="number of robots")
    g.add_argument("--arena", type=float, default=d.arena, help="arena side [m]")
    g.add_argument("--duration", type=float, default=d.duration, help="simulated seconds")
    g.add_argument("--seed", type=int, default=d.seed, help="run seed (world and every robot derive theirs from it)")
    g.add_argument("--behaviour", default=d.behaviour,
                   help=f"robot behaviour, one of: {', '.join(BEHAVIOURS)} (plugins too: `dsa plugins`; default: "
                   "the scenario's: convergence rw, shapes sf, logistics ke)")
    g = p.add_argument_group("GBP (paper Table 2 defaults)")
    g.add_argument("--t-message", type=float, default=d.t_message, help="GBP update and exchange period [s]")
    g.add_argument("--t-node", type=float, default=d.t_node, help="variable creation interval [s]")
    g.add_argument("--n-window", type=int, default=d.n_window, help="variables kept per robot")
    g.add_argument("--comms-dwell", type=float, default=d.comms_dwell,
                   help="seconds before asking the same robot again (paper: 0; authors' later code: 1)")
    g.add_argument("--eager", action="store_true", help="recompute outward messages as soon as a reply arrives")
    g.add_argument("--reanchor", choices=("marginal", "belief"), default=d.reanchor,
                   help="anchor of the new oldest variable on prune (docs/decisions.md)")
    g.add_argument("--first-message", choices=FIRST_MESSAGES, default=d.first_message,
                   help="when a new outward factor computes its first message to the peer: at creation "
                   "(default, as the paper's example) or when first fired at random (for comparison)")
    g.add_argument("--standin", type=float, default=d.standin, metavar="SIGMA",
                   help="give a new outward factor a weak stand-in message of this sigma [m] until the "
                   "peer's belief arrives (the paper has none; for comparison)")
    g.add_argument("--rw-collision", choices=RW_COLLISIONS, default=d.rw_collision,
                   help="DSA-RW on a collision: 'contact' reflects the heading about the contact normal "
                   "when a contact begins, 'reflect' when the own velocity sensor shows the robot blocked, "
                   f"'push' keeps pushing (default {FirmwareParams.rw_collision}; docs/decisions.md)")
    g.add_argument("--sf-alone", choices=SF_ALONE, default=d.sf_alone,
                   help="DSA-SF in the shape with no neighbour in view: 'walk' on at v_slow, or 'keep' the "
                   f"heading (default {FirmwareParams.sf_alone}; docs/decisions.md#d99)")
    g.add_argument("--sf-aggregate", choices=SF_AGGREGATE, default=d.sf_aggregate,
                   help="DSA-SF in the shape: head for the mean of 'all' neighbours in view, or only of those "
                   f"'in_shape' themselves (default {FirmwareParams.sf_aggregate}; docs/decisions.md#d99)")
    g = p.add_argument_group("world")
    g.add_argument("--velocity-sensor", choices=VELOCITY_SENSORS, default=d.velocity_sensor,
                   help="v_sense: the velocity that moved the robot over the last tick (default) or "
                   "pymunk's post-step velocity, one tick ahead (for comparison)")
    g.add_argument("--physics", choices=tuple(PHYSICS), default=d.physics,
                   help="robot body: the paper's 2 kg disk with floor friction (default) or the "
                   "authors' code's 0.049 kg disk without floor friction (for comparison)")
    g = p.add_argument_group("applications")
    g.add_argument("--carriers", type=int, default=d.carriers, help="carriers (logistics; default 5 there, 0 elsewhere)")
    g.add_argument("--v-agg", type=float, default=d.v_agg, help="aggregate mean carrier speed [m/s]")
    g.add_argument("--shapes", default=d.shapes, help="DSA-SF schedule, e.g. 'circle,horizontal_bar,wavy:k=3', of: "
                   f"{', '.join(shapes.SHAPES)} (default: {','.join(shapes.DEFAULT_SCHEDULE)})")
    g.add_argument("--shape-interval", type=float, default=d.shape_interval, help="seconds each shape is held")
    g = p.add_argument_group("radio (unset: the paper's perfect radio; world/radio.py)")
    for name, flag, meta, text in RADIO_OPTIONS:
        g.add_argument(flag, dest=radio_dest(flag), type=float, default=getattr(RadioParams(), name), metavar=meta,
                       help=text)
    g.add_argument("--radio-model", default=d.radio_model, metavar="NAME",
                   help=f"the radio model by name, one of: {', '.join(RADIO_MODELS)} (default: perfect without "
                   "--radio-* settings, model with them)")
    g = p.add_argument_group("adversaries and the defence")
    g.add_argument("--adversary", action="append", default=[], metavar="ID:KIND[:ARG]",
                   help=f"robot ID runs an adversary firmware (repeatable): {', '.join(ADVERSARIES)}; e.g. 3:spoof:1 "
                   "(beliefs 1 m off at 1 mm sigma), 4:replay:2, 5:silent, 6:noisy:1 (agent/adversaries.py)")
    g.add_argument("--defence", choices=("none", "robust"), default=d.defence,
                   help="none: the paper's GBP; robust: bounded precision, Huber factors and a detector that "
                   "names and ignores a lying robot (agent/robust.py)")
    g = p.add_argument_group("plugins (`dsa plugins` lists them; docs/plugins.md)")
    g.add_argument("--metric", action="append", default=[], metavar="NAME",
                   help=f"also sample this per-tick metric into timeseries.csv and metrics.json (repeatable), one of: "
                   f"{', '.join(METRICS) or '(none installed)'}")
    g.add_argument("--plugin-timeout", type=_seconds, default=DEFAULT_PLUGIN_TIMEOUT, metavar="S",
                   help="a robot step (firmware and plugins) that takes longer stops the run, naming its plugin "
                   f"(default {DEFAULT_PLUGIN_TIMEOUT:g} s; 0: never)")
    _note_given(p)  # last: after every run flag


def _seconds(text: str) -> float:
    """--plugin-timeout: a number of seconds >= 0."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number of seconds") from None
    if not 0 <= v <= 86_400:
        raise argparse.ArgumentTypeError(f"{text!r} must be from 0 to 86400 s")
    return v


GIVEN = "_given_settings"
"""The namespace attribute that holds the dests of the run flags given on the command line."""
_NOTING: dict[type, type] = {}


def _note_given(p: argparse.ArgumentParser) -> None:
    """Make every run flag of ``p`` note its dest in GIVEN when argparse meets it (argparse calls
    an action only for an option on the command line, never for a default)."""
    for a in p._actions:
        if a.dest in SETTING_NAMES and type(a) not in _NOTING.values():
            a.__class__ = _noting(type(a))


def _noting(cls: type) -> type:
    if cls not in _NOTING:
        def __call__(self: Any, parser: Any, namespace: Any, values: Any, option_string: Any = None) -> None:
            setattr(namespace, GIVEN, {*getattr(namespace, GIVEN, ()), self.dest})
            cls.__call__(self, parser, namespace, values, option_string)

        _NOTING[cls] = type(f"Noting{cls.__name__}", (cls,), {"__call__": __call__})
    return _NOTING[cls]


def given_settings(args: argparse.Namespace) -> set[str]:
    """The settings given on the command line (not left at their defaults)."""
    return set(getattr(args, GIVEN, ()))


def options_from_args(args: argparse.Namespace) -> RunOptions:
    """The RunOptions of parsed flags (add_run_arguments' dests; other attributes are ignored),
    over the settings of --config FILE where it was given (the module's rule)."""
    kw = {k: getattr(args, k) for k in setting_defaults()}
    path = getattr(args, "config", None)
    if path:
        from dsa.config import differs_from_here, read_run_file

        in_file, recorded = read_run_file(path)
        given = given_settings(args)
        kw.update({k: v for k, v in in_file.items() if k not in given})
        note = differs_from_here(recorded)
        if note:
            print(f"dsa: --config {path}: {note}", file=sys.stderr, flush=True)
    return run_options(**kw)


def settings_from_args(args: argparse.Namespace) -> RunSettings:
    """The RunSettings of `dsa sim`/`dsa run`/`dsa world`'s flags (SettingsError in one line)."""
    return settings_from_options(options_from_args(args))
