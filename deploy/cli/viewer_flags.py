"""The Rerun flags of `dsa sim` and `dsa run` (the viewer itself: deploy/runners/viewer.py)."""

from __future__ import annotations

import argparse

from dsa.runners.viewer import DEFAULT_GRPC_PORT, DEFAULT_WEB_HOST, DEFAULT_WEB_PORT, RRD_NAME, VIEWERS


def add_viewer_arguments(p: argparse.ArgumentParser) -> None:
    """The Rerun options shared by `dsa sim` and `dsa run`."""
    g = p.add_argument_group("live view and recording (Rerun)")
    g.add_argument("--viewer", choices=VIEWERS, default=None,
                   help="native: spawn the Rerun viewer; web: serve the web viewer on localhost and print its "
                        "URL; none (default: native if a display exists, else none)")
    g.add_argument("--rrd", metavar="FILE", default=None,
                   help=f"write a Rerun recording (default: {RRD_NAME} in the --out directory, when given)")
    g.add_argument("--no-rrd", action="store_true", help="no recording file, even with --out")
    g.add_argument("--connect", metavar="URL", default=None,
                   help="log to an already running viewer, e.g. rerun+http://127.0.0.1:9876/proxy")
    g.add_argument("--linger", metavar="S", type=float, default=None,
                   help="--viewer web: keep serving S seconds after the run (default: until Ctrl-C)")
    g.add_argument("--log-rate", metavar="HZ", type=float, default=10.0,
                   help="logged frames per simulated second")
    g.add_argument("--log-graphs", action="store_true",
                   help="also log each robot's local factor graph under world/robots/<id>/graph "
                        "(dsa sim: the final graphs, at the last tick)")
    g.add_argument("--web-host", metavar="ADDR", default=DEFAULT_WEB_HOST,
                   help="--viewer web: the IP address the viewer page and its data server listen on; "
                        "0.0.0.0 opens both to every network this machine is on (anyone who can reach it "
                        "can watch the run)")
    g.add_argument("--web-port", type=int, default=DEFAULT_WEB_PORT, help="--viewer web: HTTP port of the viewer")
    g.add_argument("--grpc-port", type=int, default=DEFAULT_GRPC_PORT, help="--viewer web: port of the data server")
