"""Drawing a recording's rows: the Recorder's buffered frames, vectorised over the frames,
and a robot's local factor graph.

deploy/shells/recorder.py captures a Frame per logged tick (plain lists, cheap) and hands the
buffer to draw_frames when it flushes (its rule 4): one batched archetype per layer, sent with
`send_columns` on the "tick" and "sim_time" timelines (its rule 3). Where each entity is and
what it shows: deploy/shells/recorder_scene.py.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import rerun as rr

from dsa.protocol import shapes
from dsa.shells.recorder_scene import TYPES
from dsa.world.world_params import WorldParams

SHAPE_GRID_M = 0.05
"""Cell of the grid the shape outline is traced on [m]: the outline is exact to this."""
SHAPE_MOVE_M = 0.05
"""The outline is logged again when the swarm frame's origin has moved this far [m] (or the
shape changed): the frame drifts slowly once converged, so a few rows a minute suffice."""


def send(rec: rr.RecordingStream, path: str, ticks: Sequence[int], dt: float, columns: Any,
         lengths: Sequence[int] | np.ndarray) -> None:
    """One entity's rows at ``ticks``, ``lengths[i]`` instances in row i, on both timelines."""
    t = np.asarray(ticks, dtype=np.int64)
    rec.send_columns(path, indexes=[rr.TimeColumn("tick", sequence=t), rr.TimeColumn("sim_time", duration=t * dt)],
                     columns=columns.partition(np.asarray(lengths, dtype=np.int64)))


