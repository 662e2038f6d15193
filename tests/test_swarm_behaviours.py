"""The batched step (agent/swarm.py) for DSA-SF, DSA-KE, DSA-RW's 'reflect', the carriers, the
defence and the adversaries, against each robot's Firmware.step, bit for bit.

As tests/test_swarm.py does for DSA-RW: one world per way of stepping its robots (each
robot's own Firmware.step, the reference; Swarms of 1, 3 and 7 robots given Sighting
frames; one Swarm given the world's FrameBatch). Every tick's Commands must be the same
bytes (the telemetry's state and carrier table with them), and after the run each robot's
graph, knowledge and behaviour the same. The runs are long enough that the robots converge
and do what the behaviour is for (enter shapes, seek carriers, reflect off walls): each test
checks that they did, so that it cannot pass on robots that only walked. A robot dies
mid-run, so its frames stop.
"""

from __future__ import annotations

import collections
import json
import sys

import msgspec
import pytest

from dsa.agent import adversaries, behaviours
from dsa.agent.adversaries import make_firmware
from dsa.agent.firmware import Firmware
from dsa.agent.firmware_params import FirmwareParams
from dsa.agent.swarm import Swarm
from dsa.protocol import plugins
from dsa.runners.inprocess import run_inprocess
from dsa.settings import make_settings
from dsa.world.core import World
from tests.test_plugins import make_distribution
from tests.test_swarm import tick_commands

ENC = msgspec.msgpack.Encoder()
WAYS = (1, 3, 7, "arrays")
"""Swarms of 1, 3 and 7 robots (frames in, Commands out), and one Swarm on arrays both ways."""


def _run(settings, batch: int | str | None, kill: tuple[int, int] = (40, 3)
         ) -> tuple[list[bytes], dict[int, Firmware], collections.Counter]:
    """Every tick's Commands (encoded; then the world's results), the robots' Firmware, and
    how often each telemetry state and a non-empty carrier table were seen."""
    w = World(settings.world, settings.seed, settings.n_ticks)
    ids = list(w.robot_ids)
    adversary = dict(settings.world.adversaries)
    swarms: list[Swarm] = []
    if batch is None:
        fws = {i: make_firmware(i, settings.seed, settings.firmware, adversary.get(i)) for i in ids}
    else:
        size = len(ids) if batch == "arrays" else int(batch)
        swarms = [Swarm(ids[k:k + size], settings.seed, settings.firmware, adversary)
                  for k in range(0, len(ids), size)]
        fws = {i: fw for s in swarms for i, fw in s.firmware.items()}
    ticks, seen = [], collections.Counter()
    for k in range(settings.n_ticks):
        if k == kill[0]:
            w.mark_dead(kill[1])
        if batch == "arrays":
            cmds = swarms[0].step_batch(w.frames_batch()).commands()
        else:
            cmds = tick_commands(w.frames(), fws, swarms if batch is not None else None)
        for c in cmds.values():
            seen[c.telemetry.state] += 1
            seen["carrier table"] += bool(c.telemetry.carriers)
            seen["named"] += any(x >= 1.0 for _, x in c.telemetry.suspicion)
        ticks.append(ENC.encode(cmds))
        w.step(cmds)
    for s in swarms:
        s.sync()
    ticks.append(json.dumps(w.results(), sort_keys=True).encode())
    return ticks, fws, seen


def _behaviour_state(fw: Firmware) -> tuple:
    b = fw.behaviour
    w = b.walk
    return (b.state, w.heading, w._unit, w.leg_end, w.settled_at, w.speed, w.blocked_ticks, w.reflections,
            getattr(b, "_heading", None), getattr(b, "missing", None))


