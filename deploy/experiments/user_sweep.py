"""`dsa experiment FILE.toml`: a sweep of your own, written in a file, run as one more Experiment;
and the specs, rows and per-cell statistics that `dsa.sweep` shares with it.

The file (docs/api.md has a complete example):

    name = "tmessage"          # required: results in ./dsa-results/NAME/ (letters, digits, . _ -)
    title = "t_conv against t_message"   # optional: the figure's title and the results row's
    seeds = 10                 # required: seeds 1..10, or a list of seeds: [1, 2, 5]
    stop = "conv"              # optional: end each run at t_conv ("conv_met_half": and t_met_half)
    skip_impossible = true     # optional: a run whose robots do not fit the arena is skipped, not failed
    [settings]                 # the base settings: any dsa.settings keyword (robots, duration, ...)
    [grid]                     # the axes: setting -> the list of its values; every combination runs
    [[figure]]                 # one panel each: a figure of the result against an axis
    metric = "t_conv_s"        # any number of the result object (a column of the CSV)
    x = "t_message"            # an axis of [grid]; one line per combination of the other axes
    log_x = true               # optional

Rules:
1. Everything is checked before any run starts: an unknown key (of the file, of [[figure]], or
   a setting name in [settings] or [grid]) is a one-line SettingsError naming the closest valid
   one, and every grid cell's settings are built once, so an impossible one fails at once.
2. A spec is the base settings, one grid cell, the seed and the run keys, each value typed as
   dsa.settings types it, always with its scenario and duration: the same run asked for by two
   sweeps, or by a built-in experiment, is one entry of the cache (sweep.py rule 1).
3. A row is the spec's settings, the status (ok, not converged, skipped, failed) and every
   scalar figure of the result; a cell's statistic is the median (or mean) of a figure over
   its runs that finished, with its seeded bootstrap interval (stats.py; non-finite values
   such as the t_conv of a run that never converged are left out and counted).
4. The outputs are the built-in experiments': OUT/NAME/sweep.csv (one row per run),
   sweep.png (mean +- sigma bands, the paper's style), sweep-summary.csv (per figure and cell:
   runs, n, median and its 95 % interval, mean, sd) and the row of OUT/NAME/results.md.
"""

from __future__ import annotations

import itertools
import math
import re
import tomllib
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar, cast

from dsa.experiments import stats
from dsa.experiments.experiment import STATUS_OK, Experiment, Grid, Row, listify
from dsa.experiments.plotting import band, new_figure, save_figure
from dsa.experiments.rows import base_row, mean_sd, num, write_rows_csv
from dsa.protocol.errors import SettingsError
from dsa.settings import (
    RUN_DURATION,
    SETTING_NAMES,
    RunSettings,
    check_setting,
    closest_setting,
    keyword_settings,
    options_of,
    unknown_setting,
)

PRESET = "sweep"
"""The one grid of a sweep file: its outputs are sweep.csv, sweep.png, sweep-summary.csv."""
FILE_KEYS = ("name", "title", "claim", "seeds", "stop", "skip_impossible", "settings", "grid", "figure")
FIGURE_KEYS = ("metric", "x", "log_x", "title")
STOPS = ("conv", "conv_met_half")
FINISHED = (STATUS_OK, "not converged")
"""The statuses of runs that have figures (rule 3)."""
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,63}")


@dataclass(frozen=True)
class Figure:
    """One panel: ``metric`` (a figure of the result) against the grid axis ``x``."""

    metric: str
    x: str
    log_x: bool = False
    title: str = ""


@dataclass(frozen=True)
class SweepFile:
    """A sweep file, checked (rule 1)."""

    path: Path
    name: str
    title: str
    claim: str
    base: dict[str, Any]
    axes: dict[str, list[Any]]
    seeds: int | list[int]
    run: dict[str, Any]
    figures: tuple[Figure, ...]

    def grid(self) -> Grid:
        """The Experiment grid: the base settings, the axes (lists) and the seeds."""
        return {**self.base, **self.axes, "seeds": self.seeds}


# --- specs ------------------------------------------------------------------------------------


def normal_seeds(seeds: Iterable[int] | int) -> list[int]:
    """The seeds of a sweep: an int N is 1..N (the built-in experiments' seeds); else each one."""
    if isinstance(seeds, bool):
        raise SettingsError(f"seeds must be a number N (seeds 1..N) or a list of seeds, not {seeds!r}")
    if isinstance(seeds, int):
        if seeds < 1:
            raise SettingsError(f"seeds must be at least 1, not {seeds}")
        return list(range(1, seeds + 1))
    try:
        out = [check_setting("seed", s) for s in seeds]
    except TypeError:
        raise SettingsError(f"seeds must be a number N (seeds 1..N) or a list of seeds, not {seeds!r}") from None
    if not out:
        raise SettingsError("seeds is empty: give at least one seed")
    if min(out) < 0 or len(set(out)) != len(out):
        raise SettingsError(f"seeds must be distinct and >= 0, not {out}")
    return out


