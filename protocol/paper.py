"""The paper's numbers, in one place, under the paper's names.

Source: Jones & Hauert, "Distributed Spatial Awareness for Robot Swarms", Table 2 and the
Methods section; where the paper is silent, the authors' code defaults as recorded in
docs/design.md section 6. Both sides of the system read these: the firmware (agent/firmware_params.py)
and the world (world/world_params.py) build their parameter dataclasses from them, so a number
of the paper is written exactly once. Units are SI throughout.
"""

from __future__ import annotations

# --- Table 2 -------------------------------------------------------------------------
N_WINDOW = 10
"""Max number of variable nodes in a robot's local factor graph."""
T_NODE = 0.5
"""New variable node creation interval [s]."""
T_MESSAGE = 0.1
"""GBP update / message exchange period [s]."""
R_SENSE = 0.5
"""Object and robot sense and communication radius [m], measured to the other body's edge."""
SIGMA_VELOCITY = 0.1
"""Velocity sense noise [m per m travelled]: v_sense = v * N(1, sigma_velocity^2)."""
SIGMA_POSITION = 0.02
"""Relative position sense noise [m]."""
V_FAST = 0.5
"""Speed of DSA-RW and DSA-KE [m/s]."""
V_SLOW = 0.05
"""Speed inside a shape in DSA-SF [m/s] (= 0.1 * v_fast)."""

# --- Methods section -----------------------------------------------------------------
R_DAMP = 0.8
"""Damping of factor-to-variable messages."""
BETA = 3.0
"""Proxy convergence constant: t_proxyconv = beta * t_met_half."""
PHYSICS_HZ = 60.0
"""Simulation update rate [Hz]."""
ROBOT_MASS = 2.0
"""Robot mass [kg]."""
ROBOT_DIAMETER = 0.25
"""Robot body diameter [m]."""
V_MAX = 1.0
"""Maximum robot speed [m/s]."""
RW_DURATION_MEAN = 2.0
"""DSA-RW leg duration: max(RW_DURATION_MIN, N(mean, sd^2)) [s]."""
RW_DURATION_SD = 1.0
RW_DURATION_MIN = 0.1

# --- Authors' code defaults (docs/design.md section 6) -----------------------------------
SIGMA_PRIOR = 1.0
"""Weak prior on the very first variable, at (0, 0) [m]."""
DEFAULT_ROBOTS = 10
DEFAULT_ARENA = 5.0
"""Arena side [m]."""
DEFAULT_CARRIERS = 5
CARRIER_SIZE = 0.35
"""Carrier side [m] (square)."""
CARRIER_MOVE_DISTANCE = 1.0
"""Distance a carrier moves in one relocation [m]."""
AUTHORS_ROBOT_MASS = 0.049
"""The robot body's mass in the authors' simulator code [kg] (with no floor friction), which
contradicts the paper's text (2 kg, friction); only the 'authors' physics preset uses it."""

# --- Paper's accounting of computation (Methods, "Convergence, Computation, ...") ---
OPS_BELIEF_PER_FACTOR = 3
"""Belief update: 3 operations per attached factor (eta_x, eta_y, lambda sums)."""
OPS_BETWEEN_FACTOR = 13
"""Both messages of a between (measurement) factor: 2 + (1+2+2+1) + (2+2+1)."""
OPS_DAMPING_PER_MESSAGE = 9
"""Damping one message: (1-d)*a + d*b on 3 components. Counted separately from the paper's figure."""

# --- Convergence metric ----------------------------------------------------------------
CONV_TICKS = 60
"""t_conv: r_error below 2 sigma_position on this many ticks in total (authors' definition)."""
SETTLE_SECONDS = 10.0
"""t_settle: start of the first stretch of this length that stays below the threshold."""

# --- Results the paper reports (the targets of `dsa experiment`, docs/results.md) ------
CLAIM_T_CONV_25M2 = 60.0
"""10 robots in 25 m^2 at t_message 0.1 s converge in under this [s] (Fig. conv)."""
CLAIM_BETA_PASS = 0.95
"""beta = 3 makes t_proxyconv exceed t_conv in more than this share of runs (Fig. char)."""
CLAIM_BETA_RUNS = 2886
"""Runs behind CLAIM_BETA_PASS (5..100 robots, 4..100 m^2)."""
CLAIM_SHAPE_FORM_S = 40.0
"""150 robots, 7.5 m arena: each shape emerges in about this [s] after convergence (Fig. shape)."""
CLAIM_S_ERROR_STATIC = 0.04
"""s_error with static carriers, 10 robots, about [m] (Fig. error)."""
CLAIM_KE_GAIN = 0.38
"""DSA-KE's s_error below DSA-RW's at 10 carriers and 0.01 m/s, as a fraction (Fig. error)."""
