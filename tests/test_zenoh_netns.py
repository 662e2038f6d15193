"""Multi-host over Zenoh: the world and the agents in separate Linux network namespaces.

Three namespaces stand in for three machines: the world's, and two agent hosts, each joined
to the world's by its own veth pair (10.77.<k>.1 <-> 10.77.<k>.2). The world listens on its
two addresses; each agent host runs several robots in one process and connects across its
link, host 1 through its own `dsa router` peered with the world's (its robots batched), host 2
directly. The lockstep result must equal `dsa sim` bit for bit. The test creates and removes
every namespace and link itself; it needs root and `ip`, and is skipped with a reason
otherwise.
"""

from __future__ import annotations

import json
import subprocess

import pytest

from tests.netns_helpers import IP, in_ns
from tests.netns_helpers import hosts as netns_hosts
from tests.zenoh_helpers import comparable, sim_json

pytestmark = [pytest.mark.e2e, pytest.mark.netns]


@pytest.fixture
def hosts():
    """The world's namespace and two agent hosts (tests/netns_helpers.py), as (ns, world address)."""
    with netns_hosts(2, net=77) as (world_ns, made):
        yield world_ns, [(h.ns, h.world_addr) for h in made]


def test_world_and_agents_on_separate_hosts(hosts, procs, tmp_path):
    world_ns, agent_hosts = hosts
    port = 7447
    args = ["--robots", "6", "--duration", "20", "--seed", "9"]
    listen = []
    for _, addr in agent_hosts:
        listen += ["--zenoh-listen", f"tcp/{addr}:{port}"]
    # Procs runs `python -c ...` which execs `ip netns exec NS python ...`, which execs python inside
    # NS: one pid all along, in its own process group, so the teardown kills it like any other
    world = procs.start(in_ns(world_ns, "-m", "dsa.cli", "world", *listen, "--json", "--require-all", *args),
                        tmp_path, "world")
    # host 1 runs its own router, peered with the world's (docs/multihost.md: its agents reach
    # the world through it, one link crossing the "network"); host 2's agents connect directly
    (ns1, addr1), _ = agent_hosts
    procs.start(in_ns(ns1, "-m", "dsa.cli", "router", "--listen", f"tcp/127.0.0.1:{port}",
                      "--connect", f"tcp/{addr1}:{port}"), tmp_path, "router1")
    for k, ((ns, addr), ids) in enumerate(zip(agent_hosts, ("0-2", "3-5"))):
        via = f"tcp/127.0.0.1:{port}" if k == 0 else f"tcp/{addr}:{port}"
        procs.start(in_ns(ns, "-m", "dsa", "agent", "--ids", ids, "--connect", via, "-v", *(["--batch"] if k == 0 else [])),
                    tmp_path, f"host{k + 1}")
    assert world.wait(timeout=400) == 0, world.stderr()
    r = json.loads(world.stdout())
    assert r["faults"]["never_joined"] == [] and r["dead"] == []
    assert comparable(r) == comparable(sim_json(*args))
    # and the namespaces really were separate hosts: none of their addresses exists out here
    assert "10.77." not in subprocess.run([IP, "-o", "addr"], capture_output=True, text=True).stdout
