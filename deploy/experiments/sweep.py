"""Sweeps: many in-process runs in parallel, each cached on disk the moment it finishes.

Rules:
1. A run is a *spec*: a JSON-able dict of `make_settings` keyword arguments (scenario, seed,
   duration, robots, arena, t_message, ...) plus, optionally, the run keys of RUN_KEYS (early
   stop, what to keep of the time series; see `run_one`). Its cache key (`spec_key`) is the
   SHA-1 of the canonical JSON of the spec, CACHE_VERSION, the behaviour's revision and the
   canary digest (deploy/experiments/canary.py: the bytes of a few very short runs through
   every result-deciding path, and the plugins' versions). So a changed spec is a different
   run, and so is the same spec run by code that computes anything differently; code that
   computes the same bits (a comment, a refactor) keeps the cache. The key never depends on
   source text. The digest is computed once per process, in the sweep's parent.
2. A finished run is written at once, atomically (temporary file in the same directory,
   fsync, rename), to `<cache>/<key>.json`: an interrupted sweep never loses a finished
   result, never leaves a partial file under a key, and a rerun skips every spec already in
   the cache.
3. A failing run is recorded (its error and traceback, in the cache too) and the sweep goes
   on; failed runs are retried on the next sweep only with `retry_failed=True`. An
   interrupt (Ctrl-C) is not a failure: the pool stops, unfinished runs are not recorded.
4. Executors: local processes by default (concurrent.futures, one per core; seed by seed,
   the most expensive specs of a seed first); `dask` runs the same function on a Dask distributed cluster
   (deploy/experiments/dask_executor.py; docs/sweeps.md says why Dask). Both write the same cache.
"""

from __future__ import annotations

import hashlib
import json
import os
import signal
import sys
import tempfile
import time
import traceback
from collections.abc import Callable, Iterable, Mapping
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from pathlib import Path
from typing import Any

from tqdm import tqdm

from dsa.experiments.canary import canary_digest
from dsa.protocol.errors import SettingsError
from dsa.world.scenario import get_scenario

CACHE_VERSION = 4
"""Bump when a change makes every old cached result wrong and the canary does not see it: a
change of run_one's own logic (this module's: the canary runs as `dsa sim` does), or a change
of results only outside the canary's coverage (canary.py rule 4).
3: the faithful defaults of docs/convergence.md (first outward message at creation, no
stand-in, the velocity that moved the robot, reflection on contact).
4: the key holds the canary digest (no result changed: the v3 archive was re-keyed,
tools/pack_cache.py --rekey)."""
BEHAVIOUR_REVISIONS: dict[str, int] = {"ke": 2}
"""Bump a behaviour's revision when a change of its code makes only the cached runs of that
behaviour wrong; runs of the other behaviours stay valid (a behaviour absent here is at 1).
ke 2: a target within ke_verify_range that is not in view has moved (docs/decisions.md)."""

Spec = Mapping[str, Any]
Finish = Callable[[int, dict], None]

RUN_KEYS = ("stop", "skip_impossible", "timeseries", "rows_every_s")
"""Spec keys that are not settings but tell `run_one` how to run and what to keep:
- stop: "conv" ends the run at the first whole second after t_conv; "conv_met_half" also
  waits until every robot has met half the swarm (t_met_half known). Absent: full duration.
- skip_impossible: true turns a SettingsError (e.g. the robots do not fit the arena) into
  the result {"skipped": reason} instead of a failure (the paper skips such runs).
- timeseries: {"every_s": 1.0, "columns": ["t", "s_error", ...]} keeps those columns of
  World.timeseries(), subsampled, under result["timeseries"].
- rows_every_s: keep World.robot_rows() every that many seconds under result["robot_rows"].
"""


def _behaviour_of(spec: Spec) -> str:
    """The behaviour a spec runs: its own, or its scenario's (world/scenario.py)."""
    if spec.get("behaviour"):
        return str(spec["behaviour"])
    try:
        return get_scenario(str(spec.get("scenario", "convergence"))).behaviour
    except SettingsError:  # an unknown scenario fails in run_one, with its message
        return ""


