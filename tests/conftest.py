"""Shared fixtures."""

from __future__ import annotations

import pytest

from tests.zenoh_helpers import Procs


@pytest.fixture
def procs():
    """Child processes of one test, every one killed (its whole process group) at the end."""
    ps = Procs()
    try:
        yield ps
    finally:
        ps.kill_all()
