"""`dsa dots`: the DOTS port. `dsa dots robot` runs the robot-side shell (deploy/shells/dots_zenoh.py) on one
robot; `dsa dots world` runs the emulator's ROS 2 face (deploy/shells/ros_face.py), which exposes every
simulated robot as a DOTS-like ROS 2 robot so the shells run against it exactly as on DOTS."""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

from dsa.cli.helpformat import HelpFormatter

if TYPE_CHECKING:
    from dsa.agent.dots_core import DotsOptions

HELP = "DOTS robots: the robot-side shell (robot) or the emulator's ROS 2 face (world)"
DESCRIPTION = __doc__


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from dsa.cli import dots_world
    from dsa.shells import dots_zenoh as dots

    sub = parser.add_subparsers(dest="dots_command", metavar="{robot,world}", required=True)
    r = sub.add_parser("robot", help="run the unchanged firmware on one DOTS robot (ROS 2 over Zenoh)",
                       description=dots.__doc__.split("\n")[0],
                       formatter_class=HelpFormatter)
    add_robot_arguments(r)
    r.set_defaults(_dots_run=run_robot)
    w = sub.add_parser("world", help="run the emulator's ROS 2 face: simulated robots as DOTS robots",
                       description=dots_world.__doc__.split("\n")[0],
                       formatter_class=HelpFormatter)
    dots_world.add_arguments(w)
    w.set_defaults(_dots_run=dots_world.run_from_args)


def run(args: argparse.Namespace) -> int:
    return int(args._dots_run(args) or 0)


# --- `dsa dots robot`: the robot-side shell (deploy/shells/dots_zenoh.py) ---------------------------


def add_robot_arguments(p: argparse.ArgumentParser) -> None:
    from dsa.agent.dots_core import TWIST_FRAMES
    from dsa.cli.argtypes import name_value
    from dsa.protocol import keys, paper, ros2

    p.add_argument("--robot-id", type=int, required=True, help="this robot's id (its tag id)")
    p.add_argument("--namespace", default=None, help="ROS namespace of this robot (default /robot_<id>)")
    p.add_argument("--domain", type=int, default=0, help="ROS_DOMAIN_ID")
    p.add_argument("--swarm", default=keys.DEFAULT_SWARM, help="swarm name: radio and time keys dsa/<swarm>/...")
    p.add_argument("--connect", action="append", default=None, metavar="ENDPOINT",
                   help="Zenoh router/bridge endpoint (repeatable); default tcp/127.0.0.1:7447")
    p.add_argument("--robots", type=int, default=paper.DEFAULT_ROBOTS, help="swarm size")
    p.add_argument("--seed", type=int, default=1, help="firmware seed (with the robot id)")
    p.add_argument("--behaviour", default="rw", help="rw, sf or ke")
    p.add_argument("--set", dest="settings", action="append", type=name_value, default=[], metavar="NAME=VALUE",
                   help="a firmware setting (agent/firmware_params.py), repeatable, e.g. --set t_message=0.1")
    p.add_argument("--rate", type=float, default=60.0, help="control rate [Hz]")
    p.add_argument("--twist-frame", choices=TWIST_FRAMES, default="body",
                   help="frame of odom's twist and cmd_vel: body (rotated by the compass heading) or world")
    p.add_argument("--compass-offset", type=float, default=0.0,
                   help="added to the compass heading [rad] so that 0 is the arena's +x axis")
    p.add_argument("--peer", choices=list(ros2.PEERS), default="rmw_zenoh",
                   help="the robot's Zenoh side: " + "; ".join(f"{k}: {v.note}" for k, v in ros2.PEERS.items()))
    p.add_argument("--attachment", choices=ros2.ATTACHMENT_LAYOUTS, default=None,
                   help="override the peer's attachment layout")
    p.add_argument("--bridge-namespace", default="", help="ros2dds peer: the bridge's namespace setting")
    p.add_argument("--odom-topic", default="odom")
    p.add_argument("--compass-topic", default="sensor/compass")
    p.add_argument("--cmd-topic", default="cmd_vel")
    p.add_argument("--obs-topic", default="dsa/observations")
    p.add_argument("--telemetry-topic", default="dsa/telemetry")
    p.add_argument("--telemetry-hz", type=float, default=10.0, help="telemetry rate [Hz], 0 = off")
    p.add_argument("--odom-timeout", type=float, default=10.0, help="fail if no odom within this long [s]")
    p.add_argument("--odom-stale", type=float, default=0.5, help="stop the robot when odom is older [s]")
    p.add_argument("--obs-max-age", type=float, default=0.1, help="use an observation this long [s]")
    p.add_argument("--radio-window", type=float, default=1.0, help="address robots seen within [s]")
    p.add_argument("--epoch", type=float, default=None,
                   help="shared epoch [UNIX s]; default: the time service's, else UTC midnight")
    p.add_argument("--max-clock-offset", type=float, default=None,
                   help="warn above this clock offset [s] (default sigma_position / v_fast)")
    p.add_argument("--time-timeout", type=float, default=1.0, help="time query timeout [s]")
    p.add_argument("--clock-skew", type=float, default=0.0, help=argparse.SUPPRESS)
    p.add_argument("--duration", type=float, default=None, help="stop after this long [s]")
    p.add_argument("-v", "--verbose", action="store_true")


def robot_options(a: argparse.Namespace) -> DotsOptions:
    from dsa.agent.dots_core import DotsOptions

    return DotsOptions(
        robot_id=a.robot_id, robots=a.robots, seed=a.seed, behaviour=a.behaviour, firmware=dict(a.settings),
        namespace=a.namespace, domain=a.domain, swarm=a.swarm, connect=tuple(a.connect or ()), rate=a.rate,
        twist_frame=a.twist_frame, compass_offset=a.compass_offset, peer=a.peer, attachment=a.attachment,
        bridge_namespace=a.bridge_namespace, compass_topic=a.compass_topic, odom_topic=a.odom_topic,
        cmd_topic=a.cmd_topic, obs_topic=a.obs_topic,
        telemetry_topic=a.telemetry_topic, telemetry_hz=a.telemetry_hz, odom_timeout=a.odom_timeout,
        odom_stale=a.odom_stale, obs_max_age=a.obs_max_age, radio_window=a.radio_window, epoch=a.epoch,
        max_clock_offset=a.max_clock_offset, time_timeout=a.time_timeout, clock_skew=a.clock_skew,
        duration=a.duration, verbose=a.verbose)


def run_robot(a: argparse.Namespace) -> int:
    import sys

    from dsa.agent.dots_core import DotsError
    from dsa.protocol.wire import ProtocolError
    from dsa.shells import dots_zenoh

    try:
        opts = robot_options(a)
        dots_zenoh.check_options(opts)
    except (ValueError, ProtocolError, DotsError) as exc:
        print(f"dots: {exc}", file=sys.stderr)
        return 2
    return dots_zenoh.run_shell(opts)
