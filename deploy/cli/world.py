"""`dsa world`: the world process alone (agents started elsewhere with `dsa agent`).

The same settings as `dsa sim` / `dsa run`; by default this process hosts the Zenoh router
on tcp/127.0.0.1:7447 (use --zenoh-listen tcp/0.0.0.0:7447 for agents on other machines, or
--zenoh-connect to join an existing router). Agents fetch the seed and firmware settings
from the world, so `dsa agent --ids 0-9 --connect tcp/HOST:7447` needs no other flags.
"""

from __future__ import annotations

import argparse

from dsa.cli.run_flags import add_run_arguments, settings_from_args
from dsa.cli.server_flags import add_server_arguments, server_settings_from_args

HELP = "run only the world process over Zenoh; start the robots with `dsa agent`"
DESCRIPTION = __doc__.strip().splitlines()[0]


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_run_arguments(p, duration=120.0)
    add_server_arguments(p, zenoh_prefix=True)
    g = p.add_argument_group("output")
    g.add_argument("--out", metavar="DIR", help="write metrics.json, timeseries.csv, robots.csv here")
    g.add_argument("--overwrite", action="store_true",
                   help="replace an earlier run's results in --out (without it, such a folder is refused)")
    g.add_argument("--json", action="store_true", help="print exactly one JSON object on stdout")
    g.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                   help="progress bar on stderr (default: when stderr is a terminal)")


def run(args: argparse.Namespace) -> int:
    import sys

    from dsa.cli.finish import RunCapture, finish_run, prepare_outputs
    from dsa.cli.signals import stop_on_signals
    from dsa.runners.inprocess import RunResult
    from dsa.runners.launch import run_config, summary_extra
    from dsa.runners.progress import RunProgress
    from dsa.shells.world_process import announce_start, serve
    from dsa.world.core import World

    settings = settings_from_args(args)
    server = server_settings_from_args(args, settings.duration)
    outputs = prepare_outputs(args, settings)
    world = World(settings.world, settings.seed, settings.n_ticks)
    cap = RunCapture(settings, outputs, backend="zenoh")
    cap.attach(world)
    eps = ", ".join(server.session_settings().listen or server.session_settings().connect)
    print(f"dsa world: swarm {server.swarm!r}, {settings.world.n_robots} robots, "
          f"{'listening on' if server.mode == 'router' else 'connecting to'} {eps}; waiting for agents",
          file=sys.stderr, flush=True)
    if server.seal and not server.secret:
        print("dsa world: no swarm secret (--secret-file or $DSA_SECRET): frames are checked for corruption "
              "and replays, but not authenticated", file=sys.stderr, flush=True)
    with stop_on_signals("dsa world"):
        try:
            with RunProgress(settings.duration, args.progress) as bar:
                report = serve(world, server, run_config(settings), progress=lambda pr: bar.update(pr.t, pr.r_error),
                               on_start=lambda srv: announce_start(srv, bar.write))
        except KeyboardInterrupt as exc:
            return cap.interrupted(exc, args.json, "dsa world")
        except BaseException:
            if outputs is not None:
                outputs.abort()
            raise
        result = RunResult(settings, world, None, report["zenoh"]["wall_run_s"], summary_extra(report))
        from dsa.config import with_provenance

        return finish_run("dsa world", with_provenance(result.summary(), settings), outputs, args.json)
