"""docs/tutorial.md, executed: every fenced code block, in order, in a fresh working folder.

A block's info string says what to do with it (the first word is the language, for the reader):

- ``LANG file=PATH``: its text is written to PATH, relative to the working folder.
- ``console``: each line starting with ``$ `` is a command (a trailing `` \\`` continues it on
  the next line), run with bash in the working folder, in order; it must exit 0. The other
  lines are the output the reader is shown: each of them (but ``...``) must be one of the
  output lines of the command above it, spaces aside. A command ending in `` &`` runs in the
  background, in its own process group with its output in logs/, as in a second terminal:
  those are stopped (the whole group) when the block ends, and one that has already exited
  with an error fails the test.
- ``python``: run with this interpreter, in the working folder, as a script of its own; it
  must exit 0 (its ``assert``s are the tutorial's checks).
- the word ``ros2`` after the language: the block needs ROS 2 (tests/ros_helpers.py). It runs
  with the ROS 2 environment of a fresh domain; where ROS 2 cannot load, these blocks alone are
  skipped, with a warning (and the test fails instead under DSA_REQUIRE_ROS=1, as in CI).

Any other fenced block is an error: every block is executed. `dsa`, `python` and `pip` are this
interpreter's (its bin/ first on PATH); no display, so no viewer window opens. ``pip install -e
DIR`` runs as ``python -m pip install -e DIR --no-deps -q --no-build-isolation`` (no network,
no build environment: the same install, in seconds), into this interpreter, and the package is
uninstalled at the end, also when the test fails.
"""

from __future__ import annotations

import os
import re
import shlex
import signal
import subprocess
import sys
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from tests import ros_helpers

ROOT = Path(__file__).resolve().parent.parent
TUTORIAL = ROOT / "docs" / "tutorial.md"
DISTRIBUTION = "my-rendezvous"
"""The tutorial's package, uninstalled at the end."""
FENCE = re.compile(r"^```([^\n`]*)\n(.*?)^```[ \t]*$", re.MULTILINE | re.DOTALL)
COMMAND_TIMEOUT = 600.0
"""Wall seconds any one command or Python block may take (the whole test: 900)."""
FAST_PIP = ["--no-deps", "-q", "--no-build-isolation"]


@dataclass
class Block:
    line: int
    lang: str
    flags: set[str]
    file: str | None
    text: str

    @property
    def where(self) -> str:
        return f"docs/tutorial.md:{self.line} ({self.lang}{' file=' + self.file if self.file else ''})"


def blocks(md: str) -> list[Block]:
    out = []
    for m in FENCE.finditer(md):
        line = md.count("\n", 0, m.start()) + 1
        words = m.group(1).split()
        assert words, f"docs/tutorial.md:{line}: a fenced block without a language"
        attrs = dict(w.split("=", 1) for w in words[1:] if "=" in w)
        flags = {w for w in words[1:] if "=" not in w}
        unknown = (set(attrs) - {"file"}) | (flags - {"ros2"})
        assert not unknown, f"docs/tutorial.md:{line}: unknown words {sorted(unknown)} in {m.group(1)!r}"
        out.append(Block(line, words[0], flags, attrs.get("file"), m.group(2)))
    return out


def commands(text: str) -> list[tuple[str, list[str]]]:
    """(command, the output lines shown after it) for every ``$ `` line of a console block."""
    out: list[tuple[str, list[str]]] = []
    lines = iter(text.splitlines())
    for line in lines:
        if line.startswith("$ "):
            cmd = line[2:]
            while cmd.endswith("\\"):
                cmd = cmd[:-1] + " " + next(lines).strip()
            out.append((" ".join(cmd.split()), []))
        elif line.strip():
            assert out, f"output line {line!r} before any command"
            out[-1][1].append(line)
    return out


def _words(line: str) -> str:
    return " ".join(line.split())


def _kill_group(p: subprocess.Popen, grace: float = 10.0) -> None:
    """SIGTERM the process's whole group, SIGKILL what is left after ``grace`` s, and reap it."""
    for sig in (signal.SIGTERM, signal.SIGKILL):
        try:
            os.killpg(p.pid, sig)
        except ProcessLookupError:  # the group is gone
            break
        if sig == signal.SIGTERM:
            try:
                p.wait(timeout=grace)
            except subprocess.TimeoutExpired:
                pass
    p.wait(timeout=grace)


