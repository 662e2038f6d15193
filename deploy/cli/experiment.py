"""`dsa experiment NAME`: one figure of the paper, swept, cached, plotted, and written up.

Each run of the grid goes through the sweep runner (parallel, cached per finished run under
--cache, so a rerun resumes), then the experiment writes OUT/NAME/PRESET.csv (one row per
run), OUT/NAME/PRESET.png (mean with a shaded +-1 sigma band, like the paper) and its row,
beside the paper's claim, in OUT/NAME/results.md. OUT is ./dsa-results unless --out says
otherwise; --update-docs writes the project's own docs/results/ and docs/results.md instead
(maintainers regenerating the reference figures). stdout: our headline and the verdict (or
one JSON object with --json); progress on stderr.

`dsa experiment FILE.toml` runs a sweep of your own the same way (deploy/experiments/user_sweep.py,
docs/api.md): its name, base settings, grid, seeds and figures come from the file, its
outputs go to OUT/NAME/sweep.csv, sweep.png, sweep-summary.csv and OUT/NAME/results.md.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import sys
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from dsa.experiments.experiment import Experiment

HELP = "reproduce a figure of the paper, or run a sweep file of your own (CSV, PNG, results row) in ./dsa-results/NAME/"
DESCRIPTION = __doc__.split("\n\n")[0] + " `dsa experiment --list` names them."

DEFAULT_OUT = "dsa-results"
"""Where a user's results go by default: a folder of their own in the working directory,
never the project's tracked docs (those take --update-docs)."""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("name", nargs="?", help="experiment name (see --list), 'all', or a sweep file FILE.toml (docs/api.md)")
    p.add_argument("--list", action="store_true", help="list the experiments and their presets")
    p.add_argument("--preset", default=None,
                   help="quick (the default: minutes on 2 cores), full (the paper's grid, 50 seeds), smoke (seconds; "
                   "tests); a sweep file has one grid of its own")
    p.add_argument("--seeds", type=int, default=None, help="seeds per grid point (default: the preset's; paper: 50)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=V[,V...]",
                   help="override a grid parameter of the preset, e.g. --set t_message=0.05,0.1 (see --list)")
    p.add_argument("--workers", type=int, default=None, help="parallel runs (default: one per core)")
    p.add_argument("--cache", default="runs/cache", help="sweep cache directory (one JSON per finished run)")
    p.add_argument("--executor", choices=("process", "dask"), default="process",
                   help="local processes, or Dask distributed (docs/sweeps.md)")
    p.add_argument("--dask-address", default=None,
                   help="scheduler of an existing Dask cluster, e.g. tcp://host:8786 (default: a LocalCluster)")
    p.add_argument("--retry-failed", action="store_true", help="rerun the runs the cache holds as failed")
    p.add_argument("--cached-only", action="store_true",
                   help="run nothing: write the CSV, PNG and row from the runs already in the cache")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--out", metavar="DIR", default=DEFAULT_OUT,
                       help="write NAME/PRESET.csv, NAME/PRESET.png and the row in NAME/results.md here")
    where.add_argument("--update-docs", action="store_true",
                       help="write the project's reference results instead: docs/results/NAME/ and the "
                            "experiment's row of docs/results.md in this source checkout")
    p.add_argument("--results-md", metavar="FILE", default=None,
                   help="the results page whose row is written (default: NAME/results.md under --out; with "
                        "--update-docs, docs/results.md; '' for none)")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of the text summary")


def _list() -> str:
    from dsa.experiments.registry import EXPERIMENTS

    out = []
    for e in EXPERIMENTS.values():
        out.append(f"{e.name:20s} {e.figure}: {e.help}")
        for pname, g in e.presets.items():
            kv = ", ".join(f"{k}={','.join(map(str, v)) if isinstance(v, list) else v}" for k, v in g.items())
            out.append(f"    {pname:6s} {kv}")
    return "\n".join(out)


def project_root() -> Path:
    """The source checkout this package runs from (pip install -e), for --update-docs."""
    return Path(__file__).resolve().parents[2]


def output_paths(args: argparse.Namespace, name: str) -> tuple[Path, Path | None]:
    """(directory for the CSV and PNG, results page for the row or None), checked writable
    before anything runs: a sweep can take hours, and its outputs must have somewhere to go."""
    from dsa.protocol.errors import SettingsError

    md: Path | None
    if args.update_docs:
        if args.out not in (None, DEFAULT_OUT):
            raise SettingsError("--update-docs writes the project's docs/results/; drop --out (or drop --update-docs)")
        docs = project_root() / "docs"
        if not (docs / "results.md").is_file():
            raise SettingsError(f"--update-docs needs the project's source checkout (pip install -e): "
                                f"no docs/results.md in {docs.parent}")
        out_dir, md = docs / "results" / name, docs / "results.md"
    else:
        out_dir = Path(args.out if args.out is not None else DEFAULT_OUT) / name
        md = out_dir / "results.md"
    if args.results_md is not None:
        md = Path(args.results_md) if args.results_md else None
    for d in (out_dir, *((md.parent,) if md is not None else ())):
        try:
            d.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise SettingsError(f"cannot write results to {d}: {e.strerror or e}") from None
        if not os.access(d, os.W_OK):
            raise SettingsError(f"cannot write results to {d}: not writable")
    if md is not None and md.is_dir():
        raise SettingsError(f"--results-md {md} is a directory; name a file")
    return out_dir, md


