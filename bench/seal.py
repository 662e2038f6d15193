"""What the tamper-evident tag (protocol/seal.py) costs: per frame, and on `dsa run`'s rtf.

    python bench/seal.py                      # per-frame figures, then dsa run with and without
    python bench/seal.py --runs 0             # per-frame figures only

Per frame: the median of --repeat CPU-time timings of seal + open of a real tick frame and command
(taken from a 10-robot run at t = 20 s), beside their msgpack encode + decode. Whole run:
`dsa run --json` (lockstep, 10 robots) alternately with and without `--no-seal`, --runs
times each, median rtf and CPU seconds per simulated second (world + agents) of each and
their ratios (same machine, same load, interleaved).
Prints one JSON object.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from dsa.agent.firmware import Firmware
from dsa.protocol import framecodec as fc
from dsa.protocol import (
    keys,
    seal,
)
from dsa.settings import make_settings
from dsa.world.core import World


def _sample_frames() -> tuple[object, object]:
    s = make_settings(seed=1, duration=20.0)
    w = World(s.world, s.seed)
    fws = {i: Firmware(i, s.seed, s.firmware) for i in w.robot_ids}
    frame = cmd = None
    for _ in range(s.n_ticks):
        frames = w.frames()
        cmds = {f.robot_id: fws[f.robot_id].step(f) for f in frames}
        frame, cmd = frames[0], cmds[0]
        w.step(cmds)
    return frame, cmd


def _per_call_ns(fn, n: int, repeat: int) -> float:
    out = []
    for _ in range(repeat):
        t0 = time.thread_time_ns()  # CPU time: the shared machine's load does not inflate it
        for _ in range(n):
            fn()
        out.append((time.thread_time_ns() - t0) / n)
    return statistics.median(out)


def per_frame(repeat: int) -> dict[str, float]:
    frame, cmd = _sample_frames()
    sl = seal.Seal(seal.new_secret(), seal.new_run_id())
    sender = seal.new_sender()
    tk, ck = keys.tick("default", 0), keys.cmd("default", 0)
    tb, cb = fc.encode_tick(frame), fc.encode_command(cmd)
    ts, cs = sl.seal(tk, frame.tick, tb), sl.seal(ck, cmd.tick, cb, sender)
    n = 20_000
    res = {
        "tick_frame_bytes": len(tb), "command_bytes": len(cb), "seal_overhead_bytes": seal.HEADER_BYTES,
        "seal_tick_ns": _per_call_ns(lambda: sl.seal(tk, 1, tb), n, repeat),
        "open_tick_ns": _per_call_ns(lambda: sl.open(tk, ts), n, repeat),
        "seal_command_ns": _per_call_ns(lambda: sl.seal(ck, 1, cb, sender), n, repeat),
        "open_command_ns": _per_call_ns(lambda: sl.open(ck, cs), n, repeat),
        "encode_tick_ns": _per_call_ns(lambda: fc.encode_tick(frame), n, repeat),
        "decode_tick_ns": _per_call_ns(lambda: fc.decode_tick(tb), n, repeat),
        "encode_command_ns": _per_call_ns(lambda: fc.encode_command(cmd), n, repeat),
        "decode_command_ns": _per_call_ns(lambda: fc.decode_command(cb), n, repeat),
    }
    # per robot-tick the world seals a frame and opens a command, the agent the other way round
    res["seal_per_robot_tick_us"] = (res["seal_tick_ns"] + res["open_tick_ns"] + res["seal_command_ns"]
                                     + res["open_command_ns"]) / 1000
    return res


def whole_run(runs: int, robots: int, duration: float) -> dict[str, object]:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    rtf: dict[str, list[float]] = {"sealed": [], "unsealed": []}
    cpu: dict[str, list[float]] = {"sealed": [], "unsealed": []}
    for _ in range(runs):
        for name, extra in (("sealed", []), ("unsealed", ["--no-seal"])):
            p = subprocess.run([sys.executable, "-m", "dsa.cli", "run", "--robots", str(robots), "--duration",
                                str(duration), "--json", "--no-progress", "--viewer", "none", *extra],
                               capture_output=True, text=True, cwd=ROOT, env=env, timeout=3600, check=True)
            r = json.loads(p.stdout)
            z = r["zenoh"]
            rtf[name].append(z["rtf"])
            cpu[name].append((z["cpu_world_run_s"] + z["cpu_agents_run_s"]) / r["simulated_s"])
            print(f"seal bench: {name} rtf {z['rtf']:.2f}, CPU s per simulated s {cpu[name][-1]:.3f}",
                  file=sys.stderr, flush=True)
    med = {k: statistics.median(v) for k, v in rtf.items()}
    mc = {k: statistics.median(v) for k, v in cpu.items()}
    return {"runs_each": runs, "robots": robots, "duration_s": duration, "rtf": rtf,
            "cpu_s_per_simulated_s": cpu,
            "rtf_median_sealed": med["sealed"], "rtf_median_unsealed": med["unsealed"],
            "rtf_ratio_sealed_over_unsealed": med["sealed"] / med["unsealed"],
            "cpu_ratio_sealed_over_unsealed": mc["sealed"] / mc["unsealed"]}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=7, help="timings per per-frame figure (median taken)")
    ap.add_argument("--runs", type=int, default=3, help="dsa run pairs (sealed, unsealed); 0: per-frame only")
    ap.add_argument("--robots", type=int, default=10)
    ap.add_argument("--duration", type=float, default=30.0, help="simulated seconds per dsa run")
    args = ap.parse_args(argv)
    out: dict[str, object] = {"per_frame": per_frame(args.repeat)}
    if args.runs > 0:
        out["dsa_run"] = whole_run(args.runs, args.robots, args.duration)
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
