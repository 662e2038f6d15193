"""How long the firmware's kernels take to compile on an empty numba cache, and to load from it.

Why: the first run on a machine (a fresh install, a clean checkout, a new CPU) compiles every
kernel it calls before its clock starts (agent/jit.py rule 1); every later process loads
numba's cache instead. A process that steps each robot's Firmware (`dsa sim` below 20 robots,
a lone agent) compiles Firmware.step's kernels; a batched step (agent/swarm.py) compiles its
own on top. Both go through the shells' `warm_kernels` (deploy/runners/warm.py: on both cores
while the cache is cold). Each repeat times, in fresh processes on a cache directory of its own
(NUMBA_CACHE_DIR, removed after, so the checkout's own cache is neither used nor touched): the
first, then the batched step's on the same cache, then a process loading both; and a batched
first run's whole compile on another. With --alone, also a batched run's kernels compiled by
one process on a cache of its own, with no helper: the compile's CPU, which a machine's other
load moves less than the two processes' wall clock.

    python bench/first_compile.py                 # 3 repeats
    python bench/first_compile.py --repeats 7 --json
    python bench/first_compile.py --repeats 5 --alone
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile

_TIMED = """
import json, sys, time
t0 = time.perf_counter()
from dsa.agent.firmware_params import FirmwareParams
from dsa.agent.swarm import Swarm
from dsa.runners.warm import warm_kernels
if sys.argv[1] == "swarm":
    compiled = warm_kernels(True)
    Swarm([0, 1], 1, FirmwareParams())
elif sys.argv[1] == "alone":  # every kernel of a batched run, in this process only
    from dsa.agent import graph_arrays
    from dsa.agent.swarm import warm_ticks
    compiled = graph_arrays.warm(True)
    warm_ticks()
else:
    compiled = warm_kernels(False)
print(json.dumps({"seconds": time.perf_counter() - t0, "compiled": compiled}))
"""
"""One process, timed from before its imports, warming as the shells do: the per-robot kernels,
and with "swarm" the batched step's as well; "alone": the batched run's kernels with no helper."""


def _timed(cache: str, what: str, timeout: float) -> dict:
    env = {**os.environ, "NUMBA_CACHE_DIR": cache}
    out = subprocess.run([sys.executable, "-c", _TIMED, what], env=env, capture_output=True, text=True,
                         timeout=timeout, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def first_compile(repeats: int, timeout: float = 600.0, alone: bool = False) -> dict:
    """Per repeat on an empty cache: the per-robot kernels' first compile [s], then the
    batched step's on top (a Swarm made on the same cache), then a process loading both; and,
    on another empty cache, a batched first run's whole compile; with `alone`, on a third, the
    batched run's kernels compiled by one process."""
    firmware, batched, load, whole, by_one, compiled = [], [], [], [], [], True
    for _ in range(repeats):
        for what in ("firmware", "whole", *(("alone",) if alone else ())):
            cache = tempfile.mkdtemp(prefix="dsa-numba-cache-")
            try:
                first = _timed(cache, {"firmware": "firmware", "whole": "swarm"}.get(what, what), timeout)
                compiled = compiled and first["compiled"]
                if what != "firmware":
                    (whole if what == "whole" else by_one).append(first["seconds"])
                    continue
                firmware.append(first["seconds"])
                batched.append(_timed(cache, "swarm", timeout)["seconds"])
                load.append(_timed(cache, "swarm", timeout)["seconds"])
            finally:
                shutil.rmtree(cache, ignore_errors=True)
    out = {"compiled": compiled, "firmware_s": firmware, "batched_s": batched, "load_s": load, "whole_s": whole,
           "firmware_median_s": statistics.median(firmware), "batched_median_s": statistics.median(batched),
           "load_median_s": statistics.median(load), "whole_median_s": statistics.median(whole)}
    if alone:
        out.update(alone_s=by_one, alone_median_s=statistics.median(by_one))
    return out


def _range(xs: list[float]) -> str:
    return f"{statistics.median(xs):.1f} s ({min(xs):.1f}-{max(xs):.1f})"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=3, help="cold and warm process pairs (default: 3)")
    ap.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    ap.add_argument("--alone", action="store_true",
                    help="also time a batched run's kernels compiled by one process, with no helper")
    a = ap.parse_args(argv)
    if a.repeats < 1:
        ap.error("--repeats must be at least 1")
    try:
        r = first_compile(a.repeats, alone=a.alone)
    except subprocess.CalledProcessError as exc:
        print(f"first_compile: the timed process failed: {(exc.stderr or '').strip()[-300:]}", file=sys.stderr)
        return 1
    if a.json:
        print(json.dumps(r))
    elif not r["compiled"]:
        print(f"no compiler (numba missing or NUMBA_DISABLE_JIT=1): the kernels stay Python; warm "
              f"{r['firmware_median_s']:.2f} s, with a Swarm {r['batched_median_s']:.2f} s (medians of {a.repeats})")
    else:
        print(f"first compile, medians of {a.repeats}: each robot's Firmware {_range(r['firmware_s'])}; "
              f"then the batched step's kernels {_range(r['batched_s'])}; both from the cache "
              f"{_range(r['load_s'])}; a batched first run, all at once, {_range(r['whole_s'])}"
              + (f"; its kernels by one process alone {_range(r['alone_s'])}" if a.alone else ""))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
