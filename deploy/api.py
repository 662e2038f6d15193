"""The Python API (docs/api.md): settings, one run in process or over Zenoh, and sweeps.

    import dsa
    s = dsa.settings(robots=10, arena=5.0, duration=120, seed=3)
    r = dsa.simulate(s)                          # in this process, as `dsa sim`
    r.t_conv_s, r.timeseries["r_error"]          # the figures; the columns as numpy arrays
    sw = dsa.sweep({"robots": 10, "duration": 300, "stop": "conv"}, grid={"t_message": [0.05, 0.1]},
                   seeds=range(1, 11))
    sw.summary("t_conv_s")                       # medians and 95 % bootstrap intervals per cell

Rules:
1. `dsa sim` and `dsa run` are thin layers over this module: they build their settings with
   the same checks (deploy/settings.py: run_options, settings_from_options) and run through
   :func:`simulate` and :func:`launch`, so a run from a notebook and from the command line
   are the same run, bit for bit, with the same result object.
2. Errors are the CLI's: a SettingsError in one line that names the setting (by its flag,
   --robots, as `dsa sim` does) and says what to change.
3. A sweep is the sweep machinery of `dsa experiment` (deploy/experiments/sweep.py): cached per
   finished run, resumable, on local processes or Dask, with tqdm progress on stderr.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeAlias

from dsa.protocol.errors import SettingsError
from dsa.result import Result, SweepResult
from dsa.settings import RunSettings, keyword_settings

if TYPE_CHECKING:
    from dsa.runners.inprocess import OnTick
    from dsa.runners.launch import AgentFleet, LaunchOptions
    from dsa.shells.server_settings import ServerSettings
    from dsa.world.core import World

Progress: TypeAlias = "bool | Callable[[World], None]"
"""A progress bar on stderr (True), none (False), or a callable given the world every 60 ticks."""


def settings(**kw: Any) -> RunSettings:
    """RunSettings from setting keywords: the dest names of `dsa sim`'s options (robots, arena,
    duration, seed, scenario, behaviour, t_message, radio_loss, adversary, ...; the full list is
    ``dsa.settings.SETTING_NAMES``), with `dsa sim`'s defaults (180 s). SettingsError (one line,
    the CLI's) for an unknown name (with the closest one), a value of the wrong type, or an
    impossible setting."""
    return keyword_settings(**kw)


def load_config(path: str | Path) -> dict[str, Any]:
    """The settings of a run file by keyword: a TOML run file or a run's metrics.json (its config);
    ``dsa.settings(**dsa.load_config("run.toml"))`` is what `dsa sim --config run.toml` runs."""
    from dsa.config import read_run_file

    return read_run_file(path)[0]


def simulate(settings: RunSettings, *, progress: Progress = False, on_tick: OnTick | None = None,
             prepare: Callable[[World], None] | None = None, **runner: Any) -> Result:
    """Run the whole swarm in this process, as `dsa sim` does (deploy/runners/inprocess.py).

    ``on_tick(world, commands)`` is called every tick before the world steps (viewers, recorders);
    ``prepare(world)`` once before tick 0 (e.g. to stream the rows to files); ``runner``: more of
    run_inprocess's keywords (``plugin_timeout``, the budget of one robot's step [s])."""
    from dsa.runners.inprocess import run_inprocess

    _check_settings(settings)
    with _Progress(settings, progress) as (every, bar):
        run = run_inprocess(settings, progress=every, on_tick=on_tick, prepare=prepare, **runner)
        if bar is not None:
            bar.update(run.world.t, None)
    return Result.of_run(run)


def launch(settings: RunSettings, server: ServerSettings | None = None, options: LaunchOptions | None = None, *,
           progress: bool | Callable[[Any], None] = False, on_tick: Callable[[Any, Mapping], None] | None = None,
           prepare: Callable[[World], None] | None = None, note: Callable[[str], None] | None = None,
           on_fleet: Callable[[AgentFleet], None] | None = None, **kw: Any) -> Result:
    """Run the swarm as one process per robot over Zenoh, as `dsa run` does (deploy/runners/launch.py):
    the world in this process as the Zenoh router, the agents spawned and always shut down.

    ``server`` (ServerSettings: clock, swarm, endpoints, TLS, ...) and ``options`` (LaunchOptions:
    agents_per_process, batch, dispatch, ...) default to `dsa run`'s; keywords set single fields of
    either (``dsa.launch(s, agents_per_process=3, clock="realtime")``). The server's duration is
    the settings'. Lockstep (the default clock) is bit-identical to :func:`simulate`."""
    from dsa.runners.launch import LaunchOptions, chunk_ids, default_join_timeout
    from dsa.runners.launch import launch as run_launch
    from dsa.shells.server_settings import ServerSettings, secret_from

    _check_settings(settings)
    server_fields = {f.name for f in dataclasses.fields(ServerSettings)}
    option_fields = {f.name for f in dataclasses.fields(LaunchOptions)}
    for k in kw:
        if k not in server_fields | option_fields or k == "duration":
            known = sorted((server_fields | option_fields) - {"duration"})
            from dsa.settings import closest_setting

            near = closest_setting(k, known)
            raise SettingsError(f"launch() has no option '{k}'" + (f": did you mean '{near}'?" if near else
                                                                   f": use {', '.join(known)}"))
    opts = dataclasses.replace(options or LaunchOptions(), **{k: v for k, v in kw.items() if k in option_fields})
    n_procs = len(chunk_ids(range(settings.world.n_robots), opts.agents_per_process))
    if server is None:
        server = ServerSettings(duration=settings.duration, join_timeout=default_join_timeout(n_procs),
                                require_all=True, secret=secret_from(None))
    server = dataclasses.replace(server, duration=settings.duration,
                                 **{k: v for k, v in kw.items() if k in server_fields})
    server.check_endpoints()
    with _Progress(settings, progress) as (_, bar):
        on_progress = None if bar is None else (lambda pr: bar.update(pr.t, pr.r_error))
        if callable(progress) and not isinstance(progress, bool):
            on_progress = progress
        run, _report = run_launch(settings, server, opts, progress=on_progress, on_tick=on_tick, prepare=prepare,
                                  note=note if note is not None else (bar.write if bar is not None else None),
                                  on_fleet=on_fleet)
    return Result.of_run(run)


