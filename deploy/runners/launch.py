"""The local launcher behind `dsa run`: the world in this process, N agent processes.

Rules:
1. Never fork after a Zenoh session is open (the child hangs). So the agents are spawned
   first (subprocess.Popen: fork+exec of a fresh `python -m agent`), and only then does this
   process open its session as the Zenoh router and run the world. The agents keep retrying
   to connect until the router is up.
2. Nothing is left behind. Every agent process gets its own session (process group); on any
   exit path -- the run's end, an error, Ctrl-C -- the launcher closes its Zenoh session
   (the agents see the world's "end" message and liveliness token go away and exit), waits,
   then sends SIGTERM to each group, waits, and SIGKILLs what is left. Interrupted or failed
   before the end, it does not wait: SIGTERM at once. Each agent's stdin is a pipe from the
   launcher: if the launcher dies (even by SIGKILL) the pipe closes and the agents exit.
4. The per-run secret (protocol/seal.py) goes to the agents as the first line on that pipe,
   never in argv. A listen port that is taken fails before any agent is spawned.
3. The result is the same object `dsa sim` prints (deploy/runners/inprocess.py's RunResult.summary),
   plus the Zenoh figures and the faults, so the lockstep result can be compared with the
   in-process one field by field.
"""

from __future__ import annotations

import contextlib
import errno
import os
import resource
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from deploy.report import jsonable
from deploy.runners.inprocess import RunResult
from deploy.settings import RunSettings
from protocol import seal as sealing
from protocol import session as zs
from protocol.errors import SettingsError
from world.core import World
from world.process import announce_start
from world.server import WorldServer
from world.server_settings import ServerSettings


@dataclass(frozen=True)
class LaunchOptions:
    agents_per_process: int = 1
    """Robots hosted by one agent process (each keeps its own Firmware and Zenoh session)."""
    batch: bool = False
    """Agent processes batch their robots' frames and commands (one message each way per tick)."""
    dispatch: str = "inline"
    """Agent frame dispatch: inline (on Zenoh's receive thread) or loop (asyncio)."""
    shutdown_timeout: float = 10.0
    """Wall seconds to wait for agents to exit by themselves, then again after SIGTERM."""
    log_dir: str | None = None
    """Where agents' stderr goes (agent-<first id>.log); default: a temporary directory."""
    python: str = sys.executable
    tls_dir: str | None = None
    """Agents connect with mutual TLS, each robot with its certificate from this directory."""


def chunk_ids(ids: Sequence[int], per_process: int) -> list[list[int]]:
    if per_process < 1:
        raise SettingsError(f"--agents-per-process must be >= 1, not {per_process}")
    ids = list(ids)
    return [ids[i:i + per_process] for i in range(0, len(ids), per_process)]


def _ids_arg(ids: Sequence[int]) -> str:
    if list(ids) == list(range(ids[0], ids[-1] + 1)):
        return f"{ids[0]}-{ids[-1]}" if len(ids) > 1 else str(ids[0])
    return ",".join(map(str, ids))


