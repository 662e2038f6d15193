"""The per-tick arithmetic of the batched step (agent/swarm.py), one compiled loop over robots.

What every robot does every tick, whatever happens: integrate odometry, see which robots
cross a timestep boundary, are due for a GBP iteration or end a leg of the walk, and turn
the newest belief into p_robot, sigma and the convergence proxy, and the walk's heading into
a velocity. Firmware.step does the same per robot in float32 scalars; these are the same
IEEE operations in the same order (agent/jit.py rule 3), so the bits are the same
(tests/test_swarm.py). And every t_message, on each robot's own phase, a GBP iteration
(`iterate`): one factor fired and one robot in view asked, at each robot's own draws from
its own generator (agent/draws.py), in the order Firmware.step draws them. The rare parts
(turns, new variables) stay in Python.
"""

from __future__ import annotations

import math

import numpy as np

from . import draws as D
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
def meet(rows, robot_start, robot_id, ids, met, n_met, t_met_half, t_start, t, half):
    """Step 2 of Firmware.step: each robot in view but itself into the robot's met set (bit
    j of met[r] for robot j), n_met counting them, t_met_half = t - t_start when the count
    first exceeds `half` (n_robots / 2). False, with nothing changed, when an id in view is
    not one the bits hold (below 0, or from 64 * met.shape[1]): the caller makes room first."""
    cap = 64 * met.shape[1]
    for a in range(robot_id.shape[0]):
        if robot_id[a] < 0 or robot_id[a] >= cap:
            return False
    for i in range(rows.shape[0]):
        r = rows[i]
        me = ids[i]
        k = n_met[r]
        for a in range(robot_start[i], robot_start[i + 1]):
            j = robot_id[a]
            if j == me:
                continue
            w, bit = j >> 6, np.uint64(1) << np.uint64(j & 63)
            if not met[r, w] & bit:
                met[r, w] |= bit
                k += 1
        if k != n_met[r]:
            n_met[r] = k
            if k > half and math.isnan(t_met_half[r]):
                t_met_half[r] = t - t_start[r]
    return True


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
def walk(rows, flags, t, v, lim2, v_sense, reflect, rw_settle, n_blocked, v_near_max, ux, uy, speed, settled_at,
         blocked, cmd_x, cmd_y, turn_i, turn_x, turn_y):
    """The random walk after this tick's contact turns and new legs
    (agent/behaviours.RandomWalk.direction), the i-th robot at speed v[i] (DSA-RW: v_fast;
    DSA-SF: v_fast or v_slow): a changed speed settles the drive; with `reflect` (the
    'reflect' reading) a settled robot whose sensed velocity misses the command by more than
    sqrt(lim2[i]) counts a blocked tick, and at n_blocked its index and the reflected
    direction 2 v_sense - v_cmd go to turn_i, turn_x, turn_y (the caller turns it and
    settles it). The velocity is the speed times the heading. Returns the robots at or near
    v_max (checked exactly in Python, as Firmware.step checks them) and the turns."""
    near = 0
    m = 0
    for i in range(rows.shape[0]):
        r = rows[i]
        vi = v[i]
        if not flags[i] & LEG_OVER:
            if speed[r] != vi:
                settled_at[r] = t + rw_settle
                blocked[r] = 0
            elif reflect and vi > 0 and t >= settled_at[r]:
                cx, cy = vi * ux[r], vi * uy[r]
                dx, dy = cx - v_sense[i, 0], cy - v_sense[i, 1]
                if dx * dx + dy * dy > lim2[i]:
                    blocked[r] += 1
                    if blocked[r] >= n_blocked:
                        turn_i[m] = i
                        turn_x[m] = 2.0 * v_sense[i, 0] - cx
                        turn_y[m] = 2.0 * v_sense[i, 1] - cy
                        m += 1
                else:
                    blocked[r] = 0
        speed[r] = vi
        cx = vi * ux[r]
        cy = vi * uy[r]
        cmd_x[i] = cx
        cmd_y[i] = cy
        if math.hypot(cx, cy) > v_near_max:
            near += 1
    return near, m


@kernel
def iterate(due, rows, t, t_message, next_message, fn32, states, robot_start, robot_id, ids, seq, var_ts, var_bel,
            st, fac_i, fac_f, rem_n, rem_msg, prm64, prm32, sus_score, sus_tests, ask_i, ask_peer, ask_seq):
    """Step 6 of Firmware.step for the due robots (indices `due` of the frame batch, rows
    `rows[due]`), with comms_dwell 0 (the carriers' knowledge requests follow in the Swarm,
    agent/swarm.py `_iterate`): the next t_message of its phase, one random factor fired (a
    draw below its factor count), then one random robot of those in view but itself, taken
    in ascending id order (a draw below their count), asked with the robot's next sequence
    number. The asks go to ask_i (frame index), ask_peer, ask_seq: their count is returned.
    `states[r]` is row r's stream, `fn32` numpy's next_uint32."""
    m = 0
    width = 0
    for j in range(due.shape[0]):
        i = due[j]
        width = max(width, robot_start[i + 1] - robot_start[i])
    view = np.empty(width, np.int64)
    for j in range(due.shape[0]):
        i = due[j]
        r = rows[i]
        nm = next_message[r]
        while nm <= t:
            nm += t_message
        next_message[r] = nm
        nf = st[r, K.NFAC]
        if nf:
            K.fire(var_ts, var_bel, st, fac_i, fac_f, rem_n, rem_msg, prm64, prm32, sus_score, sus_tests, r,
                   D.below(fn32, states[r], nf))
        c = K._I(0)  # the ids in view but its own, ascending and each once (Firmware._pick_peer's sorted set)
        me = ids[i]
        for a in range(robot_start[i], robot_start[i + 1]):
            peer = robot_id[a]
            if peer == me:
                continue
            k = c
            while k > 0 and view[k - 1] > peer:
                k -= 1
            if k > 0 and view[k - 1] == peer:
                continue
            for q in range(c, k, -1):
                view[q] = view[q - 1]
            view[k] = peer
            c += 1
        if c:
            s = (seq[r] + 1) & 0xFFFF
            seq[r] = s
            ask_i[m] = i
            ask_peer[m] = view[D.below(fn32, states[r], c)]
            ask_seq[m] = s
            m += 1
    return m
