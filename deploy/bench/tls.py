"""What mutual TLS and access control cost: `dsa run` over TLS against plain TCP, same run.

Each repeat runs the same swarm (seed, size, duration) as `dsa run --json` in a fresh process
twice, plain TCP then `--tls` with a throw-away swarm PKI (so the TLS run also pays for the
access control and for reading the router's decisions from Zenoh's log), alternating, and
checks that both give the same results bit for bit. It prints the medians of the real-time
factor and of the CPU seconds per simulated second (world, agents, both), and the TLS/TCP
ratios of the medians with a Mann-Whitney p-value per figure; `--no-acl-log` adds a third
case, TLS without the log reading, to split the cost of the two. On a loaded machine the
real-time factor follows the other jobs; CPU seconds per simulated second are the figure.

    dsa bench tls                        # 10 robots, 60 simulated seconds, 3 repeats
    dsa bench tls --robots 10 --repeats 5 --json
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

from dsa.bench import Flags

ROOT = Path(__file__).resolve().parents[2]
NOT_COMPARED = {"wall_s", "rtf", "cpu_s", "rtf_cpu", "backend", "clock", "swarm", "zenoh", "faults",
                "zenoh_bytes_per_s_per_robot", "agent_process_stats", "late_commands", "security", "security_summary"}


def _run(argv: list[str], timeout: float, env_extra: dict[str, str] | None = None) -> dict[str, Any]:
    env = dict(os.environ, **(env_extra or {}))
    p = subprocess.run([sys.executable, "-m", "dsa.cli", "run", *argv, "--json", "--no-progress"],
                       capture_output=True, text=True, timeout=timeout, cwd=ROOT, env=env, check=False,
                       stdin=subprocess.DEVNULL)
    if p.returncode != 0:
        tail = p.stderr.strip().splitlines()[-1:] or ["?"]
        raise RuntimeError(f"dsa run {' '.join(argv)} failed ({p.returncode}): {tail[0]}")
    return json.loads(p.stdout)


def _row(case: str, r: dict[str, Any]) -> dict[str, Any]:
    z = r["zenoh"]
    sim = r["simulated_s"]
    return {"case": case, "rtf": z["rtf"], "wall_run_s": z["wall_run_s"],
            "cpu_world_per_sim_s": z["cpu_world_run_s"] / sim, "cpu_agents_per_sim_s": z["cpu_agents_run_s"] / sim,
            "cpu_per_sim_s": (z["cpu_world_run_s"] + z["cpu_agents_run_s"]) / sim,
            "links": len(r.get("security", {}).get("links", [])),
            "refused": len(r.get("security", {}).get("messages_refused") or ())}


def _mann_whitney(a: list[float], b: list[float]) -> float:
    from scipy.stats import mannwhitneyu

    return float(mannwhitneyu(a, b, alternative="two-sided").pvalue) if len(a) > 1 and len(b) > 1 else float("nan")


def run(args: Flags) -> int:
    from dsa.certs import SwarmPKI

    base = ["--robots", str(args.robots), "--duration", str(args.duration), "--seed", str(args.seed)]
    rows: list[dict[str, Any]] = []
    ref: dict[str, Any] | None = None
    identical = True
    with tempfile.TemporaryDirectory(prefix="dsa-bench-tls-") as tmp:
        pki = SwarmPKI.init(Path(tmp) / "pki", range(args.robots))
        cases = [("tcp", base, None), ("tls", [*base, "--tls", str(pki.dir)], None)]
        if args.no_acl_log:
            cases.append(("tls-no-acl-log", [*base, "--tls", str(pki.dir), "--no-acl-log"], None))
        for repeat in range(args.repeats):
            for case, argv, env in cases:
                print(f"dsa bench tls: {case} run {repeat + 1}/{args.repeats}", file=sys.stderr, flush=True)
                r = _run(argv, args.timeout, env)
                same = {x: v for x, v in r.items() if x not in NOT_COMPARED}
                if ref is None:
                    ref = same
                identical &= same == ref
                rows.append(_row(case, r))
    med: dict[str, dict[str, float]] = {}
    names = [c[0] for c in cases]
    for case in names:
        rs = [r for r in rows if r["case"] == case]
        med[case] = {k: statistics.median(r[k] for r in rs)
                     for k in ("rtf", "cpu_world_per_sim_s", "cpu_agents_per_sim_s", "cpu_per_sim_s")}
    ratio = {case: {k: med[case][k] / med["tcp"][k] for k in med["tcp"]} for case in names[1:]}
    pvalue = {case: {k: _mann_whitney([r[k] for r in rows if r["case"] == case],
                                      [r[k] for r in rows if r["case"] == "tcp"]) for k in med["tcp"]}
              for case in names[1:]}
    out = {"robots": args.robots, "duration_s": args.duration, "seed": args.seed, "repeats": args.repeats,
           "identical_results": identical, "rows": rows, "median": med, "tls_over_tcp": ratio,
           "mann_whitney_p": pvalue,
           "load_average": os.getloadavg()}
    if args.json:
        print(json.dumps(out))
        return 0 if identical else 1
    print(f"dsa run, {args.robots} robots, {args.duration:g} s simulated, seed {args.seed}, {args.repeats} runs each "
          f"(alternated); load average {os.getloadavg()[0]:.1f}")
    head = {"tcp": "plain TCP", "tls": "mutual TLS", "tls-no-acl-log": "TLS, no log"}
    print(f"  {'':24s}" + "".join(f" {head[c]:>11s}" for c in names) + "".join(f" {c + ' / tcp':>19s}" for c in names[1:]))
    labels = {"rtf": "real-time factor", "cpu_world_per_sim_s": "world CPU s / sim s",
              "cpu_agents_per_sim_s": "agents CPU s / sim s", "cpu_per_sim_s": "total CPU s / sim s"}
    for k, label in labels.items():
        print(f"  {label:24s}" + "".join(f" {med[c][k]:11.3f}" for c in names)
              + "".join(f" {ratio[c][k]:19.3f}" for c in names[1:]))
    for c in names[1:]:
        print(f"  {c} vs tcp, Mann-Whitney p (two-sided): "
              + ", ".join(f"{labels[k]} {pvalue[c][k]:.3f}" for k in labels))
    print(f"  results bit-identical across all runs: {'yes' if identical else 'NO'}")
    return 0 if identical else 1