def sweep_specs(base: Mapping[str, Any], axes: Mapping[str, Iterable[Any]], seeds: Sequence[int],
                run: Mapping[str, Any] | None = None) -> list[dict[str, Any]]:
    """Every cell of the grid x every seed, as sweep specs (rule 2), each cell's settings checked (rule 1)."""
    base = {k: check_setting(k, v) for k, v in base.items()}
    run = dict(run or {})
    if run.get("stop") not in (None, *STOPS):
        raise SettingsError(f"unknown stop '{run['stop']}': use {' or '.join(STOPS)}")
    for k in (*base, *axes):
        if k == "seed":
            raise SettingsError("the seeds are the sweep's own (seeds = N or a list): leave 'seed' out of the settings")
        if k not in SETTING_NAMES:
            raise SettingsError(unknown_setting(k, " in the grid" if k in axes else ""))
    both = sorted(set(base) & set(axes))
    if both:
        raise SettingsError(f"'{both[0]}' is both a base setting and a grid axis: keep one")
    grid: dict[str, list[Any]] = {}
    for k, values in axes.items():
        items = [] if isinstance(values, (str, bytes, Mapping)) or not isinstance(values, Iterable) else list(values)
        if not items:
            raise SettingsError(f"grid axis '{k}' needs a non-empty list of values, not {values!r}")
        grid[k] = [check_setting(k, v) for v in items]
    base.setdefault("scenario", "convergence")
    base.setdefault("duration", RUN_DURATION)
    specs: list[dict[str, Any]] = []
    for combo in itertools.product(*grid.values()):
        cell = dict(zip(grid, combo))
        try:
            keyword_settings(**base, **cell, seed=seeds[0])
        except SettingsError as exc:
            raise SettingsError(f"{exc} (grid cell {_label(cell)})" if cell else str(exc)) from None
        specs.extend({**base, **cell, "seed": s, **run} for s in seeds)
    return specs


def minimal_keywords(s: RunSettings) -> dict[str, Any]:
    """The keywords of ``s`` that differ from its scenario's defaults, with its scenario and duration
    (so that `dsa.sweep(dsa.settings(...))` and `dsa.sweep({...})` ask for the same specs)."""
    config, exact = options_of(s)
    if not exact:
        raise SettingsError("these settings were changed beyond the run settings: sweep them as keywords")
    defaults, _ = options_of(keyword_settings(scenario=s.scenario, duration=s.duration))
    keep = {"scenario", "duration"}
    return {k: v for k, v in config.items() if k != "seed" and (k in keep or v != defaults[k])}


def _label(cell: Mapping[str, Any]) -> str:
    return ", ".join(f"{k}={v}" for k, v in cell.items()) or "all runs"


# --- rows and cells ---------------------------------------------------------------------------


def sweep_rows(records: Sequence[Mapping[str, Any]]) -> list[Row]:
    """One row per finished run (rule 3)."""
    rows = []
    for rec in records:
        row = base_row(rec)
        for k, v in rec["spec"].items():
            if isinstance(v, list):  # adversary: one text cell, "1:spoof,4:noisy"
                row[k] = ",".join(map(str, v))
        if row["status"] == STATUS_OK:
            r = rec["result"]
            for k, v in r.items():
                if k not in row and not isinstance(v, (dict, list)):
                    row[k] = v
            if r.get("t_conv_s") is None:
                row["status"] = "not converged"
        rows.append(row)
    return rows


def check_metric(rows: Sequence[Row], metric: str) -> None:
    """SettingsError naming the closest figure if no row has ``metric`` at all."""
    if not rows or any(metric in r for r in rows):
        return
    names = sorted({k for r in rows for k, v in r.items() if isinstance(v, (int, float)) and not isinstance(v, bool)})
    near = closest_setting(metric, names)
    raise SettingsError(f"no run reports a figure '{metric}'" + (f": did you mean '{near}'?" if near else
                                                                 f": choose from {', '.join(names)}"))


def _cells(rows: Sequence[Row], axes: Sequence[str]) -> list[tuple[Any, ...]]:
    return list(dict.fromkeys(tuple(r.get(a) for a in axes) for r in rows))


