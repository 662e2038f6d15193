"""The run flags of `dsa sim`, `dsa run` and `dsa world`: deploy/settings.py's RunOptions, by
dest name, and the RunSettings they make."""

from __future__ import annotations

import argparse

from dsa.agent.adversaries import ADVERSARIES
from dsa.agent.firmware_params import FIRST_MESSAGES, RW_COLLISIONS, FirmwareParams
from dsa.protocol import shapes
from dsa.settings import (
    PHYSICS,
    RADIO_OPTIONS,
    RunOptions,
    RunSettings,
    radio_dest,
    run_options,
    setting_defaults,
    settings_from_options,
)
from dsa.world.scenario import scenario_names
from dsa.world.world_params import VELOCITY_SENSORS, RadioParams


def add_run_arguments(p: argparse.ArgumentParser, *, duration: float) -> None:
    """The options shared by `dsa sim` and `dsa run` (RunOptions' fields, with its defaults)."""
    d = RunOptions(duration=duration)
    g = p.add_argument_group("swarm and scenario")
    g.add_argument("--scenario", default=d.scenario, help=f"one of: {', '.join(scenario_names())}")
    g.add_argument("--robots", type=int, default=d.robots, help="number of robots")
    g.add_argument("--arena", type=float, default=d.arena, help="arena side [m]")
    g.add_argument("--duration", type=float, default=d.duration, help="simulated seconds")
    g.add_argument("--seed", type=int, default=d.seed, help="run seed (world and every robot derive theirs from it)")
    g.add_argument("--behaviour", default=d.behaviour,
                   help="robot behaviour: rw, sf or ke (default: the scenario's: convergence rw, shapes sf, "
                   "logistics ke)")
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
    g.add_argument("--shapes", default=d.shapes, help="DSA-SF schedule, e.g. 'circle,horizontal_bar,wavy:k=3' "
                   f"(default: {','.join(shapes.DEFAULT_SCHEDULE)})")
    g.add_argument("--shape-interval", type=float, default=d.shape_interval, help="seconds each shape is held")
    g = p.add_argument_group("radio (unset: the paper's perfect radio; world/radio.py)")
    for name, flag, meta, text in RADIO_OPTIONS:
        g.add_argument(flag, dest=radio_dest(flag), type=float, default=getattr(RadioParams(), name), metavar=meta,
                       help=text)
    g = p.add_argument_group("adversaries and the defence")
    g.add_argument("--adversary", action="append", default=[], metavar="ID:KIND[:ARG]",
                   help=f"robot ID runs an adversary firmware (repeatable): {', '.join(ADVERSARIES)}; e.g. 3:spoof:1 "
                   "(beliefs 1 m off at 1 mm sigma), 4:replay:2, 5:silent, 6:noisy:1 (agent/adversaries.py)")
    g.add_argument("--defence", choices=("none", "robust"), default=d.defence,
                   help="none: the paper's GBP; robust: bounded precision, Huber factors and a detector that "
                   "names and ignores a lying robot (agent/robust.py)")




def options_from_args(args: argparse.Namespace) -> RunOptions:
    """The RunOptions of parsed flags (add_run_arguments' dests; other attributes are ignored)."""
    return run_options(**{k: getattr(args, k) for k in setting_defaults()})


def settings_from_args(args: argparse.Namespace) -> RunSettings:
    """The RunSettings of `dsa sim`/`dsa run`/`dsa world`'s flags (SettingsError in one line)."""
    return settings_from_options(options_from_args(args))
