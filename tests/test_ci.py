"""The README's test command works as written, and .ci/run runs exactly it."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

from tests.zenoh_helpers import ROOT


def test_ci_runs_the_readme_command_as_written():
    awk = (Path(ROOT) / ".ci" / "run").read_text().split('CMD="$(', 1)[1].split(' README.md)"', 1)[0]
    got = subprocess.run(["bash", "-c", f"{awk} README.md"], capture_output=True, text=True, cwd=ROOT, check=True)
    readme = (Path(ROOT) / "README.md").read_text()
    line = readme.split("Install and pass the tests", 1)[1].split("\n\n", 1)[1].splitlines()[0].strip()
    assert got.stdout.strip() == line == "pip install -e '.[test]' -e examples/rendezvous && pytest"
    assert 'bash -c "$CMD"' in (Path(ROOT) / ".ci" / "run").read_text()


def test_ci_runs_the_readme_end_to_end_command_too():
    run = (Path(ROOT) / ".ci" / "run").read_text()
    awk = run.split('E2E_CMD="$(', 1)[1].split(' README.md)"', 1)[0]
    got = subprocess.run(["bash", "-c", f"{awk} README.md"], capture_output=True, text=True, cwd=ROOT, check=True)
    assert got.stdout.strip() == "pytest -m e2e"
    assert 'bash -c "$E2E_CMD"' in run


def test_plain_pytest_collects_without_the_repository_on_sys_path():
    """`pytest`, not `python -m pytest`: the latter adds the cwd to sys.path and hid the bug."""
    exe = Path(sys.executable).with_name("pytest")
    exe = str(exe) if exe.exists() else shutil.which("pytest")
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTEST_ADDOPTS")}
    p = subprocess.run([exe, "--collect-only", "-q", "-p", "no:cacheprovider", "tests/test_seal.py"],
                       capture_output=True, text=True, cwd=ROOT, env=env, timeout=300)
    assert p.returncode == 0, p.stdout + p.stderr
    assert "No module named 'tests'" not in p.stdout + p.stderr