def segments(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Line segments a[i] -> b[i] as (m, 2, 2)."""
    return np.stack([a, b], axis=1).reshape(-1, 2, 2)


def shape_outline(fn: Any, half: float, step: float = SHAPE_GRID_M) -> np.ndarray:
    """The boundary of in_shape over [-half, half]^2 as segments (m, 2, 2) [m; swarm frame].

    The edges between neighbouring grid cells on either side of the boundary: a staircase at
    `step` that needs nothing but the shape function (a plugin's shape too) and no plotting
    library on the recorder's side."""
    g = np.arange(-half, half + 0.5 * step, step)
    X, Y = np.meshgrid(g, g)  # rows are y, columns x
    M = np.asarray(fn(X, Y), dtype=bool)
    h = 0.5 * step
    r, c = np.nonzero(M[:, 1:] != M[:, :-1])  # vertical edges, between x neighbours
    x, y = 0.5 * (g[c] + g[c + 1]), g[r]
    vert = np.stack([np.stack([x, y - h], axis=1), np.stack([x, y + h], axis=1)], axis=1)
    r, c = np.nonzero(M[1:, :] != M[:-1, :])  # horizontal edges, between y neighbours
    x, y = g[c], 0.5 * (g[r] + g[r + 1])
    horiz = np.stack([np.stack([x - h, y], axis=1), np.stack([x + h, y], axis=1)], axis=1)
    return np.concatenate([vert, horiz])


class ShapeOutline:
    """The DSA-SF shape in force, drawn in the swarm frame (world/shape, recorder_scene.py).

    The outline is the shape's in swarm coordinates, moved by the swarm frame's mean origin
    mean_j(GT_j - p_robot_j), so it sits where the robots' shared frame puts the shape. Logged
    when the shape changes or the origin has moved SHAPE_MOVE_M; state kept across flushes."""

    def __init__(self, p: WorldParams) -> None:
        self.schedule, self.interval = p.shapes, p.shape_interval
        # the swarm origin lies in the arena, so the swarm coordinates of its points are within +-arena
        self.outlines = [shape_outline(shapes.shape_function(n, dict(kv)), p.arena) for n, kv in p.shapes]
        self._last: tuple[int, np.ndarray] | None = None

    def draw(self, rec: rr.RecordingStream, dt: float, ticks: Sequence[int], origin: np.ndarray,
             has: np.ndarray) -> None:
        rows: list[tuple[int, int, np.ndarray]] = []
        for tick, o, h in zip(ticks, origin, has):
            if not h:  # no robot reports yet: no swarm frame to draw the shape in
                continue
            k = shapes.shape_at(self.schedule, self.interval, tick * dt)
            last = self._last
            if last is None or last[0] != k or float(np.hypot(*(o - last[1]))) > SHAPE_MOVE_M:
                self._last = (k, o.copy())
                rows.append((tick, k, o))
        if rows:
            strips = np.concatenate([self.outlines[k] + o for _, k, o in rows])
            send(rec, "world/shape", [t for t, _, _ in rows], dt, rr.LineStrips2D.columns(strips=strips),
                 [len(self.outlines[k]) for _, k, _ in rows])


class Frame:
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


def draw_frames(rec: rr.RecordingStream, p: WorldParams, frames: list[Frame], every: int,
                per_robot_every: int, shape: ShapeOutline | None = None) -> None:
    """Every layer of the buffered frames: one send_columns per entity (recorder.py rule 4).

    ``every`` and ``per_robot_every`` are the Recorder's: frames are the multiples of ``every``,
    the per-robot plots get every ``per_robot_every``-th of them."""
    dt, n = p.dt, p.n_robots
    F = len(frames)
    ticks = [f.tick for f in frames]
    P = np.array([f.pos for f in frames]).reshape(F, n, 2)
    A = np.array([f.alive for f in frames]).reshape(F, n)
    PR = np.array([f.p_robot for f in frames], dtype=np.float64).reshape(F, n, 2)
    CLS = np.array([f.cls for f in frames], dtype=np.uint16).reshape(F, n)
    send(rec, "world/robots/truth", ticks, dt,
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
    send(rec, "world/robots/estimate", ticks, dt,
         rr.Points2D.columns(positions=est, class_ids=CLS[use]), cnt)
    send(rec, "world/robots/error", ticks, dt, rr.LineStrips2D.columns(strips=segments(est, truth)), cnt)
    has = cnt > 0
    axes = np.tile(np.array([[0.5, 0.0], [0.0, 0.5]]), (int(has.sum()), 1))
    send(rec, "world/frame/origin", ticks, dt,
         rr.Arrows2D.columns(origins=np.repeat(origin[has], 2, axis=0), vectors=axes), 2 * has)
    if shape is not None:
        shape.draw(rec, dt, ticks, origin, has)

    # radio links used since the previous frame
    fi = np.repeat(np.arange(F), [len(f.pairs) for f in frames])
    pairs = np.array([pr for f in frames for pr in f.pairs], dtype=np.intp).reshape(-1, 2)
    send(rec, "world/links", ticks, dt,
         rr.LineStrips2D.columns(strips=segments(P[fi, pairs[:, 0]], P[fi, pairs[:, 1]])),
         [len(f.pairs) for f in frames])

    # the radio: lost links, drops by cause, per-link loss; adversaries; suspicion
    lens = [len(f.lost_pairs) for f in frames]
    fi = np.repeat(np.arange(F), lens)
    lp = np.array([q for f in frames for q in f.lost_pairs], dtype=np.intp).reshape(-1, 2)
    lost = rr.LineStrips2D.columns(strips=segments(P[fi, lp[:, 0]], P[fi, lp[:, 1]]))
    send(rec, "world/links/lost", ticks, dt, lost, lens)
    sent = np.maximum(np.array([f.sent for f in frames], dtype=np.float64), 1.0)
    drops = np.array([f.dropped for f in frames], dtype=np.float64).reshape(F, -1) / sent[:, None]
    send(rec, "plots/radio", ticks, dt, rr.Scalars.columns(scalars=drops.reshape(-1)), [drops.shape[1]] * F)
    ll = np.array([f.link_loss for f in frames], dtype=np.float64).reshape(F, 2)
    has_ll = np.isfinite(ll[:, 0])
    if has_ll.any():
        send(rec, "plots/link_loss", [t for t, h in zip(ticks, has_ll) if h], dt,
             rr.Scalars.columns(scalars=ll[has_ll].reshape(-1)), [2] * int(has_ll.sum()))
    if p.adversaries:
        ids = [i for i, _ in p.adversaries]
        send(rec, "world/robots/adversaries", ticks, dt,
             rr.Points2D.columns(positions=P[:, ids].reshape(-1, 2)), [len(ids)] * F)
    S = np.array([f.suspicion for f in frames], dtype=np.float64).reshape(F, n)
    if S.any():
        S = np.concatenate([S, np.ones((F, 1))], axis=1)
        send(rec, "plots/suspicion", ticks, dt, rr.Scalars.columns(scalars=S.reshape(-1)), [n + 1] * F)

    # time series
    n_alive = A.sum(axis=1)
    alive_safe = np.maximum(n_alive, 1)
    elapsed = (np.asarray(ticks, dtype=np.float64) + 1.0) * dt
    per = 1.0 / (n * elapsed)
    thr = np.full(F, p.conv_threshold_m)
    scalar = rr.Scalars.columns
    send(rec, "plots/r_error", ticks, dt, scalar(scalars=np.stack([r_error, thr], axis=1).reshape(-1)), [2] * F)
    conv = np.array([f.n_conv for f in frames], dtype=np.float64) / alive_safe
    send(rec, "plots/converged_fraction", ticks, dt, scalar(scalars=conv), [1] * F)
    bw = np.array([f.delivered for f in frames], dtype=np.float64) * per[:, None]
    send(rec, "plots/bandwidth", ticks, dt, scalar(scalars=bw.reshape(-1)), [len(TYPES)] * F)
    fl = np.array([f.flops for f in frames], dtype=np.float64).reshape(F, n)
    dm = np.array([f.damp for f in frames], dtype=np.float64).reshape(F, n)
    comp = np.stack([fl.sum(axis=1) * per, dm.sum(axis=1) * per], axis=1)
    send(rec, "plots/computation", ticks, dt, scalar(scalars=comp.reshape(-1)), [2] * F)
    # per-robot plots, decimated for large swarms (PER_ROBOT_SCALARS_PER_FRAME)
    pick = [i for i, t in enumerate(ticks) if (t // every) % per_robot_every == 0]
    if pick:
        pt = [ticks[i] for i in pick]
        bw_r = np.array([frames[i].charged for i in pick], dtype=np.float64) / elapsed[pick, None]
        send(rec, "plots/bandwidth_per_robot", pt, dt, scalar(scalars=bw_r.reshape(-1)), [n] * len(pick))
        send(rec, "plots/computation_per_robot", pt, dt,
             scalar(scalars=(fl[pick] / elapsed[pick, None]).reshape(-1)), [n] * len(pick))
    fac = np.array([(f.nf, f.nv) for f in frames], dtype=np.float64) / alive_safe[:, None]
    send(rec, "plots/factors", ticks, dt, scalar(scalars=fac.reshape(-1)), [2] * F)
    if p.n_carriers:
        draw_carriers(rec, dt, frames, ticks, P, use)


def draw_carriers(rec: rr.RecordingStream, dt: float, frames: list[Frame], ticks: list[int], P: np.ndarray,
                  use: np.ndarray) -> None:
    """The carriers' layers and plots/s_error (only with carriers)."""
    C = np.array([f.carriers for f in frames], dtype=np.float64).reshape(len(frames), -1, 2)
    m = C.shape[1]
    send(rec, "world/carriers/truth", ticks, dt, rr.Boxes2D.columns(centers=C.reshape(-1, 2)), [m] * len(frames))
    lens = [len(f.c_id) for f in frames]
    est = np.array([e for f in frames for e in f.c_est], dtype=np.float64).reshape(-1, 2)
    cid = np.array([c for f in frames for c in f.c_id], dtype=np.intp)
    send(rec, "world/carriers/estimate", ticks, dt,
         rr.Points2D.columns(positions=est, class_ids=cid.astype(np.uint16)), lens)
    # s_error: mean |GT_c - (GT_robot + estimate - p_robot)| over the entries live robots hold
    fi = np.repeat(np.arange(len(frames)), lens)
    ok = (cid >= 0) & (cid < m)
    err = np.sqrt(((C[fi[ok], cid[ok]] - est[ok]) ** 2).sum(axis=1))
    total = np.bincount(fi[ok], weights=err, minlength=len(frames))
    count = np.bincount(fi[ok], minlength=len(frames))
    s_err = np.where(count > 0, total / np.maximum(count, 1), np.nan)
    cov = count / np.maximum(use.sum(axis=1) * m, 1)
    send(rec, "plots/s_error", ticks, dt, rr.Scalars.columns(scalars=np.stack([s_err, cov], axis=1).reshape(-1)),
         [2] * len(frames))


def draw_observations(rec: rr.RecordingStream, dt: float, obs: list[tuple[int, np.ndarray, int | None]]) -> None:
    """world/observations and plots/observations: (tick, segments, factors made or None) each."""
    send(rec, "world/observations", [o[0] for o in obs], dt,
         rr.LineStrips2D.columns(strips=np.concatenate([o[1] for o in obs]).reshape(-1, 2, 2)),
         [len(o[1]) for o in obs])
    made = [(tick, n_made) for tick, _, n_made in obs if n_made is not None]
    if made:
        send(rec, "plots/observations", [tick for tick, _ in made], dt,
             rr.Scalars.columns(scalars=np.array([float(n_made) for _, n_made in made])), [1] * len(made))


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
