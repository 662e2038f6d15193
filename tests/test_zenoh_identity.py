"""No silent mix-up: a second agent for a live id, a second world in a namespace, a taken
listen port; no orphan when the launcher dies while agents join; agents whose world
vanishes exit non-zero with one line."""

from __future__ import annotations

import signal
import socket
import time

import pytest

from tests.zenoh_helpers import alive, children_of, comparable, endpoint, sim_json, wait_for

pytestmark = pytest.mark.e2e


def _lines(text: str) -> list[str]:
    return [ln for ln in text.strip().splitlines() if ln.startswith("agent:")]


def test_a_second_agent_for_a_live_id_is_refused_and_the_result_unchanged(procs, tmp_path):
    # The world waits for robot 2 (--require-all) while the duplicate of robot 1 comes and is
    # refused, so the refusal never races the end of a run that takes a second of wall clock.
    ep = endpoint()
    args = ["--robots", "3", "--arena", "3", "--duration", "20", "--seed", "9"]
    world = procs.world(tmp_path, ep, *args, "--require-all", "--join-timeout", "400", "--cmd-timeout", "120")
    first = [procs.agent(tmp_path, ep, str(i)) for i in range(2)]
    wait_for(lambda: "robot 1 joined" in first[1].stderr(), 240, "robot 1 to join")
    dup = procs.start(["-m", "dsa", "agent", "--id", "1", "--connect", ep], tmp_path, "dup")
    assert dup.wait(timeout=240) == 2, dup.stderr()
    lines = _lines(dup.stderr())
    assert len(lines) == 1 and "already run by another agent" in lines[0], dup.stderr()
    assert "world: starting" not in world.stderr()  # the refusal came while the world waited
    procs.agent(tmp_path, ep, "2")
    assert world.wait(timeout=400) == 0, world.stderr()
    r = world.json()
    assert r["dead"] == [] and r["zenoh"]["duplicate_commands"] == 0
    assert comparable(r) == comparable(sim_json(*args))


def test_a_second_world_in_the_same_namespace_refuses_to_start(procs, tmp_path):
    ep = endpoint()
    first = procs.world(tmp_path, ep, "--robots", "2", "--duration", "30", "--join-timeout", "120")
    wait_for(lambda: "waiting for agents" in first.stderr(), 120, "the first world")
    time.sleep(1.0)
    second = procs.start(["-m", "dsa.cli", "world", "--zenoh-connect", ep, "--robots", "2", "--duration", "5"],
                         tmp_path, "second")
    assert second.wait(timeout=120) == 2, second.stderr()
    assert "another world already serves swarm 'default'" in second.stderr()
    other = procs.start(["-m", "dsa.cli", "world", "--zenoh-connect", ep, "--robots", "2", "--duration", "1",
                         "--swarm", "other", "--join-timeout", "1"], tmp_path, "other")
    assert other.wait(timeout=120) == 1, other.stderr()  # its own namespace: starts (and no robot joins)


def test_dsa_run_on_a_taken_port_fails_before_any_agent_starts(procs, tmp_path):
    logs = tmp_path / "logs"
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        p = procs.start(["-m", "dsa.cli", "run", "--robots", "3", "--duration", "5", "--zenoh-listen",
                         f"tcp/127.0.0.1:{port}", "--agent-logs", str(logs)], tmp_path, "run")
        assert p.wait(timeout=120) == 2, p.stderr()
    assert "in use" in p.stderr() and "Traceback" not in p.stderr()
    assert not logs.exists() or not list(logs.iterdir())  # no agent was spawned


def test_launcher_killed_while_agents_join_leaves_no_process(procs, tmp_path):
    p = procs.start(["-m", "dsa.cli", "run", "--robots", "6", "--duration", "30", "--join-timeout", "600"],
                    tmp_path, "run")
    kids: set[int] = set()

    def spawned() -> bool:
        kids.update(children_of(p.pid))
        return len(kids) >= 6

    wait_for(spawned, 120, "the agents to be spawned", every=0.02)
    p.signal(signal.SIGKILL)  # no chance to clean up, in the middle of the join
    p.wait(timeout=30)
    wait_for(lambda: not any(alive(k) for k in kids), 60, "every agent to exit (well before its 120 s config wait)")


def test_agents_whose_world_vanishes_exit_non_zero_with_one_line(procs, tmp_path):
    ep = endpoint()
    world = procs.world(tmp_path, ep, "--robots", "2", "--duration", "600", "--require-all")
    agents = [procs.start(["-m", "dsa", "agent", "--id", str(i), "--connect", ep], tmp_path, f"a{i}") for i in range(2)]
    wait_for(lambda: "world: starting" in world.stderr(), 240, "the world to start")
    time.sleep(1.0)
    world.signal(signal.SIGKILL)
    for a in agents:
        assert a.wait(timeout=60) == 1, a.stderr()
        lines = _lines(a.stderr())
        assert len(lines) == 1 and "the world went away before the end of the run" in lines[0], a.stderr()
