"""Cost per robot-tick and memory per robot against swarm size, at the paper's density.

Each size runs once in-process (`dsa sim`) and, up to --run-max robots, once over Zenoh
(`dsa run --clock lockstep`, the robots shared among --procs batched agent processes), each in
a fresh process; the two results are also checked for bit-identity. Arena sides keep 0.4
robots per m^2, so every robot meets the same neighbourhood whatever N: a flat cost per
robot-tick means nothing the world or the firmware does grows faster than the swarm.

    dsa bench robots                                   # 10 ... 2000 in-process, to 1000 over Zenoh
    dsa bench robots --sizes 10,100,1000 --duration 5 --figure docs/img/robots.png

Figures per case: real-time factor (wall and CPU); CPU microseconds per robot-tick (the run
loop's CPU time, world and agents together for `dsa run`, / ticks / N); peak RSS in all and
its growth per robot against the smallest size (start-up imports take ~80 MiB whatever N).
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from dsa.bench import Flags
from dsa.bench.scale import DENSITY, cell, differing_keys, render

DEFAULT_SIZES = "10,30,100,300,1000,2000"
DEFAULT_RUN_MAX = 1000
DEFAULT_PROCS = 2
"""Batched agent processes for `dsa run`: one per core on the 2-core reference machine."""


def arena_for(n: int) -> float:
    """Arena side [m] for n robots at the paper's density."""
    return round(math.sqrt(n / DENSITY), 2)


def _child(argv: list[str], timeout: float) -> tuple[dict[str, Any], float]:
    """Run `python -m dsa argv --json` in a fresh process: (its JSON, its peak RSS [MiB]).

    The peak RSS is the child's own (os.wait4), not that of the processes it starts."""
    root = str(Path(__file__).resolve().parent.parent.parent)
    env = dict(os.environ)
    env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    with tempfile.TemporaryFile() as out, tempfile.TemporaryFile() as err:
        p = subprocess.Popen([sys.executable, "-m", "dsa.cli", *argv, "--json", "--no-progress"],
                             stdout=out, stderr=err, env=env, cwd=root)
        t0 = time.monotonic()
        while True:
            pid, status, ru = os.wait4(p.pid, os.WNOHANG)
            if pid:
                break
            if time.monotonic() - t0 > timeout:
                p.kill()
                p.wait()
                raise RuntimeError(f"timed out after {timeout:g} s")
            time.sleep(0.05)
        p.returncode = os.waitstatus_to_exitcode(status)
        out.seek(0)
        err.seek(0)
        if p.returncode != 0:
            tail = err.read().decode(errors="replace").strip().splitlines()[-1:] or ["?"]
            raise RuntimeError(f"dsa {argv[0]} exited {p.returncode}: {tail[0]}")
        return json.loads(out.read()), ru.ru_maxrss / 1024


