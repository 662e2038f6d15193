"""bench/swarm_of_one.py compares the same Commands two ways."""

from __future__ import annotations

from bench.swarm_of_one import main, swarm_of_one


def test_both_forms_give_the_same_commands_and_are_timed(capsys):
    r = swarm_of_one(duration=3.0, seed=2)  # it raises if the Commands differ
    assert r["firmware_us"] > 0 and r["swarm_of_one_us"] > 0
    assert main(["--duration", "1"]) == 0
    assert "Swarm of one" in capsys.readouterr().out