def spec_key(spec: Spec, *, digest: str | None = None) -> str:
    """The cache key of a spec (rule 1) with today's key function.

    ``digest``: the canary digest, if the caller has it (default: canary_digest(), computed
    once per process). The key does not depend on the source text: a comment or a refactor
    that moves no result keeps every cached run."""
    return key_of(spec, canary_digest() if digest is None else digest)


def key_of(spec: Spec, digest: str | None, version: int = CACHE_VERSION,
           revisions: Mapping[str, int] | None = None) -> str:
    """The key of a spec under a given key function: ``digest`` the canary digest (None: none,
    as keys were up to CACHE_VERSION 3), ``version`` the CACHE_VERSION, ``revisions`` the
    BEHAVIOUR_REVISIONS (default: today's). tools/pack_cache.py --rekey reads an archive's
    names with the function that wrote them and writes them with today's."""
    head: dict[str, Any] = {"v": version}
    if digest is not None:
        head["canary"] = digest
    rev = (BEHAVIOUR_REVISIONS if revisions is None else revisions).get(_behaviour_of(spec), 1)
    if rev > 1:  # revision 1 adds nothing, so runs cached before revisions existed stay valid
        head["behaviour_rev"] = rev
    used = spec_plugins(spec)
    if used:  # a third-party plugin the spec names: its distribution and version (the canary never runs it)
        head["plugins"] = used
    canon = json.dumps({**head, **spec}, sort_keys=True, separators=(",", ":"))
    return hashlib.sha1(canon.encode()).hexdigest()[:16]


PLUGIN_KEYS: tuple[tuple[str, str], ...] = (("behaviour", "behaviour"), ("scenario", "scenario"),
                                            ("radio_model", "radio_model"), ("metric", "metric"),
                                            ("adversary", "adversary"), ("shape", "shapes"))
"""(plugin kind, spec key) of every setting that names a plugin."""


def spec_plugins(spec: Spec) -> list[list[str]]:
    """[kind, name, distribution, version] of every plugin from another distribution than
    dsa-swarm that the spec names: a run's result depends on their code, which only their
    version identifies. Built-ins add nothing (the canary runs them), so a spec that uses only
    built-ins keys as it did before plugins existed, whatever else is installed."""
    from dsa.protocol import plugins

    out = []
    for kind, key in PLUGIN_KEYS:
        value = spec.get(key)
        names = [value] if isinstance(value, str) else list(value or ())
        reg = plugins.registry(kind)
        for item in names:
            name = str(item).split(":")[1] if kind == "adversary" and ":" in str(item) else str(item)
            name = name.split(":")[0] if kind == "shape" else name
            if name in reg:
                info = reg.info(name)
                if info.distribution != plugins.HOME:
                    out.append([kind, name, info.distribution, info.version])
    return sorted(out)


class _Stop(Exception):
    """Raised by the on_tick hook to end a run early (the world is kept by the hook)."""


