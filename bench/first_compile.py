"""How long the firmware's kernels take to compile on an empty numba cache, and to load from it.

Why: the first run on a machine (a fresh install, a clean checkout, a new CPU) compiles every
kernel before its clock starts (agent/jit.py rule 1, `graph_arrays.warm()` and a Swarm's tick
kernels); every later process loads numba's cache instead. Each repeat times both in fresh
processes on a cache directory of its own (NUMBA_CACHE_DIR), removed after, so the checkout's
own cache is neither used nor touched.

    python bench/first_compile.py                 # 3 repeats
    python bench/first_compile.py --repeats 7 --json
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
import json, time
t0 = time.perf_counter()
from dsa.agent import graph_arrays
from dsa.agent.firmware_params import FirmwareParams
from dsa.agent.swarm import Swarm
compiled = graph_arrays.warm()
Swarm([0, 1], 1, FirmwareParams())
print(json.dumps({"seconds": time.perf_counter() - t0, "compiled": compiled}))
"""
"""One process: import, warm and a Swarm (its tick kernels), timed from before the imports."""


def _timed(cache: str, timeout: float) -> dict:
    env = {**os.environ, "NUMBA_CACHE_DIR": cache}
    out = subprocess.run([sys.executable, "-c", _TIMED], env=env, capture_output=True, text=True,
                         timeout=timeout, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def first_compile(repeats: int, timeout: float = 600.0) -> dict:
    """Per repeat: the cold process's seconds (it compiles) and the next one's (it loads)."""
    cold, warm, compiled = [], [], True
    for _ in range(repeats):
        cache = tempfile.mkdtemp(prefix="dsa-numba-cache-")
        try:
            first = _timed(cache, timeout)
            cold.append(first["seconds"])
            warm.append(_timed(cache, timeout)["seconds"])
            compiled = compiled and first["compiled"]
        finally:
            shutil.rmtree(cache, ignore_errors=True)
    return {"compiled": compiled, "compile_s": cold, "load_s": warm,
            "compile_median_s": statistics.median(cold), "load_median_s": statistics.median(warm)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=3, help="cold and warm process pairs (default: 3)")
    ap.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    a = ap.parse_args(argv)
    if a.repeats < 1:
        ap.error("--repeats must be at least 1")
    try:
        r = first_compile(a.repeats)
    except subprocess.CalledProcessError as exc:
        print(f"first_compile: the timed process failed: {(exc.stderr or '').strip()[-300:]}", file=sys.stderr)
        return 1
    if a.json:
        print(json.dumps(r))
    elif not r["compiled"]:
        print(f"no compiler (numba missing or NUMBA_DISABLE_JIT=1): warm and a Swarm take "
              f"{r['compile_median_s']:.2f} s (median of {a.repeats}), the kernels stay Python")
    else:
        print(f"first compile {r['compile_median_s']:.1f} s (median of {a.repeats}, "
              f"{min(r['compile_s']):.1f}-{max(r['compile_s']):.1f} s); from the cache "
              f"{r['load_median_s']:.2f} s ({min(r['load_s']):.2f}-{max(r['load_s']):.2f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
