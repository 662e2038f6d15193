"""The firmware's kernels compiled before a run: on both cores when numba's cache is cold.

Why: a first run on a machine (a fresh install, a clean checkout) compiles every kernel it
will call before its clock starts (agent/jit.py rule 1), about 9 s for each robot's Firmware
on one core and 13 s with the batched step's (docs/decisions.md#d121). The kernels fall in two
halves that share few callees (agent/graph_arrays.py WARM_PARTS): here the graph's compile in
this process (with the batched step's tick kernels, agent/swarm.py `warm_ticks`, for a batched
run) while a helper process compiles the exchange's, and each loads what the other has already
cached (numba's cache is per kernel; a process finds there what another wrote), so a first
compile takes about half as long. With the cache warm this is the plain `graph_arrays.warm`: a
cache load, no helper.

Rules:
1. The helper is started with subprocess (no fork) before any Zenoh session of this process
   exists, and is always stopped: waited for (at most HELPER_TIMEOUT), or killed when it is
   stuck or this process's own compile fails or is interrupted (Ctrl-C).
2. The helper cannot change a result: kernels are the same compiled or not, and whatever it
   did not cache (it failed, it was killed) this process compiles itself afterwards.
"""

from __future__ import annotations

import contextlib
import subprocess
import sys

from dsa.agent import exchange_kernels as X
from dsa.agent import graph_arrays, jit
from dsa.agent import graph_kernels as K
from dsa.agent.swarm import warm_ticks

HELPER_TIMEOUT = 600.0
"""Wall-clock bound on the helper's compile [s]: about 10 s on an idle core."""


def warm_kernels(batched: bool) -> bool:
    """`graph_arrays.warm(batched)`, on two processes when the cache is cold (module rules).
    Whether the kernels are compiled."""
    if not (jit.compile_kernels() and jit.cache_cold(*_probes(batched))):  # no compiler, or a warm cache
        return graph_arrays.warm(batched)
    helper = subprocess.Popen(
        [sys.executable, "-c", f"from dsa.agent import graph_arrays; graph_arrays.warm({batched}, part='exchange')"],
        stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        graph_arrays.warm(batched, part="graph")
        if batched:  # the batched step's tick kernels: this half, while the helper compiles its own
            warm_ticks()
        with contextlib.suppress(subprocess.TimeoutExpired):  # stuck: its half is compiled here below
            helper.wait(timeout=HELPER_TIMEOUT)
    finally:  # done, stuck, this compile failed, or Ctrl-C: the helper does not outlive it
        if helper.poll() is None:
            helper.kill()
            helper.wait()
    return graph_arrays.warm(batched)  # the helper's half from the cache, or compiled here


def _probes(batched: bool) -> tuple:
    """A kernel of each half (read after compile_kernels replaced them by their compiled forms)."""
    return (K.fire, X.apply, K.fire_each, X.intake) if batched else (K.fire, X.apply)
