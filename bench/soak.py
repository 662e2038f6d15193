"""Soak: a long realtime `dsa run` with agents killed and restarted at random; memory and
file descriptors over time, no lost result, no orphan.

    nice -n 10 python bench/soak.py --duration 7200 --robots 50 --report /tmp/soak

What it does:
1. Starts `dsa run --clock realtime --robots N --out REPORT/out --json` on a fixed port, with
   a swarm secret in a file (so that restarted agents can join) and its own swarm name.
2. Every --sample-every wall seconds: the world process's RSS, open file descriptors and
   threads, and how many agent processes of this swarm are alive (REPORT/samples.csv).
3. At random (exponential gaps, mean --kill-every s) SIGKILLs one agent process (its K robots,
   batched) and starts a replacement for the same robots a few seconds later, as an operator
   rebooting robots would (`python -m dsa agent --ids A-B --batch --secret-file F`). The world
   marks the robots dead, then rejoined.
4. At the end: `dsa run` must exit 0 with one JSON object on stdout, metrics.json must be
   valid and its final figures the last row of robots.csv; no process of the swarm may
   be left 45 s after the end. RSS growth after warm-up: per hour (linear fit, 95 % interval)
   and per agent restart.

Prints one JSON object (the summary); progress on stderr. It stops by itself.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import json
import math
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from dsa.protocol import seal as sealing
from dsa.shells import session as zs


def _status(pid: int) -> dict[str, float] | None:
    try:
        out: dict[str, float] = {}
        with open(f"/proc/{pid}/status") as fh:
            for line in fh:
                k, _, v = line.partition(":")
                if k in ("VmRSS", "VmHWM"):
                    out[k] = int(v.split()[0]) / 1024
                elif k == "Threads":
                    out[k] = int(v)
        out["fds"] = len(os.listdir(f"/proc/{pid}/fd"))
        return out
    except (OSError, ValueError):
        return None


def swarm_pids(swarm: str) -> dict[int, list[int]]:
    """Agent processes of ``swarm``: pid -> robot ids (from their command lines)."""
    out: dict[int, list[int]] = {}
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            with open(f"/proc/{d}/cmdline", "rb") as fh:
                argv = fh.read().split(b"\0")
        except OSError:
            continue
        if b"agent" not in argv or swarm.encode() not in argv:
            continue
        try:
            with open(f"/proc/{d}/stat") as fh:
                if fh.read().rsplit(")", 1)[1].split()[0] == "Z":
                    continue
        except OSError:
            continue
        ids: list[int] = []
        for flag in (b"--id", b"--ids"):
            if flag in argv:
                v = argv[argv.index(flag) + 1].decode()
                if "-" in v:
                    a, b = map(int, v.split("-"))
                    ids = list(range(a, b + 1))
                else:
                    ids = [int(x) for x in v.split(",")]
        out[int(d)] = ids
    return out


def analyse(samples: list[dict]) -> dict:
    """RSS and fds over the run, and RSS growth after warm-up (the first 10 %) per hour and per
    agent restart. With restarts at a steady rate the two are collinear: each figure is the
    growth as if all of it came from that cause (bench/soak.py cannot tell them apart; a
    soak with --kill-every large measures time alone)."""
    if not samples:
        return {}
    rss = [s["rss_mib"] for s in samples]
    fds = [s["fds"] for s in samples]
    out: dict = {"rss_mib_first": rss[0], "rss_mib_last": rss[-1], "rss_mib_max": max(rss),
                 "fds_min": min(fds), "fds_max": max(fds), "fds_last": fds[-1]}
    warm = [s for s in samples if s["wall_s"] >= 0.1 * samples[-1]["wall_s"] and s["agents_alive"] > 0]
    if len(warm) >= 4:
        from scipy import stats

        a, b = warm[0], warm[-1]
        hours = (b["wall_s"] - a["wall_s"]) / 3600
        restarts = b["restarts"] - a["restarts"]
        grow = b["rss_mib"] - a["rss_mib"]
        lr = stats.linregress([s["wall_s"] / 3600 for s in warm], [s["rss_mib"] for s in warm])
        tq = stats.t.ppf(0.975, len(warm) - 2)
        out.update({"rss_after_warmup_mib": [a["rss_mib"], b["rss_mib"]], "hours_after_warmup": hours,
                    "restarts_after_warmup": restarts,
                    "rss_mib_per_hour": [lr.slope, lr.slope - tq * lr.stderr, lr.slope + tq * lr.stderr],
                    "rss_mib_per_restart_if_all_from_restarts": grow / restarts if restarts else None,
                    "fds_after_warmup": [min(s["fds"] for s in warm), max(s["fds"] for s in warm)]})
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=7200.0, help="simulated seconds (realtime: as many wall seconds)")
    ap.add_argument("--robots", type=int, default=50)
    ap.add_argument("--arena", type=float, default=11.2, help="arena side [m] (the paper's density for 50 robots)")
    ap.add_argument("--kill-every", type=float, default=60.0, help="mean wall seconds between agent kills")
    ap.add_argument("--restart-after", type=float, default=3.0, help="wall seconds before the killed agent is restarted")
    ap.add_argument("--sample-every", type=float, default=30.0, help="wall seconds between samples")
    ap.add_argument("--first-kill", type=float, default=60.0, help="no kill in the first this many wall seconds (join)")
    ap.add_argument("--agents-per-process", type=int, default=10, metavar="K",
                    help="robots per agent process (batched); a kill takes the K robots of one process")
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--report", required=True, help="directory for samples.csv, out/, logs")
    ap.add_argument("--analyse", action="store_true", help="only fit REPORT/samples.csv of an earlier soak")
    args = ap.parse_args(argv)
    if args.analyse:
        with open(Path(args.report) / "samples.csv", newline="") as fh:
            rows = [{k: float(v) for k, v in r.items()} for r in csv.DictReader(fh)]
        print(json.dumps(analyse(rows)))
        return 0
    signal.signal(signal.SIGINT, signal.default_int_handler)  # even when started in the background

    def on_term(signum, frame):
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, on_term)

    rep = Path(args.report)
    rep.mkdir(parents=True, exist_ok=True)
    (rep / "logs").mkdir(exist_ok=True)
    secret_file = rep / "secret"
    secret_file.write_text(sealing.new_secret().hex() + "\n")
    secret_file.chmod(0o600)
    port = zs.free_port()
    ep = zs.endpoint(port=port)
    swarm = f"soak{os.getpid()}"
    rng = random.Random(args.seed)
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    cmd = [sys.executable, "-m", "dsa.cli", "run", "--clock", "realtime", "--robots", str(args.robots),
           "--arena", str(args.arena), "--duration", str(args.duration), "--seed", str(args.seed),
           "--swarm", swarm, "--zenoh-listen", ep, "--secret-file", str(secret_file),
           "--agents-per-process", str(args.agents_per_process), *(["--batch"] if args.agents_per_process > 1 else []),
           "--out", str(rep / "out"), "--no-rrd", "--viewer", "none", "--json", "--no-progress",
           "--agent-logs", str(rep / "logs")]
    out_fh = open(rep / "run.json", "wb")  # noqa: SIM115 -- held open for the world's whole life
    err_fh = open(rep / "run.err", "wb")  # noqa: SIM115
    world = subprocess.Popen(cmd, stdout=out_fh, stderr=err_fh, stdin=subprocess.DEVNULL, cwd=ROOT, env=env,
                             start_new_session=True)
    restarted: list[subprocess.Popen] = []
    restart_codes: list[int] = []  # of restarted agents that have ended (reaped as they end)
    pending: list[tuple[float, int]] = []
    kills = restarts = 0
    t0 = time.monotonic()
    next_sample = t0
    next_kill = t0 + args.first_kill + rng.expovariate(1.0 / args.kill_every)  # after the join
    samples = []
    fields = ["wall_s", "rss_mib", "hwm_mib", "fds", "threads", "agents_alive", "kills", "restarts"]
    with open(rep / "samples.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(fields)
        try:
            while world.poll() is None:
                now = time.monotonic()
                if now >= next_sample:
                    next_sample += args.sample_every
                    st = _status(world.pid)
                    if st is not None:
                        row = [round(now - t0, 1), round(st["VmRSS"], 2), round(st["VmHWM"], 2), st["fds"],
                               st["Threads"], len(swarm_pids(swarm)), kills, restarts]
                        w.writerow(row)
                        fh.flush()
                        samples.append(dict(zip(fields, row)))
                        print(f"soak: {row}", file=sys.stderr, flush=True)
                if now >= next_kill and now - t0 < args.duration - 30:
                    next_kill = now + rng.expovariate(1.0 / args.kill_every)
                    procs = {p: ids for p, ids in swarm_pids(swarm).items() if ids}
                    if procs:
                        pid = rng.choice(sorted(procs))
                        try:
                            os.kill(pid, signal.SIGKILL)
                            kills += 1
                            pending.append((now + args.restart_after, procs[pid]))
                        except ProcessLookupError:
                            pass
                for when, ids in list(pending):
                    if now >= when:
                        pending.remove((when, ids))
                        log = open(rep / "logs" / f"restart-{ids[0]}-{restarts}.log", "wb")  # noqa: SIM115 -- the child's log
                        idarg = f"{ids[0]}-{ids[-1]}" if len(ids) > 1 else str(ids[0])
                        restarted.append(subprocess.Popen(
                            [sys.executable, "-m", "dsa", "agent", "--ids", idarg, *(["--batch"] if len(ids) > 1 else []),
                             "--swarm", swarm, "--connect", ep, "--secret-file", str(secret_file),
                             "--config-timeout", "20"],
                            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=log, cwd=ROOT, env=env,
                            start_new_session=True))
                        log.close()
                        restarts += 1
                for p in [p for p in restarted if p.poll() is not None]:  # reap: no zombie waits for the end
                    restarted.remove(p)
                    restart_codes.append(p.returncode)
                time.sleep(0.5)
        except KeyboardInterrupt:
            world.send_signal(signal.SIGTERM)
        finally:
            rc = world.wait()
            out_fh.close()
            err_fh.close()
    # no orphans: everything of this swarm must be gone within 45 s of the end (a restarted
    # agent that had not joined yet waits its --config-timeout, 20 s, for a world)
    deadline = time.monotonic() + 45.0
    while swarm_pids(swarm) and time.monotonic() < deadline:
        time.sleep(0.5)
    orphans = sorted(swarm_pids(swarm))
    for p in orphans:
        with contextlib.suppress(OSError):
            os.kill(p, signal.SIGKILL)
    restart_codes += [p.wait(timeout=10) for p in restarted]
    result_ok = False
    final_row_ok = False
    faults: dict = {}
    try:
        res = json.loads((rep / "run.json").read_text())
        metrics = json.loads((rep / "out" / "metrics.json").read_text())
        result_ok = res.get("final_tick") == metrics.get("final_tick") and not res.get("partial")
        faults = res.get("faults", {})
        with open(rep / "out" / "robots.csv") as fh:
            last = fh.readlines()[-1].split(",")
        final_row_ok = math.isclose(float(last[0]), metrics["final_t_s"])
    except (OSError, ValueError, KeyError, IndexError) as exc:
        print(f"soak: result check failed: {exc}", file=sys.stderr)
    summary = {"exit_code": rc, "wall_s": time.monotonic() - t0, "kills": kills, "restarts": restarts,
               "restart_exit_codes": sorted(set(restart_codes)), "orphans": len(orphans),
               "result_ok": result_ok, "final_row_ok": final_row_ok,
               "dead_events": len(faults.get("dead", [])), "rejoined_events": len(faults.get("rejoined", [])),
               "samples": len(samples)}
    summary.update(analyse(samples))
    print(json.dumps(summary))
    return 0 if rc == 0 and not orphans and result_ok and final_row_ok else 1


if __name__ == "__main__":
    sys.exit(main())
