"""What `dsa.simulate`, `dsa.launch` and `dsa.sweep` return: a run's result, a sweep's rows.

Rules:
1. A Result is the run's result object (the metrics.json object: the summary figures, the
   config and the provenance, deploy/config.py rule 3), readable as attributes
   (``r.t_conv_s``) or as a dict (``r["t_conv_s"]``, ``r.to_dict()``), and its time series and
   per-robot rows as columns: column name -> numpy array, the columns of timeseries.csv
   (dsa.world.metrics.TIMESERIES_COLUMNS) and robots.csv (ROBOT_COLUMNS).
2. ``Result.save(dir)`` writes exactly the files `dsa sim --out dir` writes (metrics.json,
   timeseries.csv, robots.csv; deploy/report.py), and refuses a folder that holds an earlier
   run's results unless ``overwrite=True``. ``Result.load(dir)`` reads them back.
3. pandas and polars are not dependencies: ``to_pandas()`` / ``to_polars()`` import them when
   called, and say in one line how to install them when they are missing.
4. A SweepResult is one row per run (the spec's settings, a status, the figures) as columns,
   and per grid cell a median (or mean) with its seeded bootstrap interval
   (deploy/experiments/stats.py).
"""

from __future__ import annotations

import csv
import importlib
import json
import math
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from dsa.config import with_provenance
from dsa.protocol.errors import SettingsError
from dsa.report import check_earlier_run, check_output_paths, jsonable, summary_table, write_outputs
from dsa.settings import RunSettings, closest_setting, keyword_settings

if TYPE_CHECKING:
    from dsa.agent.firmware import Firmware
    from dsa.runners.inprocess import RunResult
    from dsa.world.core import World

Columns = dict[str, np.ndarray]
"""A table as column name -> numpy array (one entry per row)."""
Table = Literal["timeseries", "robots"]
INT_COLUMNS = ("id", "converged")
"""robots.csv's integer columns."""


