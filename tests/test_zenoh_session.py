"""deploy/shells/session.py: importing it changes nothing; opening a session sizes zenoh's runtime.

Each check that imports zenoh runs in a fresh interpreter: zenoh reads ZENOH_RUNTIME once per
process, and other tests in this process have opened sessions already.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from dsa.shells import session as zs

ROOT = Path(__file__).resolve().parents[1]


def _python(code: str, **env: str) -> dict:
    """Run code in a fresh interpreter whose environment has no ZENOH_RUNTIME (plus env)."""
    clean = {k: v for k, v in os.environ.items() if k != "ZENOH_RUNTIME"}
    clean.update(env)
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=clean, capture_output=True, text=True,
                         timeout=120, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_import_leaves_the_environment_unchanged() -> None:
    got = _python(
        "import json, os\n"
        "before = dict(os.environ)\n"
        "import dsa.shells.session\n"
        "print(json.dumps({'same': dict(os.environ) == before, 'runtime': os.environ.get('ZENOH_RUNTIME')}))\n")
    assert got == {"same": True, "runtime": None}


@pytest.mark.parametrize("user_value", [None, "(rx: (worker_threads: 2))"])
def test_open_session_sets_the_runtime_unless_the_user_did(user_value: str | None) -> None:
    code = (
        "import json, os\n"
        "from dsa.shells import session as zs\n"
        "s = zs.open_session(zs.router_settings([zs.endpoint(port=zs.free_port())]))\n"
        "try:\n"
        "    print(json.dumps({'runtime': os.environ.get('ZENOH_RUNTIME')}))\n"
        "finally:\n"
        "    zs.close(s)\n")
    env = {} if user_value is None else {"ZENOH_RUNTIME": user_value}
    got = _python(code, **env)
    assert got == {"runtime": zs.RUNTIME if user_value is None else user_value}


def test_use_runtime_fills_only_a_missing_or_blank_value() -> None:
    for environ in ({}, {"ZENOH_RUNTIME": ""}, {"ZENOH_RUNTIME": "  "}):
        assert zs.use_runtime(environ) == zs.RUNTIME
        assert environ["ZENOH_RUNTIME"] == zs.RUNTIME
    mine = {"ZENOH_RUNTIME": "(app: (worker_threads: 3))", "OTHER": "x"}
    assert zs.use_runtime(mine) == "(app: (worker_threads: 3))"
    assert mine == {"ZENOH_RUNTIME": "(app: (worker_threads: 3))", "OTHER": "x"}
    assert zs.RUNTIME.startswith("(") and zs.RUNTIME.endswith(")") and "rx: (worker_threads: 1)" in zs.RUNTIME