def run(args: list[str], cwd: Path, env: dict[str, str], what: str) -> str:
    """Run to completion in its own process group (killed whole on a timeout or an error); its stdout."""
    p = subprocess.Popen(args, cwd=cwd, env=env, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        out, err = p.communicate(timeout=COMMAND_TIMEOUT)
    except BaseException:
        _kill_group(p)
        raise
    _kill_group(p, grace=1.0)  # nothing it started may outlive it
    print(f"--- {what}\n{out}", end="" if out.endswith("\n") else "\n")
    if err.strip():
        print(f"--- stderr\n{err[-4000:]}")
    assert p.returncode == 0, f"{what}: exit {p.returncode}\n{err[-4000:]}"
    return out


@dataclass
class Background:
    """The ``&`` commands of one console block, as in a second terminal."""

    logs: Path
    procs: list[tuple[str, subprocess.Popen, Path]] = field(default_factory=list)

    def start(self, cmd: str, cwd: Path, env: dict[str, str]) -> None:
        log = self.logs / f"bg-{len(os.listdir(self.logs))}.log"
        with open(log, "wb") as fh:
            p = subprocess.Popen(["bash", "-c", cmd], cwd=cwd, env=env, stdin=subprocess.DEVNULL, stdout=fh,
                                 stderr=subprocess.STDOUT, start_new_session=True)
        self.procs.append((cmd, p, log))

    def tails(self) -> str:
        return "\n".join(f"--- {cmd} (exit {p.poll()})\n{log.read_text(errors='replace')[-3000:]}"
                         for cmd, p, log in self.procs)

    def failed(self) -> list[str]:
        return [cmd for cmd, p, _ in self.procs if p.poll() not in (None, 0)]

    def stop(self) -> None:
        for _cmd, p, _log in reversed(self.procs):
            _kill_group(p)
        self.procs.clear()


def ros_env() -> tuple[dict[str, str] | None, str | None]:
    """The ROS 2 variables of a fresh domain (as the ``ros`` fixture sets them), or why there are none."""
    why = ros_helpers.probe()
    if why is not None:
        if os.environ.get("DSA_REQUIRE_ROS") == "1":
            pytest.fail(why)
        return None, why
    env = ros_helpers.ros_environment(100 + next(ros_helpers._DOMAINS) % 100)
    env.pop("ROS_LOCALHOST_ONLY")  # deprecated in Kilted; the discovery range says it
    return env, None


def base_env() -> dict[str, str]:
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    env["PATH"] = str(Path(sys.executable).parent) + os.pathsep + env.get("PATH", "")
    for name in ("DISPLAY", "WAYLAND_DISPLAY", "ROS_LOCALHOST_ONLY"):
        env.pop(name, None)
    return env


def shell_command(cmd: str) -> str:
    """A ``pip install`` into this interpreter, fast (the module docstring); anything else as written."""
    words = shlex.split(cmd)
    if words[:2] == ["pip", "install"]:
        return shlex.join([sys.executable, "-m", "pip", *words[1:], *FAST_PIP])
    return cmd


def run_console(block: Block, work: Path, env: dict[str, str], logs: Path) -> None:
    bg = Background(logs)
    try:
        for cmd, shown in commands(block.text):
            if cmd.endswith(" &"):
                assert not shown, f"{block.where}: output shown after a background command: {shown}"
                bg.start(cmd[:-2], work, env)
                continue
            assert not bg.failed(), f"{block.where}: {bg.failed()} failed\n{bg.tails()}"
            try:
                out = run(["bash", "-c", shell_command(cmd)], work, env, f"{block.where}: $ {cmd}")
            except AssertionError as exc:
                raise AssertionError(f"{exc}\n{bg.tails()}") from None
            got = {_words(line) for line in out.splitlines()}
            missing = [line for line in shown if line.strip() != "..." and _words(line) not in got]
            assert not missing, f"{block.where}: $ {cmd}: shown but not printed: {missing}\n{out}"
        assert not bg.failed(), f"{block.where}: {bg.failed()} failed\n{bg.tails()}"
    finally:
        bg.stop()


@pytest.mark.e2e
@pytest.mark.timeout(900)
def test_every_block_of_the_tutorial_runs_as_written(tmp_path):
    todo = blocks(TUTORIAL.read_text())
    assert {"console", "python"} <= {b.lang for b in todo}, "the tutorial has no commands to run"
    work, logs, scripts = tmp_path / "work", tmp_path / "logs", tmp_path / "blocks"
    for d in (work, logs, scripts):
        d.mkdir()
    env = base_env()
    ros, why_not = ros_env() if any("ros2" in b.flags for b in todo) else (None, None)
    skipped: list[str] = []
    t0 = time.monotonic()
    try:
        for k, block in enumerate(todo):
            if "ros2" in block.flags and ros is None:
                skipped.append(block.where)
                continue
            block_env = {**env, **ros} if "ros2" in block.flags and ros is not None else env
            t = time.monotonic()
            if block.file is not None:
                path = work / block.file
                path.parent.mkdir(parents=True, exist_ok=True)
                path.write_text(block.text)
            elif block.lang == "console":
                run_console(block, work, block_env, logs)
            elif block.lang == "python":
                script = scripts / f"block{k:02d}_line{block.line}.py"
                script.write_text(block.text)
                run([sys.executable, str(script)], work, block_env, block.where)
            else:
                pytest.fail(f"{block.where}: a block the test cannot execute (give it file=PATH, or make it console "
                            "or python)")
            print(f"=== {block.where}: {time.monotonic() - t:.1f} s")
    finally:
        gone = subprocess.run([sys.executable, "-m", "pip", "uninstall", "-y", "-q", DISTRIBUTION], capture_output=True,
                              text=True, timeout=300)
    assert gone.returncode == 0, f"pip uninstall {DISTRIBUTION}: {gone.stderr}"
    print(f"=== the tutorial: {time.monotonic() - t0:.0f} s")
    if skipped:
        warnings.warn(f"ROS 2 blocks skipped ({why_not}): {', '.join(skipped)}", stacklevel=1)