def _proc_stats(pid: int) -> dict[str, float] | None:
    """CPU seconds (user+sys) and peak RSS [MiB] of a live process, from /proc."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            fields = fh.read().rsplit(")", 1)[1].split()
        ticks = os.sysconf("SC_CLK_TCK")
        cpu = (int(fields[11]) + int(fields[12])) / ticks
        rss = hwm = 0.0
        with open(f"/proc/{pid}/status") as fh:
            for line in fh:
                if line.startswith("VmRSS:"):
                    rss = int(line.split()[1]) / 1024
                elif line.startswith("VmHWM:"):
                    hwm = int(line.split()[1]) / 1024
        return {"cpu_s": cpu, "rss_mib": rss, "peak_rss_mib": hwm}
    except (OSError, ValueError, IndexError):
        return None


class AgentFleet:
    """The agent processes of one run. Spawn before any Zenoh session exists; always shut down."""

    def __init__(self, ids: Sequence[int], connect: Sequence[str], swarm: str, opts: LaunchOptions,
                 lease_ms: int | None = None, config_timeout: float = 120.0, secret: bytes = b"") -> None:
        self.groups = chunk_ids(ids, opts.agents_per_process)
        self.connect = list(connect)
        self.swarm = swarm
        self.opts = opts
        self.lease_ms = lease_ms
        self.config_timeout = config_timeout
        self.secret = secret
        self.procs: list[subprocess.Popen] = []
        self.logs: list[Path] = []
        self._tmp: tempfile.TemporaryDirectory | None = None

    def __enter__(self) -> AgentFleet:
        self.spawn()
        return self

    def __exit__(self, exc_type: object, *exc: object) -> None:
        self.shutdown(graceful=exc_type is None)

    def command(self, ids: Sequence[int]) -> list[str]:
        cmd = [self.opts.python, "-m", "agent", "--ids", _ids_arg(ids), "--swarm", self.swarm,
               "--dispatch", self.opts.dispatch, "--config-timeout", str(self.config_timeout), "--secret-stdin"]
        for ep in self.connect:
            cmd += ["--connect", ep]
        if self.lease_ms is not None:
            cmd += ["--lease-ms", str(self.lease_ms)]
        if self.opts.batch and len(ids) > 1:
            cmd.append("--batch")
        if self.opts.tls_dir:
            cmd += ["--tls", self.opts.tls_dir]
        return cmd

    def spawn(self) -> None:
        if self.opts.log_dir:
            log_dir = Path(self.opts.log_dir)
            log_dir.mkdir(parents=True, exist_ok=True)
        else:
            self._tmp = tempfile.TemporaryDirectory(prefix="dsa-agents-")
            log_dir = Path(self._tmp.name)
        env = dict(os.environ)
        root = str(Path(__file__).resolve().parent.parent)
        env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
        try:
            for ids in self.groups:
                log = log_dir / f"agent-{ids[0]}.log"
                with open(log, "wb") as fh:
                    p = subprocess.Popen(self.command(ids), stdin=subprocess.PIPE, stdout=subprocess.DEVNULL,
                                         stderr=fh, env=env, start_new_session=True)
                self.procs.append(p)
                self.logs.append(log)
                assert p.stdin is not None  # stdin=PIPE
                try:  # the secret, then the pipe stays open: the agents' lifeline
                    p.stdin.write(self.secret.hex().encode() + b"\n")
                    p.stdin.flush()
                except OSError:
                    pass  # it died at once: check() reports it
        except BaseException:
            self.shutdown()
            raise

    def pids(self) -> dict[int, int]:
        """robot id -> pid of the process that hosts it."""
        return {rid: p.pid for ids, p in zip(self.groups, self.procs) for rid in ids}

    def check(self, *_: Any) -> None:
        """Raise if an agent process has already exited with an error (while joining)."""
        for ids, p, log in zip(self.groups, self.procs, self.logs):
            rc = p.poll()
            if rc not in (None, 0):
                tail = _tail(log)
                raise SettingsError(f"agent process for robots {_ids_arg(ids)} exited with {rc}"
                                    + (f": {tail}" if tail else ""))

    def reap(self) -> None:
        """Collect the agent processes that have ended (killed or crashed during a run), so
        that none waits as a zombie for the end of the run; their exit codes stay in Popen."""
        for p in self.procs:
            p.poll()

    def stats(self) -> list[dict[str, Any]]:
        """Per process: robots, pid, CPU so far, RSS now and peak (live processes only)."""
        out = []
        for ids, p in zip(self.groups, self.procs):
            st = _proc_stats(p.pid) if p.poll() is None else None
            if st is not None:
                out.append({"robots": len(ids), "pid": p.pid, **st})
        return out

    def shutdown(self, graceful: bool = True) -> None:
        """Wait for the agents to exit (``graceful``: the run ended and told them); SIGTERM
        their groups; SIGKILL what is left. Idempotent."""
        t = self.opts.shutdown_timeout
        if graceful:
            _wait_all(self.procs, t)
        for p in self.procs:  # the lifeline: agents still waiting for a world exit now
            if p.stdin is not None:
                with contextlib.suppress(OSError):
                    p.stdin.close()
        for sig in (signal.SIGTERM, signal.SIGKILL):
            alive = [p for p in self.procs if p.poll() is None]
            if not alive:
                break
            for p in alive:
                with contextlib.suppress(ProcessLookupError, PermissionError):
                    os.killpg(p.pid, sig)
            _wait_all(alive, t if sig == signal.SIGTERM else 5.0)
        # the agents' own children, if any, share their process group
        for p in self.procs:
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(p.pid, signal.SIGKILL)
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None

    def exit_codes(self) -> list[int | None]:
        return [p.poll() for p in self.procs]


def _wait_all(procs: Sequence[subprocess.Popen], timeout: float) -> None:
    deadline = time.monotonic() + timeout
    for p in procs:
        left = deadline - time.monotonic()
        try:
            p.wait(timeout=max(left, 0.01))
        except subprocess.TimeoutExpired:
            pass


def _tail(path: Path, n: int = 300) -> str:
    try:
        return path.read_text(errors="replace").strip().splitlines()[-1][-n:]
    except (OSError, IndexError):
        return ""


def check_listen(endpoints: Sequence[str]) -> None:
    """A TCP listen port that is taken fails here, before any agent is spawned (one line)."""
    for ep in endpoints:
        proto, _, rest = ep.partition("/")
        host, _, port = rest.rpartition(":")
        if proto != "tcp" or not port.isdigit():
            continue
        host = host.strip("[]") or "127.0.0.1"
        fam = socket.AF_INET6 if ":" in host else socket.AF_INET
        with socket.socket(fam, socket.SOCK_STREAM) as s:
            try:
                s.bind((host, int(port)))
            except OSError as exc:
                why = "in use (another world?)" if exc.errno == errno.EADDRINUSE else exc.strerror
                raise SettingsError(f"--zenoh-listen {ep}: the address is {why}: choose a free port") from None


def run_config(settings: RunSettings) -> dict[str, Any]:
    """What the world serves to joining agents: the seed, the firmware settings and which
    robots run an adversary firmware (agent/adversaries.py)."""
    return {"seed": settings.seed, "firmware": jsonable(settings.to_dict()["firmware"]),
            "scenario": settings.scenario, "adversaries": [list(a) for a in settings.world.adversaries]}


def default_join_timeout(n_agents_processes: int) -> float:
    """Agent processes import numpy and open a session: ~0.5-1 s of CPU each on 2 cores."""
    return max(60.0, 1.0 * n_agents_processes)


def launch(settings: RunSettings, server: ServerSettings, opts: LaunchOptions = LaunchOptions(),
           progress: Callable[[Any], None] | None = None,
           on_tick: Callable[[Any, dict], None] | None = None,
           on_fleet: Callable[[AgentFleet], None] | None = None,
           announce: bool = True, prepare: Callable[[World], None] | None = None,
           note: Callable[[str], None] | None = None) -> tuple[RunResult, dict[str, Any]]:
    """Run one swarm: agents as processes, the world here. Returns (RunResult, world report).

    ``server.listen`` empty: a free port on 127.0.0.1 is chosen. ``server.mode == "client"``:
    world and agents join the routers in ``server.connect``. ``on_fleet(fleet)`` is called
    once the agents are spawned (tests use it to find pids); ``prepare(world)`` before
    anything else (output streams, a handle for a partial result). Without a secret in
    ``server`` one is made for this run."""
    import dataclasses

    world = World(settings.world, settings.seed, settings.n_ticks)  # fails fast on impossible settings
    if prepare is not None:
        prepare(world)
    if server.seal and not server.secret:
        server = dataclasses.replace(server, secret=sealing.new_secret())
    if server.security is not None:
        if opts.batch and opts.agents_per_process > 1:
            raise SettingsError("--batch is not available with --tls: each robot keeps its own certificate")
        opts = dataclasses.replace(opts, tls_dir=server.security.dir)
        missing = [rid for rid in world.robot_ids if rid not in server.security.identities.robots]
        if missing:
            raise SettingsError(f"--tls {server.security.dir}: no certificate for robots {missing}: "
                                f"`dsa certs issue {server.security.dir} --ids ...`")
    if server.mode == "router":
        proto = "tls" if server.security is not None else "tcp"
        listen = list(server.listen) or [zs.endpoint(port=zs.free_port(), proto=proto)]
        check_listen(listen)
        server = dataclasses.replace(server, listen=tuple(listen))
        connect = [_reachable(ep) for ep in listen]
    else:
        connect = list(server.connect)
    fleet = AgentFleet(world.robot_ids, connect, server.swarm, opts, server.lease_ms,
                       config_timeout=max(120.0, server.join_timeout + 30), secret=server.secret)
    extra: dict[str, Any] = {}
    c_self0 = time.process_time()
    ch0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    with fleet:  # spawned now, before this process opens any Zenoh session
        if on_fleet is not None:
            on_fleet(fleet)
        marks: dict[str, Any] = {}

        def on_start(srv: WorldServer) -> None:
            if announce:
                announce_start(srv, note)
            marks["cpu_world0"] = time.process_time()
            marks["agents0"] = {s["pid"]: s for s in fleet.stats()}

        def on_finish(srv: WorldServer) -> None:
            marks["cpu_world"] = time.process_time() - marks.get("cpu_world0", c_self0)
            marks["agents1"] = fleet.stats()

        next_note = [time.monotonic() + 5.0]

        def on_wait(srv: WorldServer) -> None:
            fleet.check()
            if announce and time.monotonic() > next_note[0]:
                next_note[0] = time.monotonic() + 5.0
                msg = f"dsa run: {len(srv.roster.joined)} of {len(srv.ids)} robots joined"
                if note is not None:
                    note(msg)
                else:
                    print(msg, file=sys.stderr, flush=True)

        def progress_and_reap(pr: Any) -> None:  # every progress_every wall seconds
            fleet.reap()
            if progress is not None:
                progress(pr)

        with WorldServer(world, server, run_config(settings)) as srv:
            report = srv.run(progress=progress_and_reap, on_tick=on_tick, on_wait=on_wait, on_start=on_start,
                             on_finish=on_finish)
        cpu_world = marks["cpu_world"]
        agents1 = marks["agents1"]
        # closing the session told the agents to exit; the fleet reaps them
    ch1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    a0 = marks.get("agents0", {})
    per_proc = []
    for s in agents1:
        s0 = a0.get(s["pid"])
        per_proc.append({**s, "cpu_run_s": s["cpu_s"] - (s0["cpu_s"] if s0 else 0.0)})
    z = report["zenoh"]
    z["agent_processes"] = len(fleet.procs)
    z["agents_per_process"] = opts.agents_per_process
    z["agent_dispatch"] = opts.dispatch
    z["agent_batch"] = opts.batch
    z["cpu_world_run_s"] = cpu_world
    z["cpu_agents_run_s"] = sum(p["cpu_run_s"] for p in per_proc)
    z["cpu_agents_total_s"] = (ch1.ru_utime + ch1.ru_stime) - (ch0.ru_utime + ch0.ru_stime)
    z["agent_peak_rss_mib_max"] = max((p["peak_rss_mib"] for p in per_proc), default=None)
    z["agent_peak_rss_mib_mean"] = (sum(p["peak_rss_mib"] for p in per_proc) / len(per_proc)) if per_proc else None
    z["world_peak_rss_mib"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    z["agent_exit_codes"] = sorted({c for c in fleet.exit_codes() if c is not None})
    extra.update(summary_extra(report))
    extra["agent_process_stats"] = per_proc
    wall = z["wall_run_s"]
    cpu_total = cpu_world + z["cpu_agents_run_s"]
    result = RunResult(settings, world, None, wall, extra, cpu_total if cpu_total > 0 else None)
    return result, report


def summary_extra(report: dict[str, Any]) -> dict[str, Any]:
    """The fields `dsa run` and `dsa world` add to the `dsa sim` result object."""
    z = report["zenoh"]
    out: dict[str, Any] = {"backend": "zenoh", "clock": z["clock"], "swarm": z["swarm"],
                           "zenoh_bytes_per_s_per_robot": z["zenoh_bytes_per_s_per_robot"],
                           "zenoh": z, "faults": report["faults"]}
    if "security" in report:
        out["security"] = report["security"]
        out["security_summary"] = report["security"]["summary"]
    if z["clock"] == "realtime":
        out["late_commands"] = z["late_commands"]
    return out


def _reachable(listen_ep: str) -> str:
    """Where a local agent connects for a listen endpoint (0.0.0.0 / [::] -> loopback)."""
    proto, _, rest = listen_ep.partition("/")
    host, _, port = rest.rpartition(":")
    if host in ("0.0.0.0", "[::]", "::", ""):  # noqa: S104 -- a comparison: where to connect to a wildcard listener
        host = "127.0.0.1"
    return f"{proto}/{host}:{port}"