def run_one(spec: Spec) -> dict[str, Any]:
    """Run one spec in this process; the result is the --json summary plus per-robot extras.

    Always: 't_met_half_s' (one entry per robot, None if it never met half the swarm) and
    'stopped_early'. The RUN_KEYS add or change what is kept (see there).
    """
    from dsa.protocol.errors import SettingsError
    from dsa.report import jsonable
    from dsa.runners.inprocess import RunResult, run_inprocess
    from dsa.settings import make_settings

    spec = dict(spec)
    run = {k: spec.pop(k) for k in RUN_KEYS if k in spec}
    stop = run.get("stop")
    if stop not in (None, "conv", "conv_met_half"):
        raise SettingsError(f"unknown stop '{stop}': use conv or conv_met_half")
    try:
        settings = make_settings(**spec)
        if run.get("skip_impossible"):
            from dsa.world.core import World

            World(settings.world, settings.seed)  # placement is checked here
    except SettingsError as exc:
        if run.get("skip_impossible"):
            return {"skipped": str(exc)}
        raise

    met_half: dict[int, float | None] = {}
    box: dict[str, Any] = {}
    every = max(1, round(settings.world.physics_hz))

    def on_tick(world, commands) -> None:
        for rid, cmd in commands.items():
            if cmd.telemetry is not None:
                met_half[rid] = cmd.telemetry.t_met_half
        box["world"] = world
        if stop and world.tick % every == 0 and world.tick > 0 and world.results()["t_conv_s"] is not None \
                and (stop == "conv" or (len(met_half) == len(world.robot_ids)
                                        and all(v is not None for v in met_half.values()))):
            raise _Stop

    t0, c0 = time.perf_counter(), time.process_time()
    try:
        result = run_inprocess(settings, on_tick=on_tick)
        stopped = False
        assert result.firmware is not None  # a finished in-process run returns its firmware
        t_met = [fw.t_met_half for fw in result.firmware.values()]
    except _Stop:
        result = RunResult(settings, box["world"], None, time.perf_counter() - t0, {"backend": "inprocess"},
                           time.process_time() - c0)
        stopped = True
        t_met = [met_half.get(i) for i in result.world.robot_ids]
    out = result.summary()
    out["t_met_half_s"] = t_met
    out["stopped_early"] = stopped
    if run.get("timeseries"):
        ts_spec = run["timeseries"]
        out["timeseries"] = _subsample(result.world.timeseries(), float(ts_spec.get("every_s", 1.0)),
                                       ts_spec.get("columns"))
    if run.get("rows_every_s"):
        out["robot_rows"] = _subsample(result.world.robot_rows(), float(run["rows_every_s"]), None)
    return jsonable(out)


def _subsample(cols: Mapping[str, Any], every_s: float, columns: Iterable[str] | None) -> dict[str, list]:
    """The rows whose t is a multiple of every_s (to 1 ms), floats rounded to 0.1 mm."""
    import numpy as np

    t = np.asarray(cols["t"], dtype=float)
    q = t / every_s
    keep = np.abs(q - np.round(q)) * every_s < 1e-3
    names = list(columns) if columns else list(cols)
    out: dict[str, list] = {}
    for n in names:
        a = np.asarray(cols[n])[keep]
        out[n] = np.round(a, 4).tolist() if a.dtype.kind == "f" else a.tolist()
    return out


def _safe(fn: Callable[[Spec], dict], spec: Spec) -> dict[str, Any]:
    try:
        return {"spec": dict(spec), "result": fn(spec)}
    except Exception as exc:  # noqa: BLE001 - a failing run is recorded, not fatal
        return {"spec": dict(spec), "error": f"{type(exc).__name__}: {exc}", "traceback": traceback.format_exc()}


