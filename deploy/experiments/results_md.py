"""The results page: each experiment writes its own row of a markdown table, in place.

A row is the figure, the paper's claim, our numbers, the verdict and the command with links
to the CSV and PNG; it is tagged with an HTML comment (dsa-experiment:NAME:PRESET), so a rerun
replaces that line and leaves every other line of the page, written by hand, alone.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from dsa.experiments.experiment import PAPER_SEEDS, Experiment, Grid

RESULTS_TABLE_HEAD = (
    "## The paper's figures, reproduced (`dsa experiment`)\n\n"
    "Generated rows: `dsa experiment NAME` rewrites its own row (tagged with an HTML comment) in this "
    "page and leaves every other line of it alone.\n\n"
    "| figure | paper's claim | ours | match? | command and files |\n"
    "| --- | --- | --- | --- | --- |\n"
)


def results_row(e: Experiment, preset: str, grid: Grid, ours: str, verdict: str, command: str,
                files: Sequence[str], runs: tuple[int, int] | None = None) -> str:
    """The experiment's row: files relative to the page, runs (finished, planned) when some did not finish."""
    tag = f"<!-- dsa-experiment:{e.name}:{preset} -->"
    links = ", ".join(f"[{Path(f).suffix[1:].upper() if not f.endswith('-snapshots.csv') else 'snapshots'}]({f})"
                      for f in files)

    def cell(s: str) -> str:
        return s.replace("|", "\\|").replace("\n", " ")

    done = "" if runs is None or runs[0] == runs[1] else f" (only {runs[0]} of {runs[1]} runs finished)"
    if preset == "full" and e.presets.get("full", {}).get("seeds") == PAPER_SEEDS \
            and int(grid.get("seeds", 0)) < PAPER_SEEDS:
        done += f" (the paper: {PAPER_SEEDS})"
    return (f"| {e.figure}: `{e.name}`, {preset} preset, {grid.get('seeds')} seeds{done} | {cell(e.claim)} | {cell(ours)} | "
            f"{cell(verdict)} | `{command}`; {links} {tag} |")


def upsert_results_md(path: Path, row: str) -> None:
    """Replace the line carrying the row's tag, or append it to the generated table."""
    tag = row[row.rindex("<!-- dsa-experiment:"):]
    text = path.read_text() if path.exists() else "# Results\n"
    lines = text.splitlines()
    for i, line in enumerate(lines):
        if tag in line:
            lines[i] = row
            break
    else:
        idx = [i for i, line in enumerate(lines) if "<!-- dsa-experiment:" in line]
        if idx:
            lines.insert(idx[-1] + 1, row)
        else:
            if lines and lines[-1].strip():
                lines.append("")
            lines += RESULTS_TABLE_HEAD.rstrip("\n").split("\n")
            lines.append(row)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".md.tmp")
    tmp.write_text("\n".join(lines) + "\n")
    tmp.replace(path)
