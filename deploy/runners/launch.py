"""The local launcher behind `dsa run`: the world in this process, N agent processes.

Rules:
1. Never fork after a Zenoh session is open (the child hangs). So the agents are spawned
   first (subprocess.Popen: fork+exec of a fresh `python -m dsa agent`), and only then does this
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
5. Plugins (docs/plugins.md): the run config names every plugin the run uses with its
   distribution and version (run_config), and the step budget; an agent that lacks one exits
   at once with one line (exit 2), which the join reports as a SettingsError. An agent whose
   plugin fails during the run (a PluginError: raised, bad velocity, too slow) prints its
   line and exits 1; the launcher notices it when that robot's command goes missing and
   stops the run with that PluginError (the caller writes the partial result, exit 1).
"""

from __future__ import annotations

import contextlib
import dataclasses
import errno
import os
import resource
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from dsa.protocol import plugins
from dsa.protocol import seal as sealing
from dsa.protocol.errors import PluginError, SettingsError
from dsa.protocol.shapes import DEFAULT_SCHEDULE
from dsa.report import jsonable
from dsa.runners.inprocess import RunResult
from dsa.settings import RunSettings
from dsa.shells import session as zs
from dsa.shells.server_settings import ServerSettings
from dsa.shells.step_watch import DEFAULT_PLUGIN_TIMEOUT
from dsa.shells.world_process import announce_start
from dsa.shells.world_server import WorldServer
from dsa.world.core import World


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
    plugin_timeout: float = DEFAULT_PLUGIN_TIMEOUT
    """The agents' per-step budget [s] (--plugin-timeout; 0: none), in the run config (rule 5)."""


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
        cmd = [self.opts.python, "-m", "dsa", "agent", "--ids", _ids_arg(ids), "--swarm", self.swarm,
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
        if len(self.groups) > 1:
            _warm_kernels(env, self.opts.batch)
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
        """Raise if an agent process has already exited with an error (while joining): the
        PluginError of a plugin that failed there (rule 5), else a SettingsError."""
        for ids, p, log in zip(self.groups, self.procs, self.logs):
            rc = p.poll()
            if rc not in (None, 0):
                tail = _tail(log)
                failed = PluginError.from_line(_tail(log, 4000)) if rc == 1 else None
                if failed is not None:
                    raise failed
                raise SettingsError(f"agent process for robots {_ids_arg(ids)} exited with {rc}"
                                    + (f": {tail}" if tail else ""))

    def check_plugins(self) -> None:
        """Raise the PluginError of an agent process that exited on one (rule 5), the earliest
        (tick, robot) of those that did; nothing else."""
        failed = [e for p, log in zip(self.procs, self.logs) if p.poll() == 1
                  and (e := PluginError.from_line(_tail(log, 4000))) is not None]
        if failed:
            raise min(failed, key=lambda e: (e.tick if e.tick is not None else -1, e.robot or 0))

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


WARM_TIMEOUT = 300.0
"""Wall-clock bound on the warming child [s]: a first compile takes seconds to tens of them."""


def _warm_kernels(env: dict[str, str], batched: bool, timeout: float = WARM_TIMEOUT) -> None:
    """Compile the firmware's kernels once, in a child of their own, before the agents start:
    on a machine whose numba cache is cold, N agents compiling at once would take N times as
    long (they share the cores) and could outlast the join timeout. With the cache warm this
    is one short process (it loads the cache and exits); the world process never imports the
    compiler itself. A failure here is not fatal: each agent warms its own kernels anyway.
    `batched`: the agents batch their robots, so the batched step's kernels too. The child
    runs in a process group of its own, with the helper it may start (deploy/runners/warm.py):
    past the timeout, or on Ctrl-C, the whole group is killed, so neither outlives this."""
    code = f"from dsa.runners.warm import warm_kernels; warm_kernels({batched})"
    try:
        child = subprocess.Popen([sys.executable, "-c", code], env=env, stdin=subprocess.DEVNULL,
                                 stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    except (OSError, subprocess.SubprocessError):
        return
    try:
        with contextlib.suppress(subprocess.TimeoutExpired):
            child.wait(timeout=timeout)
    finally:
        if child.poll() is None:  # past its timeout, or interrupted: the child and its helper
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(child.pid, signal.SIGKILL)
            child.wait()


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


def run_config(settings: RunSettings, plugin_timeout: float = DEFAULT_PLUGIN_TIMEOUT) -> dict[str, Any]:
    """What the world serves to joining agents: the seed, the firmware settings, which
    robots run an adversary firmware (agent/adversaries.py), the plugins the run uses and the
    agents' step budget (rule 5)."""
    return {"seed": settings.seed, "firmware": jsonable(settings.to_dict()["firmware"]),
            "scenario": settings.scenario, "adversaries": [list(a) for a in settings.world.adversaries],
            "plugins": run_plugins(settings), "plugin_timeout": float(plugin_timeout)}


def run_plugins(settings: RunSettings) -> list[dict[str, Any]]:
    """Every plugin a run uses, with its distribution and version (protocol/plugins.py describe):
    the robots' (behaviour, shapes, adversary kinds with their robots) and the world's
    (scenario, radio model, per-tick metrics)."""
    f, w = settings.firmware, settings.world
    shape_names = {n for n, _ in f.shapes} | {n for n, _ in w.shapes} | \
        (set(DEFAULT_SCHEDULE) if f.behaviour == "sf" and not f.shapes else set())
    kinds: dict[str, list[int]] = {}
    for rid, kind in w.adversaries:
        kinds.setdefault(kind.partition(":")[0], []).append(rid)
    radio = w.radio.model or ("perfect" if w.radio.perfect else "model")
    return [plugins.describe("behaviour", f.behaviour),
            *(plugins.describe("shape", n) for n in sorted(shape_names)),
            *(plugins.describe("adversary", k, robots=ids) for k, ids in sorted(kinds.items())),
            plugins.describe("scenario", settings.scenario), plugins.describe("radio_model", radio),
            *(plugins.describe("metric", m) for m in w.metrics)]


def default_join_timeout(n_agents_processes: int) -> float:
    """Agent processes import numpy and open a session: ~0.5-1 s of CPU each on 2 cores."""
    return max(60.0, 1.0 * n_agents_processes)


NOTE_EVERY_S = 5.0
WATCH_EVERY_S = 0.05
"""Wall seconds between looks at the agents while a robot's command is missing (rule 5)."""
EXIT_WAIT_S = 2.0
"""Lockstep: wall seconds to wait for the agent of a robot that just went missing to exit."""
"""Wall seconds between the "N of M robots joined" notes while the agents join."""


@dataclass(frozen=True)
class LaunchPlan:
    """The settings of one launch, resolved once before any process starts."""

    server: ServerSettings
    """With the run's secret (when sealing and none was given) and, as router, the listen endpoints."""
    opts: LaunchOptions
    """With the TLS directory when the world runs with --tls."""
    connect: tuple[str, ...]
    """Where the agents connect: the router's reachable endpoints, or the routers joined as client."""
    agent_config_timeout: float
    """How long an agent waits for the run config: longer than the world waits for the join."""


def plan_launch(world: World, server: ServerSettings, opts: LaunchOptions) -> LaunchPlan:
    """Resolve every setting of the launch, or fail with one line, before any agent is spawned.

    Why here and once: a secret, a TLS directory or a listen port found missing or taken
    after the agents started would leave them to be shut down; and every later step reads
    one plan instead of settings that change on the way."""
    secret = sealing.new_secret() if server.seal and not server.secret else server.secret
    tls_dir = opts.tls_dir
    if server.security is not None:
        if opts.batch and opts.agents_per_process > 1:
            raise SettingsError("--batch is not available with --tls: each robot keeps its own certificate")
        tls_dir = server.security.dir
        missing = [rid for rid in world.robot_ids if rid not in server.security.identities.robots]
        if missing:
            raise SettingsError(f"--tls {server.security.dir}: no certificate for robots {missing}: "
                                f"`dsa certs issue {server.security.dir} --ids ...`")
    listen = server.listen
    connect = tuple(server.connect)
    if server.mode == "router":
        proto = "tls" if server.security is not None else "tcp"
        listen = tuple(server.listen) or (zs.endpoint(port=zs.free_port(), proto=proto),)
        check_listen(listen)
        connect = tuple(_reachable(ep) for ep in listen)
    return LaunchPlan(server=dataclasses.replace(server, secret=secret, listen=listen),
                      opts=dataclasses.replace(opts, tls_dir=tls_dir), connect=connect,
                      agent_config_timeout=max(120.0, server.join_timeout + 30))


class _Launch:
    """One launch under way: the fleet, the hooks of the caller, and the CPU and memory marks
    the report is made of (the world server calls the on_* methods)."""

    def __init__(self, settings: RunSettings, world: World, plan: LaunchPlan, announce: bool,
                 note: Callable[[str], None] | None, progress: Callable[[Any], None] | None) -> None:
        self.settings = settings
        self.world = world
        self.plan = plan
        self.announce = announce
        self.note = note
        self.progress = progress
        self.fleet = AgentFleet(world.robot_ids, plan.connect, plan.server.swarm, plan.opts, plan.server.lease_ms,
                                config_timeout=plan.agent_config_timeout, secret=plan.server.secret)
        self.cpu_self0 = 0.0
        self.children0: resource.struct_rusage | None = None
        self.children1: resource.struct_rusage | None = None
        self.cpu_world0: float | None = None
        self.cpu_world = 0.0
        self.agents0: dict[int, dict[str, Any]] = {}
        self.agents1: list[dict[str, Any]] = []
        self.next_note = 0.0

    def serve(self, on_fleet: Callable[[AgentFleet], None] | None,
              on_tick: Callable[[Any, Mapping], None] | None) -> dict[str, Any]:
        """Spawn the agents, then open the world's session and run it; returns the world's report.

        Why this order: a process must not fork once a Zenoh session is open (rule 1). The
        fleet is shut down on every way out (rule 2): gracefully after the run's end, at
        once on an error or Ctrl-C. The CPU marks start before the spawn: the agents' CPU is
        counted from their start."""
        self.cpu_self0 = time.process_time()
        self.children0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        with self.fleet:
            if on_fleet is not None:
                on_fleet(self.fleet)
            self.next_note = time.monotonic() + NOTE_EVERY_S
            with WorldServer(self.world, self.plan.server, run_config(self.settings, self.plan.opts.plugin_timeout)) as srv:
                report = srv.run(progress=self.on_progress, on_tick=self.watching(on_tick), on_wait=self.on_wait,
                                 on_start=self.on_start, on_finish=self.on_finish)
            # closing the session told the agents to exit; the fleet reaps them
        self.children1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        self.fleet.check_plugins()  # one that failed too near the end to be seen during the run (rule 5)
        return report

    def watching(self, on_tick: Callable[[Any, Mapping], None] | None) -> Callable[[Any, Mapping], None]:
        """The caller's on_tick, after a look at the fleet whenever a robot's command is missing
        (at most every WATCH_EVERY_S): an agent that exited on a PluginError stops the run with
        it (rule 5). In lockstep, the tick a robot first goes missing waits up to EXIT_WAIT_S
        for its agent process to exit, so the run stops at the tick that failed, not later (the
        agent prints its line and exits just after its robot leaves). A tick with every command
        costs one len()."""
        n = len(self.world.robot_ids)
        lockstep = self.plan.server.clock == "lockstep"
        state: dict[str, Any] = {"next": 0.0, "prev": {}}
        host = {rid: p for ids, p in zip(self.fleet.groups, self.fleet.procs) for rid in ids}

        def on_tick_watched(world: Any, commands: Mapping) -> None:
            if len(commands) < n:
                prev = state["prev"]
                if lockstep and len(commands) < len(prev):
                    for p in {host[rid] for rid in prev if rid not in commands and rid in host}:
                        with contextlib.suppress(subprocess.TimeoutExpired):
                            p.wait(timeout=EXIT_WAIT_S)
                    state["next"] = 0.0
                if time.monotonic() >= state["next"]:
                    state["next"] = time.monotonic() + WATCH_EVERY_S
                    self.fleet.check_plugins()
            state["prev"] = commands
            if on_tick is not None:
                on_tick(world, commands)
        return on_tick_watched

    def on_wait(self, srv: WorldServer) -> None:
        """While the agents join: fail at once if one died, and say how many joined every few
        seconds (a join of hundreds of processes takes a while)."""
        self.fleet.check()
        if self.announce and time.monotonic() > self.next_note:
            self.next_note = time.monotonic() + NOTE_EVERY_S
            msg = f"dsa run: {len(srv.roster.joined)} of {len(srv.ids)} robots joined"
            if self.note is not None:
                self.note(msg)
            else:
                print(msg, file=sys.stderr, flush=True)

    def on_start(self, srv: WorldServer) -> None:
        """Every agent joined, tick 0 is next: announce it and mark the CPU, so that the report
        counts the run and not the join."""
        if self.announce:
            announce_start(srv, self.note)
        self.cpu_world0 = time.process_time()
        self.agents0 = {s["pid"]: s for s in self.fleet.stats()}

    def on_finish(self, srv: WorldServer) -> None:
        """After the last tick, before the agents are told to exit: the last CPU marks (the
        agents' figures are gone once they exited)."""
        self.cpu_world = time.process_time() - (self.cpu_self0 if self.cpu_world0 is None else self.cpu_world0)
        self.agents1 = self.fleet.stats()

    def on_progress(self, pr: Any) -> None:
        """Every progress_every wall seconds: reap the agents that ended (no zombies while the
        run goes on), then the caller's progress."""
        self.fleet.reap()
        if self.progress is not None:
            self.progress(pr)

    def result(self, report: dict[str, Any]) -> RunResult:
        """The `dsa sim` result object with the processes' figures: they go into the report's
        zenoh section (in place) and, with summary_extra, into the result's extra fields."""
        per_proc = []
        for s in self.agents1:
            s0 = self.agents0.get(s["pid"])
            per_proc.append({**s, "cpu_run_s": s["cpu_s"] - (s0["cpu_s"] if s0 else 0.0)})
        opts = self.plan.opts
        ch0, ch1 = self.children0, self.children1
        assert ch0 is not None and ch1 is not None  # serve() ran
        z = report["zenoh"]
        z["agent_processes"] = len(self.fleet.procs)
        z["agents_per_process"] = opts.agents_per_process
        z["agent_dispatch"] = opts.dispatch
        z["agent_batch"] = opts.batch
        z["cpu_world_run_s"] = self.cpu_world
        z["cpu_agents_run_s"] = sum(p["cpu_run_s"] for p in per_proc)
        z["cpu_agents_total_s"] = (ch1.ru_utime + ch1.ru_stime) - (ch0.ru_utime + ch0.ru_stime)
        z["agent_peak_rss_mib_max"] = max((p["peak_rss_mib"] for p in per_proc), default=None)
        z["agent_peak_rss_mib_mean"] = (sum(p["peak_rss_mib"] for p in per_proc) / len(per_proc)) if per_proc else None
        z["world_peak_rss_mib"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        z["agent_exit_codes"] = sorted({c for c in self.fleet.exit_codes() if c is not None})
        extra = {**summary_extra(report), "agent_process_stats": per_proc}
        cpu_total = self.cpu_world + z["cpu_agents_run_s"]
        return RunResult(self.settings, self.world, None, z["wall_run_s"], extra, cpu_total if cpu_total > 0 else None)


def launch(settings: RunSettings, server: ServerSettings, opts: LaunchOptions = LaunchOptions(),
           progress: Callable[[Any], None] | None = None,
           on_tick: Callable[[Any, Mapping], None] | None = None,
           on_fleet: Callable[[AgentFleet], None] | None = None,
           announce: bool = True, prepare: Callable[[World], None] | None = None,
           note: Callable[[str], None] | None = None) -> tuple[RunResult, dict[str, Any]]:
    """Run one swarm: agents as processes, the world here. Returns (RunResult, world report).

    ``server.listen`` empty: a free port on 127.0.0.1 is chosen. ``server.mode == "client"``:
    world and agents join the routers in ``server.connect``. ``on_fleet(fleet)`` is called
    once the agents are spawned (tests use it to find pids); ``prepare(world)`` before
    anything else (output streams, a handle for a partial result). Without a secret in
    ``server`` one is made for this run.

    Steps: the world (it fails fast on impossible settings), the caller's prepare, the plan
    (every setting resolved), then the agents and the world's run, then the result."""
    world = World(settings.world, settings.seed, settings.n_ticks)
    if prepare is not None:
        prepare(world)
    run = _Launch(settings, world, plan_launch(world, server, opts), announce, note, progress)
    report = run.serve(on_fleet, on_tick)
    return run.result(report), report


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
