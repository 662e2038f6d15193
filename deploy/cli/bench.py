"""`dsa bench ...`: benchmarks that print their figures (speed targets live here, not in tests)."""

from __future__ import annotations

import argparse
import importlib
from collections.abc import Callable

from dsa.cli import bench_flags
from dsa.cli.helpformat import HelpFormatter

HELP = "benchmarks: firmware step cost, convergence over seeds, Zenoh scaling, TLS cost, GBP against GTSAM, world tick"
DESCRIPTION = (
    "Benchmarks print medians and spreads measured in one run. This machine is shared and "
    "noisy: compare ratios from the same run, not absolute times across runs."
)

BENCHES: dict[str, tuple[str, str, Callable[[argparse.ArgumentParser], None]]] = {
    "firmware": ("dsa.bench.firmware", "cost of one Firmware.step (full window, 3 neighbours)", bench_flags.firmware_flags),
    "convergence": ("dsa.bench.convergence", "t_conv, bandwidth, flops over seeds (in-process)",
                    bench_flags.convergence_flags),
    "scale": ("dsa.bench.scale", "real-time factor, CPU, memory for N agent processes over Zenoh", bench_flags.scale_flags),
    "robots": ("dsa.bench.robots", "cost per robot-tick and memory per robot from 10 to 2000 robots",
               bench_flags.robots_flags),
    "apps": ("dsa.bench.apps", "shape formation times and logistics s_error (rw vs ke)", bench_flags.apps_flags),
    "tls": ("dsa.bench.tls", "dsa run over mutual TLS with access control against plain TCP, same run",
            bench_flags.tls_flags),
    "oracle": ("dsa.bench.oracle", "GBP's means and sigmas against the exact solution (GTSAM)", bench_flags.oracle_flags),
    "world-tick": ("dsa.bench.world_tick", "the world's own cost per tick with stand-in robots (no firmware)",
                   bench_flags.world_tick_flags),
}
"""name -> (module with ``run(args) -> int``, one-line help, the function adding its flags)."""


def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="bench", metavar="BENCH", required=True)
    for name, (modname, help_, add_flags) in BENCHES.items():
        try:
            mod = importlib.import_module(modname)
        except ModuleNotFoundError as exc:
            if exc.name != modname:
                raise
            continue
        bp = sub.add_parser(name, help=help_, description=_first_paragraph(mod.__doc__ or help_),
                            formatter_class=HelpFormatter)
        add_flags(bp)
        bp.set_defaults(_bench_run=mod.run)


def _first_paragraph(doc: str) -> str:
    """A module docstring's first paragraph as one line (the whole sentence, never cut)."""
    return " ".join(doc.strip().split("\n\n")[0].split())


def run(args: argparse.Namespace) -> int:
    from dsa.cli.signals import stop_on_signals

    # SIGTERM (a scheduler, `timeout`, `kill`) stops a benchmark's sweep pool as Ctrl-C does.
    with stop_on_signals("dsa bench"):
        return int(args._bench_run(args) or 0)