SWEEP_FILE_SUFFIX = ".toml"
"""A name ending so is a sweep file (user_sweep.py), not a registered experiment."""


def _resolve(args: argparse.Namespace, name: str) -> tuple[Experiment, str]:
    """(the experiment, its preset): a registered one, or a sweep file's (its one preset)."""
    from dsa.experiments.registry import get_experiment
    from dsa.protocol.errors import SettingsError

    if not name.endswith(SWEEP_FILE_SUFFIX):
        return get_experiment(name), args.preset or "quick"
    from dsa.experiments.user_sweep import PRESET, user_experiment

    if args.preset not in (None, PRESET):
        raise SettingsError(f"a sweep file has one grid of its own: drop --preset {args.preset}")
    if args.update_docs:
        raise SettingsError("--update-docs writes the paper's reference figures: a sweep file's go to --out")
    return user_experiment(name), PRESET


def _command(args: argparse.Namespace, name: str, preset: str) -> str:
    parts = ["dsa", "experiment", name, *(["--preset", preset] if not name.endswith(SWEEP_FILE_SUFFIX) else [])]
    if args.seeds is not None:
        parts += ["--seeds", str(args.seeds)]
    for s in args.set:
        parts += ["--set", s]
    return shlex.join(parts)


def run_experiment(args: argparse.Namespace, name: str) -> dict:
    from dsa.experiments.experiment import parse_set
    from dsa.experiments.results_md import results_row, upsert_results_md
    from dsa.experiments.rows import write_rows_csv
    from dsa.experiments.sweep import load_cached, run_sweep, spec_key

    e, preset = _resolve(args, name)
    grid = e.grid(preset)
    grid = e.grid(preset, parse_set(args.set, {**e.optional, **grid}))
    if args.seeds is not None:
        if args.seeds < 1:
            from dsa.protocol.errors import SettingsError
            raise SettingsError(f"--seeds must be at least 1, not {args.seeds}")
        grid["seeds"] = args.seeds
    specs = e.specs(grid)
    out_dir, md = output_paths(args, e.name)
    cached = sum(1 for s in specs if (Path(args.cache) / f"{spec_key(s)}.json").is_file())
    print(f"dsa experiment {name} ({preset}): {len(specs)} runs ({cached} cached), cache {args.cache}, "
          f"results in {out_dir}", file=sys.stderr)
    if args.cached_only:
        records = [r for r in (load_cached(Path(args.cache), s) for s in specs) if r is not None]
    else:
        records = run_sweep(specs, args.cache, workers=args.workers, executor=args.executor,
                            retry_failed=args.retry_failed, dask_address=args.dask_address)
    if not records:
        from dsa.protocol.errors import SettingsError
        raise SettingsError(f"no finished runs of {name} ({preset}) in {args.cache}")
    rows = e.rows(records)
    csv_path = out_dir / f"{preset}.csv"
    png_path = out_dir / f"{preset}.png"
    write_rows_csv(csv_path, rows)
    e.plot(rows, grid, png_path, records)
    files = [csv_path, png_path, *e.extra_outputs(records, grid, out_dir, preset)]
    ours, verdict = e.summarise(rows, grid)
    command = _command(args, name, preset)
    if md is not None:
        rel = [os.path.relpath(f, md.parent) for f in files]
        upsert_results_md(md, results_row(e, preset, grid, ours, verdict, command, rel,
                                          runs=(len(records), len(specs))))
    failed = sum(1 for r in records if "error" in r)
    return {"experiment": e.name, "preset": preset, "grid": grid, "runs": len(records), "of": len(specs),
            "cached": cached, "failed": failed,
            "ours": ours, "verdict": verdict, "command": command, "files": [str(f) for f in files],
            "results_md": None if md is None else str(md)}


def run(args: argparse.Namespace) -> int:
    from dsa.experiments.registry import EXPERIMENTS
    from dsa.protocol.errors import SettingsError

    if args.list:
        print(_list())
        return 0
    if not args.name:
        raise SettingsError("name an experiment (dsa experiment --list shows them)")
    names = list(EXPERIMENTS) if args.name == "all" else [args.name]
    from dsa.cli.signals import stop_on_signals

    # SIGTERM (a scheduler, `timeout`, `kill`) stops the sweep's workers as Ctrl-C does;
    # without it the parent died at once and left its workers running their current runs.
    with stop_on_signals("dsa experiment"):
        outs = [run_experiment(args, n) for n in names]
    if args.json:
        print(json.dumps(outs[0] if len(outs) == 1 else outs))
        return 0
    for o in outs:
        print(f"{o['experiment']} ({o['preset']}, {o['runs']} of {o['of']} runs, {o['failed']} failed)")
        print(f"  ours:    {o['ours']}")
        print(f"  verdict: {o['verdict']}")
        print(f"  files:   {', '.join(o['files'])}")
        if o["results_md"]:
            print(f"  row in:  {o['results_md']}")
    return 0
