"""The per-tick arithmetic of the batched step (agent/swarm.py), one compiled loop over robots.

What every robot does every tick, whatever happens: integrate odometry, see which robots
cross a timestep boundary, are due for a GBP iteration or end a leg of the walk, and turn
the newest belief into p_robot, sigma and the convergence proxy, and the walk's heading into
a velocity. Firmware.step does the same per robot in float32 scalars; these are the same
IEEE operations in the same order (agent/jit.py rule 3), so the bits are the same
(tests/test_swarm.py). The rare parts (draws, turns, graph changes) stay in Python.
"""

from __future__ import annotations

import math

import numpy as np

from . import graph_kernels as K
from .jit import kernel

FIRST, LATER, DUE, LEG_OVER = 1, 2, 4, 8
"""Flags of `odometry`: the robot's first variable is due, a later one, a GBP iteration, a
new leg of the walk."""


@kernel
def odometry(rows, vx, vy, hyp, dt32, t, ts, odom_x, odom_y, path, st, var_ts, next_message, leg_end, flags, events):
    """p_odom += v dt, path += |v| dt (float32; `hyp` is |v| in double, from Python's
    math.hypot of the float32 components, as Firmware.step computes it); then the flags, and
    in events[0], [1], [2] the indices of the robots that cross a boundary, are due, end a
    leg, in order: their counts are returned."""
    n_cross = n_due = n_leg = 0
    slots = var_ts.shape[1]
    for i in range(rows.shape[0]):
        r = rows[i]
        odom_x[r] += vx[i] * dt32
        odom_y[r] += vy[i] * dt32
        path[r] += np.float32(hyp[i]) * dt32
        f = 0
        if st[r, K.NVAR] == 0:
            f |= FIRST
        elif ts > var_ts[r, (st[r, K.HEAD] + st[r, K.NVAR] - 1) % slots]:  # the newest variable's
            f |= LATER
        if t >= next_message[r]:
            f |= DUE
        if t >= leg_end[r]:
            f |= LEG_OVER
        flags[i] = f
        if f & (FIRST | LATER):
            events[0, n_cross] = i
            n_cross += 1
        if f & DUE:
            events[1, n_due] = i
            n_due += 1
        if f & LEG_OVER:
            events[2, n_leg] = i
            n_leg += 1
    return n_cross, n_due, n_leg


@kernel
def estimate(rows, st, var_bel, odom_x, odom_y, t, t_start, t_met_half, beta, p_x, p_y, sigma, converged):
    """p_robot = mu(x_ts) + p_odom (float32), sigma = 1 / sqrt(lam) (float32, via a double
    square root, as agent/gaussian.sqrt32), converged = elapsed > beta * t_met_half."""
    slots = var_bel.shape[1]
    one = np.float32(1.0)
    for i in range(rows.shape[0]):
        r = rows[i]
        v = (st[r, K.HEAD] + st[r, K.NVAR] - 1) % slots
        b0, b1, b2 = var_bel[r, v, 0], var_bel[r, v, 1], var_bel[r, v, 2]
        p_x[i] = float(b0 / b2 + odom_x[r])
        p_y[i] = float(b1 / b2 + odom_y[r])
        lam = float(b2)
        s = np.float32(math.sqrt(lam)) if lam >= 0.0 else np.float32(math.nan)
        sigma[i] = float(one / s)
        h = t_met_half[r]
        converged[i] = (not math.isnan(h)) and (t - t_start[r]) > beta * h


@kernel
def walk(rows, flags, t, v_fast, rw_settle, v_near_max, ux, uy, speed, settled_at, cmd_x, cmd_y):
    """DSA-RW at v_fast after this tick's turns: a changed speed settles the drive, the
    velocity is v_fast times the heading; the return value counts the robots at or near v_max
    (their velocities are checked exactly in Python, as Firmware.step checks them)."""
    near = 0
    for i in range(rows.shape[0]):
        r = rows[i]
        if not flags[i] & LEG_OVER and speed[r] != v_fast:
            settled_at[r] = t + rw_settle
        speed[r] = v_fast
        cx = v_fast * ux[r]
        cy = v_fast * uy[r]
        cmd_x[i] = cx
        cmd_y[i] = cy
        if math.hypot(cx, cy) > v_near_max:
            near += 1
    return near
