"""Metrics from ground truth and telemetry (DESIGN.md section 5). World side only.

Definitions:
- origin of robot i's frame in world coordinates: o_i = GT_i - p_robot_i (p_robot from the
  robot's Telemetry of that tick, or its last one; robots that never reported are left out);
  r_error = mean_i |o_i - mean_j o_j| over live robots, every tick, at that tick's time k / physics_hz.
- t_conv: the time of the tick on which r_error has been below the threshold (2 sigma_position)
  on conv_ticks (60) ticks in total, not necessarily consecutive; None if never.
- t_settle: the start of the first stretch of settle_seconds (10 s) of consecutive ticks that
  all stay below the threshold; None if none completes within the run.
- flops and damping ops per second per robot: the sum over robots of the cumulative counters
  in their last telemetry, / n_robots / elapsed time.
- beta check: fraction of robots whose t_proxyconv = beta * t_met_half exceeds t_conv. A
  robot that never met half the swarm never claimed convergence: it counts as exceeding.
  None when t_conv is None.
- s_error = mean over (robot, carrier) entries of |GT_c - (GT_i + mean_ic - p_robot_i)|, over the
  entries live robots hold, with coverage = entries / (live robots * carriers). Sampled at
  metrics_hz.
- bandwidth: delivered payload bytes / n_robots / elapsed time, by type; this equals requests
  plus the responses they bring back, charged to the requester, up to dropped requests.

Rule: cheap per tick. One numpy pass per tick for r_error; everything else at metrics_hz.
"""

from __future__ import annotations

import csv
import math
from typing import Any, Iterable, Mapping

import numpy as np

from protocol.frames import Telemetry
from world.params import WorldParams
from world.radio import TYPE_NAMES, Radio

TIMESERIES_COLUMNS: tuple[str, ...] = (
    "t", "r_error", "converged_fraction", "bandwidth", *(f"bandwidth_{n}" for n in TYPE_NAMES),
    "flops", "damping_ops", "s_error", "s_coverage", "n_alive",
)
"""Columns of World.timeseries(): bandwidth* in bytes/s/robot so far, flops and damping_ops
in ops/s/robot so far, s_error [m] (NaN without carrier estimates), s_coverage in 0..1."""

ROBOT_COLUMNS: tuple[str, ...] = ("t", "id", "gt_x", "gt_y", "est_x", "est_y", "converged")
"""Columns of World.robot_rows(): est is the robot's p_robot in its own swarm frame (NaN
before its first telemetry), converged is 0/1."""


def r_error_of(gt: np.ndarray, p_robot: np.ndarray) -> float:
    """mean_i |o_i - mean_j o_j| with o = gt - p_robot; rows are robots. 0.0 for no robots."""
    if len(gt) == 0:
        return 0.0
    o = gt - p_robot
    d = o - o.mean(axis=0)
    return float(np.sqrt((d * d).sum(axis=1)).mean())


def t_conv_of(r_error: Iterable[float], dt: float, threshold: float, ticks: int) -> float | None:
    """Time of the tick on which r_error has been below threshold on `ticks` ticks in total."""
    count = 0
    for k, r in enumerate(r_error):
        if r < threshold:
            count += 1
            if count >= ticks:
                return k * dt
    return None


def t_settle_of(r_error: Iterable[float], dt: float, threshold: float, seconds: float) -> float | None:
    """Start of the first run of consecutive below-threshold ticks lasting `seconds`."""
    need = max(1, round(seconds / dt))
    start, run = 0, 0
    for k, r in enumerate(r_error):
        if r < threshold:
            if run == 0:
                start = k
            run += 1
            if run >= need:
                return start * dt
        else:
            run = 0
    return None


def proxy_after_conv_fraction(t_met_half: Iterable[float | None], beta: float, t_conv: float | None) -> float | None:
    """Fraction of robots with beta * t_met_half > t_conv (never met half: counts as exceeding)."""
    vals = list(t_met_half)
    if t_conv is None or not vals:
        return None
    ok = sum(1 for t in vals if t is None or beta * t > t_conv)
    return ok / len(vals)


def write_csv(path: str, columns: Mapping[str, np.ndarray | list]) -> None:
    """Write columnar data (as returned by World.timeseries / robot_rows) to a CSV file."""
    names = list(columns)
    cols = [np.asarray(columns[n]).tolist() for n in names]
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(names)
        w.writerows(zip(*cols))