def cell_summaries(rows: Sequence[Row], axes: Sequence[str], metric: str, centre: str = "median") -> list[dict[str, Any]]:
    """Per grid cell (in the grid's order): the axes' values, runs, n, the centre of ``metric``
    with its interval (low, high), its mean and sd (rule 3)."""
    if centre not in stats.CENTRES:
        raise SettingsError(f"unknown centre '{centre}': choose {' or '.join(stats.CENTRES)}")
    check_metric(rows, metric)
    out = []
    for cell in _cells(rows, axes):
        sel = [r for r in rows if tuple(r.get(a) for a in axes) == cell]
        values = [r.get(metric) for r in sel if r["status"] in FINISHED]
        iv = stats.bootstrap_ci([values], stats.CENTRES[centre])
        m, sd, _ = mean_sd(values)
        out.append({**dict(zip(axes, cell)), "runs": len(sel), "n": iv.n[0], centre: iv.estimate, "low": iv.low,
                    "high": iv.high, "mean": m, "sd": sd})
    return out


def _interval_text(c: Mapping[str, Any], centre: str = "median") -> str:
    est, lo, hi = c[centre], c["low"], c["high"]
    if not math.isfinite(est):
        return f"- (n 0/{c['runs']})"
    ci = f" [95 % CI {lo:.3g}, {hi:.3g}]" if math.isfinite(lo) and math.isfinite(hi) else " (no interval)"
    return f"{centre} {est:.3g}{ci} (n {c['n']}/{c['runs']})"


# --- the file ---------------------------------------------------------------------------------


