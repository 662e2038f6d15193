"""How fast do random walkers meet? t_met_half without physics, for two wall readings.

Evidence for docs/convergence.md: the paper's t_conv < 60 s needs robots that meet half the
swarm within about 25-30 s. This script strips everything but kinematics: N walkers at
v_fast on DSA-RW legs of max(0.1, N(2, 1)) s in a square arena, sensing each other within
r_sense + body radius, and reports the median t_met_half ("more than half the swarm met")
when walkers (a) reflect off walls like billiard balls, (b) slide along / press against walls
until their leg ends. Robots pass through each other here (no robot-robot collisions).

    python bench/encounters.py --seeds 20
"""

from __future__ import annotations

import argparse

import numpy as np

from dsa.protocol import paper


def t_met_half(seed: int, walls: str, n: int, arena: float, t_max: float, hz: float = 60.0) -> float:
    rng = np.random.default_rng(seed)
    r = paper.ROBOT_DIAMETER / 2
    lo, hi = -arena / 2 + r, arena / 2 - r
    reach = paper.R_SENSE + r
    pos = rng.uniform(lo, hi, (n, 2))
    head = rng.uniform(-np.pi, np.pi, n)
    leg = np.maximum(paper.RW_DURATION_MIN, rng.normal(paper.RW_DURATION_MEAN, paper.RW_DURATION_SD, n))
    met = np.zeros((n, n), bool)
    out = np.full(n, np.nan)
    dt = 1.0 / hz
    for k in range(int(t_max * hz)):
        d = np.linalg.norm(pos[:, None] - pos[None], axis=2)
        close = d <= reach
        np.fill_diagonal(close, False)
        met |= close
        newly = np.isnan(out) & (met.sum(1) > n / 2)
        out[newly] = k * dt
        if not np.isnan(out).any():
            break
        leg -= dt
        ch = leg <= 0
        head[ch] = rng.uniform(-np.pi, np.pi, ch.sum())
        leg[ch] = np.maximum(paper.RW_DURATION_MIN, rng.normal(paper.RW_DURATION_MEAN, paper.RW_DURATION_SD, ch.sum()))
        pos += paper.V_FAST * np.stack([np.cos(head), np.sin(head)], 1) * dt
        if walls == "reflect":
            for ax in (0, 1):
                for side, bound in ((pos[:, ax] < lo, lo), (pos[:, ax] > hi, hi)):
                    pos[side, ax] = 2 * bound - pos[side, ax]
                    head[side] = (np.pi - head[side]) if ax == 0 else -head[side]
        else:
            np.clip(pos, lo, hi, out=pos)
    return float(np.nanmedian(out))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--robots", type=int, default=paper.DEFAULT_ROBOTS)
    ap.add_argument("--arena", type=float, default=paper.DEFAULT_ARENA)
    ap.add_argument("--t-max", type=float, default=300.0)
    a = ap.parse_args()
    print(f"t_met_half, kinematics only: {a.robots} walkers, {a.arena:g} m arena, {a.seeds} seeds")
    for walls in ("reflect", "slide"):
        xs = [t_met_half(s, walls, a.robots, a.arena, a.t_max) for s in range(a.seeds)]
        print(f"  walls {walls:8s} median {np.median(xs):6.1f} s   [p25 {np.percentile(xs, 25):.1f}, "
              f"p75 {np.percentile(xs, 75):.1f}]")


if __name__ == "__main__":
    main()
