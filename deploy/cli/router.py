"""`dsa router`: a Zenoh router for one agent host, peered with the world's router.

Why: a thousand robots spread over several machines means a thousand client sessions. If
they all connect to the world's machine, the world's router keeps a thousand links, a
thousand leases and a thousand liveliness tokens on its own. With a router on every agent
host, the agents connect to it over loopback and only one link per host crosses the network:
the world's router sees a handful of routers (docs/multihost.md, "A thousand robots on
several hosts"). Nothing else changes: the same key expressions, the same lockstep, the same
bit-identical results.
"""

from __future__ import annotations

import argparse
import sys
import threading

HELP = "a Zenoh router for an agent host, peered with the world's (many robots on several machines)"
DESCRIPTION = (
    "Listens on --listen (default tcp/127.0.0.1:7447) for this host's agents and connects to "
    "the world's router (--connect tcp/WORLD:7447, repeatable). Runs until SIGINT or SIGTERM."
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--listen", action="append", default=None, metavar="ENDPOINT",
                   help="endpoint this host's agents connect to (repeatable; default tcp/127.0.0.1:7447)")
    p.add_argument("--connect", action="append", default=None, metavar="ENDPOINT", required=True,
                   help="the world's router, e.g. tcp/192.168.1.10:7447 (repeatable)")
    p.add_argument("--lease-ms", type=int, default=None, help="Zenoh link lease [ms] (as the world's --lease-ms)")
    p.add_argument("--quiet", action="store_true", help="no start and stop lines on stderr")


def run(args: argparse.Namespace) -> int:
    from dsa.cli.signals import stop_on_signals
    from dsa.shells import session as zs
    from dsa.shells.server_settings import check_endpoint

    listen = tuple(args.listen or (zs.endpoint(),))
    for ep in listen:
        check_endpoint(ep, "--listen")
    for ep in args.connect:
        check_endpoint(ep, "--connect")
    # keep trying to reach the world's router (it may start later, or restart): a router's
    # connect retries for ever by default; the period as a client's (deploy/shells/session.py)
    s = zs.SessionSettings(mode="router", listen=listen, connect=tuple(args.connect), lease_ms=args.lease_ms,
                           extra={"connect/retry": {"period_init_ms": 50, "period_max_ms": 1000,
                                                    "period_increase_factor": 1.5}})
    stop = threading.Event()
    with stop_on_signals("dsa router"):
        try:
            with zs.opened(s):
                if not args.quiet:
                    print(f"router: listening on {', '.join(listen)}; peered with {', '.join(args.connect)}",
                          file=sys.stderr, flush=True)
                while not stop.wait(3600.0):
                    pass
        except KeyboardInterrupt:
            if not args.quiet:
                print("router: stopped", file=sys.stderr, flush=True)
    return 0
