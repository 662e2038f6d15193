"""The built-in behaviours over arrays, for the batched step (agent/swarm.py): DSA-RW's random
walk (every collision reading), DSA-SF's shape formation and DSA-KE's carrier seeking, every
robot of a Swarm in one pass.

agent/behaviours.py is each robot's own form, and the reference: these keep the same state by
robot as arrays, make the same decisions in the same order, and draw from each robot's own
generator what it draws, so a robot's command is the same bits either way
(tests/test_swarm.py, tests/test_swarm_behaviours.py).

Rules:
1. What every robot does every tick is one pass over arrays: the walk's velocity and, in the
   'reflect' reading, its count of blocked ticks (agent/tick_kernels.py `walk`); which robots
   are in the shape (the shape function called once on every converged robot's estimate:
   the built-in shapes are NumPy functions).
2. What is rare stays in Python, per robot, as agent/behaviours.py writes it: a new leg (its
   direction and length are the robot's own draws), a reflection (off a contact, or of a
   blocked heading: math.atan2, cos and sin), the heading of a robot in the shape towards
   its neighbours (Python's sum over them, math.atan2 and the robot's heading-noise draw:
   Python 3.12's sum is compensated, so no NumPy sum is the same bits). DSA-KE's choice of
   a carrier reads each robot's own KnowledgeTable (the carriers' messages fill it) and
   keeps its DsaKE's `missing`, for the converged robots only.
3. A float the reference computes with Python's `**` is computed by Python here too (the
   'reflect' threshold): a compiled square may differ from libm's pow in the last bit.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from dsa.protocol import shapes
from dsa.protocol.batches import FrameBatch

from . import tick_kernels as TK
from .behaviours import DsaKE, DsaSF, RandomWalk
from .firmware import Firmware, checked_velocity
from .firmware_params import FirmwareParams

SF_STATES = ("walk", "converged", "in_shape")
"""DsaSF's states, by the codes ShapeFormation keeps."""
_WALK, _CONVERGED, _IN_SHAPE = range(3)
KE_STATES = ("walk", "converged", "search", "seek")
"""DsaKE's states, by the codes KnowledgeSeek keeps."""
_SEARCH, _SEEK = 2, 3