def _case(n: int, args: Flags) -> dict[str, Any]:
    arena = arena_for(n)
    common = ["--robots", str(n), "--arena", str(arena), "--duration", str(args.duration), "--seed", str(args.seed),
              "--viewer", "none", "--no-rrd"]
    row: dict[str, Any] = {"robots": n, "arena_m": arena}
    s, rss = _child(["sim", *common], args.timeout)
    ticks = s["ticks"]
    row.update({"ticks": ticks, "sim_rtf": s["rtf"], "sim_rtf_cpu": s["rtf_cpu"],
                "sim_us_per_robot_tick": s["cpu_s"] / (ticks * n) * 1e6,
                "sim_wall_us_per_robot_tick": s["wall_s"] / (ticks * n) * 1e6, "sim_peak_rss_mib": rss})
    if n <= args.run_max:
        k = -(-n // max(1, args.procs))
        try:
            r, world_rss = _child(["run", *common, "--clock", "lockstep", "--agents-per-process", str(k),
                                   *(["--batch"] if k > 1 else [])], args.timeout)
        except (RuntimeError, OSError) as exc:
            row["run_error"] = str(exc)[:200]
            return row
        z = r["zenoh"]
        per = r.get("agent_process_stats") or []
        cpu = z["cpu_world_run_s"] + z["cpu_agents_run_s"]
        row.update({
            "run_per_process": k, "run_processes": -(-n // k), "run_rtf": r["rtf"],
            "run_rtf_cpu": r["simulated_s"] / cpu if cpu > 0 else None,
            "run_us_per_robot_tick": cpu / (r["ticks"] * n) * 1e6,
            "run_world_us_per_robot_tick": z["cpu_world_run_s"] / (r["ticks"] * n) * 1e6,
            "run_wall_join_s": z["wall_join_s"],
            "run_world_peak_rss_mib": max(world_rss, z["world_peak_rss_mib"]),
            "run_agents_peak_rss_mib": sum(p["peak_rss_mib"] for p in per) if per else None,
            "run_identical_to_sim": not differing_keys(r, s),
        })
        if not row["run_identical_to_sim"]:
            row["run_differs_in"] = differing_keys(r, s)
        row["run_peak_rss_mib"] = row["run_world_peak_rss_mib"] + (row["run_agents_peak_rss_mib"] or 0.0)
    return row


def bench_robots(args: Flags) -> list[dict[str, Any]]:
    sizes = [int(x) for x in str(args.sizes).split(",") if x.strip()]
    rows: list[dict[str, Any]] = []
    for n in sizes:
        print(f"bench robots: N={n} arena {arena_for(n)} m ...", file=sys.stderr, flush=True)
        try:
            rows.append(_case(n, args))
        except (RuntimeError, OSError) as exc:
            rows.append({"robots": n, "arena_m": arena_for(n), "error": str(exc)[:200]})
        r = rows[-1]
        print(f"  in-process {cell(r.get('sim_rtf'), '{:.2f}x')} ({cell(r.get('sim_us_per_robot_tick'), '{:.1f}')} us "
              f"per robot-tick); dsa run {cell(r.get('run_rtf'), '{:.2f}x')}", file=sys.stderr, flush=True)
    ok = [r for r in rows if "error" not in r]
    if ok:
        base = ok[0]
        for r in ok[1:]:
            dn = r["robots"] - base["robots"]
            r["sim_mib_per_robot"] = (r["sim_peak_rss_mib"] - base["sim_peak_rss_mib"]) / dn
            if r.get("run_peak_rss_mib") is not None and base.get("run_peak_rss_mib") is not None:
                r["run_mib_per_robot"] = (r["run_peak_rss_mib"] - base["run_peak_rss_mib"]) / dn
    return rows


COLUMNS = (
    ("robots", "N", "{}"), ("arena_m", "arena m", "{:.1f}"),
    ("sim_rtf", "sim rtf", "{:.2f}x"), ("sim_rtf_cpu", "sim rtf_cpu", "{:.2f}x"),
    ("sim_us_per_robot_tick", "sim us/robot-tick", "{:.1f}"),
    ("sim_peak_rss_mib", "sim MiB", "{:.0f}"), ("sim_mib_per_robot", "sim MiB/robot", "{:.3f}"),
    ("run_processes", "run procs", "{}"), ("run_rtf", "run rtf", "{:.2f}x"),
    ("run_us_per_robot_tick", "run us/robot-tick", "{:.1f}"),
    ("run_world_us_per_robot_tick", "of it world", "{:.1f}"),
    ("run_peak_rss_mib", "run MiB", "{:.0f}"), ("run_mib_per_robot", "run MiB/robot", "{:.3f}"),
    ("run_wall_join_s", "join s", "{:.1f}"), ("run_identical_to_sim", "identical", "{}"),
)


def table(rows: list[dict[str, Any]]) -> str:
    return render(rows, COLUMNS, ("robots", "arena_m"),
                  "us/robot-tick: CPU microseconds of the run loop per robot per tick (dsa run: world + agents; "
                  "'of it world': the world process). MiB: peak RSS (dsa run: world + agent processes); "
                  "MiB/robot: its growth per robot above the smallest size.")


def figure(rows: list[dict[str, Any]], path: Path) -> None:
    """Log-log: CPU us per robot-tick and peak RSS against N, in-process and dsa run."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ok = [r for r in rows if "error" not in r]
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.8))
    for ax in (a, b):
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.grid(True, which="both", alpha=0.3)
        ax.set_xlabel("robots (0.4 per m$^2$)")
    n = [r["robots"] for r in ok]
    a.plot(n, [r["sim_us_per_robot_tick"] for r in ok], "o-", label="in-process (dsa sim)")
    rn = [r for r in ok if r.get("run_us_per_robot_tick") is not None]
    if rn:
        a.plot([r["robots"] for r in rn], [r["run_us_per_robot_tick"] for r in rn], "s-",
               label="dsa run, batched (world + agents)")
        a.plot([r["robots"] for r in rn], [r["run_world_us_per_robot_tick"] for r in rn], "s--",
               label="dsa run, world process")
    a.axhline(1e6 / 60 / 1000, color="grey", lw=0.8, ls=":")
    a.text(n[0], 1e6 / 60 / 1000 * 1.05, "real time at 1000 robots, one core", fontsize=7, color="grey")
    a.set_ylabel("CPU us per robot-tick")
    a.legend(fontsize=7)
    b.plot(n, [r["sim_peak_rss_mib"] for r in ok], "o-", label="in-process")
    if rn:
        b.plot([r["robots"] for r in rn], [r["run_peak_rss_mib"] for r in rn], "s-",
               label="dsa run (world + agent processes)")
    b.set_ylabel("peak RSS [MiB]")
    b.legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    fig.savefig(tmp, dpi=120, format=path.suffix.lstrip(".") or "png")
    tmp.replace(path)
    plt.close(fig)


def run(args: Flags) -> int:
    for f in (args.out, args.figure):
        if f and not Path(f).parent.is_dir():
            print(f"dsa bench robots: no directory for {f}", file=sys.stderr)
            return 2
    rows = bench_robots(args)
    if args.out:
        tmp = Path(args.out + ".tmp")
        tmp.write_text(json.dumps({"rows": rows}, indent=1) + "\n")
        tmp.replace(args.out)
    if args.figure:
        figure(rows, Path(args.figure))
    if args.json:
        print(json.dumps({"rows": rows}))
    else:
        print(f"dsa bench robots: {args.duration:g} simulated s per case, seed {args.seed}, {os.cpu_count()} CPUs, "
              f"load average {os.getloadavg()[0]:.1f} at the end")
        print(table(rows))
    return 0 if all("error" not in r and "run_error" not in r for r in rows) else 1
