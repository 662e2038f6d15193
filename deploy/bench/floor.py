"""The floor under `dsa run`: lockstep ping-pong over Zenoh with no firmware and no world.

Why: `dsa bench scale` shows where `dsa run` stands; this shows how fast any Python
lockstep over Zenoh can go on this machine, so the gap between the two is what our own
code costs, and the rest is Zenoh's Python binding and the OS. A "world" (the Zenoh router,
in this process) publishes one payload per robot per tick, the way `dsa run` publishes tick
frames, and waits until every "agent" (one client process each, or K robots per process)
has answered, exactly the lockstep handshake, with the same session settings
(deploy/shells/session.py: loopback, multicast scouting off, direct callbacks, express puts).
Payloads are opaque bytes of the size of our tick frame and command (~130 and ~80 bytes).

    python -m dsa.bench.floor                # 10 agent processes, 3000 ticks
    python -m dsa.bench.floor --agents 10 --per-process 10 --batch

`dsa bench scale` runs it beside every case (the "floor" columns).

Prints ticks per second, the real-time factor it would allow at 60 Hz, and CPU per tick
for the world and for the agents (their own rusage, reported back at the end).
"""

from __future__ import annotations

import json
import os
import resource
import statistics
import subprocess
import sys
import threading
import time
from typing import TypedDict

from dsa.shells import session as zs

PHYSICS_HZ = 60
TICK_BYTES = 130
CMD_BYTES = 80
PREFIX = "dsafloor"


def _cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def echo(first: int, count: int, connect: str, broadcast: bool = False, batch: bool = False) -> int:
    """Agent side: K robots in this process, each with its own session; answer every ping.
    With ``batch`` the first robot's session takes one ping for all K and sends one pong."""
    sessions: list[zs.Session] = []
    keep: list[object] = []  # publishers, subscribers, tokens: held until the end
    reporter: zs.Publisher | None = None  # the first robot's publisher
    stop = threading.Event()
    cpu0: list[float] = []  # CPU at the first ping: start-up (imports, sessions) is not counted
    reply = b"c" * CMD_BYTES * (count if batch else 1)
    for rid in range(first, first + count):
        s = zs.open_session(zs.client_settings([connect]))
        sessions.append(s)
        if batch and rid != first:
            keep.append(s.liveliness().declare_token(f"{PREFIX}/alive/{rid}"))
            continue
        pub = s.declare_publisher(f"{PREFIX}/pong/{rid}", express=True,
                                  congestion_control=zs.CongestionControl.BLOCK)
        keep.append(pub)
        if reporter is None:
            reporter = pub

        def on_ping(sample, pub=pub):
            data = sample.payload.to_bytes()
            if data == b"end":
                stop.set()
                return
            if not cpu0:
                cpu0.append(_cpu_s())
            pub.put(reply)

        key = f"{PREFIX}/ping/all" if broadcast else f"{PREFIX}/ping/{rid}"
        keep.append(s.declare_subscriber(key, zs.direct_callback(on_ping)))
        keep.append(s.liveliness().declare_token(f"{PREFIX}/alive/{rid}"))
    stop.wait(600)
    cpu = _cpu_s() - (cpu0[0] if cpu0 else 0.0)
    assert reporter is not None  # the first robot always has one
    reporter.put(json.dumps({"cpu_s": cpu}).encode())  # the first robot's publisher reports
    time.sleep(0.2)
    keep.clear()
    for s in sessions:
        zs.close(s)
    return 0


class _PingState(TypedDict):
    """What the world's callbacks and its tick loop share (under ``lock``)."""

    waiting: int
    """Pongs still due this tick (robots; a batched pong counts for its K)."""
    alive: int
    """Robots whose liveliness token has appeared."""
    reports: list[dict]
    """The agents' closing CPU reports."""


