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


def pytest_sessionstart(session: pytest.Session) -> None:
    """Compile the firmware's kernels once, in the controlling process, before pytest-xdist's
    workers start: on a fresh checkout numba's cache is empty, and every worker (and every
    agent process a test starts) compiling the same kernels at once only shares the cores."""
    if not hasattr(session.config, "workerinput"):  # the controller (or a run without xdist)
        from dsa.agent import graph_arrays

        graph_arrays.warm()


@pytest.fixture
def procs():
    """Child processes of one test, every one killed (its whole process group) at the end."""
    ps = Procs()
    try:
        yield ps
    finally:
        ps.kill_all()
