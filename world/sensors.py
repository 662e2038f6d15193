"""Sensor models: noisy own velocity and noisy relative positions of robots and carriers.

Rules (docs/design.md section 3, paper Table 2):
1. v_sense = v_gt * N(1, sigma_velocity^2), the factor drawn independently per component
   (x and y) and per robot, every tick. So the odometry error grows with distance travelled
   (sigma_velocity per metre) and a robot at rest senses exactly zero velocity.
2. Robot j is sensed by robot i when |c_j - c_i| <= r_sense + radius (0.625 m at the defaults):
   its body comes within r_sense of i's centre. The same links carry radio (world/radio.py).
3. Carrier c is sensed when the distance from i's centre to c's square (its outline, or 0
   when inside it) is <= r_sense.
4. rel = centre_other - centre_own + N(0, sigma_position^2) per component, independently per
   directed sighting (i seeing j and j seeing i are two draws).
5. Dead robots are still bodies with tags: they are sensed, they just sense nothing.
6. The noise comes from the world's sensing seed only, split into a velocity stream and a
   position stream; draws happen every tick in a fixed order (velocity factors for all robots
   by id; then robot sightings sorted by (observer, target), then carrier sightings sorted by
   (observer, carrier)), whether or not frames() is asked for.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dsa.world.neighbours import DENSE_MAX, Links, neighbours, prepare, robot_links
from dsa.world.world_params import WorldParams

__all__ = ("DENSE_MAX", "Links", "NormalPool", "SenseResult", "Sensors", "carrier_distance", "robot_links")

@dataclass(slots=True)
class SenseResult:
    """What every robot senses at one tick; arrays in robot-id order."""

    v_sense: np.ndarray
    """(2n,) sensed velocities [m/s], flat: robot i is v_sense[2i], v_sense[2i+1]."""
    link: Links
    """Robot pairs with centre distance <= r_link (world/neighbours.py): the radio's range gate."""
    r_obs: np.ndarray
    """(k,) observer ids of robot sightings, sorted with r_tgt."""
    r_tgt: np.ndarray
    """(k,) sighted robot ids."""
    r_rel: np.ndarray
    """(k,) complex: noisy relative positions x + iy [m]."""
    r_start: np.ndarray
    """(n+1,) offsets: sightings of observer i are rows r_start[i]:r_start[i+1]."""
    c_obs: np.ndarray
    c_id: np.ndarray
    c_rel: np.ndarray
    """(m,) complex: noisy relative positions of carrier centres [m]."""
    c_start: np.ndarray


class NormalPool:
    """Normal draws loc + scale * N(0, 1) from one Generator, drawn in blocks, consumed in order.

    The values handed out follow the Generator's sequential stream whatever the block size:
    fewer calls into numpy per tick, the same numbers.
    """

    def __init__(self, rng: np.random.Generator, loc: float, scale: float, block: int = 8192) -> None:
        self.rng, self.loc, self.scale, self.block = rng, loc, scale, block
        self._buf = self._draw(block)
        self._i = 0

    def _draw(self, count: int) -> np.ndarray:
        z = self.rng.standard_normal(count)
        z *= self.scale
        z += self.loc
        return z

    def take(self, count: int) -> np.ndarray:
        """The next `count` values (a read-only use view; do not keep past the next take)."""
        i, j = self._i, self._i + count
        if j <= len(self._buf):
            self._i = j
            return self._buf[i:j]
        head = self._buf[i:]
        self._buf = self._draw(max(self.block, count - len(head)))
        self._i = count - len(head)
        return np.concatenate((head, self._buf[: self._i]))


def carrier_distance(pos: np.ndarray, carriers: np.ndarray, half_size: float) -> np.ndarray:
    """(n, m) distance [m] from robot centres (n, 2) to axis-aligned carrier squares (0 inside)."""
    dx = np.maximum(np.abs(pos[:, 0, None] - carriers[None, :, 0]) - half_size, 0.0)
    dy = np.maximum(np.abs(pos[:, 1, None] - carriers[None, :, 1]) - half_size, 0.0)
    return np.sqrt(dx * dx + dy * dy)


class Sensors:
    """The sensor models of every robot.

    Noise streams: the world's sensing Generator is split (SeedSequence.spawn) into a velocity
    stream and a position stream, each consumed in a fixed order every tick.
    """

    def __init__(self, p: WorldParams, seed: np.random.SeedSequence) -> None:
        self.p = p
        ss_v, ss_p = seed.spawn(2)
        self.v_factor = NormalPool(np.random.default_rng(ss_v), 1.0, p.sigma_velocity)
        self.pos_noise = NormalPool(np.random.default_rng(ss_p), 0.0, p.sigma_position)
        self._arange = np.arange(p.n_robots + 1)
        self._empty_i = np.zeros(0, dtype=np.intp)
        self._empty_c = np.zeros(0, dtype=np.complex128)
        self._zero_start = np.zeros(p.n_robots + 1, dtype=np.intp)
        self._half = 0.5 * p.carrier_size
        prepare(p.n_robots)
        self._views_of: np.ndarray | None = None
        self._views: tuple[np.ndarray, np.ndarray, np.ndarray] = ()  # type: ignore[assignment]  # filled by the first sense()

    def sense(self, pos: np.ndarray, vel: np.ndarray, carriers: np.ndarray) -> SenseResult:
        """Sense at ground-truth positions (n, 2), velocities (n, 2) and carrier centres (m, 2).

        pos rows must be contiguous (x, y) pairs (pos is viewed as complex).
        """
        p = self.p
        if pos is not self._views_of:  # the world passes the same live array every tick
            zc = pos.view(np.complex128)[:, 0]
            self._views = (zc, zc[None, :], zc[:, None])
            self._views_of = pos
        zc, zrow, zcol = self._views
        n = len(zc)
        v_sense = self.v_factor.take(2 * n).reshape(n, 2) * vel
        link, r_rel = neighbours(zc, p.r_link, views=(zrow, zcol))
        r_obs, r_tgt, r_start = link.obs, link.tgt, link.start
        r_rel += self.pos_noise.take(2 * len(r_obs)).view(np.complex128)
        if len(carriers):
            cc = np.ascontiguousarray(carriers).view(np.complex128)[:, 0]
            d = cc[None, :] - zcol  # d[i, c] = carrier c's centre - robot i's centre
            dx = np.abs(d.real)
            dx -= self._half
            np.maximum(dx, 0.0, out=dx)
            dy = np.abs(d.imag)
            dy -= self._half
            np.maximum(dy, 0.0, out=dy)
            seen = np.hypot(dx, dy) <= p.r_sense  # distance to the square (0 inside it)
            c_obs, c_id = seen.nonzero()
            c_rel = d[seen]
            c_rel += self.pos_noise.take(2 * len(c_obs)).view(np.complex128)
            c_start = c_obs.searchsorted(self._arange)
        else:
            c_obs = c_id = self._empty_i
            c_rel, c_start = self._empty_c, self._zero_start
        return SenseResult(v_sense.reshape(-1), link, r_obs, r_tgt, r_rel, r_start, c_obs, c_id, c_rel, c_start)
