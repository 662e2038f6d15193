"""Faults over Zenoh, each with real processes: killed, frozen and late agents, garbage on
every key, two swarms on one router. Every process is killed at teardown (process groups)."""

from __future__ import annotations

import random
import signal
import time

import numpy as np
import pytest

from dsa.protocol import columncodec as cc
from dsa.protocol import framecodec as fc
from dsa.protocol import keys, seal
from dsa.protocol.batches import CommandBatch
from dsa.protocol.frames import Command, ObjectKind, Sighting, TickFrame
from dsa.shells import session as zs
from tests.zenoh_helpers import comparable, endpoint, read_csv, sim_json, wait_for

pytestmark = pytest.mark.e2e


class Observer:
    """A client session watching one robot's tick frames (no Python thread: a ring channel).

    Open it only after every process of the test is spawned: never fork with a session open."""

    def __init__(self, ep: str, swarm: str, rid: int) -> None:
        self.s = zs.open_session(zs.client_settings([ep]))
        self.sub = self.s.declare_subscriber(keys.tick(swarm, rid), zs.ring(256))
        self.tick = -1

    def poll(self) -> int:
        while (smp := self.sub.try_recv()) is not None:
            self.tick = max(self.tick, fc.decode_tick(seal.peek_payload(smp.payload.to_bytes())).tick)
        return self.tick

    def wait_tick(self, k: int, timeout: float) -> int:
        wait_for(lambda: self.poll() >= k, timeout, f"tick {k}", every=0.002)
        return self.tick

    def close(self) -> None:
        zs.close(self.s)


def _positions(rows: list[list[str]], rid: int) -> np.ndarray:
    head = rows[0]
    i_id, i_t, i_x, i_y = head.index("id"), head.index("t"), head.index("gt_x"), head.index("gt_y")
    return np.array([[float(r[i_t]), float(r[i_x]), float(r[i_y])] for r in rows[1:] if int(r[i_id]) == rid])


def test_sigkill_agent_noticed_by_liveliness_robot_stays_run_goes_on(procs, tmp_path):
    ep = endpoint()
    out = tmp_path / "out"
    world = procs.world(tmp_path, ep, "--robots", "6", "--duration", "40", "--seed", "2",
                        "--cmd-timeout", "120", "--require-all", "--out", str(out))
    agents = [procs.agent(tmp_path, ep, str(i)) for i in range(6)]
    obs = Observer(ep, keys.DEFAULT_SWARM, 1)
    try:
        obs.wait_tick(600, timeout=240)
        k_kill = obs.poll()
        t_kill = time.monotonic()
        agents[2].signal(signal.SIGKILL)
        obs.wait_tick(k_kill + 5, timeout=60)
        noticed_after = time.monotonic() - t_kill
    finally:
        obs.close()
    assert world.wait(timeout=300) == 0, world.stderr()
    r = world.json()
    assert r["ticks"] == 2400  # the run went on to the end
    assert [d["id"] for d in r["dead"]] == [2]
    assert [d["id"] for d in r["faults"]["dead"]] == [2]
    assert r["faults"]["frozen"] == []  # noticed through liveliness, not through the 120 s timeout
    assert k_kill <= r["dead"][0]["tick"] <= k_kill + 10
    assert noticed_after < 10.0, noticed_after  # typically a few ms; generous for a loaded machine
    print(f"killed agent noticed, run resumed after {noticed_after * 1000:.0f} ms")
    for a in agents[:2] + agents[3:]:
        assert a.wait(timeout=60) == 0, a.stderr()
    # the dead robot leaves the metrics at its death (World keeps it as a still obstacle)
    pos = _positions(read_csv(out / "robots.csv"), 2)
    t_dead = r["dead"][0]["t_s"]
    assert len(pos) > 0 and pos[:, 0].max() <= t_dead + 0.2
    assert _positions(read_csv(out / "robots.csv"), 3)[:, 0].max() > 39.0
    from dsa.report import summary_table
    assert "robots lost" in summary_table(r) and "2 at" in summary_table(r)