class WalkArrays:
    """RandomWalk's fields, by row: the walk of every robot of a Swarm (rules 1-3)."""

    def __init__(self, walks: Sequence[RandomWalk], p: FirmwareParams) -> None:
        self.p = p
        self.heading = np.array([w.heading for w in walks], float)
        self.ux = np.array([w._unit[0] for w in walks], float)
        self.uy = np.array([w._unit[1] for w in walks], float)
        self.leg_end = np.array([w.leg_end for w in walks], float)
        self.settled_at = np.array([w.settled_at for w in walks], float)
        self.speed = np.array([w.speed for w in walks], float)
        self.blocked = np.array([w.blocked_ticks for w in walks], np.int64)
        """Each robot's blocked ticks in a row ('reflect'; 0 in the other readings)."""
        self.reflections = np.zeros(len(walks), np.int64)
        """Reflections since the last write_back (added to each RandomWalk's count there)."""
        self._contact = p.rw_collision == "contact"
        self._reflect = p.rw_collision == "reflect"

    def steer(self, fb: FrameBatch, rows: np.ndarray, flags: np.ndarray, leg_over: list[int], t: float, tick: int,
              fws: Sequence[Firmware], speed: np.ndarray, sel: np.ndarray | None = None) -> np.ndarray:
        """RandomWalk.direction at `speed`, times it: the velocities (k, 2) of the robots at the
        batch's indices `sel` (every index: None), speed[j] the speed of the j-th, checked
        and scaled as Firmware.step does."""
        p = self.p
        walking = None
        if sel is not None:
            walking = np.zeros(len(rows), np.bool_)
            walking[sel] = True
        if self._contact:
            for i, c in sorted(fb.contact.items()):  # a contact began this tick: reflect the heading (rare)
                if not flags[i] & TK.LEG_OVER and (walking is None or walking[i]):  # t < leg_end
                    r = int(rows[i])
                    ux, uy = float(self.ux[r]), float(self.uy[r])
                    nx, ny = c
                    un = ux * nx + uy * ny
                    if un < 0.0:
                        self.turn(r, math.atan2(uy - 2.0 * un * ny, ux - 2.0 * un * nx))
                        self.reflections[r] += 1
        for i in leg_over:  # a new leg: direction, duration (rare)
            if walking is not None and not walking[i]:
                continue
            r = int(rows[i])
            rng = fws[i].rng
            self.turn(r, float(rng.uniform(-math.pi, math.pi)))
            dur = max(p.rw_duration_min, float(rng.normal(p.rw_duration_mean, p.rw_duration_sd)))
            self.leg_end[r] = t + dur
            self._settle(r, t)
        v_sense = fb.v_sense
        if sel is not None:
            rows, flags, v_sense = rows[sel], flags[sel], v_sense[sel]
        n = len(rows)
        lim2 = speed  # read only with 'reflect': (rw_blocked_fraction * speed) ** 2, as Python's ** gives it
        if self._reflect:
            values, at = np.unique(speed, return_inverse=True)  # the built-ins walk at one or two speeds
            lim2 = np.array([(p.rw_blocked_fraction * x) ** 2 for x in values.tolist()])[at.reshape(-1)]
        out = np.empty((2, n))  # rows x and y, contiguous for the kernel; out.T is (n, 2)
        turn_i, turn_x, turn_y = np.empty(n, np.int64), np.empty(n), np.empty(n)
        near, m = TK.walk(rows, flags, t, speed, lim2, np.ascontiguousarray(v_sense), self._reflect, p.rw_settle,
                          p.rw_blocked_ticks, p.v_max * (1.0 - 1e-9), self.ux, self.uy, self.speed, self.settled_at,
                          self.blocked, out[0], out[1], turn_i, turn_x, turn_y)
        turned = turn_i[:m].tolist()
        for j, i in enumerate(turned):  # blocked long enough ('reflect'): the blocked part reversed (rare)
            r = int(rows[i])
            rx, ry = float(turn_x[j]), float(turn_y[j])
            if rx * rx + ry * ry > 1e-12:
                self.turn(r, math.atan2(ry, rx))
                self.reflections[r] += 1
            self._settle(r, t)
            v = float(speed[i])
            out[0, i], out[1, i] = v * float(self.ux[r]), v * float(self.uy[r])
        if near or turned:  # at or above v_max, or turned: Firmware.step's exact check and scaling
            xs, ys = out[0].tolist(), out[1].tolist()
            for j in range(n) if near else turned:
                out[0, j], out[1, j] = checked_velocity(xs[j], ys[j], fws[j if sel is None else int(sel[j])], tick)
        return out.T

    def _settle(self, r: int, t: float) -> None:
        self.settled_at[r] = t + self.p.rw_settle
        self.blocked[r] = 0

    def turn(self, r: int, heading: float) -> None:
        self.heading[r] = heading
        self.ux[r], self.uy[r] = math.cos(heading), math.sin(heading)

    def write_back(self, k: int, w: RandomWalk) -> None:
        """Row k's walk into the robot's RandomWalk (Swarm.sync)."""
        w.heading, w._unit = float(self.heading[k]), (float(self.ux[k]), float(self.uy[k]))
        w.leg_end, w.settled_at, w.speed = float(self.leg_end[k]), float(self.settled_at[k]), float(self.speed[k])
        w.blocked_ticks = int(self.blocked[k])
        w.reflections += int(self.reflections[k])
        self.reflections[k] = 0


