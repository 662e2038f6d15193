"""The batched step (agent/swarm.py) against each robot's Firmware.step, bit for bit.

One world per way of stepping its robots: every robot's own Firmware.step (the reference),
one Swarm of all of them (given its frames as Sighting objects and as one FrameBatch of
arrays), and the swarm split into batches of 1 and of 3 (the batch sizes of
a lone agent process and of a batched one). Every tick's Commands must be the same bytes,
and after the run each robot's exported graph and walk the same. The runs are dense (robots
meet, exchange, collide with walls and each other, windows fill and prune) and a robot
dies mid-run, so its frames stop.
"""

from __future__ import annotations

import json

import msgspec
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dsa.agent.firmware import Firmware
from dsa.agent.firmware_params import FirmwareParams
from dsa.agent.swarm import Swarm
from dsa.protocol import wire
from dsa.protocol.frames import ObjectKind, Sighting, TickFrame
from dsa.runners.inprocess import run_inprocess
from dsa.settings import make_settings, replace_firmware
from dsa.world.core import World

ENC = msgspec.msgpack.Encoder()


def _batches(ids: list[int], size: int) -> list[list[int]]:
    return [ids[k:k + size] for k in range(0, len(ids), size)]


def tick_commands(frames, fws: dict, swarms: list[Swarm] | None) -> dict:
    """One tick's Commands by id: each robot's Firmware.step (swarms None), or the Swarms'
    steps, each given the frames of its robots."""
    if swarms is None:
        return {f.robot_id: fws[f.robot_id].step(f) for f in frames}
    cmds: dict = {}
    for s in swarms:
        cmds.update(s.step([f for f in frames if f.robot_id in s.row]))
    return dict(sorted(cmds.items()))


def _run(settings, batch: int | str | None, kill: tuple[int, int] | None = (40, 3)) -> tuple[list[bytes], dict]:
    """Every tick's Commands (encoded, then the world's results) and the robots' Firmware,
    stepped per robot (batch None), in Swarms of `batch` robots, or (batch "arrays") in one
    Swarm that takes the world's FrameBatch and gives it a CommandBatch (protocol/batches.py)."""
    w = World(settings.world, settings.seed, settings.n_ticks)
    ids = list(w.robot_ids)
    if batch is None:
        fws = {i: Firmware(i, settings.seed, settings.firmware) for i in ids}
        swarms: list[Swarm] = []
    else:
        size = len(ids) if batch == "arrays" else int(batch)
        swarms = [Swarm(b, settings.seed, settings.firmware) for b in _batches(ids, size)]
        fws = {i: fw for s in swarms for i, fw in s.firmware.items()}
    ticks = []
    for k in range(settings.n_ticks):
        if kill is not None and k == kill[0]:
            w.mark_dead(kill[1])
        if batch == "arrays":
            cb = swarms[0].step_batch(w.frames_batch())
            ticks.append(ENC.encode(cb.commands()))
            w.step(cb)
            continue
        cmds = tick_commands(w.frames(), fws, swarms if batch is not None else None)
        ticks.append(ENC.encode(cmds))
        w.step(cmds)
    for s in swarms:
        s.sync()
    ticks.append(json.dumps(w.results(), sort_keys=True).encode())
    return ticks, fws


@pytest.mark.parametrize("collision", ["contact", "push"])
def test_batched_step_matches_firmware_at_every_batch_size(collision: str) -> None:
    s = replace_firmware(make_settings(robots=7, arena=2.0, duration=25.0, seed=5), rw_collision=collision)
    ref_ticks, ref_fws = _run(s, None)
    for batch in (1, 3, 7, "arrays"):
        ticks, fws = _run(s, batch)
        for k, (a, b) in enumerate(zip(ref_ticks, ticks)):
            assert a == b, f"batch {batch}: tick {k} differs"
        for i, fw in fws.items():
            ref = ref_fws[i]
            assert json.dumps(fw.export_graph()) == json.dumps(ref.export_graph())
            assert (fw.t_met_half, fw.next_message, fw.seq) == (ref.t_met_half, ref.next_message, ref.seq)
            w, rw = fw.behaviour.walk, ref.behaviour.walk
            assert (w.heading, w.leg_end, w.reflections) == (rw.heading, rw.leg_end, rw.reflections)
            assert (fw.odom_x, fw.odom_y, fw.path) == (ref.odom_x, ref.odom_y, ref.path)
            assert fw.behaviour.state == ref.behaviour.state
    assert sum(fw.behaviour.walk.reflections for fw in ref_fws.values()) > 0 or collision == "push"
    assert all(fw.graph.n_factors > fw.graph.n_variables for fw in ref_fws.values())  # they observed each other


