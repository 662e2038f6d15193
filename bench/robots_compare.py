"""Two trees' `dsa bench robots` rows side by side: a table and a log-log figure.

Why: the speed of a change is only seen against the tree before it, measured in the same
sitting on the same machine (docs/benchmarks.md). Run `dsa bench robots --out A.json` on
each tree (a checkout of the earlier commit on PYTHONPATH for the first), then

    python bench/robots_compare.py before.json after.json --figure docs/img/robots-batched.png

Several files per side may be given with a comma (`before.json,before-big.json`): their rows
are joined by swarm size. Prints one line per size: the in-process CPU per robot-tick and
real-time factor of each side and their ratio, and `dsa run`'s where both have it.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def _rows(spec: str) -> dict[int, dict]:
    out: dict[int, dict] = {}
    for name in spec.split(","):
        for row in json.loads(Path(name).read_text())["rows"]:
            out[int(row["robots"])] = row
    return dict(sorted(out.items()))


def _figure(before: dict[int, dict], after: dict[int, dict], path: str, labels: tuple[str, str]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_cost, ax_rtf) = plt.subplots(1, 2, figsize=(10, 4))
    for rows, label, style in ((before, labels[0], "o--"), (after, labels[1], "s-")):
        n = list(rows)
        ax_cost.plot(n, [rows[k]["sim_us_per_robot_tick"] for k in n], style, label=f"{label}, in-process")
        ax_rtf.plot(n, [rows[k]["sim_rtf"] for k in n], style, label=f"{label}, in-process")
        run = [k for k in n if rows[k].get("run_rtf")]
        if run:
            ax_cost.plot(run, [rows[k]["run_us_per_robot_tick"] for k in run], style, alpha=0.5,
                         label=f"{label}, dsa run (2 batched agent processes)")
            ax_rtf.plot(run, [rows[k]["run_rtf"] for k in run], style, alpha=0.5,
                        label=f"{label}, dsa run (2 batched agent processes)")
    ax_rtf.axhline(1.0, color="grey", lw=0.8)
    ax_rtf.axhline(5.0, color="grey", lw=0.8, ls=":")
    for ax, ylabel in ((ax_cost, "CPU per robot-tick [us]"), (ax_rtf, "real-time factor")):
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("robots (0.4 per m^2)")
        ax.set_ylabel(ylabel)
        ax.grid(True, which="both", alpha=0.3)
    ax_rtf.legend(fontsize=7)
    fig.tight_layout()
    tmp = Path(path).with_suffix(".tmp" + Path(path).suffix)
    fig.savefig(tmp, dpi=120)
    tmp.replace(path)  # written whole or not at all


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("before", help="the earlier tree's rows (dsa bench robots --out); comma-separated files join")
    ap.add_argument("after", help="the later tree's rows")
    ap.add_argument("--labels", default="before,after", help="names of the two sides (default: before,after)")
    ap.add_argument("--figure", help="write the log-log figure here (png or svg)")
    a = ap.parse_args(argv)
    try:
        before, after = _rows(a.before), _rows(a.after)
    except (OSError, ValueError, KeyError) as exc:
        print(f"robots_compare: cannot read the rows: {exc}", file=sys.stderr)
        return 2
    labels = tuple(a.labels.split(",", 1)) if "," in a.labels else ("before", "after")
    print(f"{'N':>6} {'us/robot-tick':>22} {'in-process rtf':>24} {'dsa run rtf':>22}")
    for n in sorted(set(before) & set(after)):
        b, c = before[n], after[n]
        run = ""
        if b.get("run_rtf") and c.get("run_rtf"):
            run = f"{b['run_rtf']:8.2f}x -> {c['run_rtf']:6.2f}x"
        print(f"{n:>6} {b['sim_us_per_robot_tick']:8.1f} -> {c['sim_us_per_robot_tick']:6.1f} us "
              f"{b['sim_rtf']:8.2f}x -> {c['sim_rtf']:6.2f}x ({c['sim_rtf'] / b['sim_rtf']:4.2f}) {run:>22}")
    if a.figure:
        try:
            _figure(before, after, a.figure, labels)  # type: ignore[arg-type]
        except OSError as exc:
            print(f"robots_compare: figure not written: {exc}", file=sys.stderr)
            return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
