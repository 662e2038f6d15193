"""Measure the world's own per-tick cost: physics + sensing + radio + metrics + TickFrames.

Drives World with stand-in robots (no firmware, no agent/ import): DSA-RW-like commands
(0.5 m/s in a random direction, redrawn every max(0.1, N(2, 1)) s), and every 0.1 s, on its own
phase, each robot sends a naive GBP request (5 timesteps, 32 bytes) to one robot it senses and
answers every request it receives with a 10-item response (172 bytes): the paper's traffic
pattern. Only the CPU time (thread_time) spent inside World.frames() and World.step() is counted; the best 500-tick
stretch is reported too, as the machine may be shared.

    dsa bench world-tick --robots 10 --arena 5 --ticks 6000
    dsa bench world-tick --robots 150 --arena 7.5 --ticks 3000
"""

from __future__ import annotations

import math
import time

import numpy as np

from dsa.bench import Flags
from dsa.protocol import wire
from dsa.protocol.frames import Command, ObjectKind, Packet, Telemetry
from dsa.world.core import World
from dsa.world.world_params import WorldParams


def measure(n_robots: int, arena: float, ticks: int, seed: int = 1, n_carriers: int = 0) -> dict[str, float]:
    """The world's CPU time per tick [us] (mean and best 500-tick stretch), bandwidth and packets."""
    p = WorldParams(n_robots=n_robots, arena=arena, n_carriers=n_carriers)
    world = World(p, seed)
    rng = np.random.default_rng(seed + 1000)
    n = n_robots
    req = wire.encode(wire.GbpRequest(0, 0, 0, (1, 2, 3, 4, 5)))
    item = wire.WireItem(1, (0.1, 0.2), 4.0)
    resp = wire.encode(wire.GbpResponse(0, 0, 0, (item,) * 5, (item,) * 5))
    phase = rng.integers(0, 6, n)
    vel = [(0.0, 0.0)] * n
    until = np.zeros(n)
    offset = (1.0, -2.0)
    spent = 0.0
    chunks: list[float] = []
    chunk_start = 0.0
    for k in range(ticks):
        if k % 500 == 0 and k:
            chunks.append((spent - chunk_start) / 500)
            chunk_start = spent
        t0 = time.thread_time()
        frames = world.frames()
        spent += time.thread_time() - t0
        gt = world.ground_truth()["positions"] if k % 60 == 0 else None
        cmds = {}
        t = world.t
        for f in frames:
            i = f.robot_id
            if t >= until[i]:
                a = rng.uniform(0, 2 * math.pi)
                vel[i] = (0.5 * math.cos(a), 0.5 * math.sin(a))
                until[i] = t + max(0.1, rng.normal(2.0, 1.0))
            tx = [Packet(i, pk.src, resp) for pk in f.rx if pk.payload[0] == wire.MessageType.GBP_REQUEST]
            if k % 6 == phase[i]:
                near = [s.id for s in f.sightings if s.kind == ObjectKind.ROBOT]
                if near:
                    tx.append(Packet(i, near[int(rng.integers(len(near)))], req))
            if gt is not None:
                p_rob = (float(gt[i, 0]) - offset[0], float(gt[i, 1]) - offset[1])
                tel = Telemetry(p_rob, 0.05, False, 0, None, 100 * k, 10 * k, 10, 20, "walk")
            else:
                tel = None
            cmds[i] = Command(i, f.tick, vel[i], tuple(tx), tel)
        t0 = time.thread_time()
        world.step(cmds)
        spent += time.thread_time() - t0
    res = world.results()
    return {"us_per_tick": spent / ticks * 1e6,
            "best_us_per_tick": (min(chunks) if chunks else spent / ticks) * 1e6,
            "bandwidth": res["bandwidth_bytes_per_s_per_robot"],
            "packets": res["packets_sent"]}


def run(args: Flags) -> int:
    """`dsa bench world-tick`: one measurement, printed."""
    r = measure(args.robots, args.arena, args.ticks, args.seed, args.carriers)
    print(f"{args.robots} robots, {args.arena:g} m, {args.carriers} carriers: world {r['us_per_tick']:.1f} us/tick "
          f"(best 500-tick stretch {r['best_us_per_tick']:.1f}) "
          f"({r['packets']} packets, {r['bandwidth']:.0f} B/s/robot delivered)")
    return 0
