"""Where a lockstep tick of `dsa run` goes, in CPU time: our code's parts, Zenoh's, the rest.

Why: `dsa run` with one agent process per robot is bound by the CPU of the two cores it
shares (the world and ten agents take turns on them), so its real-time factor is set by
the sum of every process's CPU per tick. This splits that sum:

- our own per-tick work, measured here in one process on the frames of a real 10-robot run
  (the same calls the world and the agents make, in the same order, without Zenoh): the
  world building the frames and stepping, the codec (protocol/framecodec.py) and the seal
  (protocol/seal.py) on both sides, and the firmware;
- Zenoh's per-message cost (the receive thread's wake-up, the GIL hand-over to the Python
  callback, the put, the world's wait for the last command): the floor
  (deploy/bench/floor.py), the same lockstep handshake with opaque payloads and nothing else;
- what `dsa run` itself spent, world and agents, from its own rusage, in the same sitting,
  run alternately with the floor.

The rest (`dsa run` minus floor minus our parts) is what neither measures: the agent's
Python shell around the firmware, the world's bookkeeping per command, the cost of the
larger working set on the caches, and the share of any other load.

    python bench/zenoh_split.py                   # parts only (in-process, a few seconds)
    python bench/zenoh_split.py --zenoh 3         # and 3 alternations of floor / dsa run
    python bench/zenoh_split.py --json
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
from dsa.protocol import keys
from dsa.protocol import seal as sealing
from dsa.settings import make_settings
from dsa.world.core import World

PARTS = (
    ("world_frames", "world: build the frames"),
    ("world_encode", "world: encode the frames (codec)"),
    ("world_seal", "world: seal the frames"),
    ("agent_open", "agent: open the frame's seal"),
    ("agent_decode", "agent: decode the frame (codec)"),
    ("firmware", "agent: Firmware.step"),
    ("agent_encode", "agent: encode the command (codec)"),
    ("agent_seal", "agent: seal the command"),
    ("world_open", "world: open the commands' seals"),
    ("world_decode", "world: decode the commands (codec)"),
    ("world_step", "world: step (commands, radio, metrics, physics, sensing)"),
)
WORLD_PARTS = ("world_frames", "world_encode", "world_seal", "world_open", "world_decode", "world_step")


def parts(robots: int, duration: float, seed: int) -> dict[str, float]:
    """CPU microseconds per tick of each part (sum over the robots), over a whole run."""
    s = make_settings(seed=seed, duration=duration, robots=robots)
    w = World(s.world, s.seed)
    fws = {i: Firmware(i, s.seed, s.firmware) for i in w.robot_ids}
    seal = sealing.Seal(sealing.new_secret(), sealing.new_run_id())
    sender = sealing.new_sender()
    tick_key = {i: keys.tick("bench", i) for i in w.robot_ids}
    cmd_key = {i: keys.cmd("bench", i) for i in w.robot_ids}
    acc = dict.fromkeys((p for p, _ in PARTS), 0)
    clock = time.thread_time_ns  # CPU time of this thread: other jobs' load does not add to it
    for _ in range(s.n_ticks):
        t0 = clock()
        frames = w.frames()
        t1 = clock()
        enc = [fc.encode_tick(f) for f in frames]
        t2 = clock()
        sealed = [seal.seal(tick_key[f.robot_id], f.tick, d) for f, d in zip(frames, enc)]
        t3 = clock()
        opened = [seal.open(tick_key[f.robot_id], d)[2] for f, d in zip(frames, sealed)]
        t4 = clock()
        got = [fc.decode_tick(d) for d in opened]
        t5 = clock()
        cmds = [fws[f.robot_id].step(f) for f in got]
        t6 = clock()
        out = [fc.encode_command(c, 0) for c in cmds]
        t7 = clock()
        out_sealed = [seal.seal(cmd_key[c.robot_id], c.tick, d, sender) for c, d in zip(cmds, out)]
        t8 = clock()
        back = [seal.open(cmd_key[c.robot_id], d)[2] for c, d in zip(cmds, out_sealed)]
        t9 = clock()
        commands = {c.robot_id: c for c, _ in (fc.decode_command_report(d) for d in back)}
        t10 = clock()
        w.step(commands)
        t11 = clock()
        for (name, _), a, b in zip(PARTS, (t0, t1, t2, t3, t4, t5, t6, t7, t8, t9, t10),
                                   (t1, t2, t3, t4, t5, t6, t7, t8, t9, t10, t11)):
            acc[name] += b - a
    return {k: v / s.n_ticks / 1e3 for k, v in acc.items()}


def _json_of(argv: list[str]) -> dict:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))}
    p = subprocess.run([sys.executable, *argv], capture_output=True, text=True, env=env, cwd=ROOT, check=False,
                       timeout=1800)
    if p.returncode:
        raise SystemExit(f"{' '.join(argv[:4])} failed ({p.returncode}): {p.stderr.strip().splitlines()[-1:]}")
    return json.loads(p.stdout)


def zenoh(robots: int, duration: float, seed: int, repeats: int) -> dict[str, float]:
    """Floor and `dsa run` alternated `repeats` times: medians of CPU us per tick and rtf."""
    ticks = round(duration * 60)
    rows: dict[str, list[float]] = {k: [] for k in ("floor_rtf", "floor_world_us", "floor_agent_us", "run_rtf",
                                                   "run_world_us", "run_agent_us")}
    for i in range(repeats):
        print(f"zenoh split: floor / dsa run, {i + 1} of {repeats}", file=sys.stderr, flush=True)
        f = _json_of(["-m", "dsa.bench.floor", "--agents", str(robots), "--ticks", str(ticks), "--json"])
        r = _json_of(["-m", "dsa.cli", "run", "--robots", str(robots), "--duration", str(duration), "--seed",
                      str(seed), "--json", "--no-progress", "--viewer", "none", "--no-rrd"])
        z, n = r["zenoh"], r["ticks"]
        rows["floor_rtf"].append(f["rtf_ceiling"])
        rows["floor_world_us"].append(f["world_cpu_us_per_tick"])
        rows["floor_agent_us"].append(f["agent_process_cpu_us_per_tick"])
        rows["run_rtf"].append(r["rtf"])
        rows["run_world_us"].append(z["cpu_world_run_s"] / n * 1e6)
        rows["run_agent_us"].append(statistics.median(p["cpu_run_s"] for p in r["agent_process_stats"]) / n * 1e6)
    out = {k: statistics.median(v) for k, v in rows.items()}
    out["share_of_floor"] = statistics.median(a / b for a, b in zip(rows["run_rtf"], rows["floor_rtf"]))
    out["runs"] = rows
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--robots", type=int, default=10)
    ap.add_argument("--duration", type=float, default=20.0, help="simulated seconds of each run")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--zenoh", type=int, default=0, metavar="N",
                    help="also run the floor and dsa run alternately N times (one agent process per robot)")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    a = ap.parse_args(argv)
    p = parts(a.robots, a.duration, a.seed)
    res: dict = {"robots": a.robots, "duration_s": a.duration, "parts_us_per_tick": p,
                 "load_average": os.getloadavg()[0]}
    if a.zenoh:
        res["zenoh"] = zenoh(a.robots, a.duration, a.seed, a.zenoh)
    if a.json:
        print(json.dumps(res))
        return 0
    n = a.robots
    print(f"dsa run's lockstep tick in CPU time, {n} robots, {a.duration:g} s, load average {res['load_average']:.1f}")
    print(f"  our parts, per tick (sum over the {n} robots; each agent process does 1/{n} of the agent rows):")
    for k, label in PARTS:
        print(f"    {label:58s} {p[k]:7.1f} us")
    world = sum(p[k] for k in WORLD_PARTS)
    agent = sum(v for k, v in p.items() if k not in WORLD_PARTS) / n
    print(f"    world process, ours: {world:.1f} us per tick; one agent process, ours: {agent:.1f} us per tick")
    if a.zenoh:
        z = res["zenoh"]
        print(f"  Zenoh, medians of {a.zenoh} alternated runs (CPU per tick from each process's rusage):")
        print(f"    floor:   {z['floor_rtf']:.2f}x; world {z['floor_world_us']:.0f} us, one agent process "
              f"{z['floor_agent_us']:.0f} us")
        print(f"    dsa run: {z['run_rtf']:.2f}x ({z['share_of_floor']:.2f} of the floor); world "
              f"{z['run_world_us']:.0f} us, one agent process {z['run_agent_us']:.0f} us")
        print(f"    rest (dsa run - floor - ours): world {z['run_world_us'] - z['floor_world_us'] - world:.0f} us, "
              f"one agent process {z['run_agent_us'] - z['floor_agent_us'] - agent:.0f} us")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
