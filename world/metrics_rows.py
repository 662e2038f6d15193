"""The rows of the metrics: the columns of timeseries.csv and robots.csv, where rows streamed
during a run go, and the CSV writer of rows kept in memory.

Rows are sampled at metrics_hz by world/metrics.py (Metrics); world/rowstream.py streams them
to a file as the run goes on.
"""

from __future__ import annotations

import csv
from collections.abc import Mapping
from typing import Protocol

import numpy as np

from dsa.world.radio import TYPE_NAMES

TIMESERIES_COLUMNS: tuple[str, ...] = (
    "t", "r_error", "converged_fraction", "bandwidth", *(f"bandwidth_{n}" for n in TYPE_NAMES),
    "flops", "damping_ops", "s_error", "s_coverage", "n_alive",
    "shape_index", "in_shape_fraction", "shape_believed_fraction", "shape_random_fraction",
)
"""Columns of World.timeseries(): bandwidth* in bytes/s/robot so far, flops and damping_ops
in ops/s/robot so far, s_error [m] (NaN without carrier estimates), s_coverage in 0..1;
shape_index (position in the schedule of the shape in force) and the three shape fractions
in 0..1 (all NaN without a shape schedule)."""

ROBOT_COLUMNS: tuple[str, ...] = ("t", "id", "gt_x", "gt_y", "est_x", "est_y", "converged")
"""Columns of World.robot_rows(): est is the robot's p_robot in its own swarm frame (NaN
before its first telemetry), converged is 0/1."""


class RowSink(Protocol):
    """Where streamed metrics rows go (world/rowstream.py's CsvStream)."""

    def write(self, rows: np.ndarray) -> None:
        """Rows (k, columns) in the column order of the stream."""


def write_csv(path: str, columns: Mapping[str, np.ndarray | list]) -> None:
    """Write columnar data (as returned by World.timeseries / robot_rows) to a CSV file."""
    names = list(columns)
    cols = [np.asarray(columns[n]).tolist() for n in names]
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(names)
        w.writerows(zip(*cols))
