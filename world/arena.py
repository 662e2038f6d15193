"""The physical arena: pymunk bodies for robots and walls, plus the kinematic carriers.

Rules:
1. pymunk is stepped single-threaded, once per tick, with fixed dt: bit-identical for the
   same inputs (docs/design.md section 8). All per-robot state goes through the batch API and
   numpy arrays in robot-id order; there is no per-body Python loop on the hot path.
2. Top-down friction (docs/design.md section 8): each robot has a PivotJoint and a GearJoint to
   the static body with max_bias 0 and max_force at the friction limit (mu m g, and
   mu m g r for spin). The drive is a proportional velocity controller with a feed-forward
   term equal to the friction limit along the commanded direction, so a robot settles at
   exactly the commanded velocity, and stops (friction plus controller) when commanded 0.
3. Carriers are NOT pymunk bodies: they are sensor-only axis-aligned squares kept in numpy,
   moved kinematically by the carrier model of docs/design.md section 3. Robots pass through them.
4. World coordinates: the arena is the square [-arena/2, arena/2]^2, y up.
5. What the senses read (docs/design.md section 3, paper Table 1): `vel_sensed` is the velocity
   that moved each robot over the last step. pymunk integrates positions before velocities,
   so the velocity it holds after a step is the one that will move the robot in the *next*
   step (one tick ahead of the motion); the velocity held before the step is the one that
   moved it, as Box2D's (velocities first) is after its step. `contacts` are the contacts
   that began in the last step: robot id -> unit normal from the obstacle towards the robot.
"""

from __future__ import annotations

import math

import numpy as np
import pymunk
import pymunk.batch as pb

from dsa.protocol.errors import SettingsError
from dsa.world.world_params import GRAVITY, WorldParams

_PLACE_BATCH = 64
_PLACE_BATCHES_PER_ROBOT = 200
_WALL_RADIUS = 0.05
_POS_VEL = pb.BodyFields.POSITION | pb.BodyFields.VELOCITY
_FORCE = pb.BodyFields.FORCE
_ROBOT_TYPE = 1
"""pymunk collision_type of robot disks (walls keep 0): the contact sense tells them apart."""


def _fit_message(p: WorldParams) -> str:
    """One line that says what to change when the robots cannot be placed."""
    r_eff = p.robot_radius + 0.5 * p.placement_gap
    need = math.sqrt(p.n_robots * math.pi * r_eff**2 / p.packing_fraction) + 2 * p.placement_gap
    need = max(need, p.robot_diameter + 2 * p.placement_gap + 0.1, p.arena + 0.1)
    need = math.ceil(need * 10) / 10
    return (f"{p.n_robots} robots do not fit a {p.arena:g} m arena: use --arena {need:.1f} or more, "
            f"or fewer --robots")


def place_robots(p: WorldParams, rng: np.random.Generator) -> np.ndarray:
    """Random non-overlapping start positions (n, 2) [m], at least placement_gap apart and from walls.

    Random sequential placement in batches of candidates; raises SettingsError (one line) when
    the robots cover more than packing_fraction of the arena, or cannot be placed in a bounded
    number of attempts.
    """
    n, r, gap = p.n_robots, p.robot_radius, p.placement_gap
    half = 0.5 * p.arena - r - gap
    r_eff = r + 0.5 * gap
    if half <= 0 or n * math.pi * r_eff**2 > p.packing_fraction * p.arena**2:
        raise SettingsError(_fit_message(p))
    min_d2 = (2 * r + gap) ** 2
    grid = _PlacedGrid(half, math.sqrt(min_d2))
    pts = np.empty((n, 2))
    for i in range(n):
        for _ in range(_PLACE_BATCHES_PER_ROBOT):
            cand = rng.uniform(-half, half, size=(_PLACE_BATCH, 2))
            if i == 0:
                pts[0] = cand[0]
                break
            px, py = grid.near(cand)  # (batch, m): every placed robot that could be too close
            dx = cand[:, 0, None] - px
            dy = cand[:, 1, None] - py
            ok = np.flatnonzero(((dx * dx + dy * dy) >= min_d2).all(axis=1))
            if ok.size:
                pts[i] = cand[ok[0]]
                break
        else:
            raise SettingsError(_fit_message(p))
        grid.add(pts[i])
    return pts


