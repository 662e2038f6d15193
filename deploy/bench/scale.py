"""Scaling of the Zenoh deployment: real-time factor, CPU and memory per process for N agent
processes in lockstep, and the ratio against the in-process runner in the same run.

Each case is one `dsa run --json` in a fresh process (its world is the Zenoh router), followed
by `dsa sim --json` with the same settings; both results are also checked for bit-identity.
Arena sides keep the paper's density (0.4 robots per m^2) unless --arena is given.

    dsa bench scale                          # N = 10, 50, 100, 150 (one robot per process),
                                             # 150 with 10 robots per process, and 150 with
                                             # 10 and 25 per process batched (dsa run --batch)
    dsa bench scale --sizes 10,50 --shared 50:5,50:25 --duration 10

What limits each figure (2 cores): every tick costs each agent process one Zenoh wake-up to
receive its frame and one to send its command (~0.1 ms of CPU each), and the world one
publish and one receive per robot; lockstep adds a round trip per tick. Sharing a process
among several robots batches their wake-ups. The "floor" columns measure that directly: the
same handshake with opaque payloads and nothing else (deploy/bench/floor.py), so
rtf / floor rtf is the share our own code (codec, firmware, world) leaves.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from dsa.bench import Flags

DEFAULT_SIZES = "10,50,100,150"
DEFAULT_SHARED = "150:10,150:10b,150:25b"
DENSITY = 0.4
"""Robots per m^2: the paper's 10 robots in 25 m^2."""


def _cases(args: Flags) -> list[tuple[int, int, bool]]:
    cases = [(int(n), 1, False) for n in str(args.sizes).split(",") if n.strip()]
    for item in str(args.shared).split(","):
        item = item.strip()
        if item:
            n, _, k = item.partition(":")
            batch = k.endswith("b")
            cases.append((int(n), int(k.rstrip("b") or 1), batch))
    return cases


def _arena(args: Flags, n: int) -> float:
    return args.arena or round(math.sqrt(n / DENSITY), 2)


def _module_json(module: str, argv: list[str], timeout: float) -> dict[str, Any]:
    """Run `python -m module argv` in a fresh process (no Zenoh session here) and parse its JSON."""
    root = str(Path(__file__).resolve().parent.parent)
    env = dict(os.environ)
    env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    p = subprocess.run([sys.executable, "-m", module, *argv], capture_output=True, text=True, timeout=timeout,
                       env=env, cwd=root, check=False)
    if p.returncode != 0:
        tail = p.stderr.strip().splitlines()[-1:] or ["?"]
        raise RuntimeError(f"{module} {' '.join(argv)} failed ({p.returncode}): {tail[0]}")
    return json.loads(p.stdout)


def _dsa(argv: list[str], timeout: float) -> dict[str, Any]:
    return _module_json("dsa.cli", [*argv, "--json", "--no-progress"], timeout)


_MISSING = object()
_NOT_COMPARED = {"wall_s", "rtf", "cpu_s", "rtf_cpu", "backend", "clock", "swarm", "zenoh", "faults",
                 "zenoh_bytes_per_s_per_robot", "agent_process_stats", "late_commands", "security",
                 "security_summary"}


def identical_results(a: dict[str, Any], b: dict[str, Any]) -> bool:
    return not differing_keys(a, b)


def differing_keys(a: dict[str, Any], b: dict[str, Any]) -> list[str]:
    """The result keys (timing and transport aside) whose values differ, sorted: kept in a
    benchmark's row beside the identity flag, so a run that is not identical says where."""
    return sorted(k for k in set(a) | set(b) if k not in _NOT_COMPARED and a.get(k, _MISSING) != b.get(k, _MISSING))


