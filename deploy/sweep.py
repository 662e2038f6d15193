"""Sweeps: many in-process runs in parallel, each cached on disk the moment it finishes.

Rules:
1. A run is a *spec*: a JSON-able dict of `make_settings` keyword arguments (scenario, seed,
   duration, robots, arena, t_message, ...). Its cache key is the SHA-1 of the canonical JSON
   of the spec plus CACHE_VERSION, so a changed spec is a different run.
2. A finished run is written at once, atomically (temporary file + rename), to
   `<cache>/<key>.json`: an interrupted sweep never loses a finished result, and a rerun skips
   every spec already in the cache.
3. A failing run is recorded (its error and traceback, in the cache too) and the sweep goes
   on; failed runs are retried on the next sweep only with `retry_failed=True`.
4. Executors: local processes by default (concurrent.futures, one per core); `dask` runs the
   same function on a Dask distributed cluster (docs/sweeps.md says why Dask).
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
import tempfile
import traceback
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping

from tqdm import tqdm

CACHE_VERSION = 1
"""Bump when a change of the code makes old cached results wrong."""

Spec = Mapping[str, Any]


def spec_key(spec: Spec) -> str:
    canon = json.dumps({"v": CACHE_VERSION, **spec}, sort_keys=True, separators=(",", ":"))
    return hashlib.sha1(canon.encode()).hexdigest()[:16]


def run_one(spec: Spec) -> dict[str, Any]:
    """Run one spec in this process; the result is the --json summary plus per-robot extras."""
    from .inprocess import run_inprocess
    from .report import jsonable
    from .settings import make_settings

    result = run_inprocess(make_settings(**dict(spec)))
    out = result.summary()
    out["t_met_half_s"] = [fw.t_met_half for fw in result.firmware.values()]
    return jsonable(out)


def _safe(fn: Callable[[Spec], dict], spec: Spec) -> dict[str, Any]:
    try:
        return {"spec": dict(spec), "result": fn(spec)}
    except Exception as exc:  # noqa: BLE001 - a failing run is recorded, not fatal
        return {"spec": dict(spec), "error": f"{type(exc).__name__}: {exc}", "traceback": traceback.format_exc()}


def _write_atomic(path: Path, record: dict) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".tmp-", suffix=".json")
    with os.fdopen(fd, "w") as fh:
        json.dump(record, fh)
    os.replace(tmp, path)


def load_cached(cache: Path, spec: Spec) -> dict | None:
    p = cache / f"{spec_key(spec)}.json"
    if not p.exists():
        return None
    try:
        return json.loads(p.read_text())
    except (OSError, json.JSONDecodeError):
        return None  # a torn file from a crash before the rename cannot happen, but be safe


def run_sweep(specs: Iterable[Spec], cache: str | Path, workers: int | None = None,
              executor: str = "process", fn: Callable[[Spec], dict] = run_one,
              retry_failed: bool = False, progress: bool | None = None,
              dask_address: str | None = None) -> list[dict]:
    """Run every spec not yet cached; return the records (spec + result or error) in order."""
    specs = [dict(s) for s in specs]
    cache = Path(cache)
    cache.mkdir(parents=True, exist_ok=True)
    records: list[dict | None] = []
    todo: list[int] = []
    for i, s in enumerate(specs):
        rec = load_cached(cache, s)
        if rec is not None and ("result" in rec or not retry_failed):
            records.append(rec)
        else:
            records.append(None)
            todo.append(i)
    bar = tqdm(total=len(specs), initial=len(specs) - len(todo), unit="run", file=sys.stderr,
               disable=(not sys.stderr.isatty()) if progress is None else not progress, dynamic_ncols=True)
    failed = 0

    def finish(i: int, rec: dict) -> None:
        nonlocal failed
        _write_atomic(cache / f"{spec_key(specs[i])}.json", rec)
        records[i] = rec
        failed += "error" in rec
        bar.update(1)
        bar.set_postfix_str(f"{failed} failed" if failed else "", refresh=False)

    try:
        if not todo:
            pass
        elif executor == "process":
            n = workers or os.cpu_count() or 1
            if n == 1:
                for i in todo:
                    finish(i, _safe(fn, specs[i]))
            else:
                _run_pool(ProcessPoolExecutor(max_workers=n), fn, specs, todo, finish)
        elif executor == "dask":
            from .dask_executor import run_on_dask

            run_on_dask(fn, specs, todo, finish, workers=workers, address=dask_address, safe=_safe)
        else:
            from protocol.errors import SettingsError

            raise SettingsError(f"unknown executor '{executor}': choose process or dask")
    finally:
        bar.close()
    return [r for r in records if r is not None]


def _run_pool(pool: ProcessPoolExecutor, fn, specs, todo, finish) -> None:
    with pool:
        pending: dict[Future, int] = {pool.submit(_safe, fn, specs[i]): i for i in todo}
        try:
            while pending:
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                for fut in done:
                    finish(pending.pop(fut), fut.result())
        except BaseException:
            for fut in pending:
                fut.cancel()
            raise


def results_only(records: Iterable[dict]) -> list[dict]:
    """The results of the records that succeeded, each with its spec under 'spec'."""
    return [{**r["result"], "spec": r["spec"]} for r in records if "result" in r]
