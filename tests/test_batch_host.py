"""The batching agent host (deploy/shells/batch_host.py) without Zenoh: when it takes the
batched step, that its robots' Commands are Firmware.step's bits, and that it drops what
each robot would drop. The same host over Zenoh: tests/test_zenoh_run.py (batched lockstep
`dsa run` equals `dsa sim`)."""

from __future__ import annotations

import asyncio
import dataclasses

import msgspec
import pytest

from dsa.agent.firmware import Firmware
from dsa.protocol import columncodec, framecodec
from dsa.protocol.batches import FrameBatch
from dsa.settings import make_settings, replace_firmware
from dsa.shells.agent_process import AgentNode, AgentOptions
from dsa.shells.batch_host import BatchHost
from dsa.world.core import World

ENC = msgspec.msgpack.Encoder()


@pytest.fixture(autouse=True)
def _small_swarms(monkeypatch):
    """These hosts of a few robots take the batched step too (it starts at BATCHED_FROM)."""
    monkeypatch.setattr("dsa.shells.batch_host.BATCHED_FROM", 1)


def _swarm_step(host: BatchHost, frames) -> list:
    """The host's batched step on these frames, as the world's column message would bring
    them (a FrameBatch); its Commands, in row order."""
    cb = host._step_swarm(host.swarm, FrameBatch.from_frames(frames))
    return [] if cb is None else list(cb.commands().values())


def _host(settings, ids, adversary: dict[int, str] | None = None, params=None) -> BatchHost:
    """A host over AgentNodes set up as open() leaves them (run config read, Firmware built)."""
    nodes = []
    for i in ids:
        n = AgentNode(i, AgentOptions(), asyncio.Event())
        n.seed, n.params, n.adversary = settings.seed, params or settings.firmware, (adversary or {}).get(i)
        n.firmware = Firmware(i, n.seed, n.params)
        nodes.append(n)
    host = BatchHost(nodes)
    host.swarm = host._make_swarm()
    return host


def test_the_host_steps_in_one_swarm_only_where_the_batched_step_applies():
    s = make_settings(robots=4, duration=1.0, seed=2)
    host = _host(s, range(4))
    assert host.swarm is not None
    assert all(host.nodes[i].firmware is host.swarm.firmware[i] for i in range(4))
    liar = _host(s, range(4), adversary={2: "spoof"})
    assert liar.swarm is not None and type(liar.swarm.firmware[2]).__name__ == "Spoof"
    with pytest.MonkeyPatch.context() as m:
        m.setattr("dsa.shells.batch_host.BATCHED_FROM", 5)
        assert _host(s, range(4)).swarm is None  # under BATCHED_FROM robots: each its own step
    assert _host(s, range(4), params=dataclasses.replace(s.firmware, defence="robust")).swarm is not None
    plugin = dataclasses.replace(s.firmware, behaviour="rendezvous")  # a behaviour plugin: watched, per robot
    assert _host(s, range(4), params=plugin).swarm is None
    # every built-in behaviour batches (a plugin's does not: tests/test_swarm_behaviours.py)
    assert _host(s, range(4), params=dataclasses.replace(s.firmware, rw_collision="reflect")).swarm is not None


@pytest.mark.parametrize("collision", ["contact", "push"])
def test_the_hosts_swarm_gives_firmware_steps_bits(collision):
    s = replace_firmware(make_settings(robots=6, arena=2.0, duration=15.0, seed=7), rw_collision=collision)
    ref_world, world = World(s.world, s.seed, s.n_ticks), World(s.world, s.seed, s.n_ticks)
    ref = {i: Firmware(i, s.seed, s.firmware) for i in ref_world.robot_ids}
    hosts = [_host(s, [0, 1, 2]), _host(s, [3, 4, 5])]
    exchanged = 0
    for _ in range(s.n_ticks):
        ref_cmds = {f.robot_id: ref[f.robot_id].step(f) for f in ref_world.frames()}
        frames = world.frames()
        cmds = {}
        for h in hosts:
            for c in _swarm_step(h, [f for f in frames if f.robot_id in h.nodes]):
                cmds[c.robot_id] = c
        assert ENC.encode(dict(sorted(cmds.items()))) == ENC.encode(ref_cmds)
        exchanged += sum(len(c.tx) for c in cmds.values())
        ref_world.step(ref_cmds)
        world.step(cmds)
    assert exchanged > 0
    assert all(h.nodes[i].stats.frames == s.n_ticks and h.nodes[i].stats.garbage == 0 for h in hosts for i in h.nodes)