class Result:
    """One finished run (rule 1): its figures, its time series and its per-robot rows.

    >>> r = dsa.simulate(dsa.settings(robots=4, duration=20))
    >>> r.t_conv_s, r["r_error_m"], r.timeseries["r_error"][-1]
    """

    def __init__(self, metrics: Mapping[str, Any], timeseries: Mapping[str, np.ndarray] | None = None,
                 robots: Mapping[str, np.ndarray] | None = None, *, run: RunResult | None = None,
                 source: Path | None = None) -> None:
        self._metrics = dict(metrics)
        self._timeseries = None if timeseries is None else dict(timeseries)
        self._robots = None if robots is None else dict(robots)
        self._run = run
        self._source = source
        self._settings: RunSettings | None = run.settings if run is not None else None

    @classmethod
    def of_run(cls, run: RunResult) -> Result:
        """The Result of a runner's RunResult; its columns when the world kept them in memory."""
        ts = rows = None
        try:
            ts = run.world.timeseries()
        except RuntimeError:  # streamed to a file (`dsa sim --out`): not kept
            pass
        try:
            rows = run.world.robot_rows()
        except RuntimeError:
            pass
        return cls(with_provenance(run.summary(), run.settings), ts, rows, run=run)

    @classmethod
    def load(cls, path: str | Path) -> Result:
        """A saved run: a folder `dsa sim --out` (or :meth:`save`) wrote, or its metrics.json."""
        p = Path(path)
        d = p.parent if p.suffix == ".json" else p
        try:
            metrics = json.loads((d / "metrics.json").read_text())
        except FileNotFoundError:
            raise SettingsError(f"{d}: no metrics.json there (not a run's output folder)") from None
        except (OSError, json.JSONDecodeError) as exc:
            raise SettingsError(f"{d / 'metrics.json'}: cannot read it ({exc})") from None
        return cls(metrics, source=d)

    # --- the figures (a dict, and attributes) ----------------------------------------------

    @property
    def metrics(self) -> dict[str, Any]:
        """The result object, as metrics.json and `dsa sim --json` hold it (the same dict each time)."""
        return self._metrics

    def to_dict(self) -> dict[str, Any]:
        """A JSON-able copy of the result object."""
        out: dict[str, Any] = jsonable(self._metrics)
        return out

    def __getitem__(self, key: str) -> Any:
        return self._metrics[key]

    def __contains__(self, key: object) -> bool:
        return key in self._metrics

    def __iter__(self) -> Iterator[str]:
        return iter(self._metrics)

    def keys(self) -> list[str]:
        return list(self._metrics)

    def get(self, key: str, default: Any = None) -> Any:
        return self._metrics.get(key, default)

    def __getattr__(self, name: str) -> Any:
        if name.startswith("_"):
            raise AttributeError(name)
        try:
            return self.__dict__["_metrics"][name]
        except KeyError:
            near = closest_setting(name, list(self.__dict__["_metrics"]))
            raise AttributeError(f"the result has no figure '{name}'" + (f": did you mean '{near}'?" if near else "")) \
                from None

    @property
    def t_conv_s(self) -> float | None:
        """Convergence time [s]: when r_error stayed below the threshold (None: never)."""
        return self._metrics.get("t_conv_s")

    @property
    def r_error_m(self) -> float | None:
        """The final r_error [m] (None: fewer than two robots ever reported)."""
        return self._metrics.get("r_error_m")

    @property
    def config(self) -> dict[str, Any]:
        """Every setting of the run by its keyword name (`dsa.settings(**r.config)` rebuilds it)."""
        return dict(self._metrics.get("config") or {})

    @property
    def settings(self) -> RunSettings:
        """The run's settings (rebuilt from its config for a loaded result)."""
        if self._settings is None:
            if self._metrics.get("config_exact") is False or not self._metrics.get("config"):
                raise SettingsError("this result does not record settings that rebuild its run")
            self._settings = keyword_settings(**self._metrics["config"])
        return self._settings

    @property
    def world(self) -> World | None:
        """The world at the end of the run (None for a loaded result)."""
        return self._run.world if self._run is not None else None

    @property
    def firmware(self) -> dict[int, Firmware] | None:
        """Each robot's firmware at the end (in-process runs only; None otherwise)."""
        return self._run.firmware if self._run is not None else None

    def summary_table(self) -> str:
        """The table `dsa sim` prints."""
        return summary_table(self._metrics)

    def __repr__(self) -> str:
        m = self._metrics
        t = m.get("t_conv_s")
        r = m.get("r_error_m")
        return (f"<Result {m.get('scenario')}, {m.get('robots')} robots, seed {m.get('seed')}, "
                f"{m.get('simulated_s', 0.0):g} s: t_conv {'never' if t is None else f'{t:.2f} s'}, "
                f"r_error {'-' if r is None else f'{r:.4f} m'}>")

    # --- the columns --------------------------------------------------------------------------

    @property
    def timeseries(self) -> Columns:
        """timeseries.csv as columns (TIMESERIES_COLUMNS), one entry per metrics sample."""
        if self._timeseries is None:
            self._timeseries = self._read_columns("timeseries.csv")
        return self._timeseries

    @property
    def robots(self) -> Columns:
        """robots.csv as columns (ROBOT_COLUMNS): one row per robot per metrics sample."""
        if self._robots is None:
            self._robots = self._read_columns("robots.csv")
        return self._robots

    def _read_columns(self, name: str) -> Columns:
        if self._source is None:
            raise SettingsError(f"this run's {name} rows were written to a file as it ran, not kept: "
                                "Result.load(its --out folder) reads them")
        return read_columns(self._source / name)

    def table(self, table: Table = "timeseries") -> Columns:
        """The columns of ``table``: "timeseries" or "robots"."""
        if table == "timeseries":
            return self.timeseries
        if table == "robots":
            return self.robots
        raise SettingsError(f"unknown table '{table}': choose timeseries or robots")

    def to_pandas(self, table: Table = "timeseries") -> Any:
        """The table as a pandas DataFrame (pandas must be installed; rule 3)."""
        return _optional("pandas").DataFrame(self.table(table))

    def to_polars(self, table: Table = "timeseries") -> Any:
        """The table as a polars DataFrame (polars must be installed; rule 3)."""
        return _optional("polars").DataFrame(self.table(table))

    # --- saving ---------------------------------------------------------------------------------

    def save(self, out_dir: str | Path, *, overwrite: bool = False) -> Path:
        """Write metrics.json, timeseries.csv and robots.csv, as `dsa sim --out` does (rule 2)."""
        d = Path(out_dir)
        check_earlier_run(d, overwrite, how="pass overwrite=True to replace them")
        ts, rows = self.timeseries, self.robots
        check_output_paths(out=str(d), n_robots=int(self._metrics.get("robots") or 1),
                           duration_s=float(self._metrics.get("simulated_s") or 0.0))
        return write_outputs(d, self._metrics, ts, rows)