class ShapeFormation:
    """DSA-SF (agent/behaviours.DsaSF, Algorithm 1) for every robot of a Swarm: who is in the
    shape is one call of the shape function, who walks walks on WalkArrays (rules 1-2)."""

    def __init__(self, behaviours: Sequence[DsaSF], p: FirmwareParams) -> None:
        self.p = p
        self.schedule = shapes.schedule_or_default(p.shapes)
        self.fns = behaviours[0].fns if behaviours else []
        self.state = np.array([SF_STATES.index(b.state) for b in behaviours], np.int8)
        heads = [b._heading for b in behaviours]
        self.has_heading = np.array([h is not None for h in heads], np.bool_)
        """Whether each robot holds DsaSF._heading (the unit heading last commanded in the shape)."""
        self.hx = np.array([h[0] if h else 0.0 for h in heads], float)
        self.hy = np.array([h[1] if h else 0.0 for h in heads], float)
        self._keep = p.sf_alone == "keep"
        self._in_shape_only = p.sf_aggregate == "in_shape"

    def command(self, walk: WalkArrays, fb: FrameBatch, rows: np.ndarray, flags: np.ndarray, leg_over: list[int],
                p_xy: np.ndarray, converged: np.ndarray, carriers_in_view: dict[int, frozenset[int]], t: float,
                tick: int, fws: Sequence[Firmware]) -> tuple[np.ndarray, list[str]]:
        """DsaSF.command for the robots at `rows` (p_xy: their estimates, rows x and y; the
        carriers are not its concern): their velocities (n, 2), checked as Firmware.step
        checks them, and their states."""
        p = self.p
        n = len(rows)
        fn = self.fns[shapes.shape_at(self.schedule, p.shape_interval, t)]  # in force now, for every robot
        inside = np.zeros(n, np.bool_)
        conv = np.flatnonzero(converged)
        if len(conv):
            inside[conv] = np.asarray(fn(p_xy[0][conv], p_xy[1][conv]), np.bool_)
        code = np.where(inside, _IN_SHAPE, np.where(converged, _CONVERGED, _WALK)).astype(np.int8)
        self.state[rows] = code
        self.has_heading[rows[~inside]] = False  # out of the shape: no heading kept
        speed = np.full(n, p.v_fast)
        walks = ~inside
        out = np.empty((n, 2))
        if inside.any():
            self._in_shape(fn, fb, rows, p_xy, inside, walk, speed, walks, out, tick, fws)
        sel = np.flatnonzero(walks)
        if len(sel):
            out[sel] = walk.steer(fb, rows, flags, leg_over, t, tick, fws, speed[sel],
                                  None if len(sel) == n else sel)
        return out, [SF_STATES[c] for c in code.tolist()]

    def _in_shape(self, fn: Callable[[Any, Any], Any], fb: FrameBatch, rows: np.ndarray, p_xy: np.ndarray,
                  inside: np.ndarray, walk: WalkArrays, speed: np.ndarray, walks: np.ndarray, out: np.ndarray,
                  tick: int, fws: Sequence[Firmware]) -> None:
        """The robots in the shape: v_slow towards their neighbours' mean direction, or on
        alone (sf_alone: the heading kept, or marked in `walks` to walk at v_slow)."""
        p = self.p
        start, ids = fb.robot_start, fb.robot_id
        keep_nb = None  # the neighbours an in-shape robot aggregates towards, by sighting
        if self._in_shape_only and len(ids):
            counts = np.diff(start)
            at_x = np.repeat(p_xy[0], counts) + fb.robot_rel[:, 0]  # each sighting's estimate: p_robot + rel
            at_y = np.repeat(p_xy[1], counts) + fb.robot_rel[:, 1]
            keep_nb = np.asarray(fn(at_x, at_y), np.bool_).tolist()
        sl, idl = start.tolist(), ids.tolist()
        rx, ry = fb.robot_rel[:, 0].tolist(), fb.robot_rel[:, 1].tolist()
        v_slow = p.v_slow
        for i in np.flatnonzero(inside).tolist():
            r, me = int(rows[i]), fws[i].id
            ks = [k for k in range(sl[i], sl[i + 1]) if idl[k] != me and (keep_nb is None or keep_nb[k])]
            if ks:
                mx = sum([rx[k] for k in ks]) / len(ks)
                my = sum([ry[k] for k in ks]) / len(ks)
                heading = math.atan2(my, mx) + float(fws[i].rng.normal(0.0, p.shape_heading_noise))
                ux, uy = math.cos(heading), math.sin(heading)
            elif not self._keep:
                walks[i], speed[i] = True, v_slow
                continue
            elif self.has_heading[r]:
                ux, uy = float(self.hx[r]), float(self.hy[r])
            else:  # just entered the shape: the heading it came in on
                ux, uy = float(walk.ux[r]), float(walk.uy[r])
            self.hx[r], self.hy[r], self.has_heading[r] = ux, uy, True
            out[i] = checked_velocity(v_slow * ux, v_slow * uy, fws[i], tick)

    def write_back(self, k: int, b: DsaSF) -> None:
        """Row k's state and kept heading into the robot's DsaSF (Swarm.sync)."""
        b.state = SF_STATES[int(self.state[k])]
        b._heading = (float(self.hx[k]), float(self.hy[k])) if self.has_heading[k] else None



