"""Process helpers for the DOTS tests: every child in its own process group, always killed."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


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
                                      start_new_session=True)

    def wait(self, timeout: float) -> int:
        return self.p.wait(timeout=timeout)

    def stdout(self) -> str:
        return self.out.read_text()

    def stderr(self) -> str:
        return self.err.read_text()

    def kill(self, grace: float = 5.0) -> None:
        """SIGTERM the whole group, then SIGKILL what is left."""
        if self.p.poll() is None:
            try:
                os.killpg(self.p.pid, signal.SIGTERM)
            except ProcessLookupError:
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

    def kill_all(self) -> None:
        for p in self:
            p.kill()


def wait_until(pred, timeout: float, step: float = 0.05) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(step)
    return pred()
