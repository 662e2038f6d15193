"""Metrics from ground truth and telemetry (docs/design.md section 5). World side only.

Definitions:
- origin of robot i's frame in world coordinates: o_i = GT_i - p_robot_i (p_robot from the
  robot's Telemetry of that tick, or its last one; robots that never reported are left out);
  r_error = mean_i |o_i - mean_j o_j| over live robots, every tick, at that tick's time k / physics_hz.
  With fewer than two such robots there is no shared frame to speak of: r_error is NaN in
  the series (never below the threshold) and None (JSON null) as the final figure.
- t_conv: the time of the tick on which r_error has been below the threshold (2 sigma_position)
  on conv_ticks (60) ticks in total, not necessarily consecutive; None if never.
- t_settle: the start of the first stretch of settle_seconds (10 s) of consecutive ticks that
  all stay below the threshold; None if none completes within the run.
- flops and damping ops per second per robot: the sum over robots of the cumulative counters
  in their last telemetry, / robot-seconds alive. A robot is alive from its first command
  (a robot whose agent never joined never counts) to its death; with every robot alive for
  the whole run this is n_robots * elapsed time.
- beta check: fraction of robots whose t_proxyconv = beta * t_met_half exceeds t_conv. A
  robot that never met half the swarm never claimed convergence: it counts as exceeding.
  None when t_conv is None.
- s_error = mean over (robot, carrier) entries of |GT_c - (GT_i + mean_ic - p_robot_i)|, over the
  entries live robots hold, with coverage = entries / (live robots * carriers). Sampled at
  metrics_hz.
- bandwidth: delivered payload bytes / robot-seconds alive (as above), by type; this equals requests
  plus the responses they bring back, charged to the requester, up to dropped requests.
  With a lossy radio, sent and delivered differ: radio (summary) counts the drops by cause,
  duplicates and packets in flight (world/radio.py), and sent = delivered + dropped -
  duplicated packets.
- t_all_converged: the first sample at which every live robot reports its proxy `converged`
  flag (when the applications are in force for the whole swarm); None if never.
- s_error_mean: the mean of the s_error samples from the warm-up end on, the later of t_conv
  and t_all_converged: before that the frame, and the knowledge gathered in it, means nothing
  shared (docs/decisions.md#d26). None if either never happens;
  s_error_mean_all is the mean over the whole run.
- adversaries (when WorldParams.adversaries is set): the same r_error, t_conv and t_settle
  over the honest robots only (every tick), and their mean origin at the end, under
  `honest`. Always: `origins_m`, every robot's final o_i (None before its first telemetry),
  and `origin_m`, the mean over the live reporting robots: the drag of the swarm frame is
  the honest mean origin's distance from the same mean in the run without adversaries.
- suspicion (the defence's detector, Telemetry.suspicion, sampled at metrics_hz): for every
  robot, the peers it has named (score >= 1) and when it first did, and the peers it names
  at the end.
- shapes (when WorldParams.shapes is set): every sample, the robots' true positions in the
  shared frame q_i = GT_i - mean_j o_j (the swarm's mean origin, over the robots in r_error)
  are tested against the shape in force (protocol/shapes.py): in_shape_fraction. Beside it,
  shape_believed_fraction tests each robot's own p_robot (what the behaviour acts on) and
  shape_random_fraction is the share of the reachable arena (robot centres, mapped into the
  shared frame) inside the shape: the fraction a uniform random placement would give.
  shape_formation (summary): per shape occurrence, the time from its effective start (the
  later of its scheduled start and t_all_converged) until in_shape_fraction first reaches
  random + shape_form_level * (steady - random), steady being the mean over the last quarter
  of the occurrence; None when the steady level is not clearly above random (3 binomial
  standard deviations: sqrt(f (1 - f) / n)). Beside it, each occurrence's enrichment: the
  in-shape fraction over the shape's area share (the mean shape_random_fraction; 1 = a
  uniform scatter, nothing formed), at +0, +20 and +40 s and at its end, and t_enriched_s,
  the time from its scheduled start until the enrichment reaches shape_enrichment_level (3)
  and holds it for 5 s; converged_start marks the occurrences that began with every robot
  converged. See shape_formation_of and enrichment_of.

Final figures: r_error_m, the counters and the last rows of timeseries.csv / robots.csv are
those of the last recorded tick (``final_tick`` in the summary). With ``ticks`` (the run's
length) the last tick is sampled too, so robots.csv ends at that tick even when it is not
on the metrics_hz grid.

Memory: the r_error series keeps 8 bytes per tick (480 B per simulated second at 60 Hz).
The metrics_hz rows (timeseries and robots) are kept in memory, about (20 + 7 * robots) * 8
bytes per sample, unless they are streamed to sinks (``stream``: `--out` does), in which
case nothing per sample is kept but the timeseries of a shape run (shape formation needs it).

Where each part lives: the formulas on a series (r_error_of, t_conv_of, t_settle_of, the beta
check) in world/convergence.py, the shape scores in world/shape_metrics.py, the columns and
CSV writing in world/metrics_rows.py; this module accumulates them over a run (Metrics) and
re-exports the names callers import from here.

Per-tick metric plugins (WorldParams.metrics; world/tick_metrics.py has their contract) are
sampled with the time series: their columns follow the built-in ones (timeseries_columns) and
their final values and means are the summary's ``tick_metrics``. Without any, the columns and
the summary are exactly the built-in ones.

Rule: cheap per tick. One numpy pass per tick for r_error; everything else at metrics_hz.
"""

