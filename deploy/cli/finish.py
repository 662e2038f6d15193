"""The end of a `dsa sim` / `dsa run` / `dsa world` run: outputs checked before, written after.

A finished run's result is never lost (deploy/report.py's rules): the output paths are
checked before the run (prepare_outputs), the result is printed even when a file cannot be
written (finish_run names the file and exits 1), and an interrupted run writes and prints
what it has, marked partial (RunCapture.interrupted, exit 130 for SIGINT, 143 for SIGTERM);
a run stopped by a bad plugin does the same with exit 1 (RunCapture.failed, PluginError).
A run in which no robot ever reported has no result: it exits 1 with one line. An --out folder
that holds an earlier run's results is refused before the run (report.py rule 5), unless
the command has and was given --overwrite.
"""

from __future__ import annotations

import argparse
import sys
import time
from typing import Any

from dsa.protocol.errors import exit_code_of
from dsa.report import RunOutputs, check_earlier_run, check_output_paths, print_result
from dsa.settings import RunSettings


def _err(what: str, msg: str) -> None:
    print(f"{what}: {msg}", file=sys.stderr, flush=True)


def prepare_outputs(args: argparse.Namespace, settings: RunSettings) -> RunOutputs | None:
    """Check --out (not an earlier run's, unless --overwrite), --rrd and --export-graph
    (SettingsError in one line); the --out writer."""
    from dsa.runners.viewer import rrd_path

    w = settings.world
    out = getattr(args, "out", None)
    if out:
        check_earlier_run(out, bool(getattr(args, "overwrite", False)))
    rrd = rrd_path(args) if hasattr(args, "no_rrd") else None
    check_output_paths(out=out, rrd=rrd, export_graph=getattr(args, "export_graph", None),
                       n_robots=w.n_robots, duration_s=settings.duration,
                       metrics_hz=w.metrics_hz, log_rate_hz=float(getattr(args, "log_rate", 10.0)))
    return RunOutputs(out, settings) if out else None


class RunCapture:
    """Holds the world of a run (given by the runner before tick 0) for a partial result."""

    def __init__(self, settings: RunSettings, outputs: RunOutputs | None, backend: str) -> None:
        self.settings = settings
        self.outputs = outputs
        self.backend = backend
        self.world: Any = None
        self.t0 = time.perf_counter()

    def attach(self, world: Any) -> None:
        self.world = world
        self.t0 = time.perf_counter()
        if self.outputs is not None:
            self.outputs.attach(world)

    def interrupted(self, exc: BaseException, as_json: bool, what: str) -> int:
        """Write and print what there is, marked partial; the exit code for the signal."""
        name = getattr(exc, "name", "SIGINT")
        return self._partial(exit_code_of(exc), as_json, what, {"interrupted": name}, f"interrupted by {name}")

    def failed(self, exc: BaseException, as_json: bool, what: str) -> int:
        """A plugin failed (PluginError): its one line, then what there is, marked partial; exit 1."""
        _err(what, str(exc))
        return self._partial(1, as_json, what, {"plugin_error": str(exc)}, "stopped by a plugin")

    def _partial(self, code: int, as_json: bool, what: str, why: dict[str, Any], how: str) -> int:
        from dsa.config import with_provenance
        from dsa.runners.inprocess import RunResult

        if self.world is None or self.world.tick == 0:
            if self.outputs is not None:
                self.outputs.abort()
            _err(what, f"{how} before tick 0: no result")
            return code
        extra = {"backend": self.backend, "partial": True, **why}
        summary = RunResult(self.settings, self.world, None, time.perf_counter() - self.t0, extra).summary()
        summary = with_provenance(summary, self.settings)
        errors = self.outputs.finish(summary) if self.outputs is not None else []
        print_result(summary, as_json)
        for e in errors:
            _err(what, e)
        where = f", written to {self.outputs.dir}" if self.outputs is not None and not errors else ""
        _err(what, f"{how} at t = {self.world.t:.1f} s: partial result{where}")
        return code


def abandon(recorder: Any, outputs: RunOutputs | None = None) -> None:
    """A run that stopped before its end: close the recording without its end-of-run
    callbacks (they would log a result there is none of) and, with `outputs`, drop the
    output files' temporary parts, so nothing half-written is left under --out."""
    if recorder is not None:
        recorder.close(run_callbacks=False)
    if outputs is not None:
        outputs.abort()


def finish_run(what: str, summary: dict[str, Any], outputs: RunOutputs | None, as_json: bool,
               errors: list[str] | None = None) -> int:
    """Write the outputs, print the result whatever happened to them, and the exit code."""
    errors = list(errors or ())
    if outputs is not None:
        errors = outputs.finish(summary) + errors
    print_result(summary, as_json)
    for e in errors:
        _err(what, e)
    if not summary.get("robot_seconds_alive"):
        _err(what, "no robot ever reported (none joined): there is no result")
        return 1
    return 1 if errors else 0
