"""The paper's figures as registered experiments: grid -> sweep -> CSV, PNG, results.md row.

Rules:
1. One Experiment per figure of the paper, registered by name (CONTRIBUTING.md section 4.4); an unknown name
   is a one-line SettingsError listing the known ones. Each is a subclass of `Experiment`
   (below) in a module of its own named after it (density.py is `dsa experiment density`),
   listed in registry.py.
2. An experiment is a *grid* (a dict of parameters, lists where swept) plus four pure
   steps: `specs(grid)` -> sweep specs (deploy/experiments/sweep.py), `rows(records)` -> one CSV row per
   run (the spec's columns, a status, the figures), `plot(rows, grid, path)` -> the PNG, and
   `summarise(rows, grid)` -> (our headline numbers, verdict) for docs/results.md.
3. Presets: `smoke` (seconds; tests only), `quick` (a few minutes on 2 cores), `full` (the
   paper's grid and 50 seeds). `--seeds` and `--set key=v1,v2` override a preset's grid.
   A quick grid is a subset of its full grid with the same durations, so the quick runs
   are cached runs of the full sweep (seeds 1..k are shared).
4. Figures are styled like the paper's: the mean over seeds as a line, +-1 sigma shaded,
   axis labels with units. Runs that did not converge are left out of t_conv means and
   counted in the legend (they are in the CSV with status 'not converged').
5. The verdict compares our numbers with the paper's claim by a stated test on an interval
   or a significance test (deploy/experiments/stats.py): a claim holds ("yes") when the whole
   95 % interval is on its side of the threshold, fails ("NO") when the whole interval is on
   the other side, and is "undecided" when the interval straddles it. The reasons for a
   mismatch are argued in docs/results.md by hand, outside the generated rows.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, ClassVar

from dsa.protocol.errors import SettingsError

Grid = dict[str, Any]
Row = dict[str, Any]

STATUS_OK = "ok"
PAPER_SEEDS = 50
"""Seeds per data point in the paper (Results section); the shape figure is a single run."""


def seed_range(grid: Grid) -> list[int]:
    """The seeds of a grid: 1..seeds, so that a smaller grid's runs are runs of a larger one."""
    return list(range(1, int(grid["seeds"]) + 1))


def listify(x: Any) -> list:
    return list(x) if isinstance(x, (list, tuple)) else [x]


class Experiment(ABC):
    """One figure: its presets and the four steps from a grid to the CSV, the PNG and the summary.

    The class attributes say what `dsa experiment --list` shows and what the results.md row
    quotes (results_md.py): `figure` and `claim` are its first two cells, `summarise`'s two
    texts the next two."""

    name: ClassVar[str]
    """`dsa experiment NAME`."""
    figure: ClassVar[str]
    """Which figure of the paper this reproduces."""
    help: ClassVar[str]
    claim: ClassVar[str]
    """The paper's claim, as docs/results.md quotes it."""
    presets: ClassVar[Mapping[str, Grid]]
    optional: ClassVar[Mapping[str, Any]] = {}
    """Grid parameters the presets leave out, with the value their absence means: `--set` may
    give them (e.g. shapes' sf_aggregate=all), and a spec carries them only when given, so
    the presets' cache keys stay as they are."""

    def grid(self, preset: str, overrides: Mapping[str, Any] | None = None) -> Grid:
        """A copy of the preset's grid with the overrides (parse_set's) applied, typed like the preset."""
        if preset not in self.presets:
            raise SettingsError(f"experiment '{self.name}' has no preset '{preset}': choose from {', '.join(self.presets)}")
        g = dict(self.presets[preset])
        for k, v in (overrides or {}).items():
            if k not in g and k not in self.optional:
                raise SettingsError(f"experiment '{self.name}' has no grid parameter '{k}': use "
                                    f"{', '.join(sorted({*g, *self.optional}))}")
            like: Any = g.get(k, self.optional.get(k))
            g[k] = type(like)(v) if not isinstance(like, (list, tuple)) else list(listify(v))
        return g

    @abstractmethod
    def specs(self, grid: Grid) -> list[dict]:
        """The sweep's specs; what each hashes to is its cache key (sweep.spec_key): keep them stable."""

    @abstractmethod
    def rows(self, records: Sequence[dict]) -> list[Row]:
        """One CSV row per finished run (record: the spec and its result or error)."""

    @abstractmethod
    def plot(self, rows: Sequence[Row], grid: Grid, path: Path, records: Sequence[dict] = ()) -> None:
        """Write the PNG; most plots need only the rows."""

    @abstractmethod
    def summarise(self, rows: Sequence[Row], grid: Grid) -> tuple[str, str]:
        """(our headline numbers, the verdict against the paper's claim) for the results.md row."""

    def extra_outputs(self, records: Sequence[dict], grid: Grid, out_dir: Path, preset: str) -> list[Path]:
        """More files from the records (e.g. the shape snapshots' CSV); none by default."""
        return []


def parse_set(items: Sequence[str], grid: Grid) -> dict[str, Any]:
    """['t_message=0.05,0.1', 'duration=300'] -> typed overrides (lists where the grid sweeps)."""
    out: dict[str, Any] = {}
    for it in items:
        if "=" not in it:
            raise SettingsError(f"--set wants key=value[,value...], not '{it}'")
        k, v = it.split("=", 1)
        k = k.strip().replace("-", "_")
        if k not in grid:
            raise SettingsError(f"no grid parameter '{k}': use {', '.join(sorted(grid))}")
        cur = grid[k]
        elem = cur[0] if isinstance(cur, (list, tuple)) and cur else cur
        is_int = isinstance(elem, int) and not isinstance(elem, bool)
        conv = (lambda s: s) if isinstance(elem, str) else (int if is_int else float)
        vals = [conv(s.strip()) for s in v.split(",") if s.strip()]
        out[k] = vals if isinstance(cur, (list, tuple)) else vals[0]
    return out


def verdict(tests: Sequence[tuple[bool | None, str]]) -> str:
    """yes / NO / undecided per test (rule 5), summed up as match, no match, undecided or partial."""
    if not tests:
        return "no verdict (too few converged runs)"
    oks = [t[0] for t in tests]
    if all(ok is True for ok in oks):
        return "**match**: " + "; ".join(t[1] for t in tests)
    if all(ok is False for ok in oks):
        return "**no match**: " + "; ".join(t[1] for t in tests)
    if all(ok is None for ok in oks):
        return "**undecided** (the intervals include the paper's figures): " + "; ".join(t[1] for t in tests)
    label = {True: "yes: ", False: "NO: ", None: "undecided: "}
    return "**partial**: " + "; ".join(label[t[0]] + t[1] for t in tests)