class KnowledgeSeek:
    """DSA-KE (agent/behaviours.DsaKE, Algorithm 2) for every robot of a Swarm: the robots
    that walk walk on WalkArrays; a converged robot picks its carrier from its own
    KnowledgeTable and keeps its DsaKE's `missing` (rule 2)."""

    def __init__(self, behaviours: Sequence[DsaKE], p: FirmwareParams) -> None:
        self.p = p
        self.state = np.array([KE_STATES.index(b.state) for b in behaviours], np.int8)

    def command(self, walk: WalkArrays, fb: FrameBatch, rows: np.ndarray, flags: np.ndarray, leg_over: list[int],
                p_xy: np.ndarray, converged: np.ndarray, carriers_in_view: dict[int, frozenset[int]], t: float,
                tick: int, fws: Sequence[Firmware]) -> tuple[np.ndarray, list[str]]:
        """DsaKE.command for the robots at `rows` (p_xy: their estimates, rows x and y;
        carriers_in_view by index): their velocities (n, 2), checked as Firmware.step checks
        them, and their states."""
        p = self.p
        n = len(rows)
        code = np.where(converged, _CONVERGED, _WALK).astype(np.int8)
        walks = np.ones(n, np.bool_)
        out = np.empty((n, 2))
        xs, ys = p_xy[0].tolist(), p_xy[1].tolist()
        for i in np.flatnonzero(converged).tolist():
            fw = fws[i]
            b: DsaKE = fw.behaviour  # type: ignore[assignment]  # KnowledgeSeek holds DSA-KE robots
            target = fw.knowledge.oldest()
            if target is None:
                continue
            e = fw.knowledge.entries[target]
            assert e is not None
            code[i] = _SEARCH
            if b.missing == (target, e.t_observed):
                continue
            dx, dy = e.mean[0] - xs[i], e.mean[1] - ys[i]
            d = math.hypot(dx, dy)
            if d < p.ke_verify_range and target not in carriers_in_view.get(i, ()):
                b.missing = (target, e.t_observed)  # close enough to see it, and it is not there
                continue
            code[i], walks[i] = _SEEK, False
            out[i] = (0.0, 0.0) if d < 1e-9 else checked_velocity(p.v_fast * dx / d, p.v_fast * dy / d, fw, tick)
        self.state[rows] = code
        sel = np.flatnonzero(walks)
        if len(sel):
            out[sel] = walk.steer(fb, rows, flags, leg_over, t, tick, fws, np.full(len(sel), p.v_fast),
                                  None if len(sel) == n else sel)
        return out, [KE_STATES[c] for c in code.tolist()]

    def write_back(self, k: int, b: DsaKE) -> None:
        """Row k's state into the robot's DsaKE (Swarm.sync; its `missing` is the object's own)."""
        b.state = KE_STATES[int(self.state[k])]
