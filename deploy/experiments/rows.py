"""The CSV rows of an experiment's runs, and the numbers read back from them.

A row is the spec's scalar settings, a status (ok, failed, skipped or not converged; a note
says why) and the run's figures. Rows are grouped by a grid axis for the plots' bands and
the summaries' tests; a value that is missing or not finite is None, never averaged.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from dsa.experiments.experiment import STATUS_OK, Row


def num(x: Any) -> float | None:
    """x as a finite float, or None (missing, not a number, inf or nan)."""
    try:
        f = float(x)
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None


def mean_sd(xs: Sequence[Any]) -> tuple[float, float, int]:
    """(mean, sample sd, n) of the finite values; nan, nan, 0 for none."""
    a = np.array([v for v in (num(x) for x in xs) if v is not None], dtype=float)
    if len(a) == 0:
        return math.nan, math.nan, 0
    return float(a.mean()), float(a.std(ddof=1)) if len(a) > 1 else 0.0, len(a)


def fmt(x: Any, f: str = "{:.1f}") -> str:
    """A number for a summary, '-' when there is none."""
    v = num(x)
    return "-" if v is None else f.format(v)


def run_status(rec: Mapping[str, Any]) -> str:
    if "error" in rec:
        return "failed"
    if "skipped" in rec["result"]:
        return "skipped"
    return STATUS_OK


def base_row(rec: Mapping[str, Any]) -> Row:
    """The spec's scalar settings as columns, then the status (and the reason if not ok)."""
    row: Row = {k: v for k, v in rec["spec"].items() if not isinstance(v, (dict, list))}
    row["status"] = run_status(rec)
    if row["status"] == "failed":
        row["note"] = rec["error"]
    elif row["status"] == "skipped":
        row["note"] = rec["result"]["skipped"]
    return row


CONV_FIELDS = (
    ("t_conv_s", "t_conv_s"), ("t_settle_s", "t_settle_s"), ("r_error_m", "r_error_final_m"),
    ("bandwidth_bytes_per_s_per_robot", "bandwidth_B_per_s_per_robot"),
    ("flops_per_s_per_robot", "flops_per_s_per_robot"),
    ("proxy_after_conv_fraction", "proxy_after_conv_fraction"),
    ("simulated_s", "simulated_s"), ("stopped_early", "stopped_early"), ("wall_s", "wall_s"),
)


def conv_row(rec: Mapping[str, Any]) -> Row:
    """base_row plus a convergence run's figures (CONV_FIELDS, t_met_half); 'not converged' without a t_conv."""
    row = base_row(rec)
    if row["status"] != STATUS_OK:
        return row
    r = rec["result"]
    for src, dst in CONV_FIELDS:
        row[dst] = r.get(src)
    th = [t for t in r.get("t_met_half_s", []) if t is not None]
    row["t_met_half_mean_s"] = float(np.mean(th)) if th else None
    row["t_met_half_median_s"] = float(np.median(th)) if th else None
    row["robots_met_half"] = len(th)
    if r.get("t_conv_s") is None:
        row["status"] = "not converged"
    return row


def group(rows: Sequence[Row], key: Callable[[Row], Any], value: str) -> dict[Any, list]:
    """key(row) -> the rows' values of `value`; runs that did not converge count for every value but t_conv."""
    out: dict[Any, list] = {}
    for r in rows:
        if r["status"] == STATUS_OK or (r["status"] == "not converged" and value != "t_conv_s"):
            out.setdefault(key(r), []).append(r.get(value))
    return out


def write_rows_csv(path: Path, rows: Sequence[Row]) -> None:
    """One row per run; the columns are the union over rows, in first-seen order."""
    cols: list[str] = []
    for r in rows:
        for k in r:
            if k not in cols:
                cols.append(k)
    path.parent.mkdir(parents=True, exist_ok=True)
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=cols, extrasaction="ignore")
    w.writeheader()
    for r in rows:
        w.writerow({k: ("" if r.get(k) is None else r.get(k)) for k in cols})
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(buf.getvalue())
    tmp.replace(path)
