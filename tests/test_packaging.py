"""One import namespace: the wheel installs `dsa` and nothing else at the top level.

The folders agent/, world/, protocol/ and deploy/ are each also the name of an unrelated
distribution on the package index; installed as top-level modules, `pip install world` in the
same environment would overwrite one of ours. So they install as dsa.agent, dsa.world,
dsa.protocol and dsa (docs/decisions.md#d89).
"""

from __future__ import annotations

import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    p = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(out),
                        str(ROOT)], capture_output=True, text=True, timeout=300, check=False)
    assert p.returncode == 0, p.stderr[-2000:]
    (whl,) = out.glob("dsa_swarm-*.whl")
    return whl


def test_dsa_is_the_only_top_level_name(wheel):
    names = zipfile.ZipFile(wheel).namelist()
    top = {n.split("/")[0] for n in names if not n.split("/")[0].endswith((".dist-info", ".data"))}
    assert top == {"dsa"}
    for core in ("agent/firmware.py", "world/core.py", "protocol/wire.py", "cli/__init__.py", "shells/session.py"):
        assert f"dsa/{core}" in names
    entry = zipfile.ZipFile(wheel).read(next(n for n in names if n.endswith("entry_points.txt"))).decode()
    assert "dsa = dsa.cli:main" in entry


def test_the_wheel_runs_from_a_plain_install(wheel, tmp_path):
    """Installed (not editable) into a folder: `python -m dsa --help` and the robot's imports work."""
    target = tmp_path / "site"
    p = subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(target), str(wheel)],
                       capture_output=True, text=True, timeout=300, check=False)
    assert p.returncode == 0, p.stderr[-2000:]
    code = ("import dsa.agent.dots_core, dsa.agent.firmware, dsa.protocol.ros2, dsa.world.core, dsa.shells.session; "
            "print(dsa.agent.firmware.__file__)")
    env = {"PYTHONPATH": str(target), "PATH": "/usr/bin:/bin", "PYTHONNOUSERSITE": "1"}
    r = subprocess.run([sys.executable, "-I", "-c", f"import sys; sys.path.insert(0, {str(target)!r}); {code}"],
                       capture_output=True, text=True, timeout=120, cwd=tmp_path, env=env, check=False)
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.strip().startswith(str(target))
    h = subprocess.run([sys.executable, "-I", "-c", f"import sys, runpy; sys.path.insert(0, {str(target)!r}); "
                        "sys.argv = ['dsa', '--help']; runpy.run_module('dsa', run_name='__main__')"],
                       capture_output=True, text=True, timeout=120, cwd=tmp_path, env=env, check=False)
    assert h.returncode == 0, h.stderr[-2000:]
    assert "usage: dsa" in h.stdout


def test_the_robot_shell_needs_none_of_the_emulators_dependencies():
    """A robot's slim install has numpy, msgspec, rosbags and zenoh, not pymunk, rerun, scipy,
    tqdm or matplotlib: `python -m dsa dots robot --help` (what the systemd unit's smoke test
    runs) must not import them, nor must the firmware."""
    code = ("import sys, runpy\n"
            "for m in ('pymunk', 'rerun', 'scipy', 'tqdm', 'matplotlib'):\n"
            "    sys.modules[m] = None  # importing it now raises ImportError\n"
            "import dsa.agent.firmware, dsa.agent.dots_core, dsa.shells.dots_zenoh\n"
            "sys.argv = ['dsa', 'dots', 'robot', '--help']\n"
            "runpy.run_module('dsa', run_name='__main__')\n")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=False)
    assert p.returncode == 0, p.stderr[-2000:]
    assert "--robot-id" in p.stdout
