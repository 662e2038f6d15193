"""What our per-tick calls cost inside `dsa run`'s processes, and the share of the floor that leaves.

Why: `dsa run` with one agent process per robot reaches about a third of the bare Zenoh floor
(docs/benchmarks.md), and bench/zenoh_split.py, which times our parts in one warm loop, leaves
a large "rest". This times the very same calls where they really run: `Firmware.step`, the
codec and the seal in every agent process, `World.frames`, `World.step`, the codec and the
seal in the world process. Eleven processes take turns on the cores, each woken once a tick
with caches the others have filled since, so the same call costs more there than in a loop.

Three legs, each repeated and alternated, all with the same per-call timer:
- warm: bench/zenoh_split.py's `parts` (every stage over all robots in one process);
- sim: `dsa sim`, the in-process runner (one process, the robots interleaved with the world);
- run: `dsa run`, lockstep, one agent process per robot, beside `python -m dsa.bench.floor`
  with the same robots and ticks.
Both runs are the same seed and compute the same bits (tests prove it), so every call does
identical work. The bound printed last is the share of the floor `dsa run` would reach if
everything except these calls cost what the floor costs: the floor's CPU per tick over the
floor's plus our calls' CPU per tick inside `dsa run`.

Every interpreter of a leg loads a `sitecustomize` from a temporary directory that wraps those
calls with `time.thread_time_ns()` and writes the sums at exit; nothing in the tree changes.
The timer (a system call here, about 2 us) is measured on an empty function in each process and
taken off every call.

    python bench/cold_cost.py                   # 10 robots, 20 simulated s, seed 1, 3 repeats
    python bench/cold_cost.py --duration 30 --repeats 5 --json
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from dsa.bench.floor import PHYSICS_HZ

CALLS = (
    # label, the sitecustomize's timer it is read from, who makes it in `dsa run`, what it is
    ("world_frames", "world_frames", "world", "World.frames"),
    ("encode_tick", "encode_tick", "world", "encode a tick frame"),
    ("world_seal", "seal", "world", "seal a tick frame"),
    ("world_open", "open", "world", "open a command's seal"),
    ("decode_command", "decode_command", "world", "decode a command"),
    ("world_step", "world_step", "world", "World.step"),
    ("agent_open", "open", "agent", "open a tick frame's seal"),
    ("decode_tick", "decode_tick", "agent", "decode a tick frame"),
    ("firmware_step", "firmware_step", "agent", "Firmware.step"),
    ("encode_command", "encode_command", "agent", "encode a command"),
    ("agent_seal", "seal", "agent", "seal a command"),
)
"""Seal.seal and Seal.open have one timer each: in `dsa run` the world's are its frames' and
commands', the agents' theirs; in one process they time both kinds alike."""

_SITECUSTOMIZE = '''
import atexit, json, os, time
_out = os.environ.get("DSA_COLD_COST_OUT")
if _out:
    _acc = {}
    clock = time.thread_time_ns

    def _timed(f, label):
        a = _acc.setdefault(label, [0, 0])

        def timed(*args, **kw):
            t0 = clock()
            try:
                return f(*args, **kw)
            finally:
                a[0] += clock() - t0
                a[1] += 1
        return timed

    from dsa.agent.firmware import Firmware
    from dsa.protocol import framecodec, seal
    from dsa.world.core import World
    Firmware.step = _timed(Firmware.step, "firmware_step")
    World.frames = _timed(World.frames, "world_frames")
    World.step = _timed(World.step, "world_step")
    for name, label in (("encode_tick", "encode_tick"), ("decode_tick", "decode_tick"),
                        ("encode_command", "encode_command"), ("decode_command_report", "decode_command")):
        setattr(framecodec, name, _timed(getattr(framecodec, name), label))
    seal.Seal.seal = _timed(seal.Seal.seal, "seal")
    seal.Seal.open = _timed(seal.Seal.open, "open")

    def _overhead_ns():
        """What the timer adds to a call (thread_time_ns is a system call here, about 2 us):
        measured on an empty function, taken off every timed call at exit."""
        probe = _timed(lambda: None, "_probe")
        for _ in range(2000):
            probe()
        ns, n = _acc.pop("_probe")
        return ns / n

    _over = _overhead_ns()

    def _dump():
        rows = {k: [max(0.0, v[0] - _over * v[1]), v[1]] for k, v in _acc.items() if v[1]}
        if rows:
            with open(os.path.join(_out, f"{os.getpid()}.json"), "w") as fh:
                json.dump(rows, fh)
    atexit.register(_dump)
'''


def _python(args: list[str], site: Path | None, out: Path | None) -> str:
    """Run this interpreter on ``args`` at the tree's root (timed if ``site``); its stdout."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(site) if site else None, str(ROOT),
                                                                    os.environ.get("PYTHONPATH")]))}
    if out is not None:
        env["DSA_COLD_COST_OUT"] = str(out)
    p = subprocess.run([sys.executable, *args], capture_output=True, text=True, env=env, cwd=ROOT, check=False,
                       timeout=1800)
    if p.returncode:
        raise SystemExit(f"{' '.join(args[:3])} failed ({p.returncode}): {p.stderr.strip().splitlines()[-1:]}")
    return p.stdout


