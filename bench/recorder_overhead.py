#!/usr/bin/env python3
"""How much the Rerun recorder slows `dsa sim` (budget: 20%, issue 5).

The same seeded `dsa sim` run without and with `--rrd FILE`, `--repeat` times each,
interleaved, after one warm-up of each (so imports and first-use set-up are not counted
against either side). Each run is timed around the whole `dsa sim` command in this process:
the run, the outputs, and for --rrd the recorder's close (its last flush and the file
footer). Prints the medians and the ratio; wall clock is the criterion, process CPU time
(which includes Rerun's encoder threads) is printed beside it. `--subprocess` also times the
whole `dsa sim` command line in fresh interpreters, where importing rerun (about half a
second) is part of the cost.

    python bench/recorder_overhead.py                   # 10 robots, 5 m, 120 s, seed 1
    python bench/recorder_overhead.py --robots 50 --arena 11 --duration 60 --subprocess
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from dsa.cli import main as dsa


def sim_args(a: argparse.Namespace) -> list[str]:
    return ["sim", "--robots", str(a.robots), "--arena", str(a.arena), "--duration", str(a.duration),
            "--seed", str(a.seed), "--viewer", "none", "--no-progress", "--json", "--log-rate", str(a.log_rate)]


def timed(argv: list[str]) -> tuple[float, float]:
    w0, c0 = time.perf_counter(), time.process_time()
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        rc = dsa(argv)
    if rc != 0:
        raise SystemExit(f"dsa {' '.join(argv)} exited {rc}")
    return time.perf_counter() - w0, time.process_time() - c0


def timed_subprocess(argv: list[str]) -> tuple[float, float]:
    """(wall, user + sys CPU) of a whole `dsa` command line in a fresh interpreter."""
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    w0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "dsa.cli", *argv], cwd=ROOT, check=True,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    w = time.perf_counter() - w0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    return w, (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--robots", type=int, default=10)
    ap.add_argument("--arena", type=float, default=5.0)
    ap.add_argument("--duration", type=float, default=120.0, help="simulated seconds (dsa sim's default)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--log-rate", type=float, default=10.0)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--subprocess", action="store_true", help="also time whole `dsa sim` command lines")
    a = ap.parse_args()
    base = sim_args(a)
    with tempfile.TemporaryDirectory() as tmp:
        rrd = os.path.join(tmp, "bench.rrd")
        with_rrd = base + ["--rrd", rrd]
        timed(base), timed(with_rrd)  # warm-up: imports, first-use set-up
        plain: list[tuple[float, float]] = []
        logged: list[tuple[float, float]] = []
        for _ in range(a.repeat):
            plain.append(timed(base))
            logged.append(timed(with_rrd))
        size = os.path.getsize(rrd)
        wp, wl = statistics.median(w for w, _ in plain), statistics.median(w for w, _ in logged)
        cp, cl = statistics.median(c for _, c in plain), statistics.median(c for _, c in logged)
        print(f"dsa {' '.join(base)}")
        print(f"  runs each           {a.repeat} (interleaved, after one warm-up each)")
        print(f"  without --rrd       wall {wp:.3f} s   cpu {cp:.3f} s   "
              f"(all: {', '.join(f'{w:.3f}' for w, _ in plain)})")
        print(f"  with --rrd          wall {wl:.3f} s   cpu {cl:.3f} s   "
              f"(all: {', '.join(f'{w:.3f}' for w, _ in logged)})")
        print(f"  recording           {size / 1e6:.2f} MB, {a.log_rate:g} frames per simulated second")
        print(f"  ratio (wall)        {wl / wp:.3f}   budget 1.20 -> {'ok' if wl / wp <= 1.2 else 'OVER'}")
        print(f"  ratio (cpu)         {cl / cp:.3f}")
        if a.subprocess:
            sp_, sl_ = [], []
            for _ in range(a.repeat):
                sp_.append(timed_subprocess(base))
                sl_.append(timed_subprocess(with_rrd))
            sp, sl = statistics.median(w for w, _ in sp_), statistics.median(w for w, _ in sl_)
            csp, csl = statistics.median(c for _, c in sp_), statistics.median(c for _, c in sl_)
            print(f"  whole command       wall {sp:.3f} s vs {sl:.3f} s: ratio {sl / sp:.3f}; "
                  f"cpu {csp:.3f} s vs {csl:.3f} s: ratio {csl / csp:.3f} (includes importing rerun)")
    return 0 if wl / wp <= 1.2 else 1


if __name__ == "__main__":
    sys.exit(main())