def test_the_host_drops_what_each_robot_would_drop_and_a_failure_stops_all():
    s = make_settings(robots=4, duration=1.0, seed=3)
    host = _host(s, [0, 1])
    world = World(s.world, s.seed, s.n_ticks)
    frames = world.frames()  # robots 0-3: 2 and 3 are not this host's
    assert [c.robot_id for c in _swarm_step(host, frames)] == [0, 1]
    assert host.garbage == 2
    assert _swarm_step(host, frames[:2]) == []  # the same tick again: old for each robot
    assert [host.nodes[i].stats.garbage for i in (0, 1)] == [1, 1]
    world.step({})
    nxt = world.frames()
    host.nodes[1].error = RuntimeError("failed before")
    assert [c.robot_id for c in _swarm_step(host, nxt[:2])] == [0]
    host.nodes[1].error = None

    def bug(fb):  # a firmware bug's stand-in
        raise ValueError("a bug")

    host.swarm.step_batch = bug
    later = msgspec.structs.replace(nxt[0], tick=nxt[0].tick + 1)
    assert _swarm_step(host, [later]) == []
    assert all(isinstance(host.nodes[i].error, ValueError) for i in (0, 1))


class _Payload:
    def __init__(self, data: bytes) -> None:
        self._data = data

    def to_bytes(self) -> bytes:
        return self._data


class _Sample:
    def __init__(self, data: bytes) -> None:
        self.payload = _Payload(data)


class _Pub:
    def __init__(self) -> None:
        self.sent: list[bytes] = []

    def put(self, data: bytes) -> None:
        self.sent.append(data)


@pytest.mark.parametrize(("adversary", "per_robot"), [(None, False), ({1: "spoof"}, False), ({1: "spoof"}, True)])
def test_a_host_answers_in_the_form_it_was_sent(adversary, per_robot, monkeypatch):
    """Columns in, columns out; framecodec's lists in, lists out: the same Commands either way,
    on the batched step and robot by robot (a host under BATCHED_FROM robots), with a liar."""
    if per_robot:
        monkeypatch.setattr("dsa.shells.batch_host.BATCHED_FROM", 4)
    s = make_settings(robots=3, arena=1.5, duration=2.0, seed=4)
    worlds = {form: World(s.world, s.seed, s.n_ticks) for form in ("columns", "lists")}
    hosts = {form: _host(s, range(3), adversary=adversary) for form in worlds}
    for h in hosts.values():
        h._seal, h._pub = None, _Pub()
        assert (h.swarm is None) == per_robot
    for _ in range(s.n_ticks):
        got = {}
        for form, w in worlds.items():
            h = hosts[form]
            data = (columncodec.encode_frames(w.frames_batch()) if form == "columns"
                    else framecodec.encode_tick_batch(w.frames()))
            h._handle_batch(_Sample(data))
            out = h._pub.sent[-1]
            if form == "columns":
                assert columncodec.kind_of(out) == columncodec.KIND_COMMAND_COLUMNS
                cb, _ = columncodec.decode_commands(out)
                got[form] = cb.commands()
            else:
                assert columncodec.kind_of(out) == framecodec.KIND_COMMAND_BATCH
                got[form] = {c.robot_id: c for c in framecodec.decode_command_batch(out)[0]}
            w.step(got[form])
        assert ENC.encode(got["columns"]) == ENC.encode(got["lists"])
    assert all(h.batches == s.n_ticks and h.garbage == 0 for h in hosts.values())
