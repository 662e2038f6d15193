"""Process helpers for the DOTS tests: every child in its own process group, always killed."""

from __future__ import annotations

import time
from pathlib import Path

from tests.zenoh_helpers import Proc, Procs  # noqa: F401  (re-exported for the DOTS tests)

ROOT = Path(__file__).resolve().parent.parent
# Child processes: the `procs` fixture in tests/conftest.py (tests/zenoh_helpers.Procs).


def wait_until(pred, timeout: float, step: float = 0.05) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(step)
    return pred()
