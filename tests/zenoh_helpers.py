"""Process helpers for the Zenoh tests: every child in its own process group, always killed.

Everything binds 127.0.0.1 on a free port; multicast scouting is off in every config
(deploy/shells/session.py). Wall-clock bounds are generous: the test machine has 2 loaded cores.
"""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from dsa.shells import session as zs

ROOT = Path(__file__).resolve().parent.parent

WALL_CLOCK = {"wall_s", "rtf", "cpu_s", "rtf_cpu"}
"""Result fields that depend on the wall clock (dsa sim and dsa run)."""
TRANSPORT = {"backend", "clock", "swarm", "zenoh", "faults", "zenoh_bytes_per_s_per_robot",
             "agent_process_stats", "late_commands", "security", "security_summary"}
"""Fields only the Zenoh backends report."""


def endpoint() -> str:
    return zs.endpoint(port=zs.free_port())


class Proc:
    """A child process (own session and process group) with its output in files."""

    def __init__(self, args: list[str], out_dir: Path, name: str) -> None:
        self.name = name
        self.out = out_dir / f"{name}.out"
        self.err = out_dir / f"{name}.err"
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
        with open(self.out, "wb") as o, open(self.err, "wb") as e:
            self.p = subprocess.Popen([sys.executable, *args], stdout=o, stderr=e, cwd=ROOT, env=env,
                                      stdin=subprocess.DEVNULL, start_new_session=True)

    @property
    def pid(self) -> int:
        return self.p.pid

    def wait(self, timeout: float) -> int:
        return self.p.wait(timeout=timeout)

    def stdout(self) -> str:
        return self.out.read_text()

    def stderr(self) -> str:
        return self.err.read_text()

    def json(self) -> dict:
        return json.loads(self.stdout())

    def signal(self, sig: int) -> None:
        os.kill(self.p.pid, sig)

    def kill(self, grace: float = 5.0) -> None:
        """SIGCONT (in case it is stopped), SIGTERM the whole group, then SIGKILL what is left."""
        for sig in (signal.SIGCONT, signal.SIGTERM):
            if self.p.poll() is None:
                try:
                    os.killpg(self.p.pid, sig)
                except (ProcessLookupError, PermissionError):
                    pass
        try:
            self.p.wait(timeout=grace)
        except subprocess.TimeoutExpired:
            pass
        try:
            os.killpg(self.p.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass
        if self.p.poll() is None:
            self.p.wait(timeout=grace)


class Procs(list):
    def start(self, args: list[str], out_dir: Path, name: str) -> Proc:
        p = Proc(args, out_dir, name)
        self.append(p)
        return p

    def world(self, out_dir: Path, ep: str, *args: str, name: str = "world") -> Proc:
        return self.start(["-m", "dsa.cli", "world", "--zenoh-listen", ep, "--json", *args], out_dir, name)

    def agent(self, out_dir: Path, ep: str, ids: str, *args: str) -> Proc:
        return self.start(["-m", "dsa", "agent", "--ids", ids, "--connect", ep, "-v", *args], out_dir, f"agent-{ids}")

    def kill_all(self) -> None:
        for p in reversed(self):
            p.kill()


def dsa(*args: str, timeout: float = 600) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return subprocess.run([sys.executable, "-m", "dsa.cli", *args], capture_output=True, text=True,
                          timeout=timeout, check=True, cwd=ROOT, env=env)


def sim_json(*args: str) -> dict:
    return json.loads(dsa("sim", "--json", *args).stdout)


def comparable(result: dict) -> dict:
    """The fields that must be bit-identical between dsa sim and lockstep dsa run (provenance
    says which code and plugins made a result, not what the result is)."""
    return {k: v for k, v in result.items() if k not in WALL_CLOCK | TRANSPORT | {"provenance"}}


def read_csv(path: Path) -> list[list[str]]:
    with open(path, newline="") as fh:
        return list(csv.reader(fh))


def children_of(pid: int) -> set[int]:
    """Every descendant pid of ``pid`` (from /proc)."""
    parent: dict[int, int] = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                fields = (d / "stat").read_text().rsplit(")", 1)[1].split()
                parent[int(d.name)] = int(fields[1])
            except (OSError, IndexError, ValueError):
                pass
    out: set[int] = set()
    todo = [pid]
    while todo:
        p = todo.pop()
        for c, pp in parent.items():
            if pp == p and c not in out:
                out.add(c)
                todo.append(c)
    return out


def alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def wait_for(pred, timeout: float, what: str, every: float = 0.1) -> None:
    deadline = time.monotonic() + timeout
    while not pred():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout:g} s waiting for {what}")
        time.sleep(every)
