"""Cost of the Zenoh frame codec (protocol/framecodec.py, msgspec) on real frames.

Why: every robot's tick frame and command cross the codec on every tick of `dsa run`, twice
(encode on one side, decode on the other), so its microseconds add up to a share of the
real-time factor beside the firmware's. The frames are taken from a 10-robot in-process run
at 20 s (so they carry sightings and radio packets), and every one is checked to round-trip.

    python bench/codec.py            # median over 5 repeats of 2000 calls, per call [us]
"""

from __future__ import annotations

import argparse
import statistics
import timeit

from dsa.agent.firmware import Firmware
from dsa.protocol import framecodec
from dsa.settings import make_settings
from dsa.world.core import World


def frames_and_commands(seconds: float = 20.0):
    s = make_settings(seed=1, duration=seconds, robots=10, arena=5.0)
    w = World(s.world, s.seed)
    fws = {i: Firmware(i, s.seed, s.firmware) for i in w.robot_ids}
    for _ in range(s.n_ticks):
        cmds = {f.robot_id: fws[f.robot_id].step(f) for f in w.frames()}
        w.step(cmds)
    frames = w.frames()
    return frames, [fws[f.robot_id].step(f) for f in frames]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--number", type=int, default=2000, help="calls per repeat")
    ap.add_argument("--repeat", type=int, default=5)
    a = ap.parse_args(argv)
    frames, cmds = frames_and_commands()
    tick_bytes = [framecodec.encode_tick(f) for f in frames]
    cmd_bytes = [framecodec.encode_command(c) for c in cmds]
    assert [framecodec.decode_tick(b) for b in tick_bytes] == frames
    assert [framecodec.decode_command(b) for b in cmd_bytes] == cmds
    n = len(frames)
    cases = {
        "encode_tick": lambda: [framecodec.encode_tick(f) for f in frames],
        "decode_tick": lambda: [framecodec.decode_tick(b) for b in tick_bytes],
        "encode_command": lambda: [framecodec.encode_command(c) for c in cmds],
        "decode_command": lambda: [framecodec.decode_command(b) for b in cmd_bytes],
        "encode_tick_batch (10 robots)": lambda: framecodec.encode_tick_batch(frames),
        "decode_tick_batch (10 robots)": lambda: framecodec.decode_tick_batch(framecodec.encode_tick_batch(frames)),
    }
    print(f"framecodec, {n} robots' frames at t = 20 s: {sum(map(len, tick_bytes)) / n:.0f} B per tick frame, "
          f"{sum(map(len, cmd_bytes)) / n:.0f} B per command")
    for name, fn in cases.items():
        per = n if not name.endswith("(10 robots)") else 1
        times = timeit.repeat(fn, number=max(1, a.number // per), repeat=a.repeat)
        us = statistics.median(times) / max(1, a.number // per) / per * 1e6
        unit = "per frame" if per == n else "per batch"
        print(f"  {name:32s} {us:7.2f} us {unit}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
