"""The world server's transport flags, shared by `dsa world` and `dsa run`, and the
ServerSettings (deploy/shells/server_settings.py) they make."""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING, Any

from dsa.protocol import keys
from dsa.protocol import seal as sealing

if TYPE_CHECKING:
    from dsa.shells.server_settings import ServerSettings


def add_server_arguments(parser: argparse.ArgumentParser, zenoh_prefix: bool = False) -> None:
    """The transport flags shared by `dsa world` and `dsa run`.

    ``zenoh_prefix``: only --zenoh-listen/--zenoh-connect (for commands whose --connect means
    the Rerun viewer); else --listen/--connect as well. Dests are zenoh_listen / zenoh_connect.
    """
    from dsa.shells.server_settings import CLOCKS

    def names(what: str) -> list[str]:
        return [f"--zenoh-{what}"] if zenoh_prefix else [f"--{what}", f"--zenoh-{what}"]

    g = parser.add_argument_group("zenoh world server")
    g.add_argument("--swarm", default=keys.DEFAULT_SWARM, help="swarm namespace: keys are dsa/<swarm>/...")
    g.add_argument("--clock", choices=CLOCKS, default="lockstep",
                   help="lockstep: wait for every robot each tick (bit-identical to dsa sim); realtime: 60 Hz wall clock")
    g.add_argument(*names("listen"), dest="zenoh_listen", action="append", default=None, metavar="ENDPOINT",
                   help="Zenoh endpoint to listen on (repeatable), e.g. tcp/0.0.0.0:7447 (default tcp/127.0.0.1:7447)")
    g.add_argument(*names("connect"), dest="zenoh_connect", action="append", default=None, metavar="ENDPOINT",
                   help="join an existing Zenoh router instead of hosting one (repeatable)")
    g.add_argument("--join-timeout", type=float, default=60.0, help="wait this long [s] for all agents before tick 0")
    g.add_argument("--require-all", action="store_true", help="fail if not every agent joined in time")
    g.add_argument("--cmd-timeout", type=float, default=5.0,
                   help="lockstep: proceed without a robot's command after this long [s] (frozen agent)")
    g.add_argument("--lease-ms", type=int, default=None,
                   help="Zenoh link lease [ms], 100 or more: how soon a frozen peer's link drops (default: Zenoh's 10000)")
    g.add_argument("--secret-file", metavar="FILE", default=None,
                   help=f"the swarm secret that keys every frame's tag (else ${sealing.SECRET_ENV}; `dsa run` makes one "
                   "per run); agents need the same")
    g.add_argument("--no-seal", action="store_true",
                   help="send frames without their tamper-evident tag (only to measure what the tag costs)")
    g.add_argument("--tls", metavar="DIR", default=None,
                   help="mutual TLS and access control with the certificates in DIR (`dsa certs init DIR`); "
                   "endpoints become tls/HOST:PORT (docs/multihost.md)")
    g.add_argument("--no-acl-log", dest="acl_log", action="store_false",
                   help="with --tls: do not read the router's access-control decisions (Zenoh logs one line per "
                   "message at TRACE; docs/benchmarks.md has the cost); refused handshakes are still reported")


def server_settings_from_args(args: argparse.Namespace, duration: float, **over: Any) -> ServerSettings:
    """The ServerSettings of these flags (SettingsError in one line if they do not fit);
    ``over``: fields the command sets itself (e.g. `dsa run`'s join_timeout, require_all)."""
    from dsa.shells import server_settings as ss
    from dsa.shells.world_security import WorldSecurity

    connect = tuple(args.zenoh_connect or ())
    mode = "client" if connect else "router"
    kw: dict[str, Any] = {"swarm": args.swarm, "clock": args.clock, "duration": duration, "join_timeout": args.join_timeout,
                          "require_all": args.require_all, "cmd_timeout": args.cmd_timeout, "mode": mode,
                          "listen": tuple(args.zenoh_listen or ()), "connect": connect, "lease_ms": args.lease_ms,
                          "seal": not getattr(args, "no_seal", False)}
    if "secret" not in over:
        kw["secret"] = ss.secret_from(getattr(args, "secret_file", None))
    if getattr(args, "tls", None):
        kw["security"] = WorldSecurity.load(args.tls, keys.check_swarm(args.swarm))
        kw["acl_log"] = getattr(args, "acl_log", True)
    kw.update(over)
    settings = ss.ServerSettings(**kw)
    settings.check_endpoints()
    return settings