def _write_atomic(path: Path, record: dict) -> None:
    """Write JSON so that `path` is either absent or complete: temp file, fsync, rename.

    The temporary name does not end in .json, so nothing that lists the cache's runs
    (``*.json``) takes a half-written file for a finished run."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".tmp-", suffix=".part")
    try:
        os.fchmod(fd, 0o644)
        with os.fdopen(fd, "w") as fh:
            json.dump(record, fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def load_cached(cache: Path, spec: Spec, *, digest: str | None = None) -> dict | None:
    """The cached record of a spec, or None."""
    p = Path(cache) / f"{spec_key(spec, digest=digest)}.json"
    if not p.exists():
        return None
    try:
        return json.loads(p.read_text())
    except (OSError, json.JSONDecodeError):
        return None  # a torn file cannot happen (rule 2), but an unreadable one is simply rerun


def _seed_of(spec: Spec) -> float:
    try:
        return float(spec.get("seed", 0))
    except (TypeError, ValueError):
        return 0.0


def spec_cost(spec: Spec) -> float:
    """A rough relative cost of a run (robots x simulated seconds), to start big runs first."""
    return float(spec.get("robots", 10)) * float(spec.get("duration", 60.0))


def run_sweep(specs: Iterable[Spec], cache: str | Path, workers: int | None = None,
              executor: str = "process", fn: Callable[[Spec], dict] = run_one,
              retry_failed: bool = False, progress: bool | None = None,
              dask_address: Any = None) -> list[dict]:
    """Run every spec not yet cached; return the records (spec + result or error) in order.

    dask_address: with executor='dask', a scheduler address ('tcp://host:8786'), an
    existing distributed.Client, or None for a LocalCluster of `workers` processes.
    """
    specs = [dict(s) for s in specs]
    cache = Path(cache)
    cache.mkdir(parents=True, exist_ok=True)
    digest = canary_digest()  # here, in the parent, once per process, before any worker starts

    def key(spec: Spec) -> str:
        return spec_key(spec, digest=digest)

    records: list[dict | None] = []
    todo: list[int] = []
    for i, s in enumerate(specs):
        rec = load_cached(cache, s, digest=digest)
        if rec is not None and ("result" in rec or not retry_failed):
            records.append(rec)
        else:
            records.append(None)
            todo.append(i)
    # Seed by seed (an interrupted sweep leaves whole seeds), the most expensive first within one.
    todo.sort(key=lambda i: (_seed_of(specs[i]), -spec_cost(specs[i])))
    show = sys.stderr.isatty() if progress is None else progress
    bar = tqdm(total=len(specs), initial=len(specs) - len(todo), unit="run", file=sys.stderr,
               disable=not show, dynamic_ncols=True)
    failed = 0
    done = len(specs) - len(todo)
    last_log = [time.monotonic()]

    def finish(i: int, rec: dict) -> None:
        nonlocal failed, done
        _write_atomic(cache / f"{key(specs[i])}.json", rec)
        records[i] = rec
        failed += "error" in rec
        done += 1
        bar.update(1)
        bar.set_postfix_str(f"{failed} failed" if failed else "", refresh=False)
        if not show and progress is None and time.monotonic() - last_log[0] > 30:
            last_log[0] = time.monotonic()  # a log line now and then when stderr is not a terminal
            print(f"sweep: {done}/{len(specs)} runs done, {failed} failed", file=sys.stderr, flush=True)

    try:
        if not todo:
            pass
        elif executor == "process":
            n = min(workers or os.cpu_count() or 1, len(todo))
            if n == 1:
                for i in todo:
                    finish(i, _safe(fn, specs[i]))
            else:
                _run_pool(n, fn, specs, todo, finish)
        elif executor == "dask":
            from dsa.experiments.dask_executor import run_on_dask

            run_on_dask(fn, specs, todo, finish, workers=workers, address=dask_address, safe=_safe,
                        task_key=key)
        else:
            from dsa.protocol.errors import SettingsError

            raise SettingsError(f"unknown executor '{executor}': choose process or dask")
    finally:
        bar.close()
    return [r for r in records if r is not None]


def _ignore_sigint() -> None:
    """Pool workers leave Ctrl-C to the parent, which stops them (rule 3)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _run_pool(n: int, fn, specs, todo, finish: Finish) -> None:
    pool = ProcessPoolExecutor(max_workers=n, initializer=_ignore_sigint)
    pending: dict[Future, int] = {pool.submit(_safe, fn, specs[i]): i for i in todo}
    try:
        while pending:
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for fut in done:
                finish(pending.pop(fut), fut.result())
    except BaseException:
        # Interrupted (or a worker died): stop the workers now; everything finished is
        # already on disk. The futures are not cancelled first: the pool's manager thread
        # then marks them broken quietly (cancelling them makes it raise InvalidStateError).
        procs = list((getattr(pool, "_processes", None) or {}).values())
        for p in procs:
            if p.is_alive():
                p.terminate()
        for p in procs:
            p.join(timeout=5)
        pool.shutdown(wait=False)
        raise
    pool.shutdown(wait=True)


def median_spread(xs: Iterable[float | None]) -> dict:
    """Median and 25-75 % spread of the finite values (None and NaN are left out), with n."""
    import numpy as np

    a = np.array([np.nan if x is None else x for x in xs], dtype=float)
    ok = a[np.isfinite(a)]
    if not len(ok):
        return {"median": None, "p25": None, "p75": None, "n": 0}
    return {"median": float(np.median(ok)), "p25": float(np.percentile(ok, 25)),
            "p75": float(np.percentile(ok, 75)), "n": len(ok)}


def results_only(records: Iterable[dict]) -> list[dict]:
    """The results of the records that succeeded, each with its spec under 'spec'."""
    return [{**r["result"], "spec": r["spec"]} for r in records if "result" in r]