def floor(n: int, per: int = 1, ticks: int = 3000, broadcast: bool = False, batch: bool = False) -> dict:
    """Run the ping-pong; return ticks per second, the real-time factor it allows, and CPU."""
    port = zs.free_port()
    connect = zs.endpoint(port=port)
    session = zs.open_session(zs.router_settings([connect]))
    lock = threading.Lock()
    wake = threading.Event()
    state: _PingState = {"waiting": 0, "alive": 0, "reports": []}

    def on_pong(sample):
        data = sample.payload.to_bytes()
        with lock:
            if data.startswith(b"{"):
                state["reports"].append(json.loads(data))
                wake.set()
                return
            state["waiting"] -= per if batch else 1
            if state["waiting"] <= 0:
                wake.set()

    def on_alive(sample):
        with lock:
            state["alive"] += 1
            wake.set()

    keep = [session.declare_subscriber(f"{PREFIX}/pong/*", zs.direct_callback(on_pong)),
            session.liveliness().declare_subscriber(f"{PREFIX}/alive/*", zs.direct_callback(on_alive))]
    pubs = [session.declare_publisher(f"{PREFIX}/ping/{i}", express=True,
                                      congestion_control=zs.CongestionControl.BLOCK)
            for i in (range(0, n, per) if batch else range(n))]
    if broadcast:
        pubs.append(session.declare_publisher(f"{PREFIX}/ping/all", express=True,
                                              congestion_control=zs.CongestionControl.BLOCK))
    procs = [subprocess.Popen([sys.executable, "-m", "dsa.bench.floor", "--echo", str(first),
                               "--count", str(min(per, n - first)), "--connect", connect]
                              + (["--broadcast"] if broadcast else []) + (["--batch"] if batch else []))
             for first in range(0, n, per)]
    finished = False
    try:
        deadline = time.monotonic() + 120
        while state["alive"] < n:
            if time.monotonic() > deadline or any(p.poll() is not None for p in procs):
                raise RuntimeError("agents did not join")
            wake.wait(0.5)
            wake.clear()
        payload = b"t" * TICK_BYTES * (n if broadcast else per if batch else 1)
        sends = pubs[-1:] if broadcast else pubs
        t0, c0 = time.perf_counter(), _cpu_s()
        for _ in range(ticks):
            with lock:
                state["waiting"] = n  # a batched pong counts for its K robots
                wake.clear()
            for pub in sends:
                pub.put(payload)
            while True:
                with lock:
                    if state["waiting"] <= 0:
                        break
                if not wake.wait(30):
                    raise RuntimeError("an agent stopped answering")
        wall, world_cpu = time.perf_counter() - t0, _cpu_s() - c0
        for pub in pubs:
            pub.put(b"end")
        deadline = time.monotonic() + 30
        while len(state["reports"]) < len(procs) and time.monotonic() < deadline:
            wake.wait(0.5)
            wake.clear()
        finished = True
    finally:
        for p in procs:  # after "end" they exit by themselves; after a failure, at once
            try:
                p.wait(timeout=20 if finished else 0.1)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        keep.clear()
        pubs.clear()
        zs.close(session)
    agent_cpu = [r["cpu_s"] for r in state["reports"]]
    tps = ticks / wall
    return {
        "agents": n, "per_process": per, "broadcast": broadcast, "batch": batch, "processes": len(procs),
        "ticks": ticks,
        "ticks_per_s": tps, "rtf_ceiling": tps / PHYSICS_HZ,
        "world_cpu_us_per_tick": world_cpu / ticks * 1e6,
        "agent_process_cpu_us_per_tick": statistics.median(agent_cpu) / ticks * 1e6 if agent_cpu else None,
        "note": "agent CPU from each process's first ping to the end (start-up not counted)",
    }


def main(argv: list[str] | None = None) -> int:
    """`python -m dsa.bench.floor` (its flags: deploy/cli/bench_flags.py), or one of its agents (--echo)."""
    from dsa.cli.bench_flags import floor_parser

    ap = floor_parser(__doc__.split("\n\n")[0])
    a = ap.parse_args(argv)
    if a.echo is not None:
        return echo(a.echo, a.count, a.connect, a.broadcast, a.batch)
    if a.agents < 1 or a.per_process < 1 or a.ticks < 1:
        ap.error("--agents, --per-process and --ticks must be at least 1")
    r = floor(a.agents, a.per_process, a.ticks, a.broadcast, a.batch)
    r["cpus"] = os.cpu_count()
    r["load_average"] = os.getloadavg()[0]
    if a.json:
        print(json.dumps(r))
    else:
        how = ("one broadcast tick message" if r["broadcast"] else
               "one tick message per process" if r["batch"] else "one tick message per robot")
        print(f"zenoh floor: {r['agents']} robots in {r['processes']} agent process(es), {how}, "
              f"{r['ticks']} lockstep ticks, load average {r['load_average']:.1f}")
        print(f"  {r['ticks_per_s']:.0f} ticks/s = at most {r['rtf_ceiling']:.1f}x real time at {PHYSICS_HZ} Hz")
        print(f"  world CPU {r['world_cpu_us_per_tick']:.0f} us/tick; agent process CPU "
              f"{r['agent_process_cpu_us_per_tick']:.0f} us/tick (median, from the first ping)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