def test_inprocess_runner_same_either_way(monkeypatch) -> None:
    """`dsa sim`'s runner gives the same result with the batched step and without it."""
    s = make_settings(robots=12, arena=3.0, duration=30.0, seed=2)
    monkeypatch.setattr("dsa.runners.inprocess.BATCHED_FROM", 1)  # this small swarm batched too

    def result(batched: bool) -> dict:
        out = run_inprocess(s, batched=batched).summary()
        for k in ("wall_s", "rtf", "cpu_s", "rtf_cpu"):
            out.pop(k, None)
        return out

    assert result(True) == result(False)


def test_supports_only_what_it_implements() -> None:
    """The built-in behaviours and adversaries, carriers or not, the defence or not
    (tests/test_swarm_behaviours.py); a plugin behaviour runs per robot."""
    assert Swarm.supports(FirmwareParams(), {})
    assert Swarm.supports(FirmwareParams(behaviour="sf"), {})
    assert Swarm.supports(FirmwareParams(rw_collision="reflect"), {})
    assert Swarm.supports(FirmwareParams(n_carriers=3), {})
    assert Swarm.supports(FirmwareParams(defence="robust"), {2: "spoof"})
    assert not Swarm.supports(FirmwareParams(behaviour="rendezvous"), {})
    with pytest.raises(ValueError, match="supports"):
        Swarm([0, 1], 1, FirmwareParams(behaviour="rendezvous"))


def _frames_of_two(a: int, b: int, tick: int, itself: bool = False) -> list[TickFrame]:
    """Robots a and b in view of each other (and, with `itself`, robot a of itself: a frame
    the world never builds, which a hostile or buggy source may)."""
    def seen(me: int, other: int) -> tuple[Sighting, ...]:
        own = (Sighting(ObjectKind.ROBOT, me, (0.0, 0.0)),) if itself and me == a else ()
        return (Sighting(ObjectKind.ROBOT, other, (0.1, 0.02)), *own)
    return [TickFrame(me, tick, tick / 60, 1 / 60, (0.01, 0.0), seen(me, other)) for me, other in ((a, b), (b, a))]


def test_a_robot_in_its_own_view_is_left_out_as_firmware_step_does() -> None:
    s = make_settings(robots=2, arena=2.0, duration=5.0, seed=5)
    fws = {i: Firmware(i, s.seed, s.firmware) for i in (0, 1)}
    sw = Swarm([0, 1], s.seed, s.firmware)
    for k in range(120):
        frames = _frames_of_two(0, 1, k, itself=k % 7 == 0)
        assert ENC.encode(sw.step(frames)) == ENC.encode({f.robot_id: fws[f.robot_id].step(f) for f in frames}), k
    sw.sync()
    for i, fw in sw.firmware.items():
        assert fw.met == fws[i].met == {1 - i}  # never itself
        assert fw.behaviour.state == fws[i].behaviour.state
        assert json.dumps(fw.export_graph()) == json.dumps(fws[i].export_graph())


def test_a_request_the_wire_cannot_carry_raises_the_wire_error_as_firmware_step() -> None:
    """A robot id beyond the header's u16: both ways stop at the same tick with the wire's words."""
    s = make_settings(robots=2, arena=2.0, duration=5.0, seed=5)
    ids = [3, wire.MAX_ID + 1]

    def first_error(step) -> tuple[int, str]:
        for k in range(200):
            try:
                step(_frames_of_two(*ids, k))
            except wire.ProtocolError as e:
                return k, str(e)
        raise AssertionError("no error")

    fws = {i: Firmware(i, s.seed, s.firmware) for i in ids}
    ref = first_error(lambda frames: [fws[f.robot_id].step(f) for f in frames])
    assert ref == first_error(Swarm(ids, s.seed, s.firmware).step)
    assert "does not fit" in ref[1]


def _frames_with_a_stranger(tick: int) -> list[TickFrame]:
    """Robots 0 and 1 in view of each other; at tick 20 robot 0 also sees robot 1000, past the
    bits a swarm of two starts with (they grow), and at tick 50 robot 70 000: an id past the
    wire's, which only the robots' own met sets can hold."""
    frames = _frames_of_two(0, 1, tick)
    if tick in (20, 50):
        f = frames[0]
        far = Sighting(ObjectKind.ROBOT, 1000 if tick == 20 else wire.MAX_ID + 4465, (0.3, -0.1))
        frames[0] = TickFrame(f.robot_id, f.tick, f.t, f.dt, f.v_sense, (*f.sightings, far))
    return frames


def _outcome(step, frames) -> bytes | str:
    try:
        return ENC.encode(step(frames))
    except wire.ProtocolError as e:  # robot 0 asked the stranger: the wire cannot carry its id
        return str(e)


