"""`dsa bench ...`: benchmarks that print their figures (speed targets live here, not in tests)."""

from __future__ import annotations

import argparse
import importlib

from deploy.cli.helpformat import HelpFormatter

HELP = "benchmarks: firmware step cost, convergence over seeds, Zenoh scaling, TLS cost, GBP against GTSAM"
DESCRIPTION = (
    "Benchmarks print medians and spreads measured in one run. This machine is shared and "
    "noisy: compare ratios from the same run, not absolute times across runs."
)

BENCHES = {
    "firmware": ("deploy.bench.firmware", "cost of one Firmware.step (full window, 3 neighbours)"),
    "convergence": ("deploy.bench.convergence", "t_conv, bandwidth, flops over seeds (in-process)"),
    "scale": ("deploy.bench.scale", "real-time factor, CPU, memory for N agent processes over Zenoh"),
    "robots": ("deploy.bench.robots", "cost per robot-tick and memory per robot from 10 to 2000 robots"),
    "apps": ("deploy.bench.apps", "shape formation times and logistics s_error (rw vs ke)"),
    "tls": ("deploy.bench.tls", "dsa run over mutual TLS with access control against plain TCP, same run"),
    "oracle": ("deploy.bench.oracle", "GBP's means and sigmas against the exact solution (GTSAM)"),
}


def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="bench", metavar="BENCH", required=True)
    for name, (modname, help_) in BENCHES.items():
        try:
            mod = importlib.import_module(modname)
        except ModuleNotFoundError as exc:
            if exc.name != modname:
                raise
            continue
        bp = sub.add_parser(name, help=help_, description=_first_paragraph(mod.__doc__ or help_),
                            formatter_class=HelpFormatter)
        mod.add_arguments(bp)
        bp.set_defaults(_bench_run=mod.run)


def _first_paragraph(doc: str) -> str:
    """A module docstring's first paragraph as one line (the whole sentence, never cut)."""
    return " ".join(doc.strip().split("\n\n")[0].split())


def run(args: argparse.Namespace) -> int:
    from deploy.cli.signals import stop_on_signals

    # SIGTERM (a scheduler, `timeout`, `kill`) stops a benchmark's sweep pool as Ctrl-C does.
    with stop_on_signals("dsa bench"):
        return int(args._bench_run(args) or 0)
