"""The sweep's distributed executor: the same runs on a Dask distributed cluster.

Rules:
1. Only this module imports dask; it is optional (`pip install -e '.[cluster]'`), and a
   missing install is a one-line SettingsError saying so.
2. Results come back to the submitting process, which writes the cache (deploy/experiments/sweep.py
   rule 2): workers need no shared file system, and a lost worker loses at most its
   running task (Dask reschedules it; a task that keeps killing workers is recorded as
   failed).
3. Each run is one task keyed by its spec's cache key, submitted with pure=False, so Dask
   never merges or reuses tasks behind the cache's back.
4. `address` None starts a LocalCluster of `workers` single-threaded worker processes for
   this sweep and closes it after; a scheduler address connects to an existing cluster;
   an existing `distributed.Client` is used as is (tests pass one on an in-process
   LocalCluster) and left open.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from dsa.protocol.errors import SettingsError


def _import():
    try:
        from dask.distributed import Client, LocalCluster, as_completed
    except ImportError:
        raise SettingsError("--executor dask needs Dask distributed: pip install -e '.[cluster]' "
                            "(or pip install 'dask[distributed]')") from None
    return Client, LocalCluster, as_completed


def run_on_dask(fn: Callable, specs: Sequence[Mapping[str, Any]], todo: Sequence[int],
                finish: Callable[[int, dict], None],
                *, workers: int | None = None, address: Any = None, safe: Callable,
                task_key: Callable[[Mapping[str, Any]], str]) -> None:
    """Run `safe(fn, specs[i])` for every i in todo on Dask; call finish(i, record) as each ends.

    `task_key(spec)` names each Dask task (the sweep passes its cache key), so this module
    needs nothing from the sweep and the two do not import each other.
    """
    Client, LocalCluster, as_completed = _import()

    owned: list = []
    if address is None:
        cluster = LocalCluster(n_workers=workers or os.cpu_count() or 1, threads_per_worker=1,
                               processes=True, dashboard_address=None, silence_logs=logging.ERROR)
        client = Client(cluster)
        owned += [client, cluster]
    elif isinstance(address, str):
        client = Client(address)
        owned.append(client)
    else:
        client = address  # an existing distributed.Client
    futures = {}
    try:
        for i in todo:
            fut = client.submit(safe, fn, specs[i], key=f"dsa-run-{task_key(specs[i])}", pure=False)
            futures[fut] = i
        for fut in as_completed(list(futures)):
            i = futures.pop(fut)
            try:
                rec = fut.result()
            except Exception as exc:  # noqa: BLE001 - e.g. KilledWorker: recorded, the sweep goes on
                rec = {"spec": dict(specs[i]), "error": f"{type(exc).__name__}: {exc}", "traceback": ""}
            finish(i, rec)
    finally:
        if futures:
            client.cancel(list(futures))
        for obj in owned:
            obj.close()
