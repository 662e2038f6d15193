"""End to end on real ROS 2: a swarm of dsa_dots robot processes (firmware node + tag node, rclpy,
Fast DDS on loopback) converges against the emulator's ROS 2 face (deploy/shells/ros_face.py, itself a
rclpy node), with the face's imperfections on: encoder yaw drift, message drops, jitter.

Small and fast on a loaded machine: 3 robots in a 1.5 m arena, seed 1, whose start puts robot 2
out of everyone's range (so the swarm converges only by moving: odom, compass and tags all
matter; ``dsa sim`` on this seed converges at t_conv 2.3 s); the face runs on simulated time
(/clock, robots use_sim_time) paced by the robots (each steps once per simulated tick however
loaded the machine is) and stops at t_conv. Real processes, so not bit-deterministic: the bound
on t_conv is generous (30 simulated s) and every other assertion holds whatever the timing."""

from __future__ import annotations

import json
import os

import pytest

from tests.dots_helpers import wait_until

N = 3
ARENA = 1.5
SEED = 1

NODE_LIST = """
import rclpy, time, json
rclpy.init()
n = rclpy.create_node("probe")
want = set(%r)
seen = set()
deadline = time.monotonic() + 60
while time.monotonic() < deadline and not want <= seen:
    rclpy.spin_once(n, timeout_sec=0.2)
    seen = {(ns.rstrip("/") + "/" + name) for name, ns in n.get_node_names_and_namespaces()}
print(json.dumps(sorted(seen)))
n.destroy_node(); rclpy.shutdown()
"""
EXPECTED_NODES = ["/dsa_world"] + [f"/robot_{i}/{name}" for i in range(N) for name in ("dsa_firmware", "dsa_tags")]


RENDEZVOUS_S = 15.0
"""The plugin run goes on past t_conv for this long (simulated): time to seek the meeting point."""


def _plugin(name: str) -> str:
    """A behaviour from an installed plugin distribution; required in CI (.ci/run installs it)."""
    from dsa.agent.behaviours import BEHAVIOURS

    if name not in BEHAVIOURS and not os.environ.get("CI"):
        pytest.skip(f"behaviour {name!r} is not installed: pip install -e examples/rendezvous")
    return name


@pytest.mark.e2e
@pytest.mark.timeout(600)
@pytest.mark.parametrize("behaviour", ["rw", "rendezvous"])
def test_swarm_of_real_ros2_nodes_converges_against_the_face(ros, procs, tmp_path, behaviour):
    """Also with a behaviour from a plugin distribution outside the project (examples/rendezvous),
    picked by name as on a robot (`ros2 launch dsa_dots dsa.launch.py behaviour:=rendezvous`)."""
    plugin = behaviour != "rw"
    if plugin:
        _plugin(behaviour)
    stop = ["--sim-duration", str(RENDEZVOUS_S)] if plugin else ["--stop-at-conv"]
    face = procs.start(["-m", "dsa", "dots", "world", "--robots", str(N), "--arena", str(ARENA), "--seed", str(SEED),
                        *stop, "--duration", "480", "--wait-robots", "240", "--json", "-v"],
                       tmp_path, "face")
    assert wait_until(lambda: "robots in a" in face.stderr() or face.p.poll() is not None, 120), face.stderr()
    assert face.p.poll() is None, face.stderr()
    # every robot is a ROS 2 node in the graph (what `ros2 node list` shows); the probe starts
    # first, so it sees the face's node too, however soon the face stops
    probe = procs.start(["-c", NODE_LIST % (EXPECTED_NODES,)], tmp_path, "probe")
    robots = [procs.start(["-m", "dsa_dots.robot", "--ros-args", "-r", f"__ns:=/robot_{i}", "-p", f"robots:={N}",
                           "-p", f"seed:={SEED}", "-p", "use_sim_time:=true", "-p", "odom_timeout:=120.0",
                           "-p", f"behaviour:={behaviour}"],
                          tmp_path, f"robot{i}") for i in range(N)]
    assert probe.wait(180) == 0, probe.stderr()
    nodes = json.loads(probe.stdout() or "[]")
    assert set(EXPECTED_NODES) <= set(nodes), (nodes, probe.stderr())
    assert face.wait(540) == 0, face.stderr()
    res = json.loads(face.stdout())
    for p in robots:
        assert p.p.poll() is None, p.stderr()  # every robot still running when the face ended
    for p in robots:
        p.kill()
    summary = {k: v for k, v in res.items() if k != "series"}
    assert res["robots_reporting"] == N and res["stop"] == ("sim_duration" if plugin else "converged"), summary
    if plugin:  # every robot runs the plugin: it walks exactly while it has not converged, then seeks the
        # shared frame's origin (checked on each robot's last telemetry, state and flag of the same tick)
        for state, converged in zip(res["robot_states"], res["robot_converged"]):
            assert state in ({"seek", "arrived"} if converged else {"walk"}), summary
    assert res["clock"] == "sim" and res["pace"] == "robots", summary
    # the world was held still until all reported, and robot 2 starts out of everyone's range,
    # so the frames disagreed then (about 0.4 m); t_conv is the authors' (below 0.04 m on 60 ticks)
    assert res["r_error_first_m"] > 0.1, summary
    assert res["t_conv_s"] is not None and 0 < res["t_conv_s"] < 30.0, summary
    assert res["r_error_m"] < 2 * 0.02, summary  # the tick that completed t_conv
    assert res["radio_packets"] > 0 and res["radio_by_type"]["malformed"] == 0
    assert res["radio_message_bytes_per_s_per_robot"] > res["radio_bytes_per_s_per_robot"] > 0
    assert sum(res["sensor_dropped"].values()) > 0  # the imperfections were on
    assert res["garbage"] == {} and res["protocol_errors"] == 0
    for p in robots:
        err = p.stderr()
        assert "epoch" in err and "from /dsa/default/epoch" in err, err
        assert "ERROR" not in err, err