class Metrics:
    """Accumulates the metrics of one run; fed by World.step."""

    def __init__(self, p: WorldParams, n_carriers: int) -> None:
        self.p = p
        n = p.n_robots
        self.n = n
        self.n_carriers = n_carriers
        self.dt = p.dt
        self.hz = p.physics_hz
        self.threshold = p.conv_threshold_m
        self.p_robot = np.full((n, 2), np.nan)
        self._p_c = self.p_robot.view(np.complex128)[:, 0]  # same memory, as x + iy
        self.known = np.zeros(n, dtype=bool)
        self._n_known = 0
        self._all_alive = True
        self._all_use = False
        self.telemetry: list[Telemetry | None] = [None] * n
        self.r_error: list[float] = []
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

    def telemetry_in(self, rid: int, tel: Telemetry) -> None:
        if self.telemetry[rid] is None:
            self.known[rid] = True
            self._n_known += 1
            self._all_use = self._all_alive and self._n_known == self.n
        self.telemetry[rid] = tel
        x, y = tel.p_robot
        self._p_c[rid] = complex(x, y)

    def alive_changed(self, alive: np.ndarray) -> None:
        self._all_alive = bool(alive.all())
        self._all_use = self._all_alive and self._n_known == self.n

    def record(self, tick: int, gt: np.ndarray, gz: np.ndarray, alive: np.ndarray, radio: Radio,
               carriers: np.ndarray) -> None:
        """Tick k: r_error with tick-k ground truth gt (n, 2) = gz (n,) complex; samples at metrics_hz."""
        if self._all_use:
            o = gz - self._p_c
        else:
            use = alive & self.known
            o = gz[use] - self._p_c[use]
        if len(o):
            o -= o.sum() / len(o)
            r = float(np.abs(o).sum()) / len(o)
        else:
            r = 0.0
        if not math.isfinite(r):
            r = math.inf  # a non-finite p_robot: not converged, and visible in the series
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
        if tick % self._every == 0:
            self._sample(tick, r, gt, alive, radio, carriers)

    def _ops(self) -> tuple[int, int]:
        flops = damp = 0
        for tel in self.telemetry:
            if tel is not None:
                flops += tel.flops
                damp += tel.damping_ops
        return flops, damp

    def s_error_now(self, gt: np.ndarray, alive: np.ndarray, carriers: np.ndarray) -> tuple[float, float]:
        """(s_error [m], coverage) from the live robots' last telemetry; (nan, 0) without entries."""
        m = len(carriers)
        if m == 0:
            return math.nan, 0.0
        rows: list[tuple[float, float, float, float, int]] = []
        n_live = 0
        gtl = gt.tolist()
        for rid, tel in enumerate(self.telemetry):
            if not alive[rid]:
                continue
            n_live += 1
            if tel is None or not tel.carriers:
                continue
            px, py = tel.p_robot
            for est in tel.carriers:
                if 0 <= est.id < m:
                    rows.append((est.mean[0] - px, est.mean[1] - py, gtl[rid][0], gtl[rid][1], est.id))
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
        elapsed = (tick + 1) / self.hz  # counters include this tick's traffic and computation
        per = 1.0 / (self.n * elapsed)
        by_type = [b * per for b in radio.delivered_by_type()]
        flops = damp = 0
        conv_flags = [0.0] * self.n
        for rid, tel in enumerate(self.telemetry):
            if tel is not None:
                flops += tel.flops
                damp += tel.damping_ops
                if tel.converged:
                    conv_flags[rid] = 1.0
        conv = np.array(conv_flags)
        ids = np.flatnonzero(alive)
        n_alive = len(ids)
        s_err, cov = self.s_error_now(gt, alive, carriers) if self.n_carriers else (math.nan, 0.0)
        if self.n_carriers:
            self.s_error_samples.append((t, s_err, cov))
        conv_frac = float(conv[ids].sum()) / n_alive if n_alive else 0.0
        self._ts.append([t, r, conv_frac, sum(by_type), *by_type, flops * per, damp * per, s_err, cov,
                         float(n_alive)])
        block = np.empty((n_alive, len(ROBOT_COLUMNS)))
        block[:, 0] = t
        block[:, 1] = ids
        block[:, 2:4] = gt[ids]
        block[:, 4:6] = self.p_robot[ids]
        block[:, 6] = conv[ids]
        self._rows.append(block)

    # --- outputs --------------------------------------------------------------------

    def timeseries(self) -> dict[str, np.ndarray]:
        a = np.array(self._ts, dtype=np.float64).reshape(-1, len(TIMESERIES_COLUMNS))
        return {name: a[:, j].copy() for j, name in enumerate(TIMESERIES_COLUMNS)}

    def robot_rows(self) -> dict[str, np.ndarray]:
        a = np.concatenate(self._rows) if self._rows else np.zeros((0, len(ROBOT_COLUMNS)))
        out = {name: a[:, j].copy() for j, name in enumerate(ROBOT_COLUMNS)}
        out["id"] = out["id"].astype(np.int64)
        out["converged"] = out["converged"].astype(np.int64)
        return out

    def summary(self, elapsed: float, radio: Radio, gt: np.ndarray, alive: np.ndarray,
                carriers: np.ndarray) -> dict[str, Any]:
        p, n = self.p, self.n
        per = 1.0 / (n * elapsed) if elapsed > 0 else 0.0
        tot = radio.totals()
        deliv = tot["delivered_bytes"].sum(axis=0)
        sent = tot["sent_bytes"].sum(axis=0)
        flops, damp = self._ops()
        s_now, cov_now = self.s_error_now(gt, alive, carriers)
        s_vals = [s for _, s, _ in self.s_error_samples if math.isfinite(s)]
        # Charged to the requester: its requests sent plus the responses delivered to it.
        charged = (tot["sent_bytes"][:, [0, 2]].sum(axis=1) + tot["delivered_bytes"][:, [1, 3]].sum(axis=1))
        return {
            "t_conv_s": self.t_conv,
            "t_settle_s": self.t_settle,
            "r_error_m": _f(self.r_error[-1]) if self.r_error else None,
            "r_error_min_m": _f(min(self.r_error)) if self.r_error else None,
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
            "flops_per_s_per_robot": float(flops * per),
            "damping_ops_per_s_per_robot": float(damp * per),
            "proxy_after_conv_fraction": proxy_after_conv_fraction(
                (tel.t_met_half if tel is not None else None for tel in self.telemetry), p.beta, self.t_conv),
            "protocol_errors": sum(tel.protocol_errors for tel in self.telemetry if tel is not None),
            "s_error_m": _f(s_now) if self.n_carriers else None,
            "s_error_mean_m": float(np.mean(s_vals)) if s_vals else None,
            "s_coverage": float(cov_now) if self.n_carriers else None,
        }


def _f(x: float) -> float | None:
    """JSON-able float: None for NaN and infinities."""
    x = float(x)
    return x if math.isfinite(x) else None
