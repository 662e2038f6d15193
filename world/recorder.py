"""Recorder: the Rerun view of a run, live and as a .rrd recording. An optional adapter.

Rules:
1. Optional, like pymunk's *_util renderers: world/core.py never imports this module, and
   world/__init__.py does not re-export it. Only deploy/ (the CLI shells) and tests do. It
   imports rerun, numpy and world/ + protocol/ only.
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

Entity paths (all under one recording; instance order = robot id where it says "per robot"):

    world                       Transform3D (static): y mirrored for the 2D view
    world/arena/walls           LineStrips2D (static): inner faces of the four walls
    world/robots                AnnotationContext (static): behaviour state -> colour, label
    world/robots/truth          Points2D: ground truth, one per robot, class id = state
    world/robots/estimate       Points2D: each reporting live robot's estimate in world
                                coordinates, est_i = p_robot_i + mean_j(GT_j - p_robot_j)
    world/robots/error          LineStrips2D: estimate -> ground truth, per reporting robot
    world/frame/origin          Arrows2D: the swarm frame's mean origin mean_j(GT_j - p_robot_j)
                                with its x and y axes (0.5 m)
    world/links                 LineStrips2D: robot pairs with at least one packet in
                                Command.tx since the previous frame (sender -> dst, unordered)
    world/links/lost            LineStrips2D (red): pairs whose channel lost a packet since the
                                previous frame (a radio model other than the perfect one)
    world/robots/adversaries    Points2D: a red ring around each adversary (WorldParams.adversaries),
                                labelled with its kind
    world/observations          LineStrips2D: observation factors made at a timestep boundary
                                (see below), drawn at that boundary tick and cleared at the
                                next frame (they flash as they are made)
    world/carriers              AnnotationContext (static): carrier id -> colour
    world/carriers/truth        Boxes2D: carriers at ground truth (when there are carriers)
    world/carriers/estimate     Points2D: every robot's carrier estimates, each mapped through
                                the robot's own frame: GT_robot + estimate - p_robot
    plots/r_error               Scalars [r_error, threshold] [m]
    plots/converged_fraction    Scalars: live robots whose proxy says converged, 0..1
    plots/bandwidth             Scalars by message type [B/s/robot]: delivered bytes since the
                                start / n_robots / elapsed (as timeseries.csv)
    plots/bandwidth_per_robot   Scalars, one per robot [B/s]: requests sent plus responses
                                received, since the start (the paper's charging)
    plots/computation           Scalars [flops/s/robot, damping ops/s/robot], from telemetry
    plots/computation_per_robot Scalars, one per robot [flops/s], from telemetry
    plots/factors               Scalars [mean factors, mean variables per robot], telemetry
    plots/observations          Scalars: observation factors made at each boundary
    plots/s_error               Scalars [s_error, coverage] (only with carriers)
    plots/radio                 Scalars: dropped packets / packets sent so far, by cause (range,
                                dead, budget, loss, burst, edge: world/radio.py)
    plots/link_loss             Scalars [mean, max] channel loss fraction over the links with at
                                least LINK_MIN_ATTEMPTS packets so far (radio models only)
    plots/suspicion             Scalars, one per robot: the highest suspicion score any live robot
                                gives it (Telemetry.suspicion; 1 = named), and the alarm level

Observation factors, honestly: the world cannot see inside the firmware, so it reconstructs
them from the firmware's rule (DESIGN.md section 3): at a timestep-boundary tick (ts =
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
import uuid
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from protocol import paper
from protocol.frames import Command, Telemetry
from protocol.wire import HEADER_SIZE, MessageType
from world.neighbours import Links
from world.params import WorldParams
from world.radio import DROP_CAUSES, MALFORMED, TYPE_NAMES

APPLICATION_ID = "dsa_swarm"
"""Rerun application id of every recording of this project (one blueprint for all)."""

DEFAULT_RATE_HZ = 10.0
"""Logged frames per simulated second."""

PER_ROBOT_SCALARS_PER_FRAME = 100
"""Budget of the per-robot plots (plots/*_per_robot): about this many scalars per plot per
logged frame. A swarm above it gets those plots on every k-th frame only, k = ceil(n /
budget) (1000 robots: one in ten, 1 Hz at the default rate): the viewer stays responsive with
a thousand series, and the swarm-level plots and the arena keep the full rate."""

STATES: tuple[tuple[str, tuple[int, int, int]], ...] = (
    ("unknown", (150, 150, 150)),   # no telemetry yet
    ("walk", (235, 130, 30)),
    ("converged", (30, 170, 80)),
    ("in_shape", (40, 110, 225)),
    ("seek", (160, 70, 200)),
    ("search", (215, 50, 110)),
    ("dead", (70, 70, 70)),
    ("other", (190, 170, 40)),
)
"""Class ids of world/robots: index = class id; Telemetry.state strings map by name."""
_STATE_ID = {name: k for k, (name, _) in enumerate(STATES)}
_UNKNOWN, _DEAD, _OTHER = _STATE_ID["unknown"], _STATE_ID["dead"], _STATE_ID["other"]

_CARRIER_COLOURS = ((230, 25, 75), (60, 180, 75), (0, 130, 200), (245, 130, 48), (145, 30, 180),
                    (70, 200, 200), (240, 50, 230), (150, 160, 40), (0, 128, 128), (170, 110, 40))

_TYPES = TYPE_NAMES[:MALFORMED]
_REQUESTS = frozenset(k for k, name in enumerate(_TYPES) if name.endswith("_request"))
_RESPONSES = frozenset(k for k, name in enumerate(_TYPES) if name.endswith("_response"))
_TS_EPS = 1e-9  # the firmware's floor(t / t_node + eps)
_NO_SEGMENTS = np.zeros((0, 2, 2))
LINK_MIN_ATTEMPTS = 10
"""A link's loss fraction is plotted once it has carried this many packets."""
_KIND = [MALFORMED] * 256
"""Accounting column by a payload's first byte, as world.radio.type_index, as a table (hot path)."""
for _m in MessageType:
    _KIND[_m.value] = _m.value - 1


def default_blueprint(params: WorldParams | None = None, *, graphs: bool = False) -> rrb.Blueprint:
    """The arena's 2D view beside the plots (whole run on the x axis); s_error with carriers."""
    half = 0.5 * (params.arena if params is not None else paper.DEFAULT_ARENA) + 0.3
    carriers = params is not None and params.n_carriers > 0
    whole = rrb.TimeAxis(view_range=rrb.TimeRange(start=rrb.TimeRangeBoundary.infinite(),
                                                  end=rrb.TimeRangeBoundary.infinite()))

    def plot(name: str, origin: str, legend: bool = True) -> rrb.TimeSeriesView:
        return rrb.TimeSeriesView(name=name, origin=origin, axis_x=whole,
                                  plot_legend=rrb.PlotLegend("RightTop", visible=legend))

    n = params.n_robots if params is not None else 0
    # the graphs are shown in their own view: keep them out of the arena (no mid-path wildcards;
    # without graphs there is nothing to exclude, and a thousand robots need no thousand rules)
    contents = ["+ world/**", *(f"- world/robots/{i}/graph/**" for i in range(n) if graphs)]
    arena = rrb.Spatial2DView(name="arena (world frame, y up)", origin="/", contents=contents,
                              visual_bounds=rrb.VisualBounds2D(x_range=[-half, half], y_range=[-half, half]))
    plots: list[Any] = [
        plot("r_error [m]", "plots/r_error"),
        plot("converged fraction", "plots/converged_fraction"),
        rrb.Tabs(plot("bandwidth by type [B/s/robot]", "plots/bandwidth"),
                 plot("bandwidth per robot [B/s]", "plots/bandwidth_per_robot", legend=False)),
        rrb.Tabs(plot("computation [ops/s/robot]", "plots/computation"),
                 plot("computation per robot [flops/s]", "plots/computation_per_robot", legend=False),
                 plot("factors per robot", "plots/factors"),
                 plot("observations made", "plots/observations")),
    ]
    if carriers:
        plots.append(plot("s_error [m]", "plots/s_error"))
    plots.append(rrb.Tabs(plot("radio: dropped / sent", "plots/radio"),
                          plot("per-link loss", "plots/link_loss"),
                          plot("suspicion (1 = named)", "plots/suspicion", legend=False)))
    left: Any = arena
    if graphs:
        left = rrb.Vertical(arena, rrb.GraphView(name="local factor graphs (swarm frames)", origin="world/robots"),
                            row_shares=[3, 1])
    return rrb.Blueprint(
        rrb.Horizontal(left, rrb.Vertical(*plots), column_shares=[3, 2]),
        rrb.TimePanel(timeline="sim_time", state="collapsed"),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
    )


def new_recording(recording_id: str | None = None, application_id: str = APPLICATION_ID) -> rr.RecordingStream:
    """A RecordingStream of this project. Processes sharing application_id and recording_id
    write one recording (e.g. the world and every agent of a `dsa run`)."""
    return rr.RecordingStream(application_id, recording_id=recording_id or str(uuid.uuid4()),
                              make_default=False, make_thread_default=False)


def _send(rec: rr.RecordingStream, path: str, ticks: Sequence[int], dt: float, columns: Any,
          lengths: Sequence[int] | np.ndarray) -> None:
    t = np.asarray(ticks, dtype=np.int64)
    rec.send_columns(path, indexes=[rr.TimeColumn("tick", sequence=t), rr.TimeColumn("sim_time", duration=t * dt)],
                     columns=columns.partition(np.asarray(lengths, dtype=np.int64)))


def _strips(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Line segments a[i] -> b[i] as (m, 2, 2)."""
    return np.stack([a, b], axis=1).reshape(-1, 2, 2)


class _Frame:
    """What one logged frame needs, captured cheaply at its tick; drawn at flush time."""

    __slots__ = ("alive", "c_est", "c_id", "carriers", "charged", "cls", "damp", "delivered", "dropped",
                 "flops", "link_loss", "lost_pairs", "n_conv", "nf", "nv", "p_robot", "pairs", "pos", "sent",
                 "suspicion", "tick")

    tick: int
    pos: np.ndarray
    """(n, 2) true positions [m]."""
    alive: np.ndarray
    """(n,) bool."""
    p_robot: list[tuple[float, float]]
    """Each robot's own position estimate [m; its swarm frame], NaN without telemetry."""
    cls: list[int]
    flops: list[int]
    damp: list[int]
    nf: int
    nv: int
    n_conv: int
    charged: list[int]
    """Bytes charged per robot; set only on the frames the per-robot plots draw."""
    delivered: list[int]
    pairs: list[tuple[int, int]]
    suspicion: list[float]
    carriers: np.ndarray
    """(n_carriers, 2) true carrier positions [m]; set only with carriers (so c_est, c_id)."""
    c_est: list[tuple[float, float]]
    c_id: list[int]
    dropped: list[int]
    sent: int
    lost_pairs: list[tuple[int, int]]
    link_loss: tuple[float, float]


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
        self._charged = [[0] * len(_TYPES) for _ in range(n)]
        self._delivered = [0] * len(_TYPES)
        self._pairs: set[tuple[int, int]] = set()
        self._ts: int | None = None
        self._started = False
        self._closed = False
        self._last_flush = time.perf_counter()
        self._frames: list[_Frame] = []
        self._obs: list[tuple[int, np.ndarray, int | None]] = []  # (tick, segments, factors made)
        self._obs_shown: int | None = None  # tick of the observation lines on screen
        self._lost_prev: np.ndarray | None = None  # per-link channel losses at the previous frame
        self.frames_logged = 0

    @property
    def recording_id(self) -> str:
        return str(self.rec.get_recording_id())

    # --- static scene ---------------------------------------------------------------------

    def _log_static(self) -> None:
        rec, p, n = self.rec, self.params, self.n
        h = 0.5 * p.arena
        rec.log("world", rr.Transform3D(scale=[1.0, -1.0, 1.0]), static=True)
        rec.log("world/arena/walls", rr.LineStrips2D([[[-h, -h], [h, -h], [h, h], [-h, h], [-h, -h]]],
                                                     radii=0.02, colors=[(120, 120, 120)], draw_order=0.0), static=True)
        rec.log("world/robots", rr.AnnotationContext(
            [rr.ClassDescription(info=rr.AnnotationInfo(k, name, color)) for k, (name, color) in enumerate(STATES)]),
            static=True)
        rec.log("world/robots/truth", rr.Points2D.from_fields(
            radii=[0.5 * p.robot_diameter] * n, show_labels=n <= 12, draw_order=20.0), static=True)
        rec.log("world/robots/estimate", rr.Points2D.from_fields(radii=0.035, show_labels=False, draw_order=40.0),
                static=True)
        rec.log("world/robots/error", rr.LineStrips2D.from_fields(radii=0.008, colors=[(90, 90, 90)],
                                                                  draw_order=30.0), static=True)
        rec.log("world/frame/origin", rr.Arrows2D.from_fields(
            radii=0.02, colors=[(200, 30, 200), (200, 30, 200)], labels=["swarm x", "swarm y"], draw_order=50.0),
            static=True)
        rec.log("world/links", rr.LineStrips2D.from_fields(radii=0.012, colors=[(0, 160, 210, 200)],
                                                           draw_order=10.0), static=True)
        rec.log("world/observations", rr.LineStrips2D.from_fields(radii=0.02, colors=[(255, 180, 0, 220)],
                                                                  draw_order=11.0), static=True)
        m = p.n_carriers
        if m:
            colour = [_CARRIER_COLOURS[c % len(_CARRIER_COLOURS)] for c in range(m)]
            rec.log("world/carriers", rr.AnnotationContext(
                [rr.ClassDescription(info=rr.AnnotationInfo(c, f"carrier {c}", colour[c])) for c in range(m)]),
                static=True)
            hs = 0.5 * p.carrier_size
            rec.log("world/carriers/truth", rr.Boxes2D.from_fields(
                half_sizes=[[hs, hs]] * m, class_ids=list(range(m)), radii=0.015, draw_order=5.0), static=True)
            rec.log("world/carriers/estimate", rr.Points2D.from_fields(radii=0.03, show_labels=False, draw_order=45.0),
                    static=True)
            rec.log("plots/s_error", rr.SeriesLines(names=["s_error [m]", "coverage"]), static=True)
        rec.log("plots/r_error", rr.SeriesLines(names=["r_error", "threshold 2 sigma"],
                                                colors=[(40, 110, 225), (150, 150, 150)]), static=True)
        rec.log("plots/converged_fraction", rr.SeriesLines(names=["converged fraction"]), static=True)
        rec.log("plots/bandwidth", rr.SeriesLines(names=list(_TYPES)), static=True)
        robots = [f"robot {i}" for i in range(n)]
        rec.log("plots/bandwidth_per_robot", rr.SeriesLines(names=robots), static=True)
        rec.log("plots/computation", rr.SeriesLines(names=["flops (paper)", "damping ops"]), static=True)
        rec.log("plots/computation_per_robot", rr.SeriesLines(names=robots), static=True)
        rec.log("plots/factors", rr.SeriesLines(names=["factors", "variables"]), static=True)
        rec.log("plots/observations", rr.SeriesLines(names=["observation factors made"]), static=True)
        rec.log("world/links/lost", rr.LineStrips2D.from_fields(radii=0.02, colors=[(230, 30, 30, 230)],
                                                                draw_order=12.0), static=True)
        rec.log("plots/radio", rr.SeriesLines(names=[f"dropped: {c}" for c in DROP_CAUSES]), static=True)
        rec.log("plots/link_loss", rr.SeriesLines(names=["mean link loss", "worst link loss"]), static=True)
        rec.log("plots/suspicion", rr.SeriesLines(names=[*robots, "alarm level"]), static=True)
        if p.adversaries:
            rec.log("world/robots/adversaries", rr.Points2D.from_fields(
                radii=0.5 * p.robot_diameter + 0.04, colors=[(230, 30, 30)], labels=[k for _, k in p.adversaries],
                show_labels=True, draw_order=19.0), static=True)

    # --- per tick ----------------------------------------------------------------------

    def log_tick(self, world: Any, commands: Mapping[int, Command]) -> None:
        """Tally tick k's traffic; capture a frame every `every`-th tick and at boundaries."""
        if self._closed:
            return
        if not self._started:
            self._log_static()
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
        self._obs.append((tick, _strips(pos[pa[:, 0]], pos[pa[:, 1]]), made))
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
        fr = _Frame()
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

    def _capture_radio(self, fr: _Frame, radio: Mapping[str, Any] | None) -> None:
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

    # --- drawing (vectorised over the buffered frames) ------------------------------------

    def _draw_frames(self, frames: list[_Frame]) -> None:
        rec, dt, n, p = self.rec, self.dt, self.n, self.params
        F = len(frames)
        ticks = [f.tick for f in frames]
        P = np.array([f.pos for f in frames]).reshape(F, n, 2)
        A = np.array([f.alive for f in frames]).reshape(F, n)
        PR = np.array([f.p_robot for f in frames], dtype=np.float64).reshape(F, n, 2)
        CLS = np.array([f.cls for f in frames], dtype=np.uint16).reshape(F, n)
        _send(rec, "world/robots/truth", ticks, dt,
              rr.Points2D.columns(positions=P.reshape(-1, 2), class_ids=CLS.reshape(-1)), [n] * F)

        # estimates in world coordinates through the swarm's mean origin (live, reporting robots)
        use = A & np.isfinite(PR).all(axis=2)
        cnt = use.sum(axis=1)
        safe = np.maximum(cnt, 1)[:, None]
        OR = np.where(use[..., None], P - np.nan_to_num(PR), 0.0)  # each robot's frame origin
        origin = OR.sum(axis=1) / safe
        D = np.where(use[..., None], OR - origin[:, None, :], 0.0)
        r_error = np.sqrt((D * D).sum(axis=2)).sum(axis=1) / safe[:, 0]
        EST = PR + origin[:, None, :]
        est, truth = EST[use], P[use]
        _send(rec, "world/robots/estimate", ticks, dt,
              rr.Points2D.columns(positions=est, class_ids=CLS[use]), cnt)
        _send(rec, "world/robots/error", ticks, dt, rr.LineStrips2D.columns(strips=_strips(est, truth)), cnt)
        has = cnt > 0
        axes = np.tile(np.array([[0.5, 0.0], [0.0, 0.5]]), (int(has.sum()), 1))
        _send(rec, "world/frame/origin", ticks, dt,
              rr.Arrows2D.columns(origins=np.repeat(origin[has], 2, axis=0), vectors=axes), 2 * has)

        # radio links used since the previous frame
        fi = np.repeat(np.arange(F), [len(f.pairs) for f in frames])
        pairs = np.array([pr for f in frames for pr in f.pairs], dtype=np.intp).reshape(-1, 2)
        _send(rec, "world/links", ticks, dt,
              rr.LineStrips2D.columns(strips=_strips(P[fi, pairs[:, 0]], P[fi, pairs[:, 1]])),
              [len(f.pairs) for f in frames])

        # the radio: lost links, drops by cause, per-link loss; adversaries; suspicion
        lens = [len(f.lost_pairs) for f in frames]
        fi = np.repeat(np.arange(F), lens)
        lp = np.array([q for f in frames for q in f.lost_pairs], dtype=np.intp).reshape(-1, 2)
        lost = rr.LineStrips2D.columns(strips=_strips(P[fi, lp[:, 0]], P[fi, lp[:, 1]]))
        _send(rec, "world/links/lost", ticks, dt, lost, lens)
        sent = np.maximum(np.array([f.sent for f in frames], dtype=np.float64), 1.0)
        drops = np.array([f.dropped for f in frames], dtype=np.float64).reshape(F, -1) / sent[:, None]
        _send(rec, "plots/radio", ticks, dt, rr.Scalars.columns(scalars=drops.reshape(-1)), [drops.shape[1]] * F)
        ll = np.array([f.link_loss for f in frames], dtype=np.float64).reshape(F, 2)
        has_ll = np.isfinite(ll[:, 0])
        if has_ll.any():
            _send(rec, "plots/link_loss", [t for t, h in zip(ticks, has_ll) if h], dt,
                  rr.Scalars.columns(scalars=ll[has_ll].reshape(-1)), [2] * int(has_ll.sum()))
        if p.adversaries:
            ids = [i for i, _ in p.adversaries]
            _send(rec, "world/robots/adversaries", ticks, dt,
                  rr.Points2D.columns(positions=P[:, ids].reshape(-1, 2)), [len(ids)] * F)
        S = np.array([f.suspicion for f in frames], dtype=np.float64).reshape(F, n)
        if S.any():
            S = np.concatenate([S, np.ones((F, 1))], axis=1)
            _send(rec, "plots/suspicion", ticks, dt, rr.Scalars.columns(scalars=S.reshape(-1)), [n + 1] * F)

        # time series
        n_alive = A.sum(axis=1)
        alive_safe = np.maximum(n_alive, 1)
        elapsed = (np.asarray(ticks, dtype=np.float64) + 1.0) * dt
        per = 1.0 / (n * elapsed)
        thr = np.full(F, p.conv_threshold_m)
        scalar = rr.Scalars.columns
        _send(rec, "plots/r_error", ticks, dt, scalar(scalars=np.stack([r_error, thr], axis=1).reshape(-1)), [2] * F)
        conv = np.array([f.n_conv for f in frames], dtype=np.float64) / alive_safe
        _send(rec, "plots/converged_fraction", ticks, dt, scalar(scalars=conv), [1] * F)
        bw = np.array([f.delivered for f in frames], dtype=np.float64) * per[:, None]
        _send(rec, "plots/bandwidth", ticks, dt, scalar(scalars=bw.reshape(-1)), [len(_TYPES)] * F)
        fl = np.array([f.flops for f in frames], dtype=np.float64).reshape(F, n)
        dm = np.array([f.damp for f in frames], dtype=np.float64).reshape(F, n)
        comp = np.stack([fl.sum(axis=1) * per, dm.sum(axis=1) * per], axis=1)
        _send(rec, "plots/computation", ticks, dt, scalar(scalars=comp.reshape(-1)), [2] * F)
        # per-robot plots, decimated for large swarms (PER_ROBOT_SCALARS_PER_FRAME)
        pick = [i for i, t in enumerate(ticks) if (t // self.every) % self.per_robot_every == 0]
        if pick:
            pt = [ticks[i] for i in pick]
            bw_r = np.array([frames[i].charged for i in pick], dtype=np.float64) / elapsed[pick, None]
            _send(rec, "plots/bandwidth_per_robot", pt, dt, scalar(scalars=bw_r.reshape(-1)), [n] * len(pick))
            _send(rec, "plots/computation_per_robot", pt, dt,
                  scalar(scalars=(fl[pick] / elapsed[pick, None]).reshape(-1)), [n] * len(pick))
        fac = np.array([(f.nf, f.nv) for f in frames], dtype=np.float64) / alive_safe[:, None]
        _send(rec, "plots/factors", ticks, dt, scalar(scalars=fac.reshape(-1)), [2] * F)
        if p.n_carriers:
            self._draw_carriers(frames, ticks, P, use)

    def _draw_carriers(self, frames: list[_Frame], ticks: list[int], P: np.ndarray, use: np.ndarray) -> None:
        rec, dt = self.rec, self.dt
        C = np.array([f.carriers for f in frames], dtype=np.float64).reshape(len(frames), -1, 2)
        m = C.shape[1]
        _send(rec, "world/carriers/truth", ticks, dt, rr.Boxes2D.columns(centers=C.reshape(-1, 2)), [m] * len(frames))
        lens = [len(f.c_id) for f in frames]
        est = np.array([e for f in frames for e in f.c_est], dtype=np.float64).reshape(-1, 2)
        cid = np.array([c for f in frames for c in f.c_id], dtype=np.intp)
        _send(rec, "world/carriers/estimate", ticks, dt,
              rr.Points2D.columns(positions=est, class_ids=cid.astype(np.uint16)), lens)
        # s_error: mean |GT_c - (GT_robot + estimate - p_robot)| over the entries live robots hold
        fi = np.repeat(np.arange(len(frames)), lens)
        ok = (cid >= 0) & (cid < m)
        err = np.sqrt(((C[fi[ok], cid[ok]] - est[ok]) ** 2).sum(axis=1))
        total = np.bincount(fi[ok], weights=err, minlength=len(frames))
        count = np.bincount(fi[ok], minlength=len(frames))
        s_err = np.where(count > 0, total / np.maximum(count, 1), np.nan)
        cov = count / np.maximum(use.sum(axis=1) * m, 1)
        _send(rec, "plots/s_error", ticks, dt, rr.Scalars.columns(scalars=np.stack([s_err, cov], axis=1).reshape(-1)),
              [2] * len(frames))

    def _draw_observations(self, obs: list[tuple[int, np.ndarray, int | None]]) -> None:
        _send(self.rec, "world/observations", [o[0] for o in obs], self.dt,
              rr.LineStrips2D.columns(strips=np.concatenate([o[1] for o in obs]).reshape(-1, 2, 2)),
              [len(o[1]) for o in obs])
        made = [(tick, n_made) for tick, _, n_made in obs if n_made is not None]
        if made:
            _send(self.rec, "plots/observations", [tick for tick, _ in made], self.dt,
                  rr.Scalars.columns(scalars=np.array([float(n_made) for _, n_made in made])), [1] * len(made))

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
            self._draw_frames(frames)
        if self._obs:
            obs, self._obs = self._obs, []
            self._draw_observations(obs)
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


GRAPH_SCALE = 100.0
"""UI points per metre for the factor-graph view (GraphView positions are not scene metres)."""


def log_graph(rec: rr.RecordingStream, graph: Mapping[str, Any], tick: int, dt: float) -> None:
    """One robot's local factor graph (Firmware.export_graph()) under world/robots/<id>/graph.

    Nodes: own variables "x<ts>" placed at their belief mean (the robot's swarm frame, scaled
    by GRAPH_SCALE),
    remote variables "r<peer>.x<ts>" at own mean + z of the observation factor, and one
    "prior" node per anchor. Edges: odometry (x_a - x_b), observation (x - r<peer>.x), prior.
    Any process may call this (an agent process in `dsa run` opens its own stream with the
    world's application id and recording_id, so the graphs land in the same recording).
    """
    rid = int(graph["robot"])
    means: dict[int, tuple[float, float]] = {}
    ids: list[str] = []
    xy: list[tuple[float, float]] = []
    labels: list[str] = []
    for v in graph.get("variables", ()):
        m = v.get("mean")
        if m is None:
            continue
        means[v["ts"]] = (float(m[0]), float(m[1]))
        ids.append(f"x{v['ts']}")
        xy.append(means[v["ts"]])
        labels.append(f"x{v['ts']}")
    edges: list[tuple[str, str]] = []
    for f in graph.get("factors", ()):
        kind = f.get("type")
        if kind == "prior" and f["ts"] in means:
            node = f"prior{f['ts']}"
            mx, my = means[f["ts"]]
            ids.append(node)
            xy.append((mx - 0.05, my - 0.05))
            labels.append("prior")
            edges.append((node, f"x{f['ts']}"))
        elif kind == "odometry" and f["ts_a"] in means and f["ts_b"] in means:
            edges.append((f"x{f['ts_a']}", f"x{f['ts_b']}"))
        elif kind == "observation" and f["ts"] in means:
            node = f"r{f['peer']}.x{f['ts']}"
            mx, my = means[f["ts"]]
            ids.append(node)
            xy.append((mx + float(f["z"][0]), my + float(f["z"][1])))
            labels.append(f"robot {f['peer']}")
            edges.append((f"x{f['ts']}", node))
    rec.set_time("tick", sequence=tick)
    rec.set_time("sim_time", duration=tick * dt)
    path = f"world/robots/{rid}/graph"
    # GraphView positions are UI points, y down: 1 m -> GRAPH_SCALE points, y mirrored
    xy_ui = np.array(xy, dtype=np.float64).reshape(-1, 2) * [GRAPH_SCALE, -GRAPH_SCALE]
    rec.log(path, rr.GraphNodes(ids, positions=xy_ui, labels=labels, show_labels=False, radii=4.0),
            rr.GraphEdges(edges, graph_type="undirected"))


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
