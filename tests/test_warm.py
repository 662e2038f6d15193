"""deploy/runners/warm.py: on a cold cache the kernels' two halves compile in two processes,
the helper always stopped; agent/jit.py's `cache_cold` tells a cold cache from a warm one."""

from __future__ import annotations

import ast
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from dsa.agent import exchange_kernels as X
from dsa.agent import graph_arrays, jit
from dsa.agent import graph_kernels as K
from dsa.runners import warm

_PROBE = ("from dsa.agent import jit; jit.compile_kernels(); from dsa.agent import graph_kernels as K; "
          "print(jit.cache_cold(K.fire))")


@pytest.mark.skipif(not jit.AVAILABLE, reason="numba is not installed: nothing is ever cold")
def test_cache_cold_on_an_empty_cache_and_not_once_warmed(tmp_path) -> None:
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path)}
    out = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True, text=True, timeout=120,
                         check=True)
    assert out.stdout.split() == ["True"]
    assert graph_arrays.warm()  # this process's cache is warm from here on
    assert not jit.cache_cold(K.fire, X.apply, K.fire_each, X.intake)


_POPEN = subprocess.Popen


class _Recorded:
    """subprocess.Popen (the real one: the test patches the module's), recording the helpers it starts."""

    def __init__(self) -> None:
        self.started: list[subprocess.Popen] = []

    def __call__(self, args, **kw) -> subprocess.Popen:
        p = _POPEN(args, **kw)
        self.started.append(p)
        return p


@pytest.mark.skipif(not jit.AVAILABLE, reason="numba is not installed: no helper is started")
def test_a_cold_cache_compiles_the_halves_in_two_processes_and_the_helper_ends(monkeypatch) -> None:
    graph_arrays.warm()  # the real cache warm: the helper only loads it
    monkeypatch.setattr(warm.jit, "cache_cold", lambda *kernels: True)
    popen = _Recorded()
    monkeypatch.setattr(warm.subprocess, "Popen", popen)
    parts: list[tuple[bool, str | None]] = []
    real = graph_arrays.warm

    def recorded(batched: bool = True, part: str | None = None) -> bool:
        parts.append((batched, part))
        return real(batched, part)

    monkeypatch.setattr(warm.graph_arrays, "warm", recorded)
    assert warm.warm_kernels(False) is True
    assert parts == [(False, "graph"), (False, None)]  # this half, then the helper's from the cache
    (helper,) = popen.started
    assert "part='exchange'" in helper.args[-1] and "warm(False" in helper.args[-1]
    assert helper.returncode == 0  # waited for, and it loaded its half


@pytest.mark.skipif(not jit.AVAILABLE, reason="numba is not installed: no helper is started")
def test_an_interrupted_compile_stops_the_helper(monkeypatch) -> None:
    monkeypatch.setattr(warm.jit, "cache_cold", lambda *kernels: True)
    popen = _Recorded()
    monkeypatch.setattr(warm.subprocess, "Popen", popen)

    def interrupted(batched: bool = True, part: str | None = None) -> bool:
        raise KeyboardInterrupt

    monkeypatch.setattr(warm.graph_arrays, "warm", interrupted)
    with pytest.raises(KeyboardInterrupt):
        warm.warm_kernels(True)
    (helper,) = popen.started
    assert helper.returncode is not None  # killed and reaped, not left behind


def test_no_compiler_no_helper(monkeypatch) -> None:
    monkeypatch.setattr(warm.jit, "compile_kernels", lambda: False)
    monkeypatch.setattr(warm.subprocess, "Popen", lambda *a, **k: pytest.fail("a helper without a compiler"))
    monkeypatch.setattr(warm.graph_arrays, "warm", lambda batched=True, part=None: False)
    assert warm.warm_kernels(True) is False