def sweep(base: RunSettings | Mapping[str, Any] | None = None, grid: Mapping[str, Iterable[Any]] | None = None,
          seeds: Iterable[int] | int = range(1, 21), *, executor: str = "process", workers: int | None = None,
          cache: str | Path = "runs/cache", progress: bool | None = True, retry_failed: bool = False,
          cached_only: bool = False, stop: str | None = None, skip_impossible: bool = False,
          dask_address: Any = None) -> SweepResult:
    """Run ``base`` at every combination of the ``grid``'s values, once per seed, on the sweep
    machinery of `dsa experiment` (cached in ``cache`` the moment each run finishes, so a rerun
    runs only what is missing; rule 3).

    ``base``: RunSettings or setting keywords (a missing duration is `dsa sim`'s 180 s).
    ``grid``: setting name -> the values it takes. ``seeds``: the seeds (an int N: 1..N).
    ``stop="conv"`` ends each run at the first whole second after t_conv (t_conv cannot change
    after it); ``skip_impossible`` records a run whose robots do not fit the arena as skipped.
    ``cached_only`` runs nothing and returns what the cache holds. ``executor="dask"`` runs on
    Dask (``dask_address``: a scheduler address or a distributed.Client; None: a LocalCluster)."""
    from dsa.experiments.sweep import load_cached, run_sweep
    from dsa.experiments.user_sweep import normal_seeds, sweep_specs

    if isinstance(base, RunSettings):
        from dsa.experiments.user_sweep import minimal_keywords

        base_kw = minimal_keywords(base)
    else:
        base_kw = dict(base or {})
    run_keys: dict[str, Any] = {}
    if stop is not None:
        run_keys["stop"] = stop
    if skip_impossible:
        run_keys["skip_impossible"] = True
    axes = dict(grid or {})
    seed_list = normal_seeds(seeds)
    specs = sweep_specs(base_kw, axes, seed_list, run_keys)
    if cached_only:
        records = [r for r in (load_cached(Path(cache), s) for s in specs) if r is not None]
    else:
        records = run_sweep(specs, cache, workers=workers, executor=executor, retry_failed=retry_failed,
                            progress=progress, dask_address=dask_address)
    return SweepResult(records, tuple(axes), seed_list, len(specs))


def _check_settings(s: Any) -> None:
    if not isinstance(s, RunSettings):
        raise SettingsError(f"give RunSettings (dsa.settings(...)), not {type(s).__name__}")


class _Progress:
    """(the runner's progress callback, the bar) for a Progress argument: True draws a bar on stderr."""

    def __init__(self, settings: RunSettings, progress: Progress | Callable[[Any], None]) -> None:
        self.settings = settings
        self.progress = progress
        self.bar: Any = None

    def __enter__(self) -> tuple[Callable[[World], None] | None, Any]:
        if callable(self.progress) and not isinstance(self.progress, bool):
            return self.progress, None
        if not self.progress:
            return None, None
        from dsa.runners.progress import RunProgress

        self.bar = bar = RunProgress(self.settings.duration, True)
        return (lambda world: bar.update(world.t, world.r_error_last())), bar

    def __exit__(self, *exc: object) -> None:
        if self.bar is not None:
            self.bar.close()