def test_sigstop_agent_world_proceeds_after_timeout_and_reports_it(procs, tmp_path):
    ep = endpoint()
    world = procs.world(tmp_path, ep, "--robots", "5", "--duration", "40", "--seed", "4",
                        "--cmd-timeout", "1.0", "--require-all")
    agents = [procs.agent(tmp_path, ep, str(i)) for i in range(5)]
    obs = Observer(ep, keys.DEFAULT_SWARM, 0)
    try:
        obs.wait_tick(300, timeout=240)
        agents[1].signal(signal.SIGSTOP)
        k_stop = obs.poll()
        # lockstep goes on without robot 1 once the 1 s timeout passed
        obs.wait_tick(k_stop + 120, timeout=60)
        time.sleep(1.0)
        agents[1].signal(signal.SIGCONT)
    finally:
        obs.close()
    assert world.wait(timeout=300) == 0, world.stderr()
    r = world.json()
    assert r["ticks"] == 2400
    assert r["dead"] == []  # frozen shorter than the link lease: not dead
    frozen = r["faults"]["frozen"]
    assert [f["id"] for f in frozen] == [1] and frozen[0]["timeouts"] >= 1
    assert k_stop <= frozen[0]["ticks"][0] <= k_stop + 10
    assert 1 in [e["id"] for e in r["faults"]["recovered"]]  # and it was driven again after SIGCONT
    assert r["zenoh"]["cmd_timeouts"] >= 1
    assert r["zenoh"]["stale_commands"] >= 1


def test_late_agent_joins_and_is_driven_from_then_on(procs, tmp_path):
    """Robot 4's agent starts only after the world has started without it; the others have
    the join timeout to come up (15 s: an agent's start, numba's import and cache load
    included, takes several seconds on a loaded machine, and one that missed it would be
    absent too)."""
    ep = endpoint()
    out = tmp_path / "out"
    world = procs.world(tmp_path, ep, "--robots", "5", "--duration", "90", "--seed", "6",
                        "--join-timeout", "15", "--out", str(out))
    for i in range(4):
        procs.agent(tmp_path, ep, str(i))
    wait_for(lambda: "world: starting" in world.stderr(), 240, "the world to start without robot 4")
    assert "absent: 4" in world.stderr()
    time.sleep(1.0)
    procs.agent(tmp_path, ep, "4")
    assert world.wait(timeout=400) == 0, world.stderr()
    r = world.json()
    f = r["faults"]
    assert f["absent_at_start"] == [4]
    assert [e["id"] for e in f["late_joined"]] == [4] and f["late_joined"][0]["tick"] > 0
    assert f["never_joined"] == [] and r["dead"] == []
    rows = read_csv(out / "robots.csv")
    head = rows[0]
    last4 = [row for row in rows[1:] if row[head.index("id")] == "4"][-1]
    assert last4[head.index("est_x")] != ""  # robot 4 reported telemetry by the end


def _garbage_samples(swarm: str) -> list[tuple[str, bytes]]:
    rnd = random.Random(0)
    junk = lambda n: bytes(rnd.randrange(256) for _ in range(n))  # noqa: E731
    valid_far_future = fc.encode_command(Command(1, 10**9, (0.0, 0.0)))
    wrong_robot = fc.encode_tick(TickFrame(3, 10**6, 0.0, 1 / 60, (0.0, 0.0),
                                           (Sighting(ObjectKind.ROBOT, 1, (0.1, 0.1)),)))
    p = keys.prefix(swarm)
    return [
        (keys.cmd(swarm, 0), junk(40)), (keys.cmd(swarm, 1), valid_far_future), (keys.cmd(swarm, 2), b""),
        (f"{p}/cmd/99", fc.encode_command(Command(99, 0, (0.0, 0.0)))), (f"{p}/cmd/x", junk(5)),
        (keys.tick(swarm, 0), junk(60)), (keys.tick(swarm, 2), wrong_robot), (keys.tick(swarm, 1), b"\x93\x01\x01\x01"),
        (keys.control(swarm), junk(10)), (keys.control(swarm), fc.encode_tick(TickFrame(0, 0, 0.0, 0.0, (0.0, 0.0)))),
        (keys.alive(swarm, 3), junk(8)), (keys.config(swarm), junk(8)), (f"{p}/foo/bar", junk(100)),
        (keys.world_alive(swarm), junk(3)), (keys.host_tick(swarm, 0), junk(30)),
        (keys.host_cmd(swarm, 0), cc.encode_commands(CommandBatch.from_commands(0, {0: Command(0, 0, (0.0, 0.0))}))),
        (keys.host_cmd(swarm, 0), junk(30)),
    ]