@pytest.mark.skipif(not jit.AVAILABLE, reason="numba is not installed: no helper is started")
def test_a_stuck_helper_is_killed_and_its_half_compiled_here(monkeypatch) -> None:
    graph_arrays.warm()
    monkeypatch.setattr(warm.jit, "cache_cold", lambda *kernels: True)
    monkeypatch.setattr(warm, "HELPER_TIMEOUT", 0.01)
    started: list[subprocess.Popen] = []

    def stuck(args, **kw) -> subprocess.Popen:  # a helper that never finishes
        started.append(_POPEN([sys.executable, "-c", "import time; time.sleep(600)"], **kw))
        return started[-1]

    monkeypatch.setattr(warm.subprocess, "Popen", stuck)
    assert warm.warm_kernels(False) is True
    assert started[0].returncode is not None  # killed and reaped


@pytest.mark.skipif(not jit.AVAILABLE, reason="numba is not installed: no helper is started")
def test_a_batched_cold_cache_warms_the_tick_kernels_beside_the_helper(monkeypatch) -> None:
    """The batched step's tick kernels are this process's, compiled while the helper compiles
    the exchange's half (not after it, when the Swarm is made)."""
    graph_arrays.warm()
    monkeypatch.setattr(warm.jit, "cache_cold", lambda *kernels: True)
    popen = _Recorded()
    monkeypatch.setattr(warm.subprocess, "Popen", popen)
    order: list[str] = []
    real_warm, real_ticks = graph_arrays.warm, warm.warm_ticks
    monkeypatch.setattr(warm.graph_arrays, "warm",
                        lambda batched=True, part=None: order.append(f"warm {part}") or real_warm(batched, part))
    monkeypatch.setattr(warm, "warm_ticks", lambda: order.append("ticks") or real_ticks())
    assert warm.warm_kernels(True) is True
    assert order == ["warm graph", "ticks", "warm None"]
    (helper,) = popen.started
    assert "part='exchange'" in helper.args[-1] and "warm(True" in helper.args[-1]
    assert helper.returncode == 0


@pytest.mark.skipif(not jit.AVAILABLE, reason="numba is not installed: nothing to compile")
def test_warm_ticks_compiles_what_a_swarm_calls() -> None:
    """After warm_ticks no tick kernel compiles again in a Swarm's steps: the same argument types."""
    from dsa.agent import tick_kernels as TK
    from dsa.agent.swarm import Swarm, warm_ticks
    from dsa.settings import make_settings
    from dsa.world.core import World

    warm_ticks()
    kernels = (TK.odometry, TK.meet, TK.estimate, TK.walk, TK.iterate)
    before = [len(k.signatures) for k in kernels]
    assert all(before)
    s = make_settings(robots=6, arena=2.0, duration=20.0, seed=3)
    w = World(s.world, s.seed, s.n_ticks)
    swarm = Swarm(w.robot_ids, s.seed, s.firmware)
    assert swarm._compiled_iteration and swarm._compiled_senses  # the kernels all run
    for _ in range(s.n_ticks):
        w.step(swarm.step_batch(w.frames_batch()).commands())
    assert [len(k.signatures) for k in kernels] == before


def test_the_launchers_warming_child_and_its_helper_are_killed_past_the_timeout(monkeypatch, tmp_path) -> None:
    """deploy/runners/launch.py's warming child runs in a group of its own: past its timeout the
    child and the helper it started are both killed, not left to finish their compile."""
    from dsa.runners import launch

    pid_file = tmp_path / "helper.pid"
    stuck = (f"import subprocess, sys, time; h = subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(600)']); "
             f"open({str(pid_file)!r}, 'w').write(str(h.pid)); time.sleep(600)")
    started: list[subprocess.Popen] = []

    def child(args, **kw) -> subprocess.Popen:  # a warming child whose compile never ends, with its helper
        assert kw.get("start_new_session") is True
        started.append(_POPEN([sys.executable, "-c", stuck], **kw))
        return started[-1]

    monkeypatch.setattr(launch.subprocess, "Popen", child)
    launch._warm_kernels(dict(os.environ), True, timeout=10.0)  # ample for the child to start its helper
    assert started[0].returncode is not None  # killed and reaped
    assert not _alive(int(pid_file.read_text()), wait=30.0)