class _PlacedGrid:
    """The robots placed so far, bucketed in square cells a little wider than the minimum
    separation, so that a candidate is tested against the robots of its 3 x 3 cells only.

    Why: testing every candidate against every placed robot made placement O(n^2) (4.6 s for
    1000 robots). A robot outside those cells is more than the minimum separation away along
    an axis, so its squared distance passes the test whatever the rounding: the test on the
    neighbours alone (the same float expression, pair by pair) accepts exactly the
    candidates the full test accepts, and the same robots are placed.

    Only the occupied cells are stored (a dict from cell to row), so memory is O(robots)
    whatever the arena: a dense grid of a 5000 m arena would take 24 GiB.
    """

    SLOTS = 6
    """Robots per cell at most: the cells are about one separation wide (4 fit at most)."""
    FAR = 1e150
    """Coordinate of an empty slot: its squared distance to any candidate is +inf or huge."""

    def __init__(self, half: float, sep: float) -> None:
        self.cell = 1.01 * sep + 1e-12
        self.half = half
        self.side = math.ceil(2.0 * half / self.cell) + 3  # cells per row, one empty border all round
        self.xy = np.full((1, self.SLOTS, 2), self.FAR)  # row 0: the empty cell
        self.count: list[int] = [0]
        self._row_of_key: dict[int, int] = {}
        self._off = np.array([-1, 0, 1])

    def _cells(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        c = np.floor((xy + self.half) / self.cell).astype(np.int64) + 1
        return c[..., 0], c[..., 1]

    def _rows(self, key: np.ndarray) -> np.ndarray:
        """Row in xy of each cell key; 0 (the empty row) for a cell nobody occupies."""
        get = self._row_of_key.get
        return np.array([get(k, 0) for k in key.ravel().tolist()], dtype=np.intp).reshape(key.shape)

    def near(self, cand: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        cx, cy = self._cells(cand)
        gx = (cx[:, None] + self._off[None, :])[:, :, None]  # (b, 3, 1)
        gy = (cy[:, None] + self._off[None, :])[:, None, :]  # (b, 1, 3)
        block = self.xy[self._rows(gx * self.side + gy)].reshape(len(cand), -1, 2)  # (b, 9 * SLOTS, 2)
        return block[:, :, 0], block[:, :, 1]

    def add(self, pt: np.ndarray) -> None:
        cx, cy = self._cells(pt)
        key = int(cx) * self.side + int(cy)
        row = self._row_of_key.get(key, 0)
        if row == 0:  # a new cell
            row = self._row_of_key[key] = len(self.count)
            if row >= len(self.xy):  # room for twice as many cells
                self.xy = np.concatenate([self.xy, np.full(self.xy.shape, self.FAR)])
            self.count.append(0)
        k = self.count[row]
        if k >= self.SLOTS:
            raise RuntimeError("placement grid cell overflow")  # cannot happen: cells hold <= 4
        self.xy[row, k] = pt
        self.count[row] = k + 1


class BodyIO:
    """Forces in from one numpy array, positions and velocities out into another, every tick.

    Why: pymunk.batch.get/set_space_bodies build their descriptor on every call and the getter
    copies out of a native array of its own; at 60 Hz that was 6 of the ~60 us of a world
    tick. With pymunk's cffi handles (pymunk._chipmunk, pymunk >= 7) the descriptors are
    built once and the native arrays *are* our numpy buffers: no allocation and no copy.
    The same batch iterators run, so the numbers are the same (tests/test_world_arena.py
    checks against the public API). If a pymunk release moves those handles, the public
    batch API is used instead.

    pymunk's getter appends to a growable native array and would realloc() it when full,
    which must never happen to numpy's memory: `pos_vel` is given twice the rows the
    bodies need, and a read that finds a different number of bodies raises.
    """

    def __init__(self, space: pymunk.Space, forces: np.ndarray, pos_vel: np.ndarray,
                 use_internals: bool = True) -> None:
        """forces: (2 per body,) in native body order, static body included; pos_vel: (8 per body,)."""
        self.space, self.pos_vel = space, pos_vel
        self._set = pb.Buffer()
        self._set.set_float_buf(forces)
        self._get = pb.Buffer()
        self.fast = False
        if not use_internals:
            return
        try:
            from pymunk._chipmunk import ffi, lib

            self._get.set_float_buf(pos_vel)
            self._lib, self._cspace = lib, space._space
            self._set_fn = ffi.addressof(lib, "pmSpaceBodySetIteratorFuncBatched")
            self._get_fn = ffi.addressof(lib, "pmSpaceBodyGetIteratorFuncBatched")
            self._set_data = self._batched_data(ffi, _FORCE, self._set)
            self._get_data = self._batched_data(ffi, _POS_VEL, self._get)
            self._set_arr, self._get_arr = self._set._float_arr, self._get._float_arr
            self._n_floats = 2 * len(forces)  # what one read writes: 4 floats for each body's 2 forces
            if 2 * self._n_floats > len(pos_vel):
                raise ValueError("pos_vel needs room for twice the bodies' positions and velocities")
            self.fast = True
        except (ImportError, AttributeError):  # pragma: no cover - depends on the pymunk release
            self._get = pb.Buffer()

    @staticmethod
    def _batched_data(ffi, fields: pb.BodyFields, buf: pb.Buffer):
        data = ffi.new("pmBatchedData *")
        data.fields = fields.value
        data.floatArray = buf._float_arr
        data.intArray = buf._int_arr
        return data

    def write(self) -> None:
        """Set every body's force from `forces` (native body order)."""
        if not self.fast:
            pb.set_space_bodies(self.space, _FORCE, self._set)
            return
        arr = self._set_arr
        num, arr.num = arr.num, 0  # the setter reads from the start of the array
        self._lib.cpSpaceEachBody(self._cspace, self._set_fn, self._set_data)
        arr.num = num

    def read(self) -> None:
        """Copy every body's position and velocity into `pos_vel` (native body order)."""
        if not self.fast:
            self._get.clear()
            pb.get_space_bodies(self.space, _POS_VEL, self._get)
            got = np.frombuffer(self._get.float_buf(), dtype=np.float64)
            self.pos_vel[:len(got)] = got
            return
        self._get_arr.num = 0  # the getter appends: write from the start, into pos_vel
        self._lib.cpSpaceEachBody(self._cspace, self._get_fn, self._get_data)
        if self._get_arr.num != self._n_floats:
            raise RuntimeError("bodies were added to or removed from the space: BodyIO reads a fixed set")


class Arena:
    """pymunk space with walls and n robot disks; state as numpy arrays in robot-id order."""

    def __init__(self, p: WorldParams, rng: np.random.Generator) -> None:
        self.p = p
        n = p.n_robots
        space = pymunk.Space(threaded=False)
        space.gravity = (0.0, 0.0)
        space.damping = 1.0
        space.iterations = p.solver_iterations
        space.collision_slop = p.collision_slop
        self.space = space
        static = space.static_body

        h = 0.5 * p.arena + _WALL_RADIUS  # inner face of each wall exactly at +-arena/2
        corners = [(-h, -h), (h, -h), (h, h), (-h, h)]
        for a, b in zip(corners, corners[1:] + corners[:1]):
            wall = pymunk.Segment(static, a, b, _WALL_RADIUS)
            wall.elasticity = 0.0
            wall.friction = 0.0
            space.add(wall)

        start = place_robots(p, rng)
        r = p.robot_radius
        f_lim = p.friction * p.robot_mass * GRAVITY
        self.friction_limit = f_lim
        self.bodies: list[pymunk.Body] = []
        self._robot_of: dict[pymunk.Shape, int] = {}
        for i in range(n):
            body = pymunk.Body(p.robot_mass, pymunk.moment_for_circle(p.robot_mass, 0.0, r))
            body.position = (float(start[i, 0]), float(start[i, 1]))
            shape = pymunk.Circle(body, r)
            shape.elasticity = 0.0
            shape.friction = 0.0
            shape.collision_type = _ROBOT_TYPE
            pivot = pymunk.PivotJoint(static, body, (0.0, 0.0), (0.0, 0.0))
            pivot.max_bias = 0.0
            pivot.max_force = f_lim
            gear = pymunk.GearJoint(static, body, 0.0, 1.0)
            gear.max_bias = 0.0
            gear.max_force = f_lim * r
            space.add(body, shape, pivot, gear)
            self.bodies.append(body)
            self._robot_of[shape] = i

        # The batch API lists bodies in native order: the robots in insertion order, then the
        # static body. We rely on that (checked here) to move whole arrays without permuting.
        buf = pb.Buffer()
        pb.get_space_bodies(space, pb.BodyFields.BODY_ID, buf)
        ids = list(memoryview(buf.int_buf()).cast("P"))
        if ids[:n] != [b.id for b in self.bodies]:
            raise RuntimeError("pymunk batch API does not list the robots first, in order")
        self._n_native = len(ids)
        self._force_native = np.zeros((self._n_native, 2))  # pymunk reads the forces from here
        self._force_c = self._force_native[:n].view(np.complex128)[:, 0]
        # pymunk writes positions and velocities into this (twice the rows: see BodyIO).
        self._pv_native = np.zeros((2 * self._n_native, 4))
        self._io = BodyIO(space, self._force_native.reshape(-1), self._pv_native.reshape(-1))
        self._mk = p.robot_mass * p.k_velocity
        # |v_cmd - v| up to this keeps |m k dv + ff| within max_drive_force: no clamp needed.
        self._dv_free = max(0.0, (p.max_drive_force - f_lim) / self._mk)
        self._pv = self._pv_native[:n]
        self.pos = self._pv[:, 0:2]
        """Robot centres (n, 2) [m; world frame], robot-id order (a live view: copy to keep)."""
        self.vel = self._pv[:, 2:4]
        """Robot velocities (n, 2) [m/s; world frame] (a live view: copy to keep)."""
        self.pos_c = self.pos.view(np.complex128)[:, 0]
        """Robot centres as x + iy (a live view)."""
        self._vel_c = self.vel.view(np.complex128)[:, 0]
        self.cmd = np.zeros((n, 2))
        """Commanded velocities (n, 2) [m/s], already clamped: set with set_command."""
        self._cmd_c = self.cmd.view(np.complex128)[:, 0]
        self._ff = np.zeros((n, 2))
        self._ff_c = self._ff.view(np.complex128)[:, 0]
        self._last: list[tuple[float, float]] = [(0.0, 0.0)] * n
        self._v_max = p.v_max
        self._vel_moved = np.zeros((n, 2))
        self.vel_sensed = self._vel_moved if p.velocity_sensor == "moved" else self.vel
        """What the velocity sensor reads (n, 2) [m/s; world frame] (a live view): with
        velocity_sensor 'moved' (default) the velocity that moved each robot over the last
        step; 'post_step' is pymunk's velocity after the step, one tick ahead (rule 5)."""
        self.contacts: dict[int, tuple[float, float]] = {}
        """Contacts that began in the last step: robot id -> unit normal, obstacle to robot."""
        self._contact_sum: dict[int, tuple[float, float]] = {}
        space.on_collision(_ROBOT_TYPE, None, begin=self._on_begin)
        self._read()

    def _on_begin(self, arbiter: pymunk.Arbiter, space: pymunk.Space, data) -> None:
        """A contact began: note its normal for each robot in it (pymunk's normal points a -> b)."""
        a, b = arbiter.shapes
        n = arbiter.normal
        acc = self._contact_sum
        for shape, sign in ((a, -1.0), (b, 1.0)):
            rid = self._robot_of.get(shape)
            if rid is not None:
                x, y = acc.get(rid, (0.0, 0.0))
                acc[rid] = (x + sign * n.x, y + sign * n.y)

    def _clamp(self, vx: float, vy: float) -> tuple[float, float, float]:
        """(vx, vy, |v|^2) clamped to v_max; non-finite becomes 0."""
        s2 = vx * vx + vy * vy
        vm = self._v_max
        if not s2 <= vm * vm:  # also true for NaN
            if math.isfinite(vx) and math.isfinite(vy):
                k = vm / math.hypot(vx, vy)
                vx, vy = vx * k, vy * k
                s2 = vx * vx + vy * vy
            else:
                vx = vy = 0.0
                s2 = 0.0
        return vx, vy, s2

    def set_command(self, rid: int, vx: float, vy: float) -> None:
        """Commanded velocity of one robot, clamped to v_max; non-finite becomes 0."""
        s2 = vx * vx + vy * vy
        if not s2 <= self._v_max * self._v_max:  # also true for NaN
            vx, vy, s2 = self._clamp(vx, vy)
        if self._last[rid] == (vx, vy):
            return
        self._last[rid] = (vx, vy)
        self.cmd[rid] = (vx, vy)
        # Feed-forward: the friction limit along the commanded direction.
        k = self.friction_limit / math.sqrt(s2) if s2 > 0.0 else 0.0
        self._ff[rid] = (vx * k, vy * k)

    def set_commands(self, rids: np.ndarray, v: np.ndarray) -> None:
        """set_command for the robots rids (distinct) at once, v (len(rids), 2): the same
        floats (the clamp, sqrt and the divisions are IEEE operations either way)."""
        vx, vy = v[:, 0], v[:, 1]
        s2 = vx * vx + vy * vy
        vm = self._v_max
        over = ~(s2 <= vm * vm)
        if over.any():  # rare: the firmware clamps already
            v, s2 = v.copy(), s2.copy()
            for k in over.nonzero()[0].tolist():
                x, y, s2[k] = self._clamp(float(v[k, 0]), float(v[k, 1]))
                v[k] = (x, y)
        changed = (self.cmd[rids] != v).any(axis=1)
        if not changed.any():
            return
        rids, v, s2 = rids[changed], v[changed], s2[changed]
        self.cmd[rids] = v
        root = np.sqrt(s2)
        k = np.divide(self.friction_limit, root, out=np.zeros_like(root), where=s2 > 0.0)
        self._ff[rids] = v * k[:, None]
        last = self._last
        for rid, xy in zip(rids.tolist(), v.tolist()):
            last[rid] = (xy[0], xy[1])

    def teleport(self, pos: np.ndarray, vel: np.ndarray | None = None) -> None:
        """Put the robots at pos (n, 2) with velocities vel (default 0): for tests and scripts."""
        pos = np.asarray(pos, dtype=np.float64).reshape(len(self.bodies), 2)
        vel = np.zeros_like(pos) if vel is None else np.asarray(vel, dtype=np.float64).reshape(pos.shape)
        for body, (x, y), (vx, vy) in zip(self.bodies, pos.tolist(), vel.tolist()):
            body.position = (x, y)
            body.velocity = (vx, vy)
            body.angle = 0.0
            body.angular_velocity = 0.0
            self.space.reindex_shapes_for_body(body)
        self._read()
        self._vel_moved[:] = vel
        self.contacts = {}

    def _read(self) -> None:
        self._io.read()

    def forces(self) -> np.ndarray:
        """Drive force (n, 2) [N]: m k (v_cmd - v) + feed-forward, limited to max_drive_force."""
        f = self._force_c
        np.subtract(self._cmd_c, self._vel_c, out=f)
        if np.maximum.reduce(np.abs(f)) > self._dv_free:  # .max() less its Python wrapper
            f *= self._mk
            f += self._ff_c
            mag = np.abs(f)
            over = mag > self.p.max_drive_force
            f[over] *= self.p.max_drive_force / mag[over]
        else:
            f *= self._mk
            f += self._ff_c
        return self._force_native[: len(f)]

    def step(self) -> None:
        """Apply the drive for the current commands and advance one tick; refresh pos and vel,
        the sensed velocity and the contacts that began in this step."""
        self.forces()  # written straight into the buffer pymunk reads
        self._io.write()
        np.copyto(self._vel_moved, self.vel)  # the velocity this step moves the robots with
        acc = self._contact_sum
        acc.clear()
        self.space.step(self.p.dt)
        self._read()
        if acc:
            out = {}
            for rid in sorted(acc):
                x, y = acc[rid]
                norm = math.hypot(x, y)
                if norm > 1e-9:  # two opposite contacts at once cancel: no direction to reflect in
                    out[rid] = (x / norm, y / norm)
            self.contacts = out
        elif self.contacts:
            self.contacts = {}


class Carriers:
    """Sensor-only square carriers and their motion model (docs/design.md section 3).

    With aggregate mean speed v_agg and n carriers, one randomly picked carrier at a time moves
    in a straight line to a target carrier_move_distance away in a random direction (kept
    inside the arena), at speed v_agg * n; when it arrives the next one is picked (it may be
    the same carrier again). The mean speed over all carriers is therefore v_agg. v_agg = 0:
    static carriers.
    """

    def __init__(self, p: WorldParams, place_rng: np.random.Generator, move_rng: np.random.Generator) -> None:
        self.p = p
        self.n = p.n_carriers
        self.half_size = 0.5 * p.carrier_size
        self.bound = 0.5 * p.arena - self.half_size  # centre stays within [-bound, bound]^2
        self.speed = p.carrier_v_agg * self.n
        self._rng = move_rng
        self.pos = self._place(place_rng)
        self.moving: int = -1
        """Index of the carrier now moving, -1 if none."""
        self.target = np.zeros(2)
        self.moves_completed = 0
        if self.n and self.speed > 0:
            self._pick()

    def _place(self, rng: np.random.Generator) -> np.ndarray:
        n, b = self.n, self.bound
        pts = np.empty((n, 2))
        sep = self.p.carrier_size + 0.05  # axis-aligned squares then never overlap at start
        for i in range(n):
            for _ in range(_PLACE_BATCHES_PER_ROBOT):
                cand = rng.uniform(-b, b, size=(_PLACE_BATCH, 2))
                if i == 0:
                    pts[0] = cand[0]
                    break
                cheb = np.maximum(np.abs(cand[:, 0, None] - pts[None, :i, 0]),
                                  np.abs(cand[:, 1, None] - pts[None, :i, 1]))
                ok = np.flatnonzero((cheb >= sep).all(axis=1))
                if ok.size:
                    pts[i] = cand[ok[0]]
                    break
            else:
                raise SettingsError(
                    f"{n} carriers of {self.p.carrier_size:g} m do not fit a {self.p.arena:g} m arena: "
                    f"use a larger --arena or fewer --carriers")
        return pts

    def _pick(self) -> None:
        i = int(self._rng.integers(self.n))
        d = self.p.carrier_move_distance
        start = self.pos[i]
        for _ in range(100):
            a = self._rng.uniform(0.0, 2.0 * math.pi)
            tgt = start + d * np.array([math.cos(a), math.sin(a)])
            if np.all(np.abs(tgt) <= self.bound):
                break
        else:
            # Towards the farthest corner of the allowed square: always has a point d away.
            corner = np.where(start >= 0, -self.bound, self.bound)
            u = corner - start
            tgt = start + d * u / math.hypot(*u)
        self.moving = i
        self.target = tgt

    def step(self, dt: float) -> None:
        if self.moving < 0:
            return
        i = self.moving
        delta = self.target - self.pos[i]
        dist = math.hypot(delta[0], delta[1])
        stride = self.speed * dt
        if dist <= stride * (1.0 + 1e-9):  # arrive without a rounding-error extra tick
            self.pos[i] = self.target
            self.moves_completed += 1
            self._pick()
        else:
            self.pos[i] = self.pos[i] + delta * (stride / dist)
