"""The emulator's ROS 2 face: every simulated robot as a DOTS-like ROS 2 robot.

The command line of `dsa dots world`: its flags, the FaceOptions they make, and the run.
What the face does, per robot and over the run: deploy/shells/ros_face.py (its docstring
and Rules); its pure part (options, drivers): world/dots_face.py.

    dsa dots world --robots 4 --arena 2.5                          a real ROS 2 node (rclpy)
    dsa dots world --transport zenoh --listen tcp/127.0.0.1:7447   rmw_zenoh's wire format
    python -m dsa.cli.dots_world ...                               (the same, without the dsa CLI)
"""

from __future__ import annotations

import argparse
import sys

from dsa.cli.argtypes import name_value
from dsa.protocol import dots_radio as dk
from dsa.protocol import keys, ros2
from dsa.protocol.wire import ProtocolError
from dsa.world.dots_face import OBSERVATIONS, PACES, TRANSPORTS, TWIST_FRAMES, FaceOptions


def add_arguments(p: argparse.ArgumentParser) -> None:
    d = FaceOptions()
    p.add_argument("--robots", type=int, default=5,
                   help="simulated robots; 0 = only the arena's services (router, time/epoch, radio count)")
    p.add_argument("--arena", type=float, default=2.5, help="arena side [m]")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--set", dest="settings", action="append", type=name_value, default=[], metavar="NAME=VALUE",
                   help="a world setting (world/world_params.py), repeatable")
    p.add_argument("--transport", choices=TRANSPORTS, default="ros2",
                   help="ros2: a real ROS 2 node (rclpy); zenoh: rmw_zenoh's wire format over Zenoh")
    p.add_argument("--observations", choices=OBSERVATIONS, default="tags",
                   help="tags: camN_tags for the tag node; direct: dsa/observations")
    p.add_argument("--swarm", default=keys.DEFAULT_SWARM)
    p.add_argument("--domain", type=int, default=0, help="zenoh: ROS_DOMAIN_ID in the keys")
    p.add_argument("--namespace", default="/robot_{id}", help="namespace pattern of robot {id}")
    p.add_argument("--listen", action="append", default=None, metavar="ENDPOINT",
                   help="zenoh: host the Zenoh router here (default tcp/127.0.0.1:7447)")
    p.add_argument("--connect", action="append", default=None, metavar="ENDPOINT",
                   help="zenoh: join an existing Zenoh router instead")
    p.add_argument("--twist-frame", choices=TWIST_FRAMES, default="body")
    p.add_argument("--yaw-rate", type=float, default=d.yaw_rate, help="max simulated heading rate [rad/s]")
    p.add_argument("--yaw-drift", type=float, default=d.yaw_drift, help="max odom (encoder) yaw drift [rad/s]")
    p.add_argument("--compass-sigma", type=float, default=d.compass_sigma, help="compass noise [rad]")
    p.add_argument("--odom-hz", type=float, default=d.odom_hz)
    p.add_argument("--compass-hz", type=float, default=d.compass_hz)
    p.add_argument("--tags-hz", type=float, default=d.tags_hz, help="camera (tag detection) rate [Hz]")
    p.add_argument("--cameras", type=int, default=d.cameras, help="cameras around each robot")
    p.add_argument("--drop", type=float, default=d.drop, help="probability a sensor message is lost")
    p.add_argument("--jitter", type=float, default=d.jitter, help="sensor messages delayed by U(0, this) [s]")
    p.add_argument("--clock", choices=("sim", "wall"), default="sim",
                   help="ros2: publish the world's time on /clock (robots need use_sim_time:=true), or wall")
    p.add_argument("--pace", choices=PACES, default=d.pace,
                   help="sim clock: advance /clock when every robot has answered (robots) or in real time (wall)")
    p.add_argument("--pace-timeout", type=float, default=d.pace_timeout,
                   help="robots pace: wait at most this long for a robot's cmd_vel [s of wall time]")
    p.add_argument("--cmd-timeout", type=float, default=0.5, help="stand still without cmd_vel for this long [s]")
    p.add_argument("--duration", type=float, default=120.0, help="wall-clock seconds to run at most")
    p.add_argument("--stop-at-conv", action="store_true",
                   help="stop at t_conv (r_error below 2 sigma_position on 60 ticks, the authors' definition)")
    p.add_argument("--sim-duration", type=float, default=None,
                   help="stop this many simulated seconds after every robot reported")
    p.add_argument("--stop-below", type=float, default=None, help="stop once r_error < this [m] ...")
    p.add_argument("--hold", type=float, default=3.0, help="... for this long [s of the face clock]")
    p.add_argument("--wait-robots", type=float, default=0.0,
                   help="hold the robots still until all report, at most this long [s]")
    p.add_argument("--epoch", type=float, default=None, help="epoch to offer [UNIX s] (default: now)")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.add_argument("-v", "--verbose", action="store_true")


def options_from_args(a: argparse.Namespace) -> FaceOptions:
    return FaceOptions(robots=a.robots, arena=a.arena, seed=a.seed, world=dict(a.settings), transport=a.transport,
                       observations=a.observations, swarm=a.swarm, domain=a.domain, namespace=a.namespace,
                       listen=tuple(a.listen or ()), connect=tuple(a.connect or ()), twist_frame=a.twist_frame,
                       yaw_rate=a.yaw_rate, yaw_drift=a.yaw_drift, compass_sigma=a.compass_sigma,
                       odom_hz=a.odom_hz, compass_hz=a.compass_hz, tags_hz=a.tags_hz, cameras=a.cameras,
                       drop=a.drop, jitter=a.jitter, clock=a.clock, pace=a.pace,
                       pace_timeout=a.pace_timeout, cmd_timeout=a.cmd_timeout, duration=a.duration,
                       stop_at_conv=a.stop_at_conv, sim_duration=a.sim_duration, stop_below=a.stop_below,
                       hold=a.hold, wait_robots=a.wait_robots, epoch=a.epoch,
                       verbose=a.verbose)


def run_from_args(a: argparse.Namespace) -> int:
    try:
        o = options_from_args(a)
        keys.check_swarm(o.swarm)
        if o.transport == "ros2":
            dk.ros_radio_topic(o.swarm, 0)
        ros2.check_domain(o.domain)
        ros2.check_namespace(o.namespace.format(id=0))
    except (ValueError, KeyError, IndexError, ProtocolError) as exc:
        print(f"ros-face: {exc}", file=sys.stderr)
        return 2
    from dsa.shells.ros_face import run_face  # rclpy or zenoh, numpy, pymunk: only when the face runs

    return run_face(o, a.json)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="dsa dots world", description=__doc__.split("\n")[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    add_arguments(ap)
    return run_from_args(ap.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
