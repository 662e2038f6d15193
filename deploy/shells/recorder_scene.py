"""The layout of a run's Rerun recording: its entities, their static look, and the blueprint.

deploy/shells/recorder.py logs the rows (its rules); this module says where they go and how
they look: the static scene (logged once, before the first tick), the class colours, and
the default blueprint (the arena's 2D view beside the plots). Coordinates are world
coordinates [m], y up (recorder.py rule 5): only the static Transform3D of `world` mirrors y.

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
    world/shape                 LineStrips2D: the outline of the DSA-SF shape in force, in the
                                swarm frame (moved by its mean origin); only with a shape schedule
    world/links                 LineStrips2D: robot pairs with at least one packet in
                                Command.tx since the previous frame (sender -> dst, unordered)
    world/links/lost            LineStrips2D (red): pairs whose channel lost a packet since the
                                previous frame (a radio model other than the perfect one)
    world/robots/adversaries    Points2D: a red ring around each adversary (WorldParams.adversaries),
                                labelled with its kind
    world/observations          LineStrips2D: observation factors made at a timestep boundary
                                (recorder.py, "Observation factors"), drawn at that boundary
                                tick and cleared at the next frame (they flash as they are made)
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
                                least LINK_MIN_ATTEMPTS (recorder.py) packets so far (radio models only)
    plots/suspicion             Scalars, one per robot: the highest suspicion score any live robot
                                gives it (Telemetry.suspicion; 1 = named), and the alarm level
"""

from __future__ import annotations

import uuid
from typing import Any

import rerun as rr
import rerun.blueprint as rrb

from dsa.protocol import paper
from dsa.world.radio import DROP_CAUSES, MALFORMED, TYPE_NAMES
from dsa.world.world_params import WorldParams

APPLICATION_ID = "dsa_swarm"
"""Rerun application id of every recording of this project (one blueprint for all)."""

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

CARRIER_COLOURS = ((230, 25, 75), (60, 180, 75), (0, 130, 200), (245, 130, 48), (145, 30, 180),
                   (70, 200, 200), (240, 50, 230), (150, 160, 40), (0, 128, 128), (170, 110, 40))
"""Class colours of world/carriers, by carrier id (cycled)."""

TYPES = TYPE_NAMES[:MALFORMED]
"""The message types of the bandwidth plots and the byte tallies (the radio's columns less malformed)."""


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


def log_static(rec: rr.RecordingStream, p: WorldParams) -> None:
    """The static part of the scene: the y mirror, the walls, class colours and labels, the plots' series."""
    n = p.n_robots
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
    if p.shapes:
        rec.log("world/shape", rr.LineStrips2D.from_fields(radii=0.015, colors=[(40, 110, 225, 200)],
                                                           draw_order=6.0), static=True)
    m = p.n_carriers
    if m:
        colour = [CARRIER_COLOURS[c % len(CARRIER_COLOURS)] for c in range(m)]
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
    rec.log("plots/bandwidth", rr.SeriesLines(names=list(TYPES)), static=True)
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
