"""Shared fixtures."""

from __future__ import annotations

import os

import pytest
from hypothesis import settings

from tests.zenoh_helpers import Procs

# In CI (the CI variable, which .ci/run and the usual CI services set) the property tests
# draw the same examples on every run, so a merge is never refused by a draw of chance;
# elsewhere they draw new ones each run and keep finding what is left (the CLI property
# test found `dsa world --arena 93918657` allocating 24 GiB that way).
settings.register_profile("ci", derandomize=True, print_blob=True)
if os.environ.get("CI"):
    settings.load_profile("ci")


# the `ros` fixture: real ROS 2 in a subprocess environment, skipped where it cannot load
pytest_plugins = ["tests.ros_helpers"]


@pytest.fixture
def procs():
    """Child processes of one test, every one killed (its whole process group) at the end."""
    ps = Procs()
    try:
        yield ps
    finally:
        ps.kill_all()
