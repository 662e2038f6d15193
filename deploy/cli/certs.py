"""`dsa certs`: the swarm's certificates for mutual TLS (one CA per swarm, one certificate per
robot, one for the world), and the access control the world derives from them.

    dsa certs init pki --robots 20 --world-host 192.168.1.10     # CA, world, robots 0-19
    dsa certs bundle pki robot-3-files --ids 3                    # what robot 3's computer needs
    dsa certs bundle pki world-files --world                      # what the world's machine needs
    dsa certs revoke pki --ids 3                                  # robot 3's certificate is out
    dsa certs issue pki --ids 3                                   # a new one (new name: robot-3.2)
    dsa certs show pki                                            # every certificate and its status
    dsa certs acl pki                                             # the Zenoh access_control JSON

Then `dsa world --tls pki ...` and `dsa agent --tls robot-3-files ...` (docs/multihost.md).
Keys are written 0600 in a 0700 directory; ca.key stays where `init` put it.
"""

from __future__ import annotations

import argparse
import json
import sys

HELP = "make and manage the swarm's TLS certificates (CA, world, robots) for --tls"
DESCRIPTION = __doc__.strip().splitlines()[0] + " " + __doc__.strip().splitlines()[1]


def add_arguments(p: argparse.ArgumentParser) -> None:
    from dsa.certs import DEFAULT_CA_DAYS, DEFAULT_DAYS, DEFAULT_WORLD_HOSTS

    p.epilog = "\n".join(__doc__.strip().splitlines()[2:])
    p.formatter_class = argparse.RawDescriptionHelpFormatter
    sub = p.add_subparsers(dest="certs_cmd", metavar="ACTION", required=True)

    def hosts(q: argparse.ArgumentParser) -> None:
        q.add_argument("--world-host", action="append", default=None, metavar="NAME_OR_IP",
                       help="a name or address agents reach the world by, checked against its certificate "
                       f"(repeatable; default: {', '.join(DEFAULT_WORLD_HOSTS)})")

    def days(q: argparse.ArgumentParser) -> None:
        q.add_argument("--days", type=float, default=DEFAULT_DAYS,
                       help="validity of the world's and robots' certificates [days]; expiry is enforced by TLS")

    q = sub.add_parser("init", help="a new CA for the swarm, the world's certificate and one per robot")
    q.add_argument("dir", metavar="DIR")
    q.add_argument("--robots", type=int, required=True, help="robots 0..N-1 get a certificate")
    q.add_argument("--swarm", default="default", help="the swarm these certificates are for (one CA per swarm)")
    hosts(q)
    days(q)
    q.add_argument("--ca-days", type=float, default=DEFAULT_CA_DAYS, help="validity of the CA [days]")
    q.add_argument("--force", action="store_true", help="replace an existing CA in DIR (its certificates stop working)")

    q = sub.add_parser("issue", help="issue or renew robots' certificates (--ids) or the world's (--world)")
    q.add_argument("dir", metavar="DIR")
    q.add_argument("--ids", help="robots: 3, 3,4,5 or 0-9")
    q.add_argument("--world", action="store_true", help="the world's certificate")
    hosts(q)
    days(q)

    q = sub.add_parser("revoke", help="revoke robots' certificates: the world's access control leaves them out")
    q.add_argument("dir", metavar="DIR")
    q.add_argument("--ids", required=True, help="robots: 3, 3,4,5 or 0-9")

    q = sub.add_parser("bundle", help="copy what one machine needs (never the CA's key) into OUT")
    q.add_argument("dir", metavar="DIR")
    q.add_argument("out", metavar="OUT")
    q.add_argument("--ids", help="robots whose certificates and keys to copy")
    q.add_argument("--world", action="store_true", help="the world's certificate, key and swarm.json")

    q = sub.add_parser("show", help="every certificate with its common name, expiry and status")
    q.add_argument("dir", metavar="DIR")
    q.add_argument("--json", action="store_true", help="print exactly one JSON object")

    q = sub.add_parser("acl", help="print the Zenoh access_control config the world enforces (for another router)")
    q.add_argument("dir", metavar="DIR")


def run(args: argparse.Namespace) -> int:
    from dsa.certs import DEFAULT_WORLD_HOSTS, SwarmPKI
    from dsa.cli.agent import parse_ids
    from dsa.protocol import acl
    from dsa.protocol.errors import SettingsError

    def ids(text: str | None) -> list[int]:
        if not text:
            return []
        try:
            return parse_ids(text)
        except ValueError as exc:
            raise SettingsError(str(exc)) from None

    cmd = args.certs_cmd
    world_hosts = tuple(args.world_host or DEFAULT_WORLD_HOSTS) if hasattr(args, "world_host") else ()
    if cmd == "init":
        if args.robots < 0:
            raise SettingsError(f"--robots must be >= 0, not {args.robots}")
        pki = SwarmPKI.init(args.dir, range(args.robots), swarm=args.swarm, world_hosts=world_hosts,
                            days=args.days, ca_days=args.ca_days, force=args.force)
        print(f"dsa certs: swarm {args.swarm!r}: a CA, the world ({', '.join(world_hosts)}) and "
              f"{args.robots} robots in {pki.dir}", file=sys.stderr)
        return _table(pki.rows())
    pki = SwarmPKI(args.dir)
    if cmd == "issue":
        if not args.ids and not args.world:
            raise SettingsError("issue what? give --ids and/or --world")
        if args.world:
            pki.issue_world(world_hosts, days=args.days)
        pki.issue_robots(ids(args.ids), days=args.days)
        return _table(pki.rows())
    if cmd == "revoke":
        names = pki.revoke_robots(ids(args.ids))
        print(f"dsa certs: revoked {', '.join(names)}: restart the world with --tls {pki.dir} (its access control "
              "leaves them out); a new certificate for the same robot gets a new name", file=sys.stderr)
        return _table(pki.rows())
    if cmd == "bundle":
        if not args.ids and not args.world:
            raise SettingsError("bundle what? give --ids and/or --world")
        files = pki.bundle(args.out, ids(args.ids), world=args.world)
        print("\n".join(str(f) for f in files))
        return 0
    if cmd == "show":
        rows = pki.rows()
        if args.json:
            print(json.dumps({"swarm": pki.identities.swarm, "certificates": rows}))
            return 0
        return _table(rows)
    if cmd == "acl":
        print(json.dumps({"access_control": acl.access_control(pki.identities)}, indent=1))
        return 0
    raise SettingsError(f"unknown action {cmd!r}")


def _table(rows: list[dict]) -> int:
    print(f"  {'file':10s} {'common name':22s} {'status':8s} {'valid until (UTC)':20s} serial")
    for r in rows:
        print(f"  {r['name']:10s} {r['cn']:22s} {r['status']:8s} {r['not_after'][:19]:20s} {r['serial'][:16]}")
    return 0
