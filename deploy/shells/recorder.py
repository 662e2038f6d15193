"""Recorder: the Rerun view of a run, live and as a .rrd recording. An optional adapter.

Rules:
1. Optional, like pymunk's *_util renderers: world/core.py never imports this module, and
   world/__init__.py does not re-export it. Only deploy/ (the CLI shells) and tests do. It
   and its parts (recorder_scene.py, recorder_draw.py) import rerun, numpy and world/ +
   protocol/ only.
2. One entry point per tick: `log_tick(world, commands)`, called with the world still at tick
   k and the robots' tick-k commands (deploy/runners/inprocess.py's on_tick hook, or the world loop of
   `dsa run`). It never changes the world or the commands.
3. Simulated time only: every row carries the timelines "sim_time" (duration, tick * dt) and
   "tick" (sequence). No wall clock is logged; the wall clock only decides when buffered rows
   are handed to Rerun (rule 4).
4. Cheap: one batched archetype per layer per logged frame (one Points2D for all robots,
   instance i = robot i), frames every `rate_hz` of simulated time (default 10 Hz). A frame
   is only captured at its tick (plain lists); the buffered frames are drawn, vectorised, and
   sent with `send_columns` when flushed (every `flush_s` of wall time, so a live view lags
   by at most that). Per tick only the radio traffic is tallied.
   bench/recorder_overhead.py measures the cost (budget: 20%). Large swarms: the per-robot
   plots are decimated (PER_ROBOT_SCALARS_PER_FRAME); everything else stays one batched
   archetype per layer, so a frame of 1000 robots costs what a frame of 10 does, times the
   array sizes.
5. World coordinates [m], y up. Rerun's 2D views draw y downward, so the entity `world`
   carries a static Transform3D that mirrors y for the view; the logged numbers stay the
   physics' coordinates (read a recording back and you get world x, y).

Entity paths, and what each shows: deploy/shells/recorder_scene.py. The drawing of the
buffered frames: deploy/shells/recorder_draw.py.

Observation factors, honestly: the world cannot see inside the firmware, so it reconstructs
them from the firmware's rule (docs/design.md section 3): at a timestep-boundary tick (ts =
floor(t / t_node) changes) every live robot makes one factor per robot it senses then, and
a robot senses exactly the pairs in ground_truth()["links"]. The recorder draws those pairs at
that tick (one line per pair; usually both ends make a factor) and plots their count. t_node
is a firmware setting, so it is a constructor argument here. plots/factors is what the
firmware itself reports (Telemetry.n_factors).

Radio traffic is tallied every tick from Command.tx (requests, and which pairs talked) and
from the tick's TickFrame.rx (responses and delivered bytes, counted on arrival), so byte
figures agree with the world's metrics up to one tick.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

import numpy as np
import rerun as rr

from dsa.protocol import paper
from dsa.protocol.frames import Command, Telemetry
from dsa.protocol.wire import HEADER_SIZE, MessageType
from dsa.shells.recorder_draw import Frame, ShapeOutline, draw_frames, draw_observations, log_graph, segments
from dsa.shells.recorder_scene import APPLICATION_ID, STATES, TYPES, default_blueprint, log_static, new_recording
from dsa.world.neighbours import Links
from dsa.world.radio import DROP_CAUSES, MALFORMED
from dsa.world.world_params import WorldParams

DEFAULT_RATE_HZ = 10.0
"""Logged frames per simulated second."""

PER_ROBOT_SCALARS_PER_FRAME = 100
"""Budget of the per-robot plots (plots/*_per_robot): about this many scalars per plot per
logged frame. A swarm above it gets those plots on every k-th frame only, k = ceil(n /
budget) (1000 robots: one in ten, 1 Hz at the default rate): the viewer stays responsive with
a thousand series, and the swarm-level plots and the arena keep the full rate."""

_STATE_ID = {name: k for k, (name, _) in enumerate(STATES)}
_UNKNOWN, _DEAD, _OTHER = _STATE_ID["unknown"], _STATE_ID["dead"], _STATE_ID["other"]

_REQUESTS = frozenset(k for k, name in enumerate(TYPES) if name.endswith("_request"))
_RESPONSES = frozenset(k for k, name in enumerate(TYPES) if name.endswith("_response"))
_TS_EPS = 1e-9  # the firmware's floor(t / t_node + eps)
_NO_SEGMENTS = np.zeros((0, 2, 2))
LINK_MIN_ATTEMPTS = 10
"""A link's loss fraction is plotted once it has carried this many packets."""
_KIND = [MALFORMED] * 256
"""Accounting column by a payload's first byte, as world.radio.type_index, as a table (hot path)."""
for _m in MessageType:
    _KIND[_m.value] = _m.value - 1


class Recorder:
    """Logs one run to a RecordingStream whose sinks the caller has set (deploy/runners/viewer.py).

    `log_tick(world, commands)` every tick; `close()` at the end. Frames are captured every
    `every`-th tick (rate_hz of simulated time) and drawn, vectorised over frames, when the
    buffer is flushed: after flush_s of wall time, after max_rows frames, and at close().
    """

    def __init__(self, recording: rr.RecordingStream, params: WorldParams, *,
                 t_node: float = paper.T_NODE, rate_hz: float = DEFAULT_RATE_HZ, flush_s: float = 0.2,
                 max_rows: int = 600) -> None:
        if not (rate_hz > 0 and math.isfinite(rate_hz)):
            raise ValueError(f"rate_hz must be a positive number, not {rate_hz!r}")
        self.rec = recording
        self.params = params
        self._shape = ShapeOutline(params) if params.shapes else None
        self.t_node = float(t_node)
        self.dt = params.dt
        self.every = max(1, round(params.physics_hz / rate_hz))
        """A frame is logged on the ticks that are multiples of this."""
        self.per_robot_every = max(1, -(-params.n_robots // PER_ROBOT_SCALARS_PER_FRAME))
        """The per-robot plots get every this-many-th frame (PER_ROBOT_SCALARS_PER_FRAME)."""
        self.flush_s = flush_s
        self.max_rows = max_rows
        self.on_close: list[Callable[[], None]] = []
        """Callables run by close() after the last flush, before the sinks close (keep serving)."""
        self.after_close: list[Callable[[], None]] = []
        """Callables run by close() after the sinks closed, also for an aborted run (stop servers)."""
        n = params.n_robots
        self.n = n
        self._tel: list[Telemetry | None] = [None] * n
        self._charged = [[0] * len(TYPES) for _ in range(n)]
        self._delivered = [0] * len(TYPES)
        self._pairs: set[tuple[int, int]] = set()
        self._ts: int | None = None
        self._started = False
        self._closed = False
        self._last_flush = time.perf_counter()
        self._frames: list[Frame] = []
        self._obs: list[tuple[int, np.ndarray, int | None]] = []  # (tick, segments, factors made)
        self._obs_shown: int | None = None  # tick of the observation lines on screen
        self._lost_prev: np.ndarray | None = None  # per-link channel losses at the previous frame
        self.frames_logged = 0

    @property
    def recording_id(self) -> str:
        return str(self.rec.get_recording_id())

    # --- per tick ----------------------------------------------------------------------

    def log_tick(self, world: Any, commands: Mapping[int, Command]) -> None:
        """Tally tick k's traffic; capture a frame every `every`-th tick and at boundaries."""
        if self._closed:
            return
        if not self._started:
            log_static(self.rec, self.params)
            self._started = True
        tick = world.tick
        tels, charged, pairs, n = self._tel, self._charged, self._pairs, self.n
        kind = _KIND
        for rid, c in commands.items():
            tel = c.telemetry
            if tel is not None:
                tels[rid] = tel
            if c.tx:
                row = charged[rid]
                for pkt in c.tx:
                    payload = pkt.payload
                    k = kind[payload[0]] if len(payload) >= HEADER_SIZE else MALFORMED
                    if k in _REQUESTS:
                        row[k] += len(payload)
                    dst = pkt.dst
                    if dst != rid and type(dst) is int and 0 <= dst < n:
                        pairs.add((rid, dst) if rid < dst else (dst, rid))
        delivered = self._delivered
        for f in world.frames():
            if f.rx:
                row = charged[f.robot_id]
                for pkt in f.rx:
                    payload = pkt.payload
                    k = kind[payload[0]] if len(payload) >= HEADER_SIZE else MALFORMED
                    if k != MALFORMED:
                        delivered[k] += len(payload)
                        if k in _RESPONSES:
                            row[k] += len(payload)
        gt = None
        ts = math.floor(tick * self.dt / self.t_node + _TS_EPS)
        if ts != self._ts:
            first = self._ts is None
            self._ts = ts
            # the firmware's rule: a robot's first variable makes factors only on a boundary tick
            if not first or tick * self.dt - ts * self.t_node < self.dt - _TS_EPS:
                gt = world.ground_truth()
                self._capture_observations(tick, gt)
        if tick % self.every == 0:
            self._capture_frame(tick, gt if gt is not None else world.ground_truth(), world.radio_state())
        if len(self._frames) >= self.max_rows or time.perf_counter() - self._last_flush >= self.flush_s:
            self.flush()

    def _capture_observations(self, tick: int, gt: Mapping[str, Any]) -> None:
        link, alive, pos = gt["links"], gt["alive"], gt["positions"]
        pa = sighting_pairs(link, alive)
        made = int(np.count_nonzero(alive[link.obs]))  # one factor per (live observer, sensed robot)
        self._obs.append((tick, segments(pos[pa[:, 0]], pos[pa[:, 1]]), made))
        self._obs_shown = tick

    def _capture_frame(self, tick: int, gt: Mapping[str, Any], radio: Mapping[str, Any] | None = None) -> None:
        if self._obs_shown is not None and self._obs_shown != tick:
            self._obs.append((tick, _NO_SEGMENTS, None))  # observation lines show for one frame
            self._obs_shown = None
        alive = gt["alive"]
        alive_l = alive.tolist()
        pr: list[tuple[float, float]] = []
        cls: list[int] = []
        flops: list[int] = []
        damp: list[int] = []
        nf = nv = n_conv = 0
        nan = (math.nan, math.nan)
        for rid, tel in enumerate(self._tel):
            if tel is None:
                pr.append(nan)
                cls.append(_UNKNOWN if alive_l[rid] else _DEAD)
                flops.append(0)
                damp.append(0)
                continue
            pr.append(tel.p_robot)
            flops.append(tel.flops)
            damp.append(tel.damping_ops)
            if alive_l[rid]:
                cls.append(_STATE_ID.get(tel.state, _OTHER))
                nf += tel.n_factors
                nv += tel.n_variables
                n_conv += tel.converged
            else:
                cls.append(_DEAD)
        fr = Frame()
        fr.tick = tick
        fr.pos = gt["positions"]
        fr.alive = alive
        fr.p_robot = pr
        fr.cls = cls
        fr.flops = flops
        fr.damp = damp
        fr.nf, fr.nv, fr.n_conv = nf, nv, n_conv
        if (tick // self.every) % self.per_robot_every == 0:
            fr.charged = [sum(row) for row in self._charged]
        fr.delivered = list(self._delivered)
        fr.pairs = sorted(self._pairs)
        self._pairs.clear()
        self._capture_radio(fr, radio)
        susp = [0.0] * self.n
        for rid, tel in enumerate(self._tel):
            if tel is not None and tel.suspicion and alive_l[rid]:
                for peer, score in tel.suspicion:
                    if 0 <= peer < self.n and score > susp[peer]:
                        susp[peer] = score
        fr.suspicion = susp
        if self.params.n_carriers:
            fr.carriers = gt["carriers"]
            c_est: list[tuple[float, float]] = []
            c_id: list[int] = []
            pos = fr.pos
            for rid, tel in enumerate(self._tel):
                if tel is None or not tel.carriers or not alive_l[rid]:
                    continue
                ox, oy = pos[rid, 0] - tel.p_robot[0], pos[rid, 1] - tel.p_robot[1]
                for est in tel.carriers:
                    c_est.append((est.mean[0] + ox, est.mean[1] + oy))
                    c_id.append(est.id)
            fr.c_est, fr.c_id = c_est, c_id
        self._frames.append(fr)
        self.frames_logged += 1

    def _capture_radio(self, fr: Frame, radio: Mapping[str, Any] | None) -> None:
        """Dropped packets by cause, and the links that lost packets since the previous frame."""
        fr.dropped = list(radio["dropped_packets_by_cause"]) if radio else [0] * len(DROP_CAUSES)
        fr.sent = int(radio["packets_sent"]) if radio else 0
        fr.lost_pairs, fr.link_loss = [], (math.nan, math.nan)
        lost = radio.get("link_lost") if radio else None
        if lost is None:
            return
        assert radio is not None  # lost came from it
        both = lost + lost.T
        if self._lost_prev is not None:
            i, j = np.nonzero(np.triu(both - self._lost_prev) > 0)
            fr.lost_pairs = list(zip(i.tolist(), j.tolist()))
        self._lost_prev = both
        att = radio["link_attempts"]
        att = att + att.T
        ok = np.triu(att >= LINK_MIN_ATTEMPTS)
        if ok.any():
            frac = both[ok] / att[ok]
            fr.link_loss = (float(frac.mean()), float(frac.max()))

    # --- factor graphs (optional) ------------------------------------------------------

    def log_graphs(self, tick: int, graphs: Iterable[Mapping[str, Any]]) -> None:
        """Log robots' local factor graphs (Firmware.export_graph()) at this tick; see log_graph."""
        for g in graphs:
            log_graph(self.rec, g, tick, self.dt)

    # --- lifecycle ---------------------------------------------------------------------

    def flush(self) -> None:
        """Draw every captured frame and hand it to Rerun (does not wait for the sinks)."""
        if self._frames:
            frames, self._frames = self._frames, []
            draw_frames(self.rec, self.params, frames, self.every, self.per_robot_every, self._shape)
        if self._obs:
            obs, self._obs = self._obs, []
            draw_observations(self.rec, self.dt, obs)
        self._last_flush = time.perf_counter()

    def close(self, run_callbacks: bool = True) -> None:
        """Flush and wait for the sinks, run the on_close callbacks (unless run_callbacks is
        False: an aborted run), then close every sink (the .rrd gets its footer; servers
        stop) and run the after_close callbacks. Idempotent."""
        if self._closed:
            return
        if self._started:
            self.flush()
        self._closed = True
        self.rec.flush(timeout_sec=60.0)
        try:
            for fn in self.on_close if run_callbacks else ():
                fn()
        finally:
            self.on_close = []
            try:
                self.rec.disconnect()
            finally:
                after, self.after_close = self.after_close, []
                for fn in after:
                    fn()


def sighting_pairs(link: Links, alive: np.ndarray) -> np.ndarray:
    """Unordered pairs (i < j) where a live robot senses the other, as (m, 2) int array, sorted.

    From the tick's sparse links (world/neighbours.py): O(pairs), never O(n^2)."""
    made = alive[link.obs]
    lo = np.minimum(link.obs[made], link.tgt[made])
    hi = np.maximum(link.obs[made], link.tgt[made])
    key = np.unique(lo.astype(np.int64) * link.n + hi)
    return np.stack([key // link.n, key % link.n], axis=1).astype(np.intp)


__all__: Sequence[str] = ("APPLICATION_ID", "DEFAULT_RATE_HZ", "PER_ROBOT_SCALARS_PER_FRAME", "STATES",
                           "Recorder", "default_blueprint",
                          "log_graph", "new_recording", "sighting_pairs")
