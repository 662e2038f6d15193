"""The figures' look, shared by every experiment: the paper's style (rule 4 of experiment.py).

A band is the mean over seeds as a line with +-1 sigma shaded; every banded axis is a time,
a rate or a distance, so its y axis starts at 0 when the figure is saved. Saving is atomic:
a reader never sees half a PNG.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from dsa.experiments.rows import mean_sd

_ZERO_BASED: set[int] = set()
"""The axes (by id) that band drew on and that save_figure starts at y = 0."""


def new_figure(ncols: int = 1, nrows: int = 1, w: float = 5.0, h: float = 3.6):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(nrows, ncols, figsize=(w * ncols, h * nrows), squeeze=False)
    for ax in axes.flat:
        ax.grid(True, alpha=0.3)
    return fig, axes


def band(ax, x: Sequence[float], groups: Sequence[Sequence[Any]], label: str, color=None, marker="o"):
    """The paper's style: mean line with a shaded +-1 sigma band; x where a group is empty is skipped."""
    pts = [(xi, *mean_sd(g)) for xi, g in zip(x, groups)]
    pts = [p for p in pts if p[3] > 0]
    if not pts:
        return None
    xs, m, s, _ = (np.array(v, dtype=float) for v in zip(*pts))
    (line,) = ax.plot(xs, m, marker=marker, ms=4, lw=1.6, label=label, color=color)
    ax.fill_between(xs, m - s, m + s, color=line.get_color(), alpha=0.2, lw=0)
    _ZERO_BASED.add(id(ax))  # every banded figure here is a time, a rate or a distance: y from 0
    return line


def save_figure(fig, path: Path) -> None:
    for ax in fig.axes:
        if id(ax) in _ZERO_BASED:
            ax.set_ylim(bottom=0)
            _ZERO_BASED.discard(id(ax))
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    tmp = path.with_name(path.name + ".tmp")
    fig.savefig(tmp, dpi=120, format=path.suffix.lstrip(".") or "png")
    tmp.replace(path)  # atomic: a reader never sees half a figure
    import matplotlib.pyplot as plt

    plt.close(fig)