from __future__ import annotations

import math
from array import array
from typing import Any

import numpy as np

from dsa.protocol.batches import TelemetryBatch
from dsa.protocol.frames import Telemetry
from dsa.world.convergence import (
    MIN_ROBOTS_FOR_R_ERROR,
    Convergence,
    proxy_after_conv_fraction,
    r_error_of,
    t_conv_of,
    t_settle_of,
)
from dsa.world.last_telemetry import LastTelemetry
from dsa.world.metrics_rows import ROBOT_COLUMNS, TIMESERIES_COLUMNS, RowSink, write_csv
from dsa.world.radio import TYPE_NAMES, Radio
from dsa.world.shape_metrics import (
    SHAPE_GRID,
    SHAPE_SIGNIFICANCE,
    SHAPE_STEADY_SHARE,
    ShapeScore,
    shape_formation_of,
)
from dsa.world.tick_metrics import TickMetrics
from dsa.world.world_params import WorldParams

_sum = np.add.reduce

__all__ = [
    "MIN_ROBOTS_FOR_R_ERROR",
    "ROBOT_COLUMNS",
    "SHAPE_GRID",
    "SHAPE_SIGNIFICANCE",
    "SHAPE_STEADY_SHARE",
    "TIMESERIES_COLUMNS",
    "Convergence",
    "Metrics",
    "RowSink",
    "ShapeScore",
    "proxy_after_conv_fraction",
    "r_error_of",
    "shape_formation_of",
    "t_conv_of",
    "t_settle_of",
    "timeseries_columns",
    "write_csv",
]


def timeseries_columns(p: WorldParams) -> tuple[str, ...]:
    """The columns of a run's time series: TIMESERIES_COLUMNS, then its metric plugins' ones."""
    return TIMESERIES_COLUMNS + TickMetrics(p).columns if p.metrics else TIMESERIES_COLUMNS


