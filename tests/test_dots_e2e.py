"""End to end, direct Zenoh: a small swarm converges with every robot running the direct-Zenoh
shell (deploy/shells/dots_zenoh.py, one process each) against the emulator's face in its rmw_zenoh transport
(dsa dots world --transport zenoh), which hosts the Zenoh router on 127.0.0.1 (multicast
scouting off). The real ROS 2 swarm is tests/test_ros_swarm.py.

The shells live on the wall clock (as on a robot), so the face keeps the world on it too,
catching up when it falls behind; on a loaded machine the starved shells tick late and their
estimate is noisier than on simulated time. The face holds the world still until every shell
reports (seed 1 starts robot 2 out of everyone's range, so the frames then disagree) and stops
at t_conv (the authors' definition); the bound on it is generous."""

from __future__ import annotations

import json

import pytest

from dsa.shells import session as zs
from tests.dots_helpers import wait_until

N = 3
ARENA = 1.5
SEED = 1  # robot 2 starts out of everyone's range: the swarm converges only by moving


@pytest.mark.e2e
@pytest.mark.timeout(480)
def test_small_swarm_converges_through_ros2_over_zenoh(procs, tmp_path):
    ep = zs.endpoint(port=zs.free_port())
    face = procs.start(["-m", "dsa", "dots", "world", "--transport", "zenoh", "--observations", "direct",
                        "--robots", str(N), "--arena", str(ARENA), "--seed", str(SEED), "--listen", ep,
                        "--duration", "300", "--wait-robots", "120", "--stop-at-conv", "--json", "-v"],
                       tmp_path, "face")
    assert wait_until(lambda: "robots in a" in face.stderr() or face.p.poll() is not None, 60), face.stderr()
    assert face.p.poll() is None, face.stderr()
    shells = [procs.start(["-m", "dsa", "dots", "robot", "--robot-id", str(i), "--robots", str(N), "--seed", str(SEED),
                           "--connect", ep, "--odom-timeout", "30", "-v"], tmp_path, f"robot{i}")
              for i in range(N)]
    assert face.wait(360) == 0, face.stderr()
    res = json.loads(face.stdout())
    for p in shells:
        assert p.p.poll() is None, p.stderr()  # every shell still running when the face ended
    for p in shells:
        p.kill()
    summary = {k: v for k, v in res.items() if k != "series"}
    assert res["robots_reporting"] == N and res["stop"] == "converged", summary
    assert res["clock"] == "wall", summary
    assert res["r_error_first_m"] > 0.1, summary
    assert res["t_conv_s"] is not None and 0 < res["t_conv_s"] < 120.0, summary
    assert res["r_error_m"] < 2 * 0.02, summary  # the tick that completed t_conv
    assert res["radio_packets"] > 0 and res["radio_by_type"]["malformed"] == 0
    assert res["garbage"] == {} and res["no_attachment"] == {}
    assert res["shell_garbage"] == 0 and res["protocol_errors"] == 0
    for p in shells:
        err = p.stderr()
        assert "clock offset to dsa/default/time/arena" in err and "warning: clock" not in err
