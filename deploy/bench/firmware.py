"""`dsa bench firmware`: the cost of one Firmware.step, full window, three neighbours.

Four robots in mutual range on the null world (deploy/runners/loopback.py), so each has a full
window of n_window variables, an outward factor per neighbour per timestep and an exchange
every t_message. After a warm-up we time robot 0's step alone, tick by tick, and report
medians: over every tick, over the ticks that run the GBP iteration and exchange, and over
the timestep-boundary ticks that create a variable.
"""

from __future__ import annotations

import json
import statistics
import sys
import time

from dsa.agent.firmware import Firmware
from dsa.agent.firmware_params import FirmwareParams
from dsa.bench import Flags
from dsa.protocol.frames import Command, TickFrame
from dsa.runners.loopback import HZ, Loopback


class _Timed:
    """Robot 0's firmware, its steps timed and classified (a wrapper, not a patched method: a
    compiled Firmware (tools/native.py) has no instance attributes to patch)."""

    def __init__(self, fw: Firmware, timed: list[tuple[int, str]]) -> None:
        self.fw, self.timed = fw, timed

    def step(self, frame: TickFrame) -> Command:
        t0 = time.perf_counter_ns()
        cmd = self.fw.step(frame)
        dt = time.perf_counter_ns() - t0
        kind = "boundary" if frame.tick % int(HZ * self.fw.p.t_node) == 0 else (
            "iteration" if cmd.tx else "plain")
        self.timed.append((dt, kind))
        return cmd


def run(args: Flags) -> int:
    from dsa.shells.server_settings import check_duration

    check_duration(args.seconds, "--seconds")
    if not (0 <= args.warmup <= 3600):
        from dsa.protocol.errors import SettingsError
        raise SettingsError(f"--warmup must be between 0 and 3600 s, not {args.warmup}")
    pos = {0: (0.0, 0.0), 1: (0.35, 0.0), 2: (0.0, 0.35), 3: (-0.3, -0.2)}
    sees = {i: tuple(j for j in pos if j != i) for i in pos}
    lb = Loopback(pos, sees, FirmwareParams(n_robots=4), seed=1)
    lb.run(args.warmup)
    fw0 = lb.fw[0]
    timed: list[tuple[int, str]] = []
    lb.fw[0] = _Timed(fw0, timed)  # type: ignore[assignment]  # time this one robot's steps
    lb.run(args.seconds)
    us = lambda xs: statistics.median(xs) / 1000 if xs else None  # noqa: E731
    res = {
        "variables": fw0.graph.n_variables,
        "factors": fw0.graph.n_factors,
        "neighbours": 3,
        "ticks": len(timed),
        "median_step_us": us([d for d, _ in timed]),
        "median_plain_tick_us": us([d for d, k in timed if k == "plain"]),
        "median_iteration_tick_us": us([d for d, k in timed if k == "iteration"]),
        "median_boundary_tick_us": us([d for d, k in timed if k == "boundary"]),
    }
    if args.json:
        print(json.dumps(res))
    else:
        print(f"Firmware.step, robot with {res['variables']} variables, {res['factors']} factors, 3 neighbours "
              f"({res['ticks']} ticks)")
        for k in ("median_step_us", "median_plain_tick_us", "median_iteration_tick_us", "median_boundary_tick_us"):
            print(f"  {k:28s} {res[k]:8.1f}")
    print("done", file=sys.stderr)
    return 0