def bench_scale(args: Flags) -> list[dict[str, Any]]:
    """Run every case; return one row per case (and print progress lines on stderr)."""
    rows: list[dict[str, Any]] = []
    sim_cache: dict[tuple[int, float], dict[str, Any]] = {}
    for n, k, batch in _cases(args):
        arena = _arena(args, n)
        common = ["--robots", str(n), "--arena", str(arena), "--duration", str(args.duration),
                  "--seed", str(args.seed)]
        print(f"bench scale: N={n} K={k}{' batched' if batch else ''} arena {arena} m ...", file=sys.stderr,
              flush=True)
        t0 = time.monotonic()
        row: dict[str, Any] = {"robots": n, "per_process": k, "batch": batch, "processes": -(-n // k),
                               "arena_m": arena, "clock": args.clock}
        try:
            r = _dsa(["run", *common, "--clock", args.clock, "--agents-per-process", str(k),
                      *(["--batch"] if batch else [])], args.timeout)
        except (RuntimeError, subprocess.TimeoutExpired) as exc:
            row["error"] = str(exc)[:200]
            rows.append(row)
            print(f"  failed: {row['error']}", file=sys.stderr, flush=True)
            continue
        z = r["zenoh"]
        sim_s = r["simulated_s"]
        per = r.get("agent_process_stats") or []
        row.update({
            "rtf": r["rtf"],
            "wall_run_s": z["wall_run_s"],
            "wall_join_s": z["wall_join_s"],
            "world_cpu_per_sim_s": z["cpu_world_run_s"] / sim_s,
            "agent_cpu_per_sim_s_mean": (sum(p["cpu_run_s"] for p in per) / len(per) / sim_s) if per else None,
            "agent_cpu_per_sim_s_max": (max(p["cpu_run_s"] for p in per) / sim_s) if per else None,
            "cpu_total_per_sim_s": (z["cpu_world_run_s"] + z["cpu_agents_run_s"]) / sim_s,
            "world_peak_rss_mib": z["world_peak_rss_mib"],
            "agent_peak_rss_mib_mean": z["agent_peak_rss_mib_mean"],
            "agent_peak_rss_mib_max": z["agent_peak_rss_mib_max"],
            "zenoh_bytes_per_s_per_robot": z["zenoh_bytes_per_s_per_robot"],
            "naive_bytes_per_s_per_robot": r["bandwidth_bytes_per_s_per_robot"],
            "cmd_timeouts": z["cmd_timeouts"],
            "late_commands": z.get("late_commands"),
        })
        if not args.no_inprocess:
            key = (n, arena)
            if key not in sim_cache:
                sim_cache[key] = _dsa(["sim", *common], args.timeout)
            s = sim_cache[key]
            row["inprocess_rtf"] = s["rtf"]
            row["inprocess_cpu_per_sim_s"] = s["cpu_s"] / s["simulated_s"] if s.get("cpu_s") else None
            row["ratio_vs_inprocess"] = r["rtf"] / s["rtf"] if s.get("rtf") else None
            row["identical_to_inprocess"] = identical_results(r, s) if args.clock == "lockstep" else None
            if row["identical_to_inprocess"] is False:
                row["differs_in"] = differing_keys(r, s)
        if not args.no_floor and args.clock == "lockstep":
            try:
                f = _module_json("dsa.bench.floor",
                                 ["--agents", str(n), "--per-process", str(k), "--ticks", str(r["ticks"]), "--json",
                                  *(["--batch"] if batch else [])], args.timeout)
                row["floor_rtf"] = f["rtf_ceiling"]
                row["floor_world_cpu_us_per_tick"] = f["world_cpu_us_per_tick"]
                row["floor_agent_cpu_us_per_tick"] = f["agent_process_cpu_us_per_tick"]
                row["share_of_floor"] = r["rtf"] / f["rtf_ceiling"]
            except (RuntimeError, subprocess.TimeoutExpired) as exc:
                row["floor_error"] = str(exc)[:200]
        row["bench_wall_s"] = time.monotonic() - t0
        rows.append(row)
        print(f"  rtf {row['rtf']:.2f}x (in-process {row.get('inprocess_rtf') or float('nan'):.1f}x)",
              file=sys.stderr, flush=True)
    return rows


def cell(v: Any, fmt: str) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    return fmt.format(v)


COLUMNS = (
    ("robots", "N", "{}"), ("per_process", "K", "{}"), ("batch", "batch", "{}"), ("processes", "procs", "{}"),
    ("rtf", "rtf", "{:.2f}x"), ("inprocess_rtf", "in-proc rtf", "{:.1f}x"),
    ("ratio_vs_inprocess", "ratio", "{:.3f}"),
    ("floor_rtf", "floor rtf", "{:.1f}x"), ("share_of_floor", "of floor", "{:.2f}"),
    ("world_cpu_per_sim_s", "world CPU/sim s", "{:.3f}"),
    ("agent_cpu_per_sim_s_mean", "agent CPU/sim s", "{:.4f}"),
    ("cpu_total_per_sim_s", "total CPU/sim s", "{:.2f}"),
    ("world_peak_rss_mib", "world MiB", "{:.0f}"),
    ("agent_peak_rss_mib_mean", "agent MiB", "{:.0f}"),
    ("wall_join_s", "join s", "{:.1f}"),
    ("identical_to_inprocess", "identical", "{}"),
)


def render(rows: list[dict[str, Any]], columns: tuple, keep: tuple[str, ...], legend: str) -> str:
    """Right-aligned columns (key, heading, format); a failed row keeps only its `keep` cells."""
    head = [c[1] for c in columns]
    body = [[cell(r.get(c[0]), c[2]) if "error" not in r or c[0] in keep else "fail" for c in columns] for r in rows]
    widths = [max(len(h), *(len(b[i]) for b in body)) if body else len(h) for i, h in enumerate(head)]
    lines = ["  ".join(h.rjust(w) for h, w in zip(head, widths))]
    lines += ["  ".join(v.rjust(w) for v, w in zip(b, widths)) for b in body]
    lines.append(legend)
    return "\n".join(lines)


def table(rows: list[dict[str, Any]]) -> str:
    return render(rows, COLUMNS, ("robots", "per_process", "batch", "processes"),
                  "CPU/sim s: CPU seconds per simulated second (world: its process; agent: mean per agent "
                  "process; total: world + all agents). MiB: peak RSS. floor: the same lockstep over Zenoh with "
                  "no firmware and no world (deploy/bench/floor.py); of floor = rtf / floor rtf.")


def run(args: Flags) -> int:
    rows = bench_scale(args)
    if args.out:
        Path(args.out).write_text(json.dumps({"rows": rows}, indent=1) + "\n")
    if args.json:
        print(json.dumps({"rows": rows}))
    else:
        print(f"dsa bench scale: {args.clock}, {args.duration:g} simulated s per case, seed {args.seed}, "
              f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f} at the end")
        print(table(rows))
    return 0 if all("error" not in r for r in rows) else 1
