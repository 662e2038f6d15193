"""Network namespaces standing in for machines, for the multi-host tests (deploy/netns.py).

``hosts(n)`` is deploy.netns.hosts that skips the test, with the reason, where namespaces
cannot be made (not root, no `ip`). ``in_ns(ns, *argv)`` is the argument list for
tests.zenoh_helpers.Procs.start that runs ``python argv...`` inside ``ns`` under one pid
(exec all the way), so the usual teardown kills it like any other child.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import pytest

from dsa import netns
from dsa.netns import IP, Host

__all__ = ["IP", "Host", "hosts", "in_ns"]


@contextlib.contextmanager
def hosts(n: int, net: int = 78) -> Iterator[tuple[str, list[Host]]]:
    try:
        with netns.hosts(n, net, prefix="t") as made:
            yield made
    except netns.NetnsUnavailable as exc:
        pytest.skip(str(exc))


def in_ns(ns: str, *argv: str) -> list[str]:
    """``python -c exec ip netns exec NS python argv...``: one pid from start to end."""
    return ["-c", "import os, sys; os.execvp(sys.argv[1], sys.argv[1:])", *netns.in_ns(ns, *argv)]