def _same_as_firmware(settings) -> tuple[collections.Counter, dict[int, Firmware]]:
    """Asserts every way of WAYS gives the reference's bytes and end state; the reference's
    counts and Firmware."""
    ref_ticks, ref_fws, seen = _run(settings, None)
    for batch in WAYS:
        ticks, fws, seen_b = _run(settings, batch)
        assert len(ticks) == len(ref_ticks)
        for k, (a, b) in enumerate(zip(ref_ticks, ticks)):
            assert a == b, f"batch {batch}: tick {k} differs"
        assert seen_b == seen
        for i, fw in fws.items():
            ref = ref_fws[i]
            assert json.dumps(fw.export_graph()) == json.dumps(ref.export_graph()), f"batch {batch}: robot {i}"
            assert fw.knowledge.entries == ref.knowledge.entries
            assert _behaviour_state(fw) == _behaviour_state(ref)
            assert (fw.t_met_half, fw.next_message, fw.seq, fw.protocol_errors) == \
                (ref.t_met_half, ref.next_message, ref.seq, ref.protocol_errors)
            assert (fw.odom_x, fw.odom_y, fw.path) == (ref.odom_x, ref.odom_y, ref.path)
            assert fw.graph.suspects == ref.graph.suspects
            assert getattr(fw, "forged", None) == getattr(ref, "forged", None)
    return seen, ref_fws


@pytest.mark.parametrize("variant", [{}, {"sf_alone": "keep"}, {"sf_aggregate": "all"}, {"shape_interval": 5},
                                     {"rw_collision": "reflect"}])
def test_shape_formation_matches_firmware(variant: dict) -> None:
    """DSA-SF on the default shapes (sf_aggregate 'in_shape' by default; 'keep' and 'all' too;
    every 5 s, every shape of the schedule has robots in it once they converge)."""
    s = make_settings(**{"scenario": "shapes", "robots": 7, "arena": 2.0, "duration": 40.0, "seed": 5,
                         "shape_interval": 15, **variant})
    assert (s.firmware.behaviour, s.firmware.shapes) == ("sf", ())
    seen, _ = _same_as_firmware(s)
    assert seen["in_shape"] > 1000 and seen["converged"] > 0 and seen["walk"] > 0


@pytest.mark.parametrize("behaviour", ["rw", "sf", "ke"])
def test_the_built_ins_step_on_arrays(behaviour: str) -> None:
    """Every built-in, in every collision reading, walks on the Swarm's arrays
    (agent/behaviour_arrays.py), and DSA-SF and DSA-KE decide there too: no behaviour object's
    command is called."""
    for collision in ("contact", "push", "reflect"):
        swarm = Swarm([0, 1, 2], 1, FirmwareParams(behaviour=behaviour, rw_collision=collision, n_carriers=1))
        assert (swarm._behaviour is not None) == (behaviour != "rw") and swarm._compiled_walk == (behaviour == "rw")
        for fw in swarm.firmware.values():
            fw.behaviour.command = None  # type: ignore[method-assign]  # a call would raise
            fw.behaviour.walk.direction = None  # type: ignore[method-assign]
        w = World(make_settings(robots=3, arena=1.0, duration=1.0, seed=1, behaviour=behaviour, rw_collision=collision,
                                carriers=1).world, 1, 60)
        for _ in range(60):
            w.step(swarm.step_batch(w.frames_batch()).commands())


def test_knowledge_enhancement_with_carriers_matches_firmware() -> None:
    """DSA-KE with carriers fast enough to be found gone from where they were seen ('search')."""
    s = make_settings(scenario="logistics", robots=7, arena=2.0, duration=30.0, seed=6, carriers=3, v_agg=0.1)
    assert s.firmware.behaviour == "ke" and s.firmware.n_carriers == 3
    swarm = Swarm(list(range(7)), s.seed, s.firmware)
    assert swarm._compiled_iteration and swarm._compiled_senses  # knowledge requests ride on the kernel's asks
    seen, _ = _same_as_firmware(s)
    assert seen["seek"] > 1000 and seen["walk"] > 0 and seen["search"] > 10 and seen["carrier table"] > 1000


def test_random_walk_reflect_matches_firmware() -> None:
    s = make_settings(robots=7, arena=2.0, duration=25.0, seed=5, rw_collision="reflect")
    seen, fws = _same_as_firmware(s)
    assert seen["converged"] > 0
    assert sum(fw.behaviour.walk.reflections for fw in fws.values()) > 0  # blocked robots turned


@pytest.mark.parametrize("collision", ["contact", "push"])
def test_random_walk_with_carriers_matches_firmware(collision: str) -> None:
    """The compiled walk with carriers: the knowledge (sightings, messages, table) rides along."""
    s = make_settings(scenario="logistics", behaviour="rw", robots=7, arena=2.0, duration=25.0, seed=7,
                      carriers=3, rw_collision=collision)
    seen, _ = _same_as_firmware(s)
    assert seen["converged"] > 0 and seen["carrier table"] > 1000


