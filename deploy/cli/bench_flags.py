"""The flags of every `dsa bench` benchmark (deploy/cli/bench.py registers them), and the
parser of `python -m dsa.bench.floor`, which `dsa bench scale` starts as a child process.

Each ``<bench>_flags(parser)`` adds one bench's flags; the bench's ``run(args)`` reads them
by their dests. Defaults that a bench also uses itself are the bench module's constants.
"""

from __future__ import annotations

import argparse


def firmware_flags(p: argparse.ArgumentParser) -> None:
    """`dsa bench firmware` (deploy/bench/firmware.py)."""
    p.add_argument("--seconds", type=float, default=60.0, help="simulated seconds to time after warm-up")
    p.add_argument("--warmup", type=float, default=10.0, help="simulated seconds before timing (fills the window)")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of the table")


def convergence_flags(p: argparse.ArgumentParser) -> None:
    """`dsa bench convergence` (deploy/bench/convergence.py)."""
    from dsa.bench.convergence import DEFAULT_VARIANTS, VARIANTS

    p.add_argument("--seeds", type=int, default=40, help="seeds 1..N per variant (default 40)")
    p.add_argument("--duration", type=float, default=300.0, help="simulated seconds per run")
    p.add_argument("--robots", type=int, default=10, help="robots per run")
    p.add_argument("--arena", type=float, default=5.0, help="arena side [m]")
    p.add_argument("--t-message", type=float, default=0.1, help="GBP update and exchange period [s]")
    p.add_argument("--variants", default=",".join(DEFAULT_VARIANTS),
                   help=f"comma list of: {', '.join(VARIANTS)} (default: {','.join(DEFAULT_VARIANTS)})")
    p.add_argument("--against", default="defaults", help="reference variant of the differences")
    p.add_argument("--stop", choices=("conv",), default=None,
                   help="end each run at the first whole second after t_conv (cheaper; bandwidth and "
                   "flops are then rates up to t_conv, not over --duration)")
    p.add_argument("--workers", type=int, default=None, help="parallel runs (default: one per core)")
    p.add_argument("--cache", default=None, help="sweep cache directory (default: a temporary one)")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of the table")


def scale_flags(p: argparse.ArgumentParser) -> None:
    """`dsa bench scale` (deploy/bench/scale.py)."""
    from dsa.bench.scale import DEFAULT_SHARED, DEFAULT_SIZES

    p.add_argument("--sizes", default=DEFAULT_SIZES, help="swarm sizes run with one robot per agent process")
    p.add_argument("--shared", default=DEFAULT_SHARED,
                   help="N:K cases with K robots per agent process, comma-separated; N:Kb batches their "
                   "frames (dsa run --batch); '' for none")
    p.add_argument("--duration", type=float, default=10.0, help="simulated seconds per case")
    p.add_argument("--arena", type=float, default=None,
                   help="arena side [m] for every case (default: sqrt(N / 0.4), the paper's density)")
    p.add_argument("--seed", type=int, default=1, help="run seed of every case")
    p.add_argument("--clock", choices=("lockstep", "realtime"), default="lockstep",
                   help="the world's clock in every case (dsa run --clock)")
    p.add_argument("--no-inprocess", action="store_true", help="skip the in-process comparison runs")
    p.add_argument("--no-floor", action="store_true",
                   help="skip the Zenoh floor runs (deploy/bench/floor.py: the same lockstep handshake with "
                   "no firmware and no world, the fastest any Python lockstep over Zenoh goes here)")
    p.add_argument("--json", action="store_true", help="print the rows as one JSON object")
    p.add_argument("--out", metavar="FILE", help="also write the rows as JSON here")
    p.add_argument("--timeout", type=float, default=1800.0, help="wall-clock limit per case [s]")


def robots_flags(p: argparse.ArgumentParser) -> None:
    """`dsa bench robots` (deploy/bench/robots.py)."""
    from dsa.bench.robots import DEFAULT_PROCS, DEFAULT_RUN_MAX, DEFAULT_SIZES

    p.add_argument("--sizes", default=DEFAULT_SIZES, help="swarm sizes, comma-separated")
    p.add_argument("--duration", type=float, default=5.0, help="simulated seconds per case")
    p.add_argument("--seed", type=int, default=1, help="run seed of every case")
    p.add_argument("--run-max", type=int, default=DEFAULT_RUN_MAX,
                   help="largest size also run with `dsa run` (0: in-process only)")
    p.add_argument("--procs", type=int, default=DEFAULT_PROCS,
                   help="batched agent processes per `dsa run` (robots per process = ceil(N / procs))")
    p.add_argument("--figure", metavar="FILE", help="write the log-log figure here (png or svg)")
    p.add_argument("--json", action="store_true", help="print the rows as one JSON object")
    p.add_argument("--out", metavar="FILE", help="also write the rows as JSON here")
    p.add_argument("--timeout", type=float, default=3600.0, help="wall-clock limit per case [s]")