def read_columns(path: Path) -> Columns:
    """A CSV that deploy/report.py wrote, as columns: floats (empty: NaN), INT_COLUMNS as int64."""
    try:
        with open(path, newline="") as fh:
            lines = list(csv.reader(fh))
    except OSError as exc:
        raise SettingsError(f"cannot read {path}: {exc.strerror or exc}") from None
    if not lines:
        raise SettingsError(f"{path} is empty")
    head, body = lines[0], lines[1:]
    out: Columns = {}
    for j, name in enumerate(head):
        vals = [r[j] for r in body]
        if name in INT_COLUMNS:
            out[name] = np.array([int(v) for v in vals], dtype=np.int64)
        else:
            out[name] = np.array([float(v) if v != "" else math.nan for v in vals], dtype=np.float64)
    return out


def _optional(module: str) -> Any:
    """pandas or polars, imported on first use (rule 3): neither is a dependency."""
    try:
        return importlib.import_module(module)
    except ImportError:
        raise ImportError(f"to_{module}() needs {module}, which dsa-swarm does not install: `pip install {module}` "
                          "(or use the columns: numpy arrays)") from None


def columns_of(rows: Sequence[Mapping[str, Any]]) -> Columns:
    """Rows (dicts) as columns, the union of their keys in first-seen order.

    A column of whole numbers is int64, of numbers with gaps float64 (a gap is NaN), of bools
    bool; anything else (text, a mix) is an object array with None for a gap."""
    names: dict[str, None] = {}
    for r in rows:
        names.update(dict.fromkeys(r))
    return {n: _column([r.get(n) for r in rows]) for n in names}


def _column(values: list[Any]) -> np.ndarray:
    present = [v for v in values if v is not None]
    if present and all(isinstance(v, (bool, np.bool_)) for v in present):
        return np.array(values, dtype=bool) if len(present) == len(values) else np.array(values, dtype=object)
    numeric = all(isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool) for v in present)
    if numeric:
        if present and len(present) == len(values) and all(isinstance(v, (int, np.integer)) for v in present):
            return np.array(values, dtype=np.int64)
        return np.array([math.nan if v is None else float(v) for v in values], dtype=np.float64)
    return np.array(values, dtype=object)


class SweepResult:
    """The runs of a sweep (rule 4): ``rows`` (one per run) as columns, and ``summary(metric)``."""

    def __init__(self, records: Sequence[dict], axes: Sequence[str], seeds: Sequence[int], n_specs: int) -> None:
        self.records = list(records)
        """Every finished run: its spec and its result (or its error), as the sweep cache holds it."""
        self.axes = tuple(axes)
        """The grid's axes (setting names), in the grid's order."""
        self.seeds = list(seeds)
        self.n_specs = n_specs
        """How many runs the sweep asked for (more than len(records) when some did not finish)."""
        self._rows: list[dict[str, Any]] | None = None

    def row_dicts(self) -> list[dict[str, Any]]:
        """One dict per run: the spec's settings, its status (ok, not converged, skipped, failed), the figures."""
        if self._rows is None:
            from dsa.experiments.user_sweep import sweep_rows

            self._rows = sweep_rows(self.records)
        return self._rows

    @property
    def rows(self) -> Columns:
        """The runs as columns (column name -> numpy array, one entry per run)."""
        return columns_of(self.row_dicts())

    @property
    def failed(self) -> int:
        return sum(1 for r in self.records if "error" in r)

    def __len__(self) -> int:
        return len(self.records)

    def __repr__(self) -> str:
        return (f"<SweepResult {len(self.records)} of {self.n_specs} runs ({self.failed} failed), "
                f"axes {', '.join(self.axes) or '-'}, {len(self.seeds)} seeds>")

    def summary(self, metric: str = "t_conv_s", centre: Literal["median", "mean"] = "median") -> Columns:
        """Per grid cell: the axes' values, ``runs``, ``n`` (runs with a finite value), the median
        (or mean) of ``metric`` and its 95 % bootstrap interval ``low``, ``high`` (NaN when
        fewer than two values: deploy/experiments/stats.py rule 4)."""
        from dsa.experiments.user_sweep import cell_summaries

        return columns_of(cell_summaries(self.row_dicts(), self.axes, metric, centre))

    def to_pandas(self) -> Any:
        """The rows as a pandas DataFrame (pandas must be installed)."""
        return _optional("pandas").DataFrame(self.rows)

    def to_polars(self) -> Any:
        """The rows as a polars DataFrame (polars must be installed)."""
        return _optional("polars").DataFrame(self.rows)