def _roles(rows: list[dict[str, list[int]]]) -> tuple[list[dict], list[dict]]:
    """The world process's timings and the agent processes' (one process in the in-process
    legs plays both roles)."""
    world = [r for r in rows if "world_step" in r]
    agents = [r for r in rows if "firmware_step" in r]
    if not world or not agents:
        raise SystemExit("a leg's processes did not report their timings (was sitecustomize loaded?)")
    return world, agents


def _per_call(rows: list[dict[str, list[int]]]) -> dict[str, float]:
    """Mean thread CPU per call [us] of each call: the world process's own, the median over the
    agent processes for theirs."""
    world, agents = _roles(rows)
    out: dict[str, float] = {}
    for label, timer, who, _ in CALLS:
        vals = [r[timer][0] / r[timer][1] / 1e3 for r in (world if who == "world" else agents) if timer in r]
        if vals:
            out[label] = statistics.median(vals)
    return out


def _us_per_tick(row: dict[str, list[int]], ticks: int) -> float:
    """One process's timed calls together, in us of thread CPU per tick."""
    return sum(ns for ns, _ in row.values()) / ticks / 1e3


def measure_once(robots: int, duration: float, seed: int, tmp: Path, i: int) -> dict:
    site = tmp / "site"
    common = ["--robots", str(robots), "--duration", str(duration), "--seed", str(seed), "--json"]
    res: dict = {}
    legs = (("warm", ["-c", f"from bench.zenoh_split import parts; parts({robots}, {duration}, {seed})"]),
            ("sim", ["-m", "dsa.cli", "sim", *common]),
            ("run", ["-m", "dsa.cli", "run", *common, "--no-progress", "--viewer", "none", "--no-rrd"]))
    for leg, args in legs:
        out = tmp / f"{leg}{i}"
        out.mkdir()
        stdout = _python(args, site, out)
        rows = [json.loads(f.read_text()) for f in sorted(out.glob("*.json"))]
        res[leg] = {"per_call_us": _per_call(rows), "processes_timed": len(rows)}
        if leg == "run":
            r = json.loads(stdout)
            n = r["ticks"]
            world, agents = _roles(rows)
            res[leg].update(rtf=r["rtf"], world_cpu_us_per_tick=r["zenoh"]["cpu_world_run_s"] / n * 1e6,
                            agent_cpu_us_per_tick=statistics.median(p["cpu_run_s"] for p in r["agent_process_stats"]) / n * 1e6,
                            our_calls_world_us_per_tick=_us_per_tick(world[0], n),
                            our_calls_agent_us_per_tick=statistics.median(_us_per_tick(a, n) for a in agents))
    f = json.loads(_python(["-m", "dsa.bench.floor", "--agents", str(robots), "--ticks", str(round(duration * PHYSICS_HZ)),
                            "--json"], None, None))
    res["floor"] = {"rtf": f["rtf_ceiling"], "world_cpu_us_per_tick": f["world_cpu_us_per_tick"],
                    "agent_cpu_us_per_tick": f["agent_process_cpu_us_per_tick"]}
    fl, run = res["floor"], res["run"]
    floor_cpu = fl["world_cpu_us_per_tick"] + robots * fl["agent_cpu_us_per_tick"]
    ours = run["our_calls_world_us_per_tick"] + robots * run["our_calls_agent_us_per_tick"]
    res["share_of_floor"] = run["rtf"] / fl["rtf"]
    res["bound_share_of_floor"] = floor_cpu / (floor_cpu + ours)
    return res


