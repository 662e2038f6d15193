"""Linux network namespaces standing in for machines: the multi-host tests and bench/multihost.py.

``hosts(n)`` makes the world's namespace and n agent hosts, each joined to the world's by its
own veth pair (10.<net>.<k>.1 on the world's side, 10.<net>.<k>.2 on the host's), and removes
them all afterwards (deleting a namespace deletes its end of the veth pair, and so the pair).
It needs root and `ip` (iproute2); without them it raises NetnsUnavailable with the reason,
which a test turns into a skip and a benchmark into a one-line error.
``in_ns(ns, *argv)`` is the command line that runs ``python argv...`` inside ``ns``.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import subprocess
import sys
import uuid
from collections.abc import Iterator
from dataclasses import dataclass

IP = shutil.which("ip")


class NetnsUnavailable(RuntimeError):
    """Network namespaces cannot be made here (not root, no `ip`, or the kernel refuses)."""


@dataclass(frozen=True)
class Host:
    ns: str
    world_addr: str
    """The world's address on this host's link."""
    addr: str


def _ip(*args: str) -> None:
    assert IP is not None  # hosts() checked
    subprocess.run([IP, *args], check=True, capture_output=True, timeout=30)


@contextlib.contextmanager
def hosts(n: int, net: int = 78, prefix: str = "t") -> Iterator[tuple[str, list[Host]]]:
    """(the world's namespace, n agent hosts); `prefix` keeps the names of concurrent users
    (tests "t", benchmarks "b") apart, a random tag those of concurrent runs."""
    if os.geteuid() != 0:
        raise NetnsUnavailable("needs root to create network namespaces")
    if IP is None:
        raise NetnsUnavailable("needs the `ip` command (iproute2)")
    tag = uuid.uuid4().hex[:6]
    world_ns = f"dsa-{prefix}w-{tag}"
    made: list[str] = []
    try:
        try:
            _ip("netns", "add", world_ns)
        except subprocess.CalledProcessError as exc:
            raise NetnsUnavailable(f"cannot create network namespaces here: {exc.stderr.decode().strip()}") from None
        made.append(world_ns)
        _ip("-n", world_ns, "link", "set", "lo", "up")
        out = []
        for k in range(1, n + 1):
            ns = f"dsa-{prefix}a{k}-{tag}"
            _ip("netns", "add", ns)
            made.append(ns)
            vw, va = f"{prefix}w{k}{tag}", f"{prefix}a{k}{tag}"
            _ip("link", "add", vw, "netns", world_ns, "type", "veth", "peer", "name", va, "netns", ns)
            _ip("-n", world_ns, "addr", "add", f"10.{net}.{k}.1/24", "dev", vw)
            _ip("-n", ns, "addr", "add", f"10.{net}.{k}.2/24", "dev", va)
            for name, dev in ((world_ns, vw), (ns, va), (ns, "lo")):
                _ip("-n", name, "link", "set", dev, "up")
            out.append(Host(ns, f"10.{net}.{k}.1", f"10.{net}.{k}.2"))
        yield world_ns, out
    finally:
        for ns in reversed(made):
            subprocess.run([IP, "netns", "del", ns], capture_output=True, timeout=30, check=False)


def in_ns(ns: str, *argv: str) -> list[str]:
    """``ip netns exec NS python argv...``."""
    assert IP is not None
    return [IP, "netns", "exec", ns, sys.executable, *argv]
