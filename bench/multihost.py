#!/usr/bin/env python3
"""One world, its robots' agents on several hosts: Linux network namespaces stand in for them.

The layout docs/multihost.md recommends for a large swarm: the world's machine runs the world
(its own Zenoh router); every agent host runs one `dsa router` peered with the world's and
its agents as a few batched processes (`dsa agent --ids a-b --batch`) connected to that
router over loopback, so one TCP link per host crosses the network. Here each host is a
network namespace joined to the world's by a veth pair (10.79.<k>.1 <-> 10.79.<k>.2); all
share this machine's cores, so the figure is what the layout costs, not what more machines
would add. Lockstep; the result is compared with `dsa sim` for bit-identity. Needs root and
`ip`; every namespace and process is removed at the end, also on Ctrl-C.

    sudo python bench/multihost.py                              # 1000 robots, 2 hosts x 1 process
    sudo python bench/multihost.py --robots 100 --hosts 2 --procs-per-host 2 --duration 5
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from dsa import netns
from dsa.bench.scale import identical_results
from dsa.netns import in_ns as _in

PORT = 7447
NET = 79


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--robots", type=int, default=1000)
    ap.add_argument("--hosts", type=int, default=2)
    ap.add_argument("--procs-per-host", type=int, default=1, help="batched agent processes per host")
    ap.add_argument("--duration", type=float, default=5.0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--direct", action="store_true", help="agents connect straight to the world (no host routers)")
    ap.add_argument("--no-sim", action="store_true", help="skip the in-process comparison run")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    n, h, pp = a.robots, a.hosts, a.procs_per_host
    arena = round(math.sqrt(n / 0.4), 2)
    common = ["--robots", str(n), "--arena", str(arena), "--duration", str(a.duration), "--seed", str(a.seed)]
    procs: list[subprocess.Popen] = []
    logs = tempfile.TemporaryDirectory()
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    # the ranges: host k gets robots [k n / h, (k+1) n / h), split again among its processes
    edges = [round(i * n / (h * pp)) for i in range(h * pp + 1)]

    def start(argv: list[str], name: str) -> subprocess.Popen:
        with open(Path(logs.name) / f"{name}.out", "wb") as out, open(Path(logs.name) / f"{name}.err", "wb") as err:
            p = subprocess.Popen(argv, stdout=out, stderr=err, env=env, cwd=ROOT, start_new_session=True)
        procs.append(p)
        return p

    try:
        with netns.hosts(h, net=NET, prefix="b") as (world_ns, made):
            try:
                r, wall, r0 = _run(a, world_ns, [(m.ns, m.world_addr) for m in made], common, edges, start, logs.name)
            finally:  # every process ends before its namespace goes
                _stop(procs)
    except netns.NetnsUnavailable as exc:
        print(f"bench/multihost.py: {exc}", file=sys.stderr)
        return 2
    except WorldFailed as exc:
        print(f"bench/multihost.py: {exc}", file=sys.stderr)
        return 1
    finally:
        logs.cleanup()
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    z = r["zenoh"]
    row = {"robots": n, "hosts": h, "procs_per_host": pp, "routers": not a.direct, "rtf": r["rtf"],
           "wall_join_s": z["wall_join_s"], "wall_run_s": z["wall_run_s"], "wall_all_s": wall,
           "cpu_all_processes_s": (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime),
           "cmd_timeouts": z.get("cmd_timeouts"),
           "load_average": os.getloadavg()[0]}
    if not a.no_sim:
        s = json.loads(subprocess.run([sys.executable, "-m", "dsa.cli", "sim", *common, "--json", "--no-progress",
                                       "--viewer", "none", "--no-rrd"], capture_output=True, check=True,
                                      cwd=ROOT, env=env).stdout)
        row["sim_rtf"] = s["rtf"]
        row["identical_to_sim"] = identical_results(r, s)
    if a.json:
        print(json.dumps(row))
    else:
        print(f"{n} robots, {h} hosts x {pp} batched agent process(es){' via host routers' if not a.direct else ''}, "
              f"{a.duration:g} simulated s, lockstep (load average {row['load_average']:.1f})")
        for k, v in row.items():
            print(f"  {k:22s} {v:.3f}" if isinstance(v, float) else f"  {k:22s} {v}")
    return 0 if row.get("identical_to_sim", True) else 1


class WorldFailed(Exception):
    """The world process exited non-zero (its last lines are the message)."""


def _stop(procs: list[subprocess.Popen]) -> None:
    for p in procs:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGTERM)
    for p in procs:
        try:
            p.wait(timeout=20)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()


def _run(a: argparse.Namespace, world_ns: str, hosts: list[tuple[str, str]], common: list[str], edges: list[int],
         start, logs: str) -> tuple[dict, float, resource.struct_rusage]:
    """The world in its namespace, each host's router and agents in theirs; the world's result."""
    pp = a.procs_per_host
    listen = [x for _, addr in hosts for x in ("--zenoh-listen", f"tcp/{addr}:{PORT}")]
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.monotonic()
    world = start(_in(world_ns, "-m", "dsa.cli", "world", *listen, *common, "--json", "--require-all",
                      "--join-timeout", "600", "--no-progress"), "world")
    for k, (ns, addr) in enumerate(hosts):
        via = f"tcp/{addr}:{PORT}"
        if not a.direct:
            start(_in(ns, "-m", "dsa.cli", "router", "--listen", f"tcp/127.0.0.1:{PORT}", "--connect", via,
                      "--quiet"), f"router{k}")
            via = f"tcp/127.0.0.1:{PORT}"
        for j in range(pp):
            lo, hi = edges[k * pp + j], edges[k * pp + j + 1] - 1
            start(_in(ns, "-m", "dsa", "agent", "--ids", f"{lo}-{hi}", "--connect", via,
                      *(["--batch"] if hi > lo else [])), f"agents{k}-{j}")
    rc = world.wait(timeout=7200)
    wall = time.monotonic() - t0
    if rc != 0:
        err = (Path(logs) / "world.err").read_text().strip().splitlines()[-3:]
        raise WorldFailed(f"the world exited {rc}: {' | '.join(err)}")
    return json.loads((Path(logs) / "world.out").read_text()), wall, r0


if __name__ == "__main__":
    sys.exit(main())