def test_inprocess_runner_same_either_way_for_ke(monkeypatch) -> None:
    """`dsa sim`'s runner, batched or not, for DSA-KE with moving carriers (its results read the
    Firmware objects after the run)."""
    s = make_settings(scenario="logistics", robots=12, arena=3.0, duration=30.0, seed=2, carriers=4, v_agg=0.01)
    monkeypatch.setattr("dsa.runners.inprocess.BATCHED_FROM", 1)

    def result(batched: bool) -> dict:
        r = run_inprocess(s, batched=batched)
        out = r.summary()
        for k in ("wall_s", "rtf", "cpu_s", "rtf_cpu"):
            out.pop(k, None)
        assert r.firmware is not None
        return {**out, "knowledge": [repr(r.firmware[i].knowledge.entries) for i in sorted(r.firmware)]}

    assert result(True) == result(False)


@pytest.mark.parametrize("behaviour", ["rw", "sf"])
def test_the_defence_and_the_adversaries_match_firmware(behaviour: str) -> None:
    """Every built-in adversary kind beside honest robots with the defence on: the detector's
    scores live in the batch's arrays, the liars' rows step honestly and rewrite their
    responses at the end of the tick."""
    s = make_settings(behaviour=behaviour, robots=9, arena=2.0, duration=40.0, seed=4, defence="robust",
                      adversary=["1:spoof", "2:noisy:0.3", "5:replay", "7:silent"])  # (3 dies at tick 40)
    seen, fws = _same_as_firmware(s)
    assert seen["named"] > 1000  # the detector named a liar, in telemetry
    assert all(fws[i].forged > 100 for i in (1, 2, 5, 7))  # type: ignore[attr-defined]  # Adversary


class _Mute(adversaries.Adversary):
    """Not a built-in: an adversary plugin's class."""

    kind = "mute"


class _Spin(behaviours.Behaviour):
    """Not a built-in: a plugin's class, even under a built-in's name."""

    def command(self, s: behaviours.Senses) -> tuple[float, float]:
        return 0.0, 0.0


def test_supports_the_built_ins_and_nothing_else(monkeypatch) -> None:
    for name in ("rw", "sf", "ke"):
        assert Swarm.supports(FirmwareParams(behaviour=name), {})
        assert Swarm.supports(FirmwareParams(behaviour=name, n_carriers=3), {})
    assert Swarm.supports(FirmwareParams(rw_collision="reflect"), {})
    assert not Swarm.supports(FirmwareParams(behaviour="rendezvous"), {})  # a plugin (examples/rendezvous)
    assert not Swarm.supports(FirmwareParams(behaviour="spin"), {})  # not registered at all
    assert Swarm.supports(FirmwareParams(behaviour="sf"), {2: "spoof", 3: "replay:1"})
    assert Swarm.supports(FirmwareParams(behaviour="ke", n_carriers=3, defence="robust"), {})
    monkeypatch.setitem(adversaries.ADVERSARIES._loaded, "spoof", _Mute)  # a plugin that took the name
    assert not Swarm.supports(FirmwareParams(behaviour="sf"), {2: "spoof"})
    monkeypatch.setitem(behaviours.BEHAVIOURS._loaded, "sf", _Spin)  # a plugin that took the name
    assert not Swarm.supports(FirmwareParams(behaviour="sf"), {})
    with pytest.raises(ValueError, match="supports"):
        Swarm([0, 1], 1, FirmwareParams(behaviour="sf"))


def test_supports_no_shape_plugin(tmp_path) -> None:
    """DSA-SF calls its shapes every tick: a shape plugin's code runs per robot, watched."""
    site = make_distribution(tmp_path / "site", entry_points={"dsa.shapes": {"disc": "dsa_testplugins:disc"}})
    sys.path.insert(0, str(site))
    plugins.refresh()
    try:
        assert Swarm.supports(FirmwareParams(behaviour="sf", shapes=(("circle", ()), ("cross", ()))), {})
        assert not Swarm.supports(FirmwareParams(behaviour="sf", shapes=(("circle", ()), ("disc", ()))), {})
        assert Swarm.supports(FirmwareParams(behaviour="ke", shapes=(("disc", ()),)), {})  # KE draws no shape
    finally:
        sys.path.remove(str(site))
        sys.modules.pop("dsa_testplugins", None)
        plugins.refresh()
