"""`dsa run`: the swarm as separate processes over Zenoh (the main job).

Starts the world in this process as the Zenoh router, spawns one `python -m dsa agent` process
per robot (or per --agents-per-process robots), waits until every agent has joined, runs the
scenario with a progress bar, prints the same summary (or --json object) as `dsa sim` plus
what Zenoh carried, writes the same --out files, and leaves no process behind. A thin layer
over the Python API (deploy/api.py rule 1): the run is `dsa.launch`.
"""

from __future__ import annotations

import argparse

from dsa.cli.run_flags import add_run_arguments, settings_from_args
from dsa.cli.server_flags import add_server_arguments, server_settings_from_args
from dsa.cli.viewer_flags import add_viewer_arguments
from dsa.settings import RUN_DURATION

DEFAULT_DURATION = RUN_DURATION
"""Long enough for the default seed to converge (t_conv 129 s; the median over 20 seeds is
~90 s, docs/convergence.md)."""

HELP = "run the swarm as one process per robot over Zenoh (world + N agents), with a summary"
DESCRIPTION = (
    "Every robot is its own OS process running the unchanged firmware; they talk only through "
    "Zenoh; this process is the world (physics, ground truth, radio gate, byte counter) and the "
    "Zenoh router. --clock lockstep (default) is bit-identical to `dsa sim` with the same seed and "
    "settings; --clock realtime runs at 60 Hz of wall clock and reports late commands."
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_run_arguments(p, duration=DEFAULT_DURATION)
    add_server_arguments(p, zenoh_prefix=True)
    g = p.add_argument_group("agent processes")
    g.add_argument("--agents-per-process", type=int, default=1, metavar="K",
                   help="robots per agent process (each keeps its own firmware and Zenoh session)")
    g.add_argument("--batch", action="store_true",
                   help="with K > 1: one frame message and one command message per agent process per tick "
                   "(fewer Zenoh wake-ups; each robot keeps its own session and liveliness token); DSA-RW "
                   "robots are then stepped in one batched call, with the same results")
    g.add_argument("--agent-dispatch", choices=("inline", "loop"), default="inline",
                   help="agents step frames on Zenoh's receive thread (inline) or on their asyncio loop")
    g.add_argument("--agent-logs", metavar="DIR", help="keep the agents' stderr here (default: discarded)")
    g = p.add_argument_group("output")
    g.add_argument("--out", metavar="DIR",
                   help="write metrics.json, timeseries.csv, robots.csv and recording.rrd (unless --no-rrd) here")
    g.add_argument("--overwrite", action="store_true",
                   help="replace an earlier run's results in --out DIR (without it, such a folder is refused)")
    g.add_argument("--json", action="store_true", help="print exactly one JSON object on stdout")
    g.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                   help="progress bar on stderr (default: when stderr is a terminal)")
    add_viewer_arguments(p)
    p.set_defaults(join_timeout=None)


def run(args: argparse.Namespace) -> int:
    from dsa.api import launch
    from dsa.cli.finish import RunCapture, abandon, finish_run, prepare_outputs
    from dsa.cli.signals import stop_on_signals
    from dsa.protocol.errors import PluginError
    from dsa.runners.launch import LaunchOptions, chunk_ids, default_join_timeout
    from dsa.runners.progress import RunProgress
    from dsa.runners.viewer import open_recorder

    settings = settings_from_args(args)
    n_procs = len(chunk_ids(range(settings.world.n_robots), args.agents_per_process))
    join_timeout = args.join_timeout if args.join_timeout is not None else default_join_timeout(n_procs)
    server = server_settings_from_args(args, settings.duration, join_timeout=join_timeout, require_all=True)
    opts = LaunchOptions(agents_per_process=args.agents_per_process, dispatch=args.agent_dispatch, batch=args.batch,
                         log_dir=args.agent_logs, plugin_timeout=args.plugin_timeout)
    outputs = prepare_outputs(args, settings)  # every output path checked before any agent starts
    cap = RunCapture(settings, outputs, backend="zenoh")
    with stop_on_signals("dsa run"):
        recorder = None
        try:
            recorder = open_recorder(args, settings)
            with RunProgress(settings.duration, args.progress) as bar:
                result = launch(settings, server, opts, progress=lambda pr: bar.update(pr.t, pr.r_error),
                                on_tick=recorder.log_tick if recorder is not None else None,
                                prepare=cap.attach, note=bar.write)
        except KeyboardInterrupt as exc:
            abandon(recorder)  # the outputs stay: the partial result is written to them
            return cap.interrupted(exc, args.json, "dsa run")
        except PluginError as exc:  # a bad plugin, here or in an agent: named, what there is kept
            abandon(recorder)
            return cap.failed(exc, args.json, "dsa run")
        except BaseException:
            abandon(recorder, outputs)
            raise
        code = finish_run("dsa run", result.metrics, outputs, args.json)
        if recorder is not None:
            recorder.close()
    return code
