"""The Zenoh benchmarks run end to end and leave no process behind (figures are not asserted:
they are the benchmark's output, and this machine is shared)."""

from __future__ import annotations

import json

import pytest

from tests.zenoh_helpers import Procs, children_of


@pytest.mark.parametrize("extra", [[], ["--per-process", "2", "--batch"]])
def test_zenoh_floor_runs_the_lockstep_handshake(procs: Procs, tmp_path, extra):
    p = procs.start(["-m", "dsa.bench.floor", "--agents", "3", "--ticks", "60", "--json", *extra],
                    tmp_path, "floor")
    assert p.wait(timeout=180) == 0, p.stderr()
    r = json.loads(p.stdout())
    assert r["ticks"] == 60 and r["agents"] == 3
    assert r["processes"] == (2 if extra else 3)
    assert r["ticks_per_s"] > 0 and r["rtf_ceiling"] == pytest.approx(r["ticks_per_s"] / 60)
    assert r["agent_process_cpu_us_per_tick"] > 0
    assert not children_of(p.pid)


def test_bench_scale_reports_dsa_run_beside_the_floor_and_in_process(procs: Procs, tmp_path):
    p = procs.start(["-m", "dsa.cli", "bench", "scale", "--sizes", "2", "--shared", "",
                     "--duration", "0.5", "--json"], tmp_path, "scale")
    assert p.wait(timeout=300) == 0, p.stderr()
    (row,) = json.loads(p.stdout())["rows"]
    assert row["robots"] == 2 and row["processes"] == 2
    assert row["identical_to_inprocess"] is True
    assert row["floor_rtf"] > 0 and row["share_of_floor"] == pytest.approx(row["rtf"] / row["floor_rtf"])


def test_cold_cost_times_the_same_calls_in_every_process_of_each_leg(procs: Procs, tmp_path):
    # 3 s (180 ticks), not less: a process's CPU time is counted in 10 ms clock ticks, and an
    # agent of a shorter run can show none on a loaded machine
    p = procs.start(["bench/cold_cost.py", "--robots", "2", "--duration", "3", "--repeats", "1", "--json"],
                    tmp_path, "cold")
    assert p.wait(timeout=300) == 0, p.stderr()
    r = json.loads(p.stdout())
    assert r["warm"]["processes_timed"] == r["sim"]["processes_timed"] == 1  # one process plays world and robots
    assert r["run"]["processes_timed"] == 3  # dsa run: the world and one agent process per robot
    calls = {"world_frames", "encode_tick", "world_seal", "world_open", "decode_command", "world_step",
             "agent_open", "decode_tick", "firmware_step", "encode_command", "agent_seal"}
    assert set(r["warm"]["per_call_us"]) == set(r["run"]["per_call_us"]) == calls  # each call timed where it runs
    assert set(r["sim"]["per_call_us"]) == {"world_frames", "world_step", "firmware_step"}  # no codec in-process
    assert all(v > 0 for leg in ("warm", "sim", "run") for v in r[leg]["per_call_us"].values())
    run = r["run"]
    assert 0 < run["our_calls_world_us_per_tick"] < run["world_cpu_us_per_tick"]
    assert 0 < run["our_calls_agent_us_per_tick"] < run["agent_cpu_us_per_tick"]
    assert r["share_of_floor"] > 0 and 0 < r["bound_share_of_floor"] < 1
    assert not children_of(p.pid)


def test_a_run_that_is_not_identical_says_which_results_differ():
    """The identity check of `dsa bench scale` and `dsa bench robots` ignores timing and
    transport, and names the keys that differ (a flag alone cannot be followed up)."""
    from dsa.bench.scale import differing_keys, identical_results

    sim = {"r_error": 0.1, "t_conv": 12.0, "wall_s": 3.0, "rtf": 20.0}
    run = {"r_error": 0.1, "t_conv": 12.0, "wall_s": 9.0, "rtf": 7.0, "zenoh": {"bytes": 1}}
    assert identical_results(run, sim) and differing_keys(run, sim) == []
    run2 = {**run, "t_conv": 12.5, "bandwidth": 3.0}
    assert not identical_results(run2, sim)
    assert differing_keys(run2, sim) == ["bandwidth", "t_conv"]
