"""Firmware parameters: one dataclass, the paper's names and units, defaults from protocol/paper.py.

Jones & Hauert, "Distributed Spatial Awareness for Robot Swarms", Table 2; settings the
paper leaves open are stated here with the reason for the value (docs/design.md section 3).
Unknown settings are errors (`FirmwareParams.from_dict`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from dsa.protocol import paper
from dsa.protocol.errors import SettingsError

FIRST_MESSAGES = ("creation", "fired")
RW_COLLISIONS = ("contact", "reflect", "push")
SF_ALONE = ("walk", "keep")
SF_AGGREGATE = ("all", "in_shape")


@dataclass(frozen=True)
class FirmwareParams:
    n_robots: int = paper.DEFAULT_ROBOTS
    """Swarm size, known to every robot: the proxy convergence counts 'more than half' of it."""

    # --- GBP (Table 2) ---
    n_window: int = paper.N_WINDOW
    t_node: float = paper.T_NODE
    """Variable creation interval [s]; timestep ts = floor(t / t_node) on the shared clock."""
    t_message: float = paper.T_MESSAGE
    """GBP iteration + exchange period [s]; each robot runs on its own random phase."""
    sigma_velocity: float = paper.SIGMA_VELOCITY
    """Odometry noise [m per m travelled]."""
    sigma_position: float = paper.SIGMA_POSITION
    """Observation factor noise [m]."""
    sigma_prior: float = paper.SIGMA_PRIOR
    """Weak prior at (0, 0) on the very first variable [m]."""
    r_damp: float = paper.R_DAMP
    """Damping of factor-to-variable messages."""
    beta: float = paper.BETA

    # --- settings the paper leaves open (docs/design.md section 3) ---
    sigma_odometry_floor: float = 0.001
    """Smallest odometry sigma [m]: a resting robot would otherwise give infinite precision.
    1 mm keeps the precision (1e6) well inside float32 while being below any real drift."""
    sigma_standin: float | None = None
    """None (the paper): a new outward factor sends nothing to its own variable until the
    peer's belief arrives. A number [m]: the earlier spec note's weak stand-in (own belief + z
    with this sigma, 0.3 m there) until then, kept only to measure what it costs."""
    first_message: str = "creation"
    """When a new outward factor computes its first message to the peer: 'creation' (at
    once, as in the paper's worked example and the authors' code) or 'fired' (the first time
    the random schedule fires it), kept for comparison (docs/convergence.md)."""
    lambda_epsilon: float = 1e-2
    """Absolute precision guard [1/m^2] (sigma 10 m): a message or belief below it carries no
    information worth using."""
    lambda_relative_epsilon: float = 1e-5
    """Relative guard: belief - message with precision below this fraction of the belief is
    float32 rounding (7 significant digits), not information, and is never used."""
    comms_dwell: float = 0.0
    """Seconds during which we do not request again from the same robot. 0 = the paper
    ('a few hundred bytes per second'); the authors' later code uses 1 s."""
    eager: bool = False
    """Recompute an outward factor's messages as soon as a reply brings the remote belief.
    Off in the paper."""
    reanchor: str = "marginal"
    """How the new oldest variable is anchored on prune; see docs/decisions.md.
    'marginal': the anchor is the information the dropped part carried (belief unchanged).
    'belief': the anchor is the full belief and the remaining edges' messages are reset."""

    # --- behaviour (DSA-RW / DSA-SF / DSA-KE) ---
    behaviour: str = "rw"
    """Registered behaviour name: rw, sf, ke (agent/behaviours.py)."""
    v_fast: float = paper.V_FAST
    v_slow: float = paper.V_SLOW
    v_max: float = paper.V_MAX
    rw_duration_mean: float = paper.RW_DURATION_MEAN
    rw_duration_sd: float = paper.RW_DURATION_SD
    rw_duration_min: float = paper.RW_DURATION_MIN
    rw_collision: str = "contact"
    """'Collisions are treated as ballistic' (paper): 'contact' reflects the walk's heading
    about the contact normal in the tick a contact begins (the simulator's contact sense, as
    the authors' code does); 'reflect' bounces it once the robot's own velocity sensor shows
    it blocked (what a robot without a contact sense can do; the DOTS shell's default);
    'push' keeps the heading until the leg ends. docs/decisions.md."""
    rw_blocked_fraction: float = 0.3
    """Blocked: |v_cmd - v_sense| above this fraction of the commanded speed (the sensor's own
    noise is 0.1 of the speed per component)..."""
    rw_blocked_ticks: int = 3
    """... on this many consecutive ticks."""
    rw_settle: float = 0.3
    """Seconds after a new heading or speed before blocking is judged (the drive's settling
    time is about 0.1 s)."""
    n_carriers: int = 0
    """Carriers in the environment (DSA-KE's table size)."""
    ke_verify_range: float = paper.R_SENSE - 0.1
    """DSA-KE: a target carrier whose estimated position is this close [m] but which is not in
    view has moved. The sensor sees any object whose edge is within r_sense, so an estimate
    within r_sense would be seen if the carrier were still there; 0.1 m is the margin for the
    robot's and the estimate's position errors. The paper's Algorithm 2 heads for the estimate
    and does not say what happens on arrival (docs/decisions.md)."""
    shapes: tuple[tuple[str, tuple[tuple[str, float], ...]], ...] = ()
    """DSA-SF schedule: ((shape name, ((param, value), ...)), ...); empty = the default schedule."""
    shape_interval: float = 60.0
    """DSA-SF: seconds each shape is held before switching to the next [s]."""
    shape_heading_noise: float = 0.3
    """DSA-SF in-shape aggregation: heading noise [rad, sd] ('a little heading noise')."""
    sf_alone: str = "walk"
    """DSA-SF, in the shape with no neighbour in view: 'walk' random-walks at v_slow (Algorithm
    1 read literally); 'keep' keeps the current heading at v_slow (the authors' code)."""
    sf_aggregate: str = "in_shape"
    """DSA-SF, in the shape: head for the mean of the neighbours in view that are themselves in
    the shape by the robot's own estimate (p_robot plus their offset), 'in_shape' (default; a
    rule the authors' code has, commented out: the reading that forms the shapes), or of
    'all' in view (Algorithm 1 read literally); with none such, as alone
    (docs/decisions.md#d99)."""
    extra: Mapping[str, Any] = field(default_factory=dict)
    """Reserved for behaviour experiments; empty by default."""

    # --- the defence against lying robots (agent/robust.py; off in the paper) ---
    defence: str = "none"
    """'none': the paper's GBP, which trusts every answer. 'robust': remote beliefs and
    messages with bounded precision, robust (Huber) observation factors and remote
    messages, and a residual-based detector that names a suspected robot and stops using
    what it says (docs/decisions.md#d59)."""
    robust_k: float = 3.0
    """Huber threshold on the residual's Mahalanobis distance [sigmas of the innovation]:
    beyond it a factor's (or a remote message's) precision is scaled by k / distance."""
    sigma_remote_min: float = 0.01
    """Bounded precision: a remote belief never counts as more precise than this sigma [m]
    (remote messages are bounded by the observation factor's own sigma_position)."""
    suspicion_gate: float = 13.8
    """A residual whose squared Mahalanobis distance exceeds this counts against the peer
    (the 0.999 quantile of chi-square with 2 degrees of freedom)."""
    suspicion_memory: int = 20
    """The detector's score is an exponential average of the failed tests over about this
    many residuals of the same peer."""
    suspicion_alarm: float = 0.5
    """A peer is named (suspected, and its answers ignored) while its score is at least this
    and it has at least suspicion_min_tests residuals; Telemetry reports score / alarm."""
    suspicion_min_tests: int = 5

    def __post_init__(self) -> None:
        checks = [
            (self.n_robots >= 1, "n_robots must be >= 1"),
            (self.n_window >= 2, "n_window must be >= 2"),
            (self.t_node > 0, "t_node must be > 0"),
            (self.t_message > 0, "t_message must be > 0"),
            (0.0 <= self.r_damp < 1.0, "r_damp must be in [0, 1)"),
            (self.sigma_velocity > 0 and self.sigma_position > 0 and self.sigma_prior > 0,
             "sigmas must be > 0"),
            (self.comms_dwell >= 0, "comms_dwell must be >= 0"),
            (self.reanchor in ("marginal", "belief"), "reanchor must be 'marginal' or 'belief'"),
            (self.first_message in FIRST_MESSAGES, f"first_message must be one of {', '.join(FIRST_MESSAGES)}"),
            (self.sigma_standin is None or self.sigma_standin > 0, "sigma_standin must be > 0 (or None: none)"),
            (self.rw_collision in RW_COLLISIONS, f"rw_collision must be one of {', '.join(RW_COLLISIONS)}"),
            (self.sf_alone in SF_ALONE, f"sf_alone must be one of {', '.join(SF_ALONE)}"),
            (self.sf_aggregate in SF_AGGREGATE, f"sf_aggregate must be one of {', '.join(SF_AGGREGATE)}"),
            (self.n_carriers >= 0, "n_carriers must be >= 0"),
            (self.ke_verify_range > 0, "ke_verify_range must be > 0"),
            (self.defence in ("none", "robust"), "defence must be 'none' or 'robust'"),
            (self.robust_k > 0 and self.sigma_remote_min > 0 and self.suspicion_gate > 0,
             "robust_k, sigma_remote_min and suspicion_gate must be > 0"),
            (self.suspicion_memory >= 1 and self.suspicion_min_tests >= 1, "suspicion_memory and "
             "suspicion_min_tests must be >= 1"),
            (0 < self.suspicion_alarm <= 1, "suspicion_alarm must be in (0, 1]"),
        ]
        for ok, msg in checks:
            if not ok:
                raise SettingsError(msg)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> FirmwareParams:
        fields = {f.name: f for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - set(fields))
        if unknown:
            raise SettingsError(f"unknown firmware setting(s) {', '.join(unknown)}: "
                                f"choose from {', '.join(sorted(fields))}")
        return cls(**{k: _typed(k, str(fields[k].type), v) for k, v in d.items()})

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def _typed(name: str, kind: str, v: Any) -> Any:
    """A setting's value checked against its field's type (``--set n_window=2.5`` and
    ``eager=yes`` are errors, not silently taken); ints are accepted where floats are."""
    bad = SettingsError(f"firmware setting {name} must be {kind.split('[')[0]}, not {v!r}")
    if kind == "bool":
        if not isinstance(v, bool):
            raise bad
    elif kind == "int":
        if isinstance(v, bool) or not isinstance(v, int):
            raise bad
    elif kind == "float":
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise bad
        v = float(v)
        if v != v or v in (float("inf"), float("-inf")):
            raise SettingsError(f"firmware setting {name} must be a finite number, not {v!r}")
    elif kind == "str":
        if not isinstance(v, str):
            raise bad
    elif kind.startswith(("tuple", "Sequence")) and (isinstance(v, (str, bytes)) or not isinstance(v, (list, tuple))):
        raise bad
    return v
