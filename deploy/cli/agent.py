"""`dsa agent`: robot firmware over Zenoh, one or several robots in this process."""

from __future__ import annotations

import argparse
import os
import sys

HELP = "run robot firmware over Zenoh (joins a world started with `dsa world` or `dsa run`)"
DESCRIPTION = (
    "Runs the unchanged firmware of robot --id N (or --ids 3,4,5 / 0-9, each with its own "
    "firmware and Zenoh session) against a world process. The seed and firmware settings come "
    "from the world. Exits on SIGTERM/SIGINT or when the world ends the run."
)


def parse_ids(text: str) -> list[int]:
    """'3' -> [3]; '3,4,5' -> [3, 4, 5]; '0-9' -> [0..9]; '0-4,8' -> [0, 1, 2, 3, 4, 8]."""
    from dsa.protocol import keys

    out: list[int] = []
    for part in str(text).split(","):
        part = part.strip()
        if not part:
            continue
        a, sep, b = part.partition("-")
        try:
            lo = int(a)
            hi = int(b) if sep else lo
        except ValueError:
            raise ValueError(f"robot ids {text!r}: use N, N,M,... or N-M") from None
        if hi < lo:
            raise ValueError(f"robot ids {text!r}: range {part} is empty")
        out.extend(range(lo, hi + 1))
    if not out or len(set(out)) != len(out):
        raise ValueError(f"robot ids {text!r}: need at least one id, each once")
    for i in out:
        keys.check_id(i)
    return out


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from dsa.protocol import keys
    from dsa.protocol import seal as sealing
    from dsa.shells.agent_process import DISPATCH

    ids = parser.add_mutually_exclusive_group(required=True)
    ids.add_argument("--id", type=int, help="the robot id this process runs")
    ids.add_argument("--ids", help="several robots in this process, each with its own firmware and "
                                   "Zenoh session: 3,4,5 or 0-9")
    parser.add_argument("--swarm", default=keys.DEFAULT_SWARM, help="swarm namespace (dsa/<swarm>/...)")
    parser.add_argument("--connect", "--zenoh-connect", dest="connect", action="append", default=None, metavar="ENDPOINT",
                        help="Zenoh router endpoint (repeatable); default tcp/127.0.0.1:7447")
    parser.add_argument("--lease-ms", type=int, default=None, help="Zenoh link lease [ms]")
    parser.add_argument("--config-timeout", type=float, default=60.0,
                        help="wait this long [s] for the router and the world's run config")
    parser.add_argument("--dispatch", choices=DISPATCH, default="inline",
                        help="step frames on Zenoh's receive thread (inline) or on the asyncio loop")
    parser.add_argument("--batch", action="store_true",
                        help="one frame message and one command message per tick for all robots of this "
                        "process (ids must be a range a-b); each robot keeps its own session and token; DSA-RW "
                        "robots are then stepped in one batched call, with the same results")
    parser.add_argument("--secret-file", metavar="FILE", default=None,
                        help=f"the swarm secret of the world (else ${sealing.SECRET_ENV}); `dsa run` hands its "
                        "agents theirs on stdin")
    parser.add_argument("--secret-stdin", action="store_true",
                        help="read the secret from the first line of stdin and exit when stdin closes "
                        "(how `dsa run` starts its agents)")
    parser.add_argument("--tls", metavar="DIR", default=None,
                        help="mutual TLS: each robot <id> connects with DIR/robot-<id>.pem and .key, trusting "
                        "DIR/ca.pem (`dsa certs bundle`); endpoints are tls/HOST:PORT")
    parser.add_argument("-v", "--verbose", action="store_true", help="log joins and counters to stderr")


def read_secret(from_stdin: bool = False, path: str | None = None) -> bytes:
    """The swarm secret: the first line of stdin (--secret-stdin), else FILE (--secret-file),
    else $DSA_SECRET, else none (b""). ValueError if it is not one."""
    from dsa.protocol import seal as sealing

    if from_stdin:
        line = b""
        while not line.endswith(b"\n") and len(line) < 4096:
            ch = os.read(0, 1)
            if not ch:
                break
            line += ch
        return sealing.parse_secret(line) if line.strip() else b""
    if path:
        try:
            with open(path, "rb") as fh:
                return sealing.parse_secret(fh.read())
        except OSError as exc:
            raise ValueError(f"--secret-file {path}: {exc.strerror}") from None
    text = os.environ.get(sealing.SECRET_ENV, "")
    return sealing.parse_secret(text) if text.strip() else b""


def run(args: argparse.Namespace) -> int:
    from dsa.protocol import keys
    from dsa.protocol.errors import SettingsError
    from dsa.shells import agent_process

    try:
        ids = [args.id] if args.id is not None else parse_ids(args.ids)
        for i in ids:
            try:
                keys.check_id(i)
            except ValueError:
                raise ValueError(f"robot id {i} must be an integer from 0 to {keys.MAX_ID}") from None
        if not (args.config_timeout > 0 and args.config_timeout <= 86_400):
            raise ValueError(f"--config-timeout must be between 0 and 86400 s, not {args.config_timeout}")
        if args.lease_ms is not None and not 100 <= args.lease_ms <= 3_600_000:
            raise ValueError(f"--lease-ms {args.lease_ms} must be between 100 and 3600000 ms")
        secret = read_secret(args.secret_stdin, args.secret_file)
        keys.check_swarm(args.swarm)
        if args.batch and ids != list(range(ids[0], ids[0] + len(ids))):
            raise ValueError(f"--batch needs a contiguous id range such as {ids[0]}-{ids[0] + len(ids) - 1}")
        opts = agent_process.AgentOptions(
            swarm=args.swarm, connect=tuple(args.connect or ()), lease_ms=args.lease_ms,
            config_timeout=args.config_timeout, verbose=args.verbose, dispatch=args.dispatch, batch=args.batch,
            secret=secret, lifeline=args.secret_stdin, tls_dir=args.tls)
        agent_process.check_tls(ids, opts)
    except (ValueError, SettingsError) as exc:
        print(f"agent: {exc}", file=sys.stderr, flush=True)
        return 2
    from dsa.agent import graph_arrays

    graph_arrays.warm(batched=False)  # loaded before the robots join (a batching host's Swarm warms its own)
    return agent_process.main(ids, opts)