def load_sweep_file(path: str | Path) -> SweepFile:
    """A sweep file, read and checked (rule 1)."""
    p = Path(path)
    where = f"sweep file {p}"
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise SettingsError(f"{where}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise SettingsError(f"{where}: cannot read it ({exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise SettingsError(f"{where}: not valid TOML: {exc}") from None
    _known(data, FILE_KEYS, f"{where}: unknown key")
    name = data.get("name")
    if not isinstance(name, str) or not _NAME.fullmatch(name):
        raise SettingsError(f"{where}: name = \"...\" names the sweep and its results folder (letters, digits, "
                            f". _ -), not {name!r}")
    if "seeds" not in data:
        raise SettingsError(f"{where}: say how many seeds: seeds = 10 (seeds 1..10) or a list, seeds = [1, 2, 5]")
    seeds = data["seeds"]
    normal_seeds(seeds)
    run: dict[str, Any] = {}
    if "stop" in data:
        run["stop"] = data["stop"]
    if data.get("skip_impossible"):
        run["skip_impossible"] = True
    base = _table(data, "settings", where)
    axes = _table(data, "grid", where)
    try:
        sweep_specs(base, axes, normal_seeds(seeds)[:1], run)
    except SettingsError as exc:
        raise SettingsError(f"{where}: {exc}") from None
    figures = tuple(_figure(f, axes, where) for f in _tables(data.get("figure", []), where))
    if not figures and axes:
        figures = (Figure("t_conv_s", next(iter(axes))),)
    texts = {k: data.get(k, "") for k in ("title", "claim")}
    for k, v in texts.items():
        if not isinstance(v, str):
            raise SettingsError(f"{where}: {k} must be text, not {v!r}")
    return SweepFile(p, name, texts["title"] or name, texts["claim"], {k: check_setting(k, v) for k, v in base.items()},
                     {k: [check_setting(k, x) for x in v] for k, v in axes.items()}, seeds, run, figures)


def _known(data: Mapping[str, Any], keys: Sequence[str], what: str) -> None:
    for k in data:
        if k not in keys:
            near = closest_setting(k, list(keys))
            raise SettingsError(f"{what} '{k}'" + (f": did you mean '{near}'?" if near else f": use {', '.join(keys)}"))


def _table(data: Mapping[str, Any], key: str, where: str) -> dict[str, Any]:
    t = data.get(key, {})
    if not isinstance(t, dict):
        raise SettingsError(f"{where}: [{key}] must be a table of settings, not {t!r}")
    return dict(t)


def _tables(x: Any, where: str) -> list[dict[str, Any]]:
    if not isinstance(x, list) or not all(isinstance(t, dict) for t in x):
        raise SettingsError(f"{where}: each figure is a [[figure]] table (metric = ..., x = ...)")
    return x


def _figure(t: Mapping[str, Any], axes: Mapping[str, Any], where: str) -> Figure:
    _known(t, FIGURE_KEYS, f"{where}: [[figure]] has no key")
    metric, x = t.get("metric"), t.get("x")
    if not isinstance(metric, str) or not metric:
        raise SettingsError(f"{where}: a [[figure]] needs metric = \"...\" (a figure of the result, e.g. t_conv_s)")
    if x not in axes:
        near = closest_setting(str(x), list(axes)) if axes else None
        raise SettingsError(f"{where}: [[figure]] x = {x!r} is not an axis of [grid]"
                            + (f": did you mean '{near}'?" if near else f" ({', '.join(axes) or 'the grid is empty'})"))
    log_x, title = t.get("log_x", False), t.get("title", "")
    if not isinstance(log_x, bool) or not isinstance(title, str):
        raise SettingsError(f"{where}: [[figure]] log_x is true or false and title is text")
    return Figure(metric, str(x), log_x, title)


# --- the experiment ---------------------------------------------------------------------------


class UserSweep(Experiment):
    """A sweep file as an Experiment (rule 4); :func:`user_experiment` makes one per file."""

    figure = "own sweep"
    presets: ClassVar[Mapping[str, Grid]] = {}

    def __init__(self, sweep: SweepFile) -> None:
        self.file = sweep

    def specs(self, grid: Grid) -> list[dict]:
        axes = {k: listify(grid[k]) for k in self.file.axes}
        base = {k: v for k, v in grid.items() if k not in axes and k != "seeds"}
        return sweep_specs(base, axes, normal_seeds(grid["seeds"]), self.file.run)

    def rows(self, records: Sequence[dict]) -> list[Row]:
        return sweep_rows(records)

    def plot(self, rows: Sequence[Row], grid: Grid, path: Path, records: Sequence[dict] = ()) -> None:
        figs = self.file.figures
        fig, axes = new_figure(ncols=max(1, len(figs)), w=5.6)
        if not figs:
            axes[0, 0].text(0.5, 0.5, "no [[figure]] in the sweep file", ha="center", va="center")
        for ax, f in zip(axes.flat, figs):
            check_metric(rows, f.metric)
            _panel(ax, rows, f, [a for a in self.file.axes if a != f.x])
            ax.set_title(f.title or f"{self.file.title}: {len(normal_seeds(grid['seeds']))} seeds, mean $\\pm\\sigma$",
                         fontsize=9)
        save_figure(fig, path)

    def summarise(self, rows: Sequence[Row], grid: Grid) -> tuple[str, str]:
        metrics = list(dict.fromkeys(f.metric for f in self.file.figures)) or ["t_conv_s"]
        parts = []
        for metric in metrics:
            cells = cell_summaries(rows, list(self.file.axes), metric)
            parts.append(f"{metric}: " + "; ".join(f"{_label({a: c[a] for a in self.file.axes})} {_interval_text(c)}"
                                                   for c in cells))
        return ". ".join(parts) + ".", "no verdict: a sweep of your own tests no claim of the paper"

    def extra_outputs(self, records: Sequence[dict], grid: Grid, out_dir: Path, preset: str) -> list[Path]:
        rows = sweep_rows(records)
        metrics = list(dict.fromkeys(f.metric for f in self.file.figures)) or ["t_conv_s"]
        table = [{"metric": m, **c} for m in metrics for c in cell_summaries(rows, list(self.file.axes), m)]
        path = out_dir / f"{preset}-summary.csv"
        write_rows_csv(path, table)
        return [path]


def _panel(ax: Any, rows: Sequence[Row], f: Figure, others: list[str]) -> None:
    """One figure: a band per combination of the other axes, over the x axis's values."""
    xs = list(dict.fromkeys(r.get(f.x) for r in rows))
    numeric = all(num(x) is not None for x in xs)
    if numeric:
        xs.sort(key=lambda x: cast(float, num(x)))
    pos = [cast(float, num(x)) for x in xs] if numeric else [float(i) for i in range(len(xs))]
    for combo in _cells(rows, others):
        groups = [[r.get(f.metric) for r in rows if r.get(f.x) == x and r["status"] in FINISHED
                   and tuple(r.get(a) for a in others) == combo] for x in xs]
        band(ax, pos, groups, _label(dict(zip(others, combo))) if others else f.metric)
    if not numeric:
        ax.set_xticks(pos)
        ax.set_xticklabels([str(x) for x in xs])
    elif f.log_x and all(p > 0 for p in pos):
        ax.set_xscale("log")
        ax.set_xticks(pos)
        ax.set_xticklabels([f"{p:g}" for p in pos])
        ax.minorticks_off()
    ax.set_xlabel(f.x)
    ax.set_ylabel(f.metric)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8)


def user_experiment(path: str | Path) -> UserSweep:
    """The Experiment of a sweep file: named by its ``name``, its one preset PRESET."""
    sf = load_sweep_file(path)
    cls = type(f"UserSweep_{sf.name}", (UserSweep,), {
        "name": sf.name, "help": sf.title, "claim": sf.claim or "none: a sweep of your own",
        "presets": {PRESET: sf.grid()},
    })
    return cast(UserSweep, cls(sf))