class Metrics:
    """Accumulates the metrics of one run; fed by World.step."""

    def __init__(self, p: WorldParams, n_carriers: int, ticks: int | None = None) -> None:
        self.p = p
        self.last_tick = None if ticks is None else int(ticks) - 1
        """The run's last tick (sampled even off the metrics_hz grid); None: unknown."""
        n = p.n_robots
        self.n = n
        self.n_carriers = n_carriers
        self.dt = p.dt
        self.hz = p.physics_hz
        self.threshold = p.conv_threshold_m
        self.p_robot = np.full((n, 2), np.nan)
        self._p_c = self.p_robot.view(np.complex128)[:, 0]  # same memory, as x + iy
        self.last = LastTelemetry(n)
        """Every robot's last telemetry (world/last_telemetry.py). Its p_robot is copied into
        p_robot by two numpy calls per tick (record, from flat lists of floats: numpy's fastest
        conversion), not one indexed store per robot."""
        self._p_new = False
        self.known = self.last.known
        self.commanded = np.zeros(n, dtype=bool)
        """Robots that have sent a command: they take part (alive from then on, until they die)."""
        self._n_commanded = 0
        self._every_id = np.arange(n)
        self._all_alive = True
        self._all_use = False
        self.r_error = array("d")
        self._r_min = math.inf
        self.robot_ticks = 0
        """Sum over recorded ticks of the robots alive and reporting (robot-seconds * hz)."""
        self.final_tick: int | None = None
        self._ts_sink: RowSink | None = None
        self._rows_sink: RowSink | None = None
        self._keep_ts = True
        self._below = 0
        self.t_conv: float | None = None
        self._run_start = 0
        self._run = 0
        self._settle_ticks = max(1, round(p.settle_seconds / p.dt))
        self._every = p.sample_every
        self.t_settle: float | None = None
        self._ts: list[list[float]] = []
        self._rows: list[np.ndarray] = []
        self.s_error_samples: list[tuple[float, float, float]] = []  # (t, s_error, coverage)
        self.t_all_converged: float | None = None
        self.shape = ShapeScore(p) if p.shapes else None
        self._honest: np.ndarray | None = None
        if p.adversaries:
            self._honest = np.ones(n, dtype=bool)
            self._honest[[i for i, _ in p.adversaries]] = False
            self.honest = Convergence(self.threshold, p.conv_ticks, self._settle_ticks, self.hz)
        self.named_first: dict[int, dict[int, float]] = {}
        """robot -> peer -> time it first named the peer [s] (Telemetry.suspicion >= 1)."""
        self.tick_metrics = TickMetrics(p) if p.metrics else None
        """The run's per-tick metric plugins (world/tick_metrics.py), or None."""
        self.columns = TIMESERIES_COLUMNS + self.tick_metrics.columns if self.tick_metrics else TIMESERIES_COLUMNS
        """The time series' columns (timeseries_columns)."""

    def joined(self, rid: int) -> None:
        """Robot rid's first command: it takes part from this tick on."""
        if not self.commanded[rid]:
            self.commanded[rid] = True
            self._n_commanded += 1

    def all_joined(self) -> bool:
        """Has every robot sent a command (so `commanded` is all True)?"""
        return self._n_commanded == self.n

    def joined_many(self, rids: np.ndarray) -> None:
        """Robots rids (distinct) commanded this tick: those new take part from this tick on."""
        new = ~self.commanded[rids]
        if new.any():
            self.commanded[rids] = True
            self._n_commanded += int(np.count_nonzero(new))

    def telemetry_in(self, rid: int, tel: Telemetry) -> None:
        if self.last.put(rid, tel):
            self._all_use = self._all_alive and self.last.n_known == self.n
        self._p_new = True

    def telemetry_batch(self, ids: np.ndarray, tb: TelemetryBatch, live: np.ndarray | None = None) -> None:
        """The telemetry of a CommandBatch of robots `ids` (only its `live` rows, when given)."""
        self.last.put_batch(ids, tb, live)
        self._all_use = self._all_alive and self.last.n_known == self.n
        self._p_new = True

    def _sync_p_robot(self) -> None:
        """p_robot (n, 2) from the telemetry of this tick (the same float64 numbers)."""
        if self._p_new:
            self.p_robot[:, 0] = self.last.p_x
            self.p_robot[:, 1] = self.last.p_y
            self._p_new = False

    def alive_changed(self, alive: np.ndarray) -> None:
        self._all_alive = bool(alive.all())
        self._all_use = self._all_alive and self.last.n_known == self.n

    def record(self, tick: int, gt: np.ndarray, gz: np.ndarray, alive: np.ndarray, radio: Radio,
               carriers: np.ndarray) -> None:
        """Tick k: r_error with tick-k ground truth gt (n, 2) = gz (n,) complex; samples at metrics_hz."""
        self._sync_p_robot()
        if self._all_use:
            o = gz - self._p_c
        else:
            use = alive & self.known
            o = gz[use] - self._p_c[use]
        n_use = len(o)
        if self._all_alive and self._n_commanded == self.n:
            self.robot_ticks += self.n
        else:
            self.robot_ticks += int(np.count_nonzero(alive & self.commanded))
        self.final_tick = tick
        if n_use >= MIN_ROBOTS_FOR_R_ERROR:
            # np.add.reduce is what ndarray.sum calls, less its Python wrapper (every tick)
            o -= _sum(o) / n_use
            r = float(_sum(np.abs(o))) / n_use
            if not math.isfinite(r):
                r = math.inf  # a non-finite p_robot: not converged, and visible in the series
            elif r < self._r_min:
                self._r_min = r
        else:
            r = math.nan  # no shared frame: no r_error (and never "below the threshold")
        self.r_error.append(r)
        if r < self.threshold:
            self._below += 1
            if self.t_conv is None and self._below >= self.p.conv_ticks:
                self.t_conv = tick / self.hz
            if self._run == 0:
                self._run_start = tick
            self._run += 1
            if self.t_settle is None and self._run >= self._settle_ticks:
                self.t_settle = self._run_start / self.hz
        else:
            self._run = 0
        if self._honest is not None:
            use = alive & self.known & self._honest
            o = gz[use] - self._p_c[use]
            self.honest.add(tick, float(np.abs(o - o.mean()).mean()) if len(o) else 0.0)
        if tick % self._every == 0 or tick == self.last_tick:
            self._sample(tick, r, gt, alive, radio, carriers)

    def _ops(self) -> tuple[int, int]:
        self.last.settle()
        return sum(self.last.flops), sum(self.last.damping_ops)

    def s_error_now(self, gt: np.ndarray, alive: np.ndarray, carriers: np.ndarray) -> tuple[float, float]:
        """(s_error [m], coverage) from the live robots' last telemetry; (nan, 0) without entries."""
        m = len(carriers)
        if m == 0:
            return math.nan, 0.0
        rows: list[tuple[float, float, float, float, int]] = []
        n_live = int(np.count_nonzero(alive))
        gtl = gt.tolist()
        last = self.last
        for rid, table in last.sorted_carriers():
            if not alive[rid]:
                continue
            px, py = last.p_x[rid], last.p_y[rid]
            rows.extend((est.mean[0] - px, est.mean[1] - py, gtl[rid][0], gtl[rid][1], est.id)
                        for est in table if 0 <= est.id < m)
        if not rows or n_live == 0:
            return math.nan, 0.0
        a = np.array(rows)
        cid = a[:, 4].astype(np.intp)
        ex = carriers[cid, 0] - (a[:, 2] + a[:, 0])
        ey = carriers[cid, 1] - (a[:, 3] + a[:, 1])
        return float(np.sqrt(ex * ex + ey * ey).mean()), len(rows) / (n_live * m)

    def _sample(self, tick: int, r: float, gt: np.ndarray, alive: np.ndarray, radio: Radio,
                carriers: np.ndarray) -> None:
        t = tick / self.hz
        per = self._per_robot_second(tick + 1)  # counters include this tick's traffic and computation
        by_type = [b * per for b in radio.delivered_by_type()]
        flops, damp = self._ops()  # settles self.last
        conv_flags = [1.0 if c else 0.0 for c in self.last.converged]
        for rid, suspicion in self.last.sorted_suspicion():
            self._named(rid, t, suspicion)
        conv_alive: list[float] | np.ndarray  # the flags as they are, or the live robots' (indexed)
        if self._all_alive:  # the common case, without the indexing
            ids, n_alive = self._every_id, self.n
            gt_alive, p_alive, conv_alive = gt, self.p_robot, conv_flags
            conv_frac = sum(conv_flags) / n_alive  # a count of 0.0s and 1.0s: exact either way
        else:
            conv = np.array(conv_flags)
            ids = alive.nonzero()[0]
            n_alive = len(ids)
            gt_alive, p_alive, conv_alive = gt[ids], self.p_robot[ids], conv[ids]
            conv_frac = float(conv_alive.sum()) / n_alive if n_alive else 0.0
        s_err, cov = self.s_error_now(gt, alive, carriers) if self.n_carriers else (math.nan, 0.0)
        if self.n_carriers:
            self.s_error_samples.append((t, s_err, cov))
        if self.t_all_converged is None and n_alive and conv_frac >= 1.0:
            self.t_all_converged = t
        shape_cols: tuple[float, ...]
        if self.shape is not None:
            use = alive & self.known
            shape_cols = self.shape.sample(t, gt[use], self.p_robot[use])
        else:
            shape_cols = (math.nan,) * 4
        ts_row = [t, r, conv_frac, sum(by_type), *by_type, flops * per, damp * per, s_err, cov,
                  float(n_alive), *shape_cols]
        if self.tick_metrics is not None:
            ts_row += self.tick_metrics.sample(tick, t, gt, alive, self.p_robot, carriers)
        if self._keep_ts:
            self._ts.append(ts_row)
        if self._ts_sink is not None:
            self._ts_sink.write(np.array([ts_row], dtype=np.float64))
        block = np.empty((n_alive, len(ROBOT_COLUMNS)))
        block[:, 0] = t
        block[:, 1] = ids
        block[:, 2:4] = gt_alive
        block[:, 4:6] = p_alive
        block[:, 6] = conv_alive
        if self._rows_sink is not None:
            self._rows_sink.write(block)
        else:
            self._rows.append(block)

    def _per_robot_second(self, ticks: int) -> float:
        """1 / robot-seconds alive over the first ``ticks`` ticks (0.0 before any)."""
        if self.robot_ticks <= 0:
            return 0.0
        if self.robot_ticks == self.n * ticks:  # everyone alive throughout: the plain form
            return 1.0 / (self.n * (ticks / self.hz))
        return self.hz / self.robot_ticks

    def stream(self, timeseries: RowSink | None, robots: RowSink | None) -> None:
        """Send the metrics_hz rows to sinks instead of keeping them (call before tick 0)."""
        self._ts_sink = timeseries
        self._rows_sink = robots
        self._keep_ts = timeseries is None or self.shape is not None

    def _named(self, rid: int, t: float, suspicion: tuple[tuple[int, float], ...]) -> None:
        for peer, score in suspicion:
            if score >= 1.0:
                first = self.named_first.setdefault(rid, {})
                if peer not in first:
                    first[peer] = t

    def _origins(self, gt: np.ndarray) -> list[list[float] | None]:
        last = self.last
        return [[float(gt[i, 0] - last.p_x[i]), float(gt[i, 1] - last.p_y[i])] if known else None
                for i, known in enumerate(last.known.tolist())]

    def _adversary_summary(self, gt: np.ndarray, alive: np.ndarray) -> dict[str, Any]:
        origins = self._origins(gt)
        live = [o for i, o in enumerate(origins) if o is not None and alive[i]]
        out: dict[str, Any] = {
            "origins_m": origins,
            "origin_m": [float(np.mean([o[0] for o in live])), float(np.mean([o[1] for o in live]))] if live else None,
            "suspicion": {
                "named_first_s": {str(r): {str(p): t for p, t in sorted(d.items())}
                                  for r, d in sorted(self.named_first.items())},
                "named_final": {str(r): [p for p, s in suspicion if s >= 1.0]
                                for r, suspicion in self.last.sorted_suspicion()
                                if any(s >= 1.0 for _, s in suspicion)},
            },
        }
        if self._honest is not None:
            h = self.honest
            hl = [o for i, o in enumerate(origins) if o is not None and alive[i] and self._honest[i]]
            out["honest"] = {
                "robots": [int(i) for i in np.flatnonzero(self._honest)],
                "t_conv_s": h.t_conv, "t_settle_s": h.t_settle,
                "r_error_m": _f(h.last) if h.n else None, "r_error_min_m": _f(h.min) if h.n else None,
                "origin_m": [float(np.mean([o[0] for o in hl])), float(np.mean([o[1] for o in hl]))] if hl else None,
            }
        return out

    # --- outputs --------------------------------------------------------------------

    def timeseries(self) -> dict[str, np.ndarray]:
        if not self._keep_ts:
            raise RuntimeError("the timeseries was streamed to its sink, not kept")
        a = np.array(self._ts, dtype=np.float64).reshape(-1, len(self.columns))
        return {name: a[:, j].copy() for j, name in enumerate(self.columns)}

    def robot_rows(self) -> dict[str, np.ndarray]:
        if self._rows_sink is not None:
            raise RuntimeError("the robot rows were streamed to their sink, not kept")
        a = np.concatenate(self._rows) if self._rows else np.zeros((0, len(ROBOT_COLUMNS)))
        out = {name: a[:, j].copy() for j, name in enumerate(ROBOT_COLUMNS)}
        out["id"] = out["id"].astype(np.int64)
        out["converged"] = out["converged"].astype(np.int64)
        return out

    def summary(self, elapsed: float, radio: Radio, gt: np.ndarray, alive: np.ndarray,
                carriers: np.ndarray) -> dict[str, Any]:
        p = self.p
        per = self._per_robot_second(round(elapsed * self.hz)) if elapsed > 0 else 0.0
        tot = radio.totals()
        deliv = tot["delivered_bytes"].sum(axis=0)
        sent = tot["sent_bytes"].sum(axis=0)
        flops, damp = self._ops()
        s_now, cov_now = self.s_error_now(gt, alive, carriers)
        s_vals = [s for _, s, _ in self.s_error_samples if math.isfinite(s)]
        warm = None if self.t_conv is None or self.t_all_converged is None else max(self.t_conv, self.t_all_converged)
        s_warm = [s for t, s, _ in self.s_error_samples if warm is not None and t >= warm and math.isfinite(s)]
        c_warm = [c for t, _, c in self.s_error_samples if warm is not None and t >= warm]
        # Charged to the requester: its requests sent plus the responses delivered to it.
        charged = (tot["sent_bytes"][:, [0, 2]].sum(axis=1) + tot["delivered_bytes"][:, [1, 3]].sum(axis=1))
        return {
            "t_conv_s": self.t_conv,
            "t_settle_s": self.t_settle,
            "r_error_m": _f(self.r_error[-1]) if self.r_error else None,
            "r_error_min_m": _f(self._r_min),
            "converged": self.t_conv is not None,
            "final_tick": self.final_tick,
            "final_t_s": None if self.final_tick is None else self.final_tick / self.hz,
            "robot_seconds_alive": self.robot_ticks / self.hz,
            "conv_threshold_m": self.threshold,
            "bandwidth_bytes_per_s_per_robot": float(deliv.sum() * per),
            "bandwidth_by_type": {name: float(deliv[k] * per) for k, name in enumerate(TYPE_NAMES)},
            "sent_bytes_per_s_per_robot": float(sent.sum() * per),
            "sent_by_type": {name: float(sent[k] * per) for k, name in enumerate(TYPE_NAMES)},
            "bandwidth_charged_by_robot": [float(c / elapsed) if elapsed > 0 else 0.0 for c in charged],
            "packets_sent": int(tot["sent_packets"].sum()),
            "packets_delivered": int(tot["delivered_packets"].sum()),
            "packets_dropped": int(tot["dropped_packets"].sum()),
            "bytes_dropped": int(tot["dropped_bytes"].sum()),
            "packets_malformed": int(tot["sent_packets"][:, -1].sum()),
            "radio": radio.stats(),
            "flops_per_s_per_robot": float(flops * per),
            "damping_ops_per_s_per_robot": float(damp * per),
            "proxy_after_conv_fraction": proxy_after_conv_fraction(self.last.t_met_half, p.beta, self.t_conv),  # settled
            "protocol_errors": sum(self.last.protocol_errors),
            "s_error_m": _f(s_now) if self.n_carriers else None,
            "s_error_mean_m": float(np.mean(s_warm)) if s_warm else None,
            "s_error_mean_all_m": float(np.mean(s_vals)) if s_vals else None,
            "s_error_warmup_end_s": warm if self.n_carriers else None,
            "s_coverage": float(cov_now) if self.n_carriers else None,
            "s_coverage_mean": float(np.mean(c_warm)) if c_warm else None,
            "t_all_converged_s": self.t_all_converged,
            **self._adversary_summary(gt, alive),
            **({"tick_metrics": self.tick_metrics.summary()} if self.tick_metrics is not None else {}),
            **({"shape_formation": shape_formation_of(
                self.timeseries(), p.shapes, p.shape_interval, p.shape_form_level, self.t_all_converged,
                elapsed, p.shape_enrichment_level)} if self.shape is not None else {}),
        }


def _f(x: float) -> float | None:
    """JSON-able float: None for NaN and infinities."""
    x = float(x)
    return x if math.isfinite(x) else None
