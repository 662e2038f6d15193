"""mypy over the `dsa` namespace as it installs: deploy/ as dsa/, the three cores inside it.

Why a link tree: the folders keep the project card's names at the top level and install under
one namespace through setuptools' package-dir (pyproject.toml). mypy names a module after its
path, so run on the folders it would call `agent/firmware.py` "agent.firmware" while the code
imports "dsa.agent.firmware". This lays out symbolic links the way the wheel lays out files
(dsa/ with deploy's entries, dsa/agent -> agent/, ...) in a temporary folder and runs mypy on
the package `dsa` there, with pyproject.toml's settings. Paths in mypy's report are mapped back
to the checkout's.

    python tools/typecheck.py          # exit 0 when mypy finds nothing
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CORES = ("agent", "world", "protocol")
ROS2 = {"dsa_dots": "deploy/ros2/dsa_dots/dsa_dots", "dsa.launch.py": "deploy/ros2/dsa_dots/launch/dsa.launch.py",
        "setup.py": "deploy/ros2/dsa_dots/setup.py"}
"""The ROS 2 package (not part of the wheel), linked beside dsa/ and checked too."""


def link_tree(dest: Path) -> Path:
    """dest/dsa laid out as installed; returns dest."""
    pkg = dest / "dsa"
    pkg.mkdir()
    for entry in (ROOT / "deploy").iterdir():
        if entry.name not in ("__pycache__", "ros2", "systemd"):
            (pkg / entry.name).symlink_to(entry)
    for core in CORES:
        (pkg / core).symlink_to(ROOT / core)
    for name, path in ROS2.items():
        (dest / name).symlink_to(ROOT / path)
    return dest


def main() -> int:
    with tempfile.TemporaryDirectory() as tmp:
        tree = link_tree(Path(tmp))
        cmd = [sys.executable, "-m", "mypy", "--config-file", str(ROOT / "pyproject.toml"), "--no-incremental",
               "--cache-dir", os.devnull, "dsa", *ROS2, *sys.argv[1:]]
        p = subprocess.run(cmd, cwd=tree, env={**os.environ, "MYPYPATH": str(tree)}, capture_output=True, text=True,
                           check=False)
        out = p.stdout
        links = [(f"dsa/{e.name}", e) for e in (tree / "dsa").iterdir()] + [(n, tree / n) for n in ROS2]
        for name, entry in sorted(links, key=lambda kv: -len(kv[0])):
            out = out.replace(name, str(entry.resolve().relative_to(ROOT)))
        print(out, end="")
        print(p.stderr, end="", file=sys.stderr)
        return p.returncode


if __name__ == "__main__":
    raise SystemExit(main())