def apps_flags(p: argparse.ArgumentParser) -> None:
    """`dsa bench apps` (deploy/bench/apps.py)."""
    p.add_argument("--quick", action="store_true", help="the quick preset (see the module doc)")
    p.add_argument("--parts", default="shapes,logistics", help="comma list of: shapes, logistics")
    p.add_argument("--seeds", type=int, default=None, help="seeds for both parts (default: the preset's)")
    p.add_argument("--shape-seeds", type=int, default=None, help="seeds of the shapes part (default: --seeds)")
    p.add_argument("--logistics-seeds", type=int, default=None, help="seeds of the logistics part (default: --seeds)")
    p.add_argument("--shapes", default=None, help="shape schedule (default: the preset's)")
    p.add_argument("--shape-interval", type=float, default=60.0, help="seconds each shape is held")
    p.add_argument("--shape-duration", type=float, default=None, help="simulated seconds per shapes run")
    p.add_argument("--shape-robots", type=int, default=150, help="robots per shapes run")
    p.add_argument("--shape-arena", type=float, default=7.5, help="arena side of the shapes runs [m]")
    p.add_argument("--logistics-duration", type=float, default=None, help="simulated seconds per logistics run")
    p.add_argument("--carriers", type=int, default=10, help="carriers per logistics run")
    p.add_argument("--v-agg", default="0,0.01", help="comma list of aggregate carrier speeds [m/s]")
    p.add_argument("--workers", type=int, default=2, help="parallel runs (this machine: 2 at most)")
    p.add_argument("--cache", default="runs/cache",
                   help="sweep cache directory, shared with `dsa experiment` (a rerun resumes)")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of the table")


def tls_flags(p: argparse.ArgumentParser) -> None:
    """`dsa bench tls` (deploy/bench/tls.py)."""
    p.add_argument("--robots", type=int, default=10, help="robots in the swarm (agent processes)")
    p.add_argument("--duration", type=float, default=60.0, help="simulated seconds per run")
    p.add_argument("--seed", type=int, default=1, help="scenario seed (the same in every run)")
    p.add_argument("--repeats", type=int, default=3, help="runs per case, alternated")
    p.add_argument("--json", action="store_true", help="print the rows and medians as one JSON object")
    p.add_argument("--timeout", type=float, default=1800.0, help="wall-clock limit per run [s]")
    p.add_argument("--no-acl-log", action="store_true",
                   help="add a third case: TLS without reading the access control's decisions (dsa run --no-acl-log)")


def oracle_flags(p: argparse.ArgumentParser) -> None:
    """`dsa bench oracle` (deploy/bench/oracle.py)."""
    p.add_argument("--seeds", type=int, default=10, help="seeds 1..N")
    p.add_argument("--robots", type=int, default=10, help="robots per run")
    p.add_argument("--arena", type=float, default=5.0, help="arena side [m]")
    p.add_argument("--duration", type=float, default=120.0, help="simulated seconds before the graph is held")
    p.add_argument("--max-rounds", type=int, default=5000, help="GBP rounds on the held graph, at most")
    p.add_argument("--tol", type=float, default=1e-5,
                   help="fixed point: no mean moves more than this over 50 rounds [m]")
    p.add_argument("--json", action="store_true",
                   help="print exactly one JSON object on stdout (with every variable's row)")


def world_tick_flags(p: argparse.ArgumentParser) -> None:
    """`dsa bench world-tick` (deploy/bench/world_tick.py)."""
    p.add_argument("--robots", type=int, default=10, help="stand-in robots")
    p.add_argument("--arena", type=float, default=5.0, help="arena side [m]")
    p.add_argument("--carriers", type=int, default=0, help="carriers (logistics)")
    p.add_argument("--ticks", type=int, default=6000, help="world ticks to time")
    p.add_argument("--seed", type=int, default=1, help="world seed")


def floor_parser(description: str) -> argparse.ArgumentParser:
    """`python -m dsa.bench.floor` (deploy/bench/floor.py); --echo, --count and --connect are
    its agent processes' (hidden)."""
    ap = argparse.ArgumentParser(description=description,
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--agents", type=int, default=10, help="robots (one ping/pong key each)")
    ap.add_argument("--per-process", type=int, default=1, help="robots per agent process")
    ap.add_argument("--ticks", type=int, default=3000, help="lockstep rounds")
    ap.add_argument("--broadcast", action="store_true",
                    help="one tick message for all robots on one key (each agent reads its part) "
                    "instead of one per robot")
    ap.add_argument("--batch", action="store_true",
                    help="one tick message and one reply per agent process (dsa run --batch)")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--echo", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--count", type=int, default=1, help=argparse.SUPPRESS)
    ap.add_argument("--connect", help=argparse.SUPPRESS)
    return ap
