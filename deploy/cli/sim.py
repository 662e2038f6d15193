"""`dsa sim`: the whole swarm in one process (the same firmware and world, no network).

A thin layer over the Python API (deploy/api.py rule 1): the settings are built by the same
checks as `dsa.settings(**kw)`, the run is `dsa.simulate`, the result object `Result.metrics`.
"""

from __future__ import annotations

import argparse

from dsa.cli.run_flags import add_run_arguments, settings_from_args
from dsa.cli.viewer_flags import add_viewer_arguments
from dsa.settings import RUN_DURATION

HELP = "run the swarm in one process: same firmware and world as `dsa run`, no network, fast"
DESCRIPTION = (
    "Runs the world core and every robot's unchanged firmware in one process. Bit-identical to "
    "`dsa run --clock lockstep` for the same seed and settings; use it for fast sweeps. Prints a "
    "summary table (or one JSON object with --json); --out DIR writes metrics.json, "
    "timeseries.csv, robots.csv and the Rerun recording.rrd."
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_run_arguments(p, duration=RUN_DURATION)
    g = p.add_argument_group("output")
    g.add_argument("--out", metavar="DIR",
                   help="write metrics.json, timeseries.csv, robots.csv and recording.rrd (unless --no-rrd) here")
    g.add_argument("--overwrite", action="store_true",
                   help="replace an earlier run's results in --out DIR (without it, such a folder is refused)")
    g.add_argument("--json", action="store_true", help="print exactly one JSON object on stdout")
    g.add_argument("--export-graph", metavar="FILE", help="write every robot's final local factor graph as JSON")
    g.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                   help="progress bar on stderr (default: when stderr is a terminal)")
    add_viewer_arguments(p)


def run(args: argparse.Namespace) -> int:
    from dsa.api import simulate
    from dsa.cli.finish import RunCapture, abandon, finish_run, prepare_outputs
    from dsa.cli.signals import stop_on_signals
    from dsa.protocol.errors import PluginError
    from dsa.report import write_graphs
    from dsa.runners.progress import RunProgress
    from dsa.runners.viewer import log_final_graphs, open_recorder

    settings = settings_from_args(args)
    outputs = prepare_outputs(args, settings)  # every output path checked before the run
    cap = RunCapture(settings, outputs, backend="inprocess")
    with stop_on_signals("dsa sim"):
        recorder = None
        try:
            recorder = open_recorder(args, settings)
            with RunProgress(settings.duration, args.progress) as bar:
                def progress(world):
                    bar.update(world.t, world.r_error_last())
                result = simulate(settings, progress=progress, prepare=cap.attach,
                                  on_tick=recorder.log_tick if recorder is not None else None,
                                  plugin_timeout=args.plugin_timeout)
                assert result.world is not None  # an in-process run keeps its world
                bar.update(result.world.t, None)
            if recorder is not None and args.log_graphs:
                log_final_graphs(recorder, result.world.tick, [fw.export_graph() for fw in (result.firmware or {}).values()])
        except KeyboardInterrupt as exc:
            abandon(recorder)  # the outputs stay: the partial result is written to them
            return cap.interrupted(exc, args.json, "dsa sim")
        except PluginError as exc:  # a bad plugin: named, and what there is is kept (docs/plugins.md)
            abandon(recorder)
            return cap.failed(exc, args.json, "dsa sim")
        except BaseException:
            abandon(recorder, outputs)
            raise
        summary = result.metrics
        errors = []
        if args.export_graph:
            try:
                write_graphs(args.export_graph, [fw.export_graph() for fw in (result.firmware or {}).values()])
            except OSError as exc:
                errors.append(f"could not write {args.export_graph}: {exc.strerror or exc}")
        code = finish_run("dsa sim", summary, outputs, args.json, errors)
        if recorder is not None:
            recorder.close()  # --viewer web: keeps serving until Ctrl-C or --linger
    return code