def test_garbage_on_every_key_counted_dropped_and_lockstep_unchanged(procs, tmp_path):
    ep = endpoint()
    args = ["--robots", "4", "--duration", "20", "--seed", "5"]
    world = procs.world(tmp_path, ep, *args, "--require-all")
    for i in range(4):
        procs.agent(tmp_path, ep, str(i))
    s = zs.open_session(zs.client_settings([ep]))
    sent = 0
    try:
        samples = _garbage_samples(keys.DEFAULT_SWARM)
        deadline = time.monotonic() + 400
        while world.p.poll() is None and time.monotonic() < deadline:
            for key, data in samples:
                s.put(key, data)
                sent += 1
            time.sleep(0.02)
    finally:
        zs.close(s)
    assert world.wait(timeout=60) == 0, world.stderr()
    r = world.json()
    z = r["zenoh"]
    assert z["garbage_dropped_by_world"]["cmd"] > 0 and z["garbage_dropped_by_world"]["other"] > 0
    assert z["garbage_dropped_by_agents"] > 0
    assert r["dead"] == [] and r["faults"]["frozen"] == []
    assert comparable(r) == comparable(sim_json(*args)), "garbage changed the lockstep result"
    print(f"sent {sent} garbage samples; world dropped {z['garbage_dropped_by_world']}, "
          f"agents {z['garbage_dropped_by_agents']}")


def test_two_swarms_on_one_router_do_not_interfere(procs, tmp_path):
    ep = endpoint()
    # alpha hosts the router: it runs longer so that beta's links outlive beta's run
    args_a = ["--robots", "4", "--duration", "60", "--seed", "11"]
    args_b = ["--robots", "3", "--duration", "15", "--seed", "12"]
    wa = procs.world(tmp_path, ep, *args_a, "--swarm", "alpha", "--require-all", name="world-a")
    wb = procs.start(["-m", "dsa.cli", "world", "--zenoh-connect", ep, "--json", *args_b, "--swarm", "beta",
                      "--require-all"], tmp_path, "world-b")
    for i in range(4):
        procs.start(["-m", "dsa", "agent", "--id", str(i), "--swarm", "alpha", "--connect", ep], tmp_path, f"a{i}")
    for i in range(3):
        procs.start(["-m", "dsa", "agent", "--id", str(i), "--swarm", "beta", "--connect", ep], tmp_path, f"b{i}")
    assert wb.wait(timeout=400) == 0, wb.stderr()
    assert wa.p.poll() is None, "alpha (the router) ended before beta: lengthen alpha's run"
    assert wa.wait(timeout=400) == 0, wa.stderr()
    ra, rb = wa.json(), wb.json()
    assert ra["swarm"] == "alpha" and rb["swarm"] == "beta" and rb["zenoh"]["mode"] == "client"
    for r in (ra, rb):
        z = r["zenoh"]
        assert z["garbage_dropped_by_world"] == {"cmd": 0, "other": 0}
        assert z["unexpected_commands"] == 0 and z["cmd_timeouts"] == 0
    assert comparable(ra) == comparable(sim_json(*args_a))
    assert comparable(rb) == comparable(sim_json(*args_b))
