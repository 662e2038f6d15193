"""bench/paired_firmware.py compares the two forms on twin worlds that must end the same."""

from __future__ import annotations

from bench.paired_firmware import main, paired


def test_the_pair_ends_with_the_same_results_and_reports_both(capsys):
    r = paired(robots=20, duration=1.0, seed=2, defence="robust", adversary=["3:spoof"])
    assert r["per_robot_us"] > 0 and r["batched_us"] > 0
    assert abs(r["ratio"] - r["batched_us"] / r["per_robot_us"]) < 1e-9
    assert main(["--robots", "20", "--duration", "0.5", "--runs", "1", "--behaviour", "sf"]) == 0
    assert "Swarm.step_batch" in capsys.readouterr().out
    assert main(["--robots", "20", "--duration", "0.5", "--runs", "1", "--rw-collision", "reflect"]) == 0
    assert "rw (reflect)" in capsys.readouterr().out
