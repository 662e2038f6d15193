"""`dsa run` over Zenoh: bit-identical to `dsa sim` in lockstep, realtime works, nothing is
left behind on Ctrl-C, SIGTERM or when the launcher itself is killed."""

from __future__ import annotations

import json
import os
import signal
import time

import pytest

from tests.zenoh_helpers import Procs, alive, children_of, comparable, dsa, read_csv, wait_for

E2E = pytest.mark.e2e
"""`pytest -m e2e`: the rest of the end-to-end runs. The default `pytest` keeps one lockstep run
equal to `dsa sim` bit for bit, and Ctrl-C leaving no process behind."""


@pytest.mark.parametrize("per_process,batch,dispatch", [(1, False, "inline"),
                                                        pytest.param(3, False, "inline", marks=E2E),
                                                        pytest.param(3, True, "inline", marks=E2E),
                                                        pytest.param(2, False, "loop", marks=E2E)])
def test_lockstep_run_equals_sim_bit_for_bit(tmp_path, per_process, batch, dispatch):
    args = ["--robots", "6", "--duration", "15", "--seed", "3"]
    run = dsa("run", *args, "--json", "--out", str(tmp_path / "run"), "--agents-per-process", str(per_process),
              "--agent-dispatch", dispatch, *(["--batch"] if batch else []))
    sim = dsa("sim", *args, "--json", "--out", str(tmp_path / "sim"))
    r, s = json.loads(run.stdout), json.loads(sim.stdout)
    assert r["backend"] == "zenoh" and s["backend"] == "inprocess"
    assert comparable(r) == comparable(s)
    assert r["r_error_m"] == s["r_error_m"] and r["bandwidth_bytes_per_s_per_robot"] == s["bandwidth_bytes_per_s_per_robot"]
    for name in ("robots.csv", "timeseries.csv"):
        assert read_csv(tmp_path / "run" / name) == read_csv(tmp_path / "sim" / name), name
    z = r["zenoh"]
    assert z["agent_processes"] == -(-6 // per_process)
    n = (2 if batch else 6) * 900  # 15 s of 60 Hz ticks; messages: a batch is one
    # a command the world waited for 2 s has its frame resent (deploy/shells/world_server.py): its repeat is
    # counted as a duplicate or stale command, never applied
    assert z["frames_out"] == n and z["commands_in"] - z["duplicate_commands"] - z["stale_commands"] == n
    assert z["batching_hosts"] == (2 if batch else 0)
    assert z["cmd_timeouts"] == 0 and z["garbage_dropped_by_world"] == {"cmd": 0, "other": 0}
    assert z["zenoh_bytes_per_s_per_robot"] > r["bandwidth_bytes_per_s_per_robot"] > 0
    assert z["agent_exit_codes"] == [0]


@E2E
def test_batched_hosts_equal_the_in_process_batched_step(tmp_path):
    """Batch sizes K and N: two agent processes of 200 robots, each one Swarm.step a tick and its
    frames and commands as columns, against `dsa sim` stepping all 400 in one Swarm.step
    (agent/swarm.py BATCHED_FROM, deploy/shells/host_columns.py COLUMNS_FROM)."""
    from dsa.agent.swarm import BATCHED_FROM
    from dsa.shells.host_columns import COLUMNS_FROM

    assert BATCHED_FROM <= 400 and COLUMNS_FROM <= 200  # else this compares other paths
    s, lines = _batched_run_equals_sim(tmp_path, ["--robots", "400", "--arena", "31.6", "--duration", "3",
                                                  "--seed", "5"], 200)
    assert len(lines) == 2 and all("180 batches" in ln and "(one Swarm.step)" in ln for ln in lines), lines
    assert s["packets_delivered"] > 100  # the robots met and exchanged


def _batched_run_equals_sim(tmp_path, args: list[str], per_process: int) -> tuple[dict, list[str]]:
    """`dsa run` with batching hosts of `per_process` robots against `dsa sim`: the results and
    both CSVs must be equal. The sim's result and the hosts' exit lines ("... batches ...")."""
    logs = tmp_path / "agents"
    run = dsa("run", *args, "--json", "--out", str(tmp_path / "run"), "--agents-per-process", str(per_process),
              "--batch", "--agent-logs", str(logs))
    sim = dsa("sim", *args, "--json", "--out", str(tmp_path / "sim"))
    r, s = json.loads(run.stdout), json.loads(sim.stdout)
    assert comparable(r) == comparable(s)
    for name in ("robots.csv", "timeseries.csv"):
        assert read_csv(tmp_path / "run" / name) == read_csv(tmp_path / "sim" / name), name
    return s, [ln for f in sorted(logs.iterdir()) for ln in f.read_text().splitlines() if "batches" in ln]


@E2E
def test_batched_hosts_with_liars_and_the_defence_equal_sim(tmp_path):
    """Two hosts of BATCHED_FROM robots, each one Swarm.step with a liar among its rows and the
    defence's detector in its arrays (agent/swarm.py rule 1), against `dsa sim`."""
    from dsa.agent.swarm import BATCHED_FROM

    n = 2 * BATCHED_FROM
    args = ["--robots", str(n), "--duration", "6", "--seed", "3", "--adversary", "2:spoof",
            "--adversary", f"{n - 3}:replay", "--defence", "robust"]
    s, lines = _batched_run_equals_sim(tmp_path, args, BATCHED_FROM)
    assert len(lines) == 2 and all("(one Swarm.step)" in ln for ln in lines), lines
    assert s["packets_delivered"] > 100


@E2E
def test_lockstep_run_with_a_lossy_radio_liars_and_the_defence_equals_sim_bit_for_bit(tmp_path):
    """The radio model lives in the world core and adversaries are firmware: both paths get
    them, and every random draw (radio, adversary) stays bit-identical over Zenoh. The agents
    are batching hosts that step robot by robot (an adversary keeps them off the batched
    step): their telemetry, the defence's suspicion lists included, travels as columns."""
    args = ["--robots", "6", "--duration", "12", "--seed", "4", "--radio-loss", "0.15", "--radio-burst-fraction",
            "0.1", "--radio-latency", "0.05", "--radio-jitter", "0.05", "--radio-duplicate", "0.05",
            "--radio-edge-loss", "0.5", "--radio-budget", "400", "--adversary", "1:spoof", "--adversary", "4:noisy",
            "--defence", "robust"]
    run = dsa("run", *args, "--json", "--out", str(tmp_path / "run"), "--agents-per-process", "3", "--batch")
    sim = dsa("sim", *args, "--json", "--out", str(tmp_path / "sim"))
    r, s = json.loads(run.stdout), json.loads(sim.stdout)
    assert r["backend"] == "zenoh" and s["backend"] == "inprocess"
    assert r["zenoh"]["batching_hosts"] == 2
    assert comparable(r) == comparable(s)
    drops = s["radio"]["dropped_packets_by_cause"]
    assert all(drops[c] > 0 for c in ("loss", "burst", "edge", "budget")) and s["radio"]["duplicated_packets"] > 0
    assert s["adversaries"] == ["1:spoof", "4:noisy"] and "honest" in s
    assert 1 in s["suspicion"]["named_final"]["0"]  # the defence ran: robot 0 names the spoofer
    for name in ("robots.csv", "timeseries.csv"):
        assert read_csv(tmp_path / "run" / name) == read_csv(tmp_path / "sim" / name), name


@E2E
def test_summary_table_has_the_sim_rows_and_the_zenoh_rows():
    out = dsa("run", "--robots", "3", "--duration", "3", "--seed", "1").stdout
    for label in ("r_error final", "bandwidth [B/s/robot]", "zenoh carried [B/s/robot]", "real-time factor"):
        assert label in out, out


@E2E
def test_realtime_clock_runs_at_wall_speed_and_reports_lateness():
    t0 = time.monotonic()
    r = json.loads(dsa("run", "--robots", "4", "--duration", "5", "--clock", "realtime", "--json").stdout)
    z = r["zenoh"]
    assert r["ticks"] == 300 and z["clock"] == "realtime"
    assert 4.5 < z["wall_run_s"] < 30 and time.monotonic() - t0 >= 5
    for k in ("late_commands", "late_ticks_max", "missed_commands", "overrun_ticks"):
        assert k in z
    assert "late_commands" in r


def _start_run(procs: Procs, tmp_path, n: int, *extra: str):
    p = procs.start(["-m", "dsa.cli", "run", "--robots", str(n), "--duration", "3000", *extra], tmp_path, "run")
    wait_for(lambda: "world: starting" in p.stderr(), 240, "dsa run to start ticking")
    kids = children_of(p.pid)
    assert len(kids) >= n, kids
    return p, kids


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_interrupt_leaves_no_process_behind(procs, tmp_path, sig):
    p, kids = _start_run(procs, tmp_path, 4)
    time.sleep(1.0)
    p.signal(sig)
    assert p.wait(timeout=60) == 128 + sig, p.stderr()  # 130 for SIGINT, 143 for SIGTERM
    wait_for(lambda: not any(alive(k) for k in kids), 30, "every agent process to exit")


@E2E
def test_an_agent_process_killed_during_the_run_is_reaped_at_once(procs, tmp_path):
    """The launcher collects a dead agent process while the run goes on: no zombie waits for
    the end of the run (a soak kills and restarts agents for hours)."""
    p, kids = _start_run(procs, tmp_path, 3)
    victim = min(kids)
    os.kill(victim, signal.SIGKILL)
    wait_for(lambda: not os.path.exists(f"/proc/{victim}"), 30, "the killed agent to be reaped (gone, not a zombie)")
    assert p.p.poll() is None  # the run goes on
    p.signal(signal.SIGTERM)
    assert p.wait(timeout=60) == 128 + signal.SIGTERM, p.stderr()


@E2E
def test_launcher_killed_hard_agents_exit_by_themselves(procs, tmp_path):
    """SIGKILL leaves the launcher no chance to clean up: the agents see the world's liveliness
    token vanish and exit on their own."""
    p, kids = _start_run(procs, tmp_path, 3)
    time.sleep(1.0)
    p.signal(signal.SIGKILL)
    p.wait(timeout=30)
    wait_for(lambda: not any(alive(k) for k in kids), 60, "every agent process to exit")
