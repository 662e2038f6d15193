"""Per-tick metric plugins: functions of the world's ground truth, sampled with the time series.

A metric is a plugin (protocol/plugins.py, entry-point group ``dsa.metrics``; docs/plugins.md)
chosen by name for a run (``--metric NAME``, WorldParams.metrics). Its columns follow the
built-in ones in timeseries.csv as ``<metric>.<column>``, and metrics.json gets, under
``tick_metrics``, each column's final value and its mean over the finite samples.

Rules (the metric contract, :class:`TickMetric`):
1. A ``dsa.metrics`` entry point names a factory ``factory(params) -> metric`` (a class
   taking the WorldParams), called once per run and again wherever the columns must be known
   before the run (the --out writer): it must be cheap and pure.
2. ``metric.columns`` names its columns (non-empty, unique, no commas); ``metric(truth)``
   is called at every sampled tick (metrics_hz, and the run's last tick) with a
   :class:`TickTruth` and returns one float per column: a mapping by column name, or a
   sequence in column order. NaN means "no value at this tick".
3. Ground truth only (CONTRIBUTING.md section 4.9): the truth's arrays are read-only views
   of the world's, valid during the call only (copy what is kept). No I/O, no clock (the
   tick's time is ``truth.t``), no randomness: a metric never changes the run it measures.
4. Cheap: it runs on the world's thread between two ticks. A metric that raises, returns
   the wrong number of values or something that is not a number is a PluginError naming
   it and the tick; the run stops and writes what it has.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from dsa.protocol.errors import PluginError, SettingsError
from dsa.protocol.plugins import Registry
from dsa.world.world_params import WorldParams


@dataclass(frozen=True)
class TickTruth:
    """What a per-tick metric sees at one sampled tick (rule 3: read-only views)."""

    tick: int
    t: float
    """Time of the tick [s] = tick / physics_hz."""
    positions: np.ndarray
    """(n, 2) every robot's true position [m; world frame], dead ones included."""
    alive: np.ndarray
    """(n,) bool: robots alive (dead ones stay obstacles, world/core.py rule 3)."""
    estimates: np.ndarray
    """(n, 2) every robot's p_robot from its last telemetry [m; its own swarm frame]; NaN
    before its first."""
    carriers: np.ndarray
    """(m, 2) the carriers' true centres [m; world frame]."""
    params: WorldParams


class TickMetric(Protocol):
    """The per-tick metric contract (the module's rules)."""

    columns: Sequence[str]

    def __call__(self, truth: TickTruth) -> Mapping[str, float] | Sequence[float]: ...


class TickMetricFactory(Protocol):
    def __call__(self, params: WorldParams) -> TickMetric: ...


def _check_factory(obj: Any) -> str | None:
    return None if callable(obj) else "is not a metric: it must be a class or callable (params) -> metric"


METRICS: Registry[TickMetricFactory] = Registry("metric", _check_factory)
"""Per-tick metrics by name: the ``dsa.metrics`` entry points."""


class NearestNeighbour:
    """'nearest_neighbour': the live robots' true centre-to-centre distance to their nearest
    live neighbour [m], mean and min (NaN with fewer than two). A built-in example of the
    contract, off unless named (``--metric nearest_neighbour``); O(n^2) per sample."""

    columns = ("mean_m", "min_m")

    def __init__(self, params: WorldParams) -> None:
        self.params = params

    def __call__(self, truth: TickTruth) -> tuple[float, float]:
        z = truth.positions[truth.alive]
        if len(z) < 2:
            return math.nan, math.nan
        zc = z[:, 0] + 1j * z[:, 1]
        d = np.abs(zc[:, None] - zc[None, :])
        np.fill_diagonal(d, np.inf)
        near = d.min(axis=1)
        return float(near.mean()), float(near.min())


class TickMetrics:
    """The metrics a run names, built once (rule 1), sampled by world/metrics.py's Metrics."""

    def __init__(self, params: WorldParams) -> None:
        self.params = params
        self.names = tuple(params.metrics)
        self.metrics: list[tuple[str, str, Any, tuple[str, ...]]] = []
        """(name, label, metric, columns)."""
        for name in self.names:
            label = METRICS.label(name)
            factory = METRICS.load(name)
            try:
                m = factory(params)
                cols = tuple(m.columns)
            except (SettingsError, PluginError):
                raise
            except Exception as exc:  # rule 4
                raise PluginError(label, f"raised {type(exc).__name__} when built: {exc}") from exc
            if not cols or len(set(cols)) != len(cols) or not all(isinstance(c, str) and c and "," not in c for c in cols):
                raise PluginError(label, f"has bad columns {cols!r}: non-empty, unique names without commas")
            self.metrics.append((name, label, m, cols))
        self.columns = tuple(f"{name}.{c}" for name, _, _, cols in self.metrics for c in cols)
        """Its timeseries columns, after the built-in ones."""
        self._final = [math.nan] * len(self.columns)
        self._sum = [0.0] * len(self.columns)
        self._n = [0] * len(self.columns)

    def sample(self, tick: int, t: float, gt: np.ndarray, alive: np.ndarray, estimates: np.ndarray,
               carriers: np.ndarray) -> list[float]:
        """One value per column at this tick (rule 2)."""
        truth = TickTruth(tick, t, _ro(gt), _ro(alive), _ro(estimates), _ro(carriers), self.params)
        out: list[float] = []
        for _name, label, m, cols in self.metrics:
            try:
                got = m(truth)
                vals = [got[c] for c in cols] if isinstance(got, Mapping) else list(got)
                if len(vals) != len(cols):
                    raise ValueError(f"{len(vals)} values for the {len(cols)} columns {', '.join(cols)}")
                out.extend(float(v) for v in vals)
            except Exception as exc:  # rule 4
                raise PluginError(label, f"raised {type(exc).__name__}: {exc}", tick=tick) from exc
        for j, v in enumerate(out):
            self._final[j] = v
            if math.isfinite(v):
                self._sum[j] += v
                self._n[j] += 1
        return out

    def summary(self) -> dict[str, dict[str, dict[str, float | None]]]:
        """metrics.json's ``tick_metrics``: per metric, per column, the final value and the mean."""
        out: dict[str, dict[str, dict[str, float | None]]] = {}
        j = 0
        for name, _, _, cols in self.metrics:
            per: dict[str, dict[str, float | None]] = {}
            for c in cols:
                f = self._final[j]
                per[c] = {"final": f if math.isfinite(f) else None,
                          "mean": self._sum[j] / self._n[j] if self._n[j] else None}
                j += 1
            out[name] = per
        return out


def _ro(a: np.ndarray) -> np.ndarray:
    v = a.view()
    v.flags.writeable = False
    return v
