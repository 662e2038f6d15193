"""bench/inprocess_split.py: the split of a tick, and --parts' timers inside it."""

from __future__ import annotations

from bench.inprocess_split import PARTS, main, split
from dsa.agent import graph_arrays, radio_intake
from dsa.agent import tick_kernels as TK


def test_parts_are_timed_inside_their_part_and_taken_off_after() -> None:
    graph_arrays.warm()  # the kernels compiled first: compiling replaces the module functions itself
    before = (TK.iterate, TK.meet, radio_intake.intake)
    parts: dict[str, float] = {}
    r = split(30, 8.66, 3.0, 1, batched=True, parts=parts)
    assert (TK.iterate, TK.meet, radio_intake.intake) == before  # the module timers are off again
    swarm = sum(parts[p] for p in PARTS["swarm"]) / r["ticks"] * 1e6
    assert 0 < swarm <= r["firmware_us"]
    assert parts["TK.iterate"] > 0 and parts["radio_intake.intake"] > 0 and parts["Arena.step"] > 0
    world = sum(parts[p] for p in PARTS["world"]) / r["ticks"] * 1e6
    assert 0 < world <= r["world_step_us"] and parts["World._take_commands"] == 0.0


def test_cli_prints_the_parts(capsys) -> None:
    assert main(["--robots", "20", "--arena", "7", "--duration", "1", "--batched", "--parts"]) == 0
    out = capsys.readouterr().out
    assert "TK.iterate" in out and "Arena.step" in out
