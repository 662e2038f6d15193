"""The DOTS port end to end: a swarm of real ROS 2 robot nodes against the emulator's ROS 2 face,
beside `dsa sim` on the same seeds and firmware settings (docs/dots.md, "End-to-end figures").

Per seed, two runs of the same swarm, arena and seed:
- `dsa sim --rw-collision reflect`: the in-process runner with the DOTS robot's firmware settings
  (a DOTS robot has no contact sense, so its random walk reflects on what its velocity sensor
  shows: agent/dots_core.DotsOptions.firmware_params);
- `dsa dots world` (Fast DDS on loopback, simulated time paced by the robots) and one
  `dsa_dots.robot` process per robot (firmware node + tag node, rclpy), as tests/test_ros_swarm.py
  runs them, for the same simulated span from the moment every robot reports.

Prints one row per seed, the medians [range], and per figure the paired difference ROS 2 - sim
(median over seeds, bootstrap 95 % interval), its equivalence test within 10 % of `dsa sim`'s
median (TOST, deploy/experiments/stats.py rule 6, docs/decisions.md#d97) and the paired
Wilcoxon signed-rank p (scipy.stats.wilcoxon); --json prints one object. Runs are cached per seed in --cache (a JSON
file written atomically), so an interrupted sweep resumes. Needs `pip install '.[ros]'` and
dsa_msgs built (deploy/ros2/build_dsa_msgs.sh PREFIX). A few minutes of wall time per seed on
a loaded 2-core machine (the face runs below real time, paced by the robots): run it under nice.

    nice -n 10 python bench/dots_e2e.py --seeds 1-8 --prefix build/dsa_msgs --cache runs/dots_e2e.json
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from statistics import median

ROOT = Path(__file__).resolve().parent.parent
FIGURES = (
    ("t_conv_s", "t_conv [simulated s]"),
    ("r_error_last10_m", "r_error, mean of the last 10 s [m]"),
    ("r_error_end_m", "r_error, median of the last 3 s [m]"),
    ("wire_bps", "radio, wire bytes per s per robot"),
)


def seeds_of(text: str) -> list[int]:
    if "-" in text:
        a, b = text.split("-", 1)
        return list(range(int(a), int(b) + 1))
    return [int(s) for s in text.split(",")]


def ros_env(prefix: Path, domain: int) -> dict[str, str]:
    """What rclpy from the Kilted wheels and dsa_msgs need (tests/ros_helpers.py does the same)."""
    venv = Path(sys.prefix)
    py = f"python{sys.version_info[0]}.{sys.version_info[1]}"
    return dict(
        os.environ,
        AMENT_PREFIX_PATH=f"{prefix}:{venv}",
        LD_LIBRARY_PATH=os.pathsep.join(filter(None, [str(prefix / "lib"), str(venv / "lib"),
                                                     os.environ.get("LD_LIBRARY_PATH", "")])),
        PYTHONPATH=os.pathsep.join(filter(None, [str(ROOT), str(prefix / "lib" / py / "site-packages"),
                                                str(ROOT / "deploy" / "ros2" / "dsa_dots"),
                                                os.environ.get("PYTHONPATH", "")])),
        ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", RMW_IMPLEMENTATION="rmw_fastrtps_cpp",
        RCUTILS_COLORIZED_OUTPUT="0",
    )


def tail_stats(series: list[tuple[float, float]], end: float) -> tuple[float, float]:
    """(mean over the last 10 s, median over the last 3 s) of an r_error series [(t, r)]."""
    last10 = [r for t, r in series if t >= end - 10.0 and r == r]
    last3 = [r for t, r in series if t >= end - 3.0 and r == r]
    return sum(last10) / len(last10), median(last3)


def run_sim(a: argparse.Namespace, seed: int) -> dict:
    with tempfile.TemporaryDirectory() as d:
        out = Path(d) / "run"
        cmd = [sys.executable, "-m", "dsa.cli", "sim", "--robots", str(a.robots), "--arena", str(a.arena),
               "--seed", str(seed), "--duration", str(a.sim_duration), "--rw-collision", "reflect", "--json",
               "--out", str(out), "--viewer", "none", "--no-rrd", "--no-progress"]
        res = json.loads(subprocess.run(cmd, check=True, capture_output=True, text=True, cwd=ROOT).stdout)
        with open(out / "timeseries.csv") as f:
            series = [(float(r["t"]), float(r["r_error"] or "nan")) for r in csv.DictReader(f)]
    last10, end3 = tail_stats(series, series[-1][0])
    return {"t_conv_s": res["t_conv_s"], "r_error_last10_m": last10, "r_error_end_m": end3,
            "wire_bps": res["bandwidth_bytes_per_s_per_robot"], "message_bps": None}


def run_ros(a: argparse.Namespace, seed: int) -> dict:
    env = ros_env(a.prefix.resolve(), 100 + (os.getpid() + seed) % 100)
    env.pop("ROS_LOCALHOST_ONLY", None)
    face_cmd = [sys.executable, "-m", "dsa", "dots", "world", "--robots", str(a.robots), "--arena", str(a.arena),
                "--seed", str(seed), "--sim-duration", str(a.sim_duration), "--wait-robots", "300",
                "--duration", "1800", "--json"]
    procs: list[subprocess.Popen] = []
    t0 = time.monotonic()
    try:
        face = subprocess.Popen(face_cmd, env=env, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                                text=True, start_new_session=True)
        procs.append(face)
        time.sleep(5.0)
        procs.extend(subprocess.Popen(
            [sys.executable, "-m", "dsa_dots.robot", "--ros-args", "-r", f"__ns:=/robot_{i}",
             "-p", f"robots:={a.robots}", "-p", f"seed:={seed}", "-p", "use_sim_time:=true",
             "-p", "odom_timeout:=120.0"],
            env=env, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
            for i in range(a.robots))
        stdout, _ = face.communicate(timeout=1900)
    finally:
        for p in procs:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGINT)
        for p in procs:
            try:
                p.wait(15)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()
    if face.returncode != 0:
        raise RuntimeError(f"seed {seed}: the face exited {face.returncode}")
    res = json.loads(stdout)
    start = res["t_all_reporting_s"]
    series = [(t - start, r) for t, r, k in res["series"] if k == a.robots and t >= start]
    last10, end3 = tail_stats(series, series[-1][0])
    return {"t_conv_s": res["t_conv_s"], "r_error_last10_m": last10, "r_error_end_m": end3,
            "wire_bps": res["radio_bytes_per_s_per_robot"], "message_bps": res["radio_message_bytes_per_s_per_robot"],
            "rtf": res["rtf"], "wall_s": time.monotonic() - t0,
            "sensor_dropped": sum(res["sensor_dropped"].values()),
            "sensor_messages": sum(res["sensor_messages"].values())}


def load(path: Path | None) -> dict:
    return json.loads(path.read_text()) if path is not None and path.exists() else {}


def save(path: Path | None, cache: dict) -> None:
    if path is None:
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(cache, indent=1, sort_keys=True))
    os.replace(tmp, path)


def equivalence_of(sim: dict[int, float | None], ros: dict[int, float | None], censored: bool = False) -> dict:
    """The paired difference ros - sim by seed (median, bootstrap 95 % interval) and its TOST
    within 10 % of sim's median. censored (t_conv): None is a run that never converged (later
    than any, stats.py rule 6); otherwise None is a missing value and its seed does not pair."""
    from dsa.experiments.stats import equivalence

    def val(v: float | None) -> float | None:
        return float("inf") if v is None and censored else v

    words = ("later", "earlier") if censored else ("higher", "lower")
    e = equivalence({k: val(v) for k, v in sim.items()}, {k: val(v) for k, v in ros.items()}, words=words)
    return {"median": e.effect95.estimate, "ci95": [e.effect95.low, e.effect95.high],
            "ci90": [e.effect.low, e.effect.high], "margin": e.margin, "pairs": e.effect95.n[0],
            "verdict": e.kind, "text": e.verdict}


def summary(rows: dict[int, dict], span: float) -> dict:
    from scipy.stats import wilcoxon

    out = {}
    seeds = sorted(rows)
    for key, _ in (*FIGURES, ("message_bps", "")):
        pairs = [(rows[s]["sim"][key], rows[s]["ros"][key]) for s in seeds]
        raw = dict(zip(seeds, pairs))
        if key == "t_conv_s":  # not converged within the run: censored at its span (a lower bound)
            pairs = [(span if x is None else x, span if y is None else y) for x, y in pairs]
        sim = [x for x, _ in pairs if x is not None]
        ros = [y for _, y in pairs if y is not None]
        both = [(x, y) for x, y in pairs if x is not None and y is not None]
        fig = {"sim_median": median(sim) if sim else None, "sim_range": [min(sim), max(sim)] if sim else None,
               "ros_median": median(ros) if ros else None, "ros_range": [min(ros), max(ros)] if ros else None}
        if len(both) >= 5:
            d = [y - x for x, y in both]
            fig["paired_median_difference"] = median(d)
            fig["wilcoxon_p"] = float(wilcoxon([x for x, _ in both], [y for _, y in both]).pvalue)
        # the equivalence test counts a run that never converged as later than any (not at the span)
        fig["equivalence"] = equivalence_of({s: x for s, (x, _) in raw.items()}, {s: y for s, (_, y) in raw.items()},
                                            censored=key == "t_conv_s")
        out[key] = fig
    out["message_over_wire"] = median(rows[s]["ros"]["message_bps"] / rows[s]["ros"]["wire_bps"] for s in seeds)
    out["rtf"] = [min(rows[s]["ros"]["rtf"] for s in seeds), max(rows[s]["ros"]["rtf"] for s in seeds)]
    walls = [rows[s]["ros"]["wall_s"] for s in seeds]
    out["wall_s_per_seed"] = [min(walls), max(walls)]
    out["converged"] = {"sim": sum(rows[s]["sim"]["t_conv_s"] is not None for s in seeds),
                        "ros": sum(rows[s]["ros"]["t_conv_s"] is not None for s in seeds), "of": len(seeds)}
    return out


def format_equivalence(e: dict, fmt: str) -> str:
    """E.g. ``-0.28 [-2.1, +1.4]: undecided at ±0.31 (-1.9, +1.2)``; +inf where never converged."""
    def f(x: float) -> str:
        if x != x:
            return "-"
        return ("+inf" if x > 0 else "-inf") if abs(x) == float("inf") else ("+" if x >= 0 else "") + fmt.format(x)

    ci = f" [{f(e['ci95'][0])}, {f(e['ci95'][1])}]" if e["ci95"][0] == e["ci95"][0] else " (too few pairs)"
    tost = f" ({f(e['ci90'][0])}, {f(e['ci90'][1])})" if e["verdict"] in ("equivalent", "undecided") and \
        e["ci90"][0] == e["ci90"][0] else ""
    return f"{f(e['median'])}{ci}: {e['text']}{tost}"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--robots", type=int, default=3, help="swarm size (default: 3)")
    p.add_argument("--arena", type=float, default=1.5, help="arena side [m] (default: 1.5)")
    p.add_argument("--seeds", default="1-8", help="seeds, 'a-b' or 'a,b,c' (default: 1-8)")
    p.add_argument("--sim-duration", type=float, default=20.0,
                   help="simulated seconds, from the moment every robot reports (default: 20)")
    p.add_argument("--prefix", type=Path, default=ROOT / "build" / "dsa_msgs",
                   help="dsa_msgs install prefix (default: build/dsa_msgs)")
    p.add_argument("--cache", type=Path, default=None, help="JSON file of finished runs, resumed from (default: none)")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    a = p.parse_args(argv)
    cache = load(a.cache)
    rows: dict[int, dict] = {}
    for seed in seeds_of(a.seeds):
        key = f"{a.robots}/{a.arena}/{a.sim_duration}/{seed}"
        if key not in cache:
            print(f"seed {seed}: dsa sim, then the ROS 2 swarm", file=sys.stderr)
            cache[key] = {"sim": run_sim(a, seed), "ros": run_ros(a, seed)}
            save(a.cache, cache)
        rows[seed] = cache[key]
        r = rows[seed]
        print(f"seed {seed}: t_conv sim {r['sim']['t_conv_s']} ros {r['ros']['t_conv_s']}; r_error end sim "
              f"{r['sim']['r_error_end_m']:.4f} ros {r['ros']['r_error_end_m']:.4f}; wire B/s sim "
              f"{r['sim']['wire_bps']:.0f} ros {r['ros']['wire_bps']:.0f}", file=sys.stderr)
    s = summary(rows, a.sim_duration)
    if a.json:
        print(json.dumps({"settings": {"robots": a.robots, "arena_m": a.arena, "sim_duration_s": a.sim_duration,
                                       "seeds": sorted(rows)}, "summary": s, "runs": rows}))
        return 0
    print("| figure (median [range]) | dsa sim | real ROS 2 swarm against the face | paired difference, Wilcoxon "
          "| paired difference [95 % CI]: equivalence within 10 % of dsa sim's median (90 % CI) |")
    print("|---|---|---|---|---|")
    for key, label in FIGURES:
        f = s[key]
        fmt = "{:.0f}" if key == "wire_bps" else "{:.3g}"
        diff = (f"{fmt.format(f['paired_median_difference'])}, p = {f['wilcoxon_p']:.2g}"
                if "wilcoxon_p" in f else "-")
        if diff[0] != "-":
            diff = "+" + diff
        cell = {who: f"{fmt.format(f[who + '_median'])} [{fmt.format(f[who + '_range'][0])}, "
                     f"{fmt.format(f[who + '_range'][1])}]" for who in ("sim", "ros")}
        print(f"| {label} | {cell['sim']} | {cell['ros']} | {diff} | {format_equivalence(f['equivalence'], fmt)} |")
    m = s["message_bps"]
    print(f"| radio as ROS 2 messages per s per robot | - | {m['ros_median']:.4g} (x {s['message_over_wire']:.3f}) | "
          f"12 bytes a packet |")
    print(f"converged: sim {s['converged']['sim']}, ROS 2 {s['converged']['ros']} of {s['converged']['of']} "
          f"(t_conv of a run that did not converge is taken as {a.sim_duration:g} s); "
          f"face real-time factor {s['rtf'][0]:.2f}-{s['rtf'][1]:.2f}; "
          f"{s['wall_s_per_seed'][0]:.0f}-{s['wall_s_per_seed'][1]:.0f} s of wall time a seed")
    return 0


if __name__ == "__main__":
    sys.exit(main())