def measure(robots: int, duration: float, seed: int, repeats: int) -> dict:
    """``repeats`` rounds of the legs, alternated; medians of every figure."""
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        (tmp / "site").mkdir()
        (tmp / "site" / "sitecustomize.py").write_text(_SITECUSTOMIZE)
        runs = []
        for i in range(repeats):
            print(f"cold cost: warm loop, dsa sim, dsa run, floor: {i + 1} of {repeats}", file=sys.stderr, flush=True)
            runs.append(measure_once(robots, duration, seed, tmp, i))
    med: dict = {"robots": robots, "duration_s": duration, "seed": seed, "repeats": repeats}
    for leg in ("warm", "sim", "run"):
        med[leg] = {"per_call_us": {k: statistics.median(r[leg]["per_call_us"][k] for r in runs)
                                    for k in runs[0][leg]["per_call_us"]},
                    "processes_timed": runs[0][leg]["processes_timed"]}
    for k in ("rtf", "world_cpu_us_per_tick", "agent_cpu_us_per_tick", "our_calls_world_us_per_tick",
              "our_calls_agent_us_per_tick"):
        med["run"][k] = statistics.median(r["run"][k] for r in runs)
    med["floor"] = {k: statistics.median(r["floor"][k] for r in runs) for k in runs[0]["floor"]}
    for k in ("share_of_floor", "bound_share_of_floor"):
        med[k] = statistics.median(r[k] for r in runs)
    med["load_average"] = os.getloadavg()[0]
    med["runs"] = runs
    return med


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--robots", type=int, default=10)
    ap.add_argument("--duration", type=float, default=20.0, help="simulated seconds of each run")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--repeats", type=int, default=3, help="rounds of the legs, alternated; medians are printed")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    a = ap.parse_args(argv)
    if a.repeats < 1 or a.robots < 1 or a.duration <= 0:
        ap.error("--repeats and --robots must be at least 1, --duration positive")
    r = measure(a.robots, a.duration, a.seed, a.repeats)
    if a.json:
        print(json.dumps(r))
        return 0
    w, s, z = r["warm"]["per_call_us"], r["sim"]["per_call_us"], r["run"]["per_call_us"]
    print(f"thread CPU per call [us], {a.robots} robots, {a.duration:g} simulated s, seed {a.seed}, "
          f"medians of {a.repeats} rounds, load average {r['load_average']:.1f} at the end")
    print(f"  {'call':32s} {'warm loop':>9s} {'dsa sim':>9s} {'dsa run':>9s} {'run/warm':>8s}")
    for k, _, who, label in CALLS:
        sim = f"{s[k]:9.1f}" if k in s else f"{'-':>9s}"
        print(f"  {who + ': ' + label:32s} {w[k]:9.1f} {sim} {z[k]:9.1f} {z[k] / w[k]:7.2f}x")
    run, fl = r["run"], r["floor"]
    print(f"  CPU per tick [us]: world {run['world_cpu_us_per_tick']:.0f} (these calls "
          f"{run['our_calls_world_us_per_tick']:.0f}; floor {fl['world_cpu_us_per_tick']:.0f}), each agent process "
          f"{run['agent_cpu_us_per_tick']:.0f} (these calls {run['our_calls_agent_us_per_tick']:.0f}; floor "
          f"{fl['agent_cpu_us_per_tick']:.0f})")
    print(f"  dsa run {run['rtf']:.2f}x against the floor's {fl['rtf']:.2f}x: {r['share_of_floor']:.2f} of the floor; "
          f"with everything but these calls at the floor's cost: {r['bound_share_of_floor']:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
