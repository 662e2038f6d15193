"""`dsa` called in this process, stopped where its real work would start.

A subprocess per bad-input case costs an interpreter start and every import (2 s idle, 10 s
on a loaded machine); the checks under test (argparse, settings, output paths, bounds) run
the same in-process. Each command's real work (the runner, the world server, the agent loop)
is replaced by one that raises :class:`Reached`, so a check that fails to stop a bad input
shows as "reached" instead of running a whole swarm."""

from __future__ import annotations

import contextlib
import io
from unittest import mock

from dsa.cli import main


class Reached(Exception):
    """The command got past its checks to the real work."""


def _reach(*_a, **_k):
    raise Reached


ENTRY_POINTS = ("dsa.runners.inprocess.run_inprocess", "dsa.runners.launch.launch", "dsa.shells.world_process.serve",
                "dsa.shells.agent_process.main", "dsa.shells.dots_zenoh.run_shell", "dsa.bench.firmware.Loopback",
                "dsa.bench.convergence.run_sweep")


def run_cli(argv: list[str], *, real: tuple[str, ...] = ()) -> tuple[object, str, str]:
    """(exit code, or "reached"; stdout; stderr) of `dsa ARGV`.

    `real`: entry points left as they are, for checks that live inside them (whether the
    robots fit the arena is the in-process runner's first step); give such a call a short
    --duration, so that a check that fails to stop it costs seconds."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.ExitStack() as stack:
        for target in ENTRY_POINTS:
            if target not in real:
                stack.enter_context(mock.patch(target, _reach))
        stack.enter_context(mock.patch("dsa.runners.viewer.open_recorder", lambda *a, **k: None))
        stack.enter_context(contextlib.redirect_stderr(err))
        stack.enter_context(contextlib.redirect_stdout(out))
        try:
            code: object = main(argv)
        except Reached:
            code = "reached"
        except SystemExit as exc:
            code = exc.code
    return code, out.getvalue(), err.getvalue()