def _alive(pid: int, wait: float) -> bool:
    """Whether process pid still runs after up to `wait` seconds (a zombie, killed and waiting
    for init to reap it, does not)."""
    deadline = time.monotonic() + wait
    while time.monotonic() < deadline:
        try:
            with open(f"/proc/{pid}/stat") as f:
                if f.read().rsplit(")", 1)[1].split()[0] == "Z":
                    return False
        except FileNotFoundError:
            return False
        time.sleep(0.1)
    return True


_CACHED = ("from dsa.agent import jit; jit.compile_kernels(); from dsa.agent import draws as D; "
           "print(jit.cache_cold(D.below)); import numpy as np; D.BoundedDraws(np.random.default_rng(0)).below(3)")


@pytest.mark.skipif(not jit.AVAILABLE, reason="numba is not installed: nothing is cached")
def test_a_changed_kernel_source_drops_the_cached_kernels(tmp_path) -> None:
    """numba keys a kernel by its own module, not its callees' (agent/jit.py rule 5): the cache
    carries the kernel modules' digest, and a process that finds another one drops the cached
    kernels, so a `git pull` that changed only a callee's module cannot run stale code."""
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path)}

    def cold() -> list[str]:
        return subprocess.run([sys.executable, "-c", _CACHED], env=env, capture_output=True, text=True, timeout=300,
                              check=True).stdout.split()

    assert cold() == ["True"]  # an empty cache
    assert cold() == ["False"]  # compiled from these sources, and kept
    (stamp,) = tmp_path.rglob(jit.KERNEL_DIGEST_FILE)
    assert stamp.read_text().strip() == jit.kernel_digest()
    stamp.write_text("the digest of other sources\n")  # as after a pull that changed a kernel module
    assert cold() == ["True"]  # its kernels were dropped, then compiled again
    assert stamp.read_text().strip() == jit.kernel_digest()
    assert cold() == ["False"]


_SCALARS = {"float32", "float64", "uint32", "int32", "int64", "uint64"}


def _array_views(source: str) -> list[str]:
    """The `.reshape(...)` and `.view(...)` calls in the @kernel functions of a module's source,
    but a scalar's bit view (`np.float32(x).view(np.uint32)`), as 'function:line'."""
    found = []
    for fn in ast.walk(ast.parse(source)):
        if not (isinstance(fn, ast.FunctionDef)
                and any(isinstance(d, ast.Name) and d.id == "kernel" for d in fn.decorator_list)):
            continue
        for node in ast.walk(fn):
            if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) \
                    and node.func.attr in ("reshape", "view"):
                of = node.func.value
                scalar = isinstance(of, ast.Call) and isinstance(of.func, ast.Attribute) and of.func.attr in _SCALARS
                if not scalar:
                    found.append(f"{fn.name}:{node.lineno}")
    return found


def test_no_kernel_makes_an_array_view_or_reshape() -> None:
    """numba compiles an array's view and reshape with their error messages' string formatting,
    about 2 s of a first compile: the callers make the views (docs/decisions.md#d119)."""
    modules = [p for p in Path(jit.__file__).parent.glob("*.py") if "\n@kernel" in p.read_text()]
    assert {p.name for p in modules} >= {"exchange_kernels.py", "graph_kernels.py", "tick_kernels.py"}
    assert {p.name: _array_views(p.read_text()) for p in modules} == {p.name: [] for p in modules}


def test_the_view_rule_catches_one() -> None:
    src = ("@kernel\ndef f(w, x):\n    v = w.view(np.float32)\n    return np.float32(x).view(np.uint32)\n\n"
           "def g(w):\n    return w.reshape(2, 2)\n")
    assert _array_views(src) == ["f:3"]