def test_met_sets_as_bits_then_as_sets_when_an_id_outgrows_them() -> None:
    """The batched step keeps who each robot met as bits (TK.meet) and writes them into the
    robots' sets at sync; a frame with an id past the bits' range moves them into the sets
    for good, mid-run. Either way the Commands and the sets are Firmware.step's, and a sync
    in the middle of a run changes nothing."""
    s = make_settings(robots=2, arena=2.0, duration=5.0, seed=5)
    fws = {i: Firmware(i, s.seed, s.firmware) for i in (0, 1)}
    sw = Swarm([0, 1], s.seed, s.firmware)
    assert sw._compiled_senses and sw._compiled_iteration and sw._met.bits.shape[1] == 1  # ids 0..63
    for k in range(120):
        frames = _frames_with_a_stranger(k)
        got = _outcome(sw.step, frames)
        assert got == _outcome(lambda fs: {f.robot_id: fws[f.robot_id].step(f) for f in fs}, frames), k
        if k == 30:
            sw.sync()
            assert [fw.met for fw in sw.firmware.values()] == [{1, 1000}, {0}] == [fws[0].met, fws[1].met]
            assert sw._met.bits.shape[1] > 1  # grown for robot 1000
        assert sw._compiled_senses == (k < 50)
        if isinstance(got, str):
            assert k == 50 and "does not fit" in got
            break
    sw.sync()
    assert sw.firmware[0].met == fws[0].met == {1, 1000, wire.MAX_ID + 4465}
    for i, fw in sw.firmware.items():
        assert (fw.t_met_half, fw.seq, fw.next_message) == (fws[i].t_met_half, fws[i].seq, fws[i].next_message)
        assert json.dumps(fw.export_graph()) == json.dumps(fws[i].export_graph())


_INTERPRETED = """
import sys
sys.path.insert(0, {tests!r})
from dsa.agent import graph_arrays
assert not graph_arrays.warm(), "NUMBA_DISABLE_JIT=1 should keep the kernels Python"
from test_swarm import _run
from dsa.settings import make_settings
s = make_settings(robots=6, arena=1.5, duration=12.0, seed=8)
ref, _ = _run(s, None)
got, swarm_fws = _run(s, "arrays")
assert got == ref
print("same", sum(fw.seq for fw in swarm_fws.values()))
"""


def test_interpreted_batched_step_matches_firmware() -> None:
    """With the kernels as Python (no compiler: NUMBA_DISABLE_JIT=1) the batched step draws
    through ctypes instead of the compiled pointer call (agent/draws.py rule 2): the same
    Commands as Firmware.step, with requests sent."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    env = {**os.environ, "NUMBA_DISABLE_JIT": "1"}
    out = subprocess.run([sys.executable, "-c", _INTERPRETED.format(tests=str(Path(__file__).parent))], env=env,
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    word, asked = out.stdout.split()
    assert word == "same" and int(asked) > 20


def test_a_copied_swarm_draws_on_its_own_generators() -> None:
    """The kernels draw through each robot's generator's address (agent/draws.py): a deepcopy
    of a Swarm must draw on the copies, leaving the original's streams where they were."""
    import copy

    s = make_settings(robots=2, arena=2.0, duration=5.0, seed=5)
    sw = Swarm([0, 1], s.seed, s.firmware)
    for k in range(20):
        sw.step(_frames_of_two(0, 1, k))
    twin = copy.deepcopy(sw)
    kept = [fw.rng.bit_generator.state for fw in sw.firmware.values()]
    later = [ENC.encode(twin.step(_frames_of_two(0, 1, k))) for k in range(20, 120)]
    assert [fw.rng.bit_generator.state for fw in sw.firmware.values()] == kept
    assert [ENC.encode(sw.step(_frames_of_two(0, 1, k))) for k in range(20, 120)] == later
    assert [fw.rng.bit_generator.state for fw in sw.firmware.values()] != kept  # it drew


@settings(max_examples=25, deadline=None)
@given(views=st.lists(st.lists(st.lists(st.integers(0, 5), max_size=6), min_size=3, max_size=3),
                      min_size=20, max_size=60))
def test_any_view_picks_the_peer_and_the_met_sets_as_firmware_step(views) -> None:
    """Views with repeats, the robot itself and robots that are not in the swarm: the compiled
    iteration's pick (ascending, each id once, never itself) and the met bits give
    Firmware.step's Commands every tick, and its sets after."""
    s = make_settings(robots=3, arena=2.0, duration=5.0, seed=9)
    ids = [0, 1, 2]
    fws = {i: Firmware(i, s.seed, s.firmware) for i in ids}
    sw = Swarm(ids, s.seed, s.firmware)
    assert sw._compiled_iteration and sw._compiled_senses
    for k, view in enumerate(views * 3):
        frames = [TickFrame(me, k, k / 60, 1 / 60, (0.01, -0.02),
                            tuple(Sighting(ObjectKind.ROBOT, j, (0.1 * (j + 1), 0.05)) for j in seen))
                  for me, seen in zip(ids, view)]
        assert ENC.encode(sw.step(frames)) == ENC.encode({f.robot_id: fws[f.robot_id].step(f) for f in frames}), k
    sw.sync()
    for i, fw in sw.firmware.items():
        assert (fw.met, fw.seq, fw.t_met_half) == (fws[i].met, fws[i].seq, fws[i].t_met_half)
