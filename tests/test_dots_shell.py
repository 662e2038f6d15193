"""deploy/shells/dots_zenoh.py as a process, against a stand-in robot bridge in the test (a Zenoh router on
127.0.0.1): a missing odom topic fails with one clear line; garbage on its topics is counted
and dropped; cmd_vel carries rmw_zenoh's attachment; a skewed clock is warned about."""

from __future__ import annotations

import itertools
import json
import re
import threading
import time

import numpy as np
import pytest

from dsa.protocol import dots_radio as dk
from dsa.protocol import ros2
from dsa.protocol.frames import ObjectKind, Sighting
from dsa.shells import session as zs
from tests.dots_helpers import wait_until

pytestmark = pytest.mark.timeout(180)


@pytest.fixture
def bridge():
    """An in-process Zenoh router standing in for the robot's ROS 2 bridge."""
    port = zs.free_port()
    ep = zs.endpoint(port=port)
    with zs.opened(zs.router_settings([ep])) as s:
        yield s, ep


def shell_args(ep: str, *extra: str) -> list[str]:
    return ["-m", "dsa", "dots", "robot", "--robot-id", "0", "--robots", "2", "--connect", ep, "--time-timeout", "0.3", *extra]


def test_missing_odom_fails_with_one_clear_line(procs, bridge, tmp_path):
    _, ep = bridge
    p = procs.start(shell_args(ep, "--odom-timeout", "2"), tmp_path, "shell")
    assert p.wait(60) == 1
    lines = [ln for ln in p.stderr().splitlines() if "no odom" in ln]
    assert len(lines) == 1, p.stderr()
    assert ("no odom on 0/robot_0/odom/nav_msgs::msg::dds_::Odometry_/* and no compass on "
            "0/robot_0/sensor/compass/std_msgs::msg::dds_::Float32_/* within 2 s") in lines[0]
    assert "--namespace (/robot_0)" in lines[0]


def test_unreachable_router_fails_with_one_clear_line(procs, tmp_path):
    ep = zs.endpoint(port=zs.free_port())  # nobody listens
    p = procs.start(shell_args(ep, "--odom-timeout", "1"), tmp_path, "shell")
    assert p.wait(60) == 1
    assert "cannot reach the Zenoh router" in p.stderr()


def test_garbage_is_dropped_cmd_vel_is_attached_and_skew_is_warned(procs, bridge, tmp_path):
    s, ep = bridge
    epoch_ns = (time.time_ns() // 10**9 - 3600) * 10**9
    # the arena's time service
    q = s.declare_queryable(dk.time_arena("default"), zs.direct_callback(
        lambda query: query.reply(dk.time_arena("default"),
                                  dk.encode_time_reply(dk.TimeReply(time.time_ns(), epoch_ns)))))
    cmds: list[tuple[bytes, bytes | None, int]] = []
    tels: list[ros2.TelemetryMsg] = []
    lock = threading.Lock()

    def on_cmd(sample):
        att = sample.attachment
        with lock:
            cmds.append((zs.payload_bytes(sample), None if att is None else att.to_bytes(), time.time_ns()))

    def on_tel(sample):
        with lock:
            tels.append(ros2.decode_telemetry(zs.payload_bytes(sample)))

    sub = s.declare_subscriber(ros2.subscription_key(0, "/robot_0/cmd_vel", ros2.TWIST), zs.direct_callback(on_cmd))
    tsub = s.declare_subscriber(ros2.subscription_key(0, "/robot_0/dsa/telemetry", ros2.TELEMETRY),
                                zs.direct_callback(on_tel))
    okey = ros2.topic_key(0, "/robot_0/odom", ros2.ODOMETRY)
    ckey = ros2.topic_key(0, "/robot_0/sensor/compass", ros2.COMPASS)
    cpub = ros2.Publication(ckey, ros2.COMPASS, ros2.make_gid("test/compass"))
    bkey = ros2.topic_key(0, "/robot_0/dsa/observations", ros2.OBSERVATIONS)
    opub = ros2.Publication(okey, ros2.ODOMETRY, ros2.make_gid("test/odom"))
    bpub = ros2.Publication(bkey, ros2.OBSERVATIONS, ros2.make_gid("test/obs"))
    stop = threading.Event()
    sent = {"garbage": 0}
    rng = np.random.default_rng(1)

    def publish():
        k = 0
        while not stop.is_set():
            now = time.time_ns()
            od = ros2.encode_odometry(ros2.Odom(now * 1e-9, 0.0, 0.0, 0.3, 0.1, 0.0, 0.0))
            s.put(okey, od, attachment=opub.attach(now))
            s.put(ckey, ros2.encode_compass(0.3), attachment=cpub.attach(now))
            s.put(bkey, ros2.encode_observations(now * 1e-9, "/robot_0", [Sighting(ObjectKind.ROBOT, 1, (0.4, 0.1))]),
                  attachment=bpub.attach(now))
            if k % 5 == 0:
                s.put(okey, b"\x00\x01\x00\x00" + rng.bytes(int(rng.integers(0, 100))), attachment=opub.attach(now))
                s.put(okey, od, attachment=b"\x01\x02")  # malformed attachment
                s.put(bkey, rng.bytes(30), attachment=bpub.attach(now))
                s.put(dk.radio_key("default", 0, 1), rng.bytes(17))        # junk wire payload
                s.put("dsa/default/radio/0/not-an-id", b"x")               # junk key (not delivered: no match)
                sent["garbage"] += 3
            k += 1
            stop.wait(0.02)

    th = threading.Thread(target=publish, daemon=True)
    th.start()
    try:
        p = procs.start(shell_args(ep, "--duration", "4", "--clock-skew", "0.3", "--telemetry-hz", "20", "-v"),
                        tmp_path, "shell")
        assert p.wait(90) == 0, p.stderr()

        def stopped() -> bool:  # the stop on exit may still be in the router when the shell is gone
            with lock:
                return bool(cmds) and ros2.decode_twist(cmds[-1][0]) == (0.0, 0.0, 0.0)

        wait_until(stopped, 10)
    finally:
        stop.set()
        th.join(5)
        for x in (q, sub, tsub):
            x.undeclare()
    err = p.stderr()
    # clock: the arena is 300 ms behind this robot's (skewed) clock, and the epoch came from it
    warn = [ln for ln in err.splitlines() if "clock offset to dsa/default/time/arena" in ln and "warning" in ln]
    assert len(warn) == 1, err
    m = re.search(r"is ([+-][0-9.]+) ms", warn[0])
    assert m and abs(float(m.group(1)) + 300.0) < 20.0, warn[0]
    assert f"epoch {epoch_ns / 1e9:.3f} from dsa/default/time/arena" in err
    # garbage: counted per topic and dropped; the shell kept running to its duration
    stats = json.loads(err.split("stats ", 1)[1].splitlines()[0])
    g = stats["garbage"]
    assert g.get("odom", 0) >= 10 and g.get("observations", 0) >= 5, stats
    assert stats["frames"] > 150 and stats["tx_packets"] > 0
    with lock:
        tel = list(tels)
        got = list(cmds)
    assert tel and tel[-1].protocol_errors > 0 and tel[-1].garbage > 0 and tel[-1].robot_id == 0
    # cmd_vel: valid Twists with rmw_zenoh attachments, numbered from 1, stamped by the robot's clock.
    # The control loop publishes with congestion control DROP (deploy/shells/dots_zenoh.py), so on a loaded
    # machine some samples are lost and delays reach 0.3 s. What is guaranteed: every delivered
    # sample decodes, numbers strictly increase (one publisher, one ordered link), none is
    # invented (at most one per stepped frame, plus the stop), stamps are the skewed clock at
    # send time, and the stop on exit, sent blocking, arrives last.
    assert len(got) >= 20  # enough to check; how many of the ~frames arrive depends on the load
    atts = [ros2.decode_attachment(a) for _, a, _ in got]
    seqs = [a.sequence_number for a in atts]
    assert seqs[0] >= 1 and all(b > a for a, b in itertools.pairwise(seqs)), seqs
    assert len(seqs) <= seqs[-1] <= stats["frames"] + 1  # one per stepped frame, plus the stop
    assert len({a.source_gid for a in atts}) == 1
    # stamped by the robot's clock, 0.3 s ahead of ours: stamp - arrival = 0.3 s - the delivery
    # delay, which a loaded machine can make long; it can never make the stamp lead by more
    lead = [(a.source_timestamp - rx) * 1e-9 for (_, _, rx), a in zip(got, atts)]
    assert max(lead) <= 0.3 + 1e-3, max(lead)
    assert max(lead) > 0.1, lead[:10]  # the skew is there: some sample arrived within 0.2 s
    twists = [ros2.decode_twist(b) for b, _, _ in got]
    assert any(abs(vx) + abs(vy) > 0.1 for vx, vy, _ in twists)
    assert twists[-1] == (0.0, 0.0, 0.0)  # stopped on exit


def test_arena_only_face_serves_time_and_counts_radio(procs, tmp_path):
    ep = zs.endpoint(port=zs.free_port())
    face = procs.start(["-m", "dsa", "dots", "world", "--transport", "zenoh", "--robots", "0", "--listen", ep,
                        "--duration", "6", "--epoch", "1767225600", "--json", "-v"], tmp_path, "arena")
    assert wait_until(lambda: "arena services" in face.stderr() or face.p.poll() is not None, 60), face.stderr()
    with zs.opened(zs.client_settings([ep])) as s:
        replies = [r.ok for r in s.get(dk.time_all("default"), timeout=2.0) if r.ok is not None]
        assert len(replies) == 1 and str(replies[0].key_expr) == dk.time_arena("default")
        r = dk.decode_time_reply(replies[0].payload.to_bytes())
        assert r.epoch_ns == 1767225600 * 10**9 and abs(r.now_ns - time.time_ns()) < 0.5e9
        for _ in range(10):
            s.put(dk.radio_key("default", 1, 7), b"\x01" + bytes(15))
        time.sleep(0.5)
    assert face.wait(60) == 0, face.stderr()
    res = json.loads(face.stdout())
    assert res["robots"] == 0 and res["radio_packets"] == 10 and res["radio_senders"] == 1


def test_cli_rejects_bad_settings_in_one_line(capsys):
    from dsa.cli import main

    assert main(["dots", "robot", "--robot-id", "0", "--set", "no_such_setting=1"]) == 2
    assert main(["dots", "robot", "--robot-id", "0", "--namespace", "/bad ns"]) == 2
    assert main(["dots", "world", "--robots", "50", "--arena", "1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 3 and "no_such_setting" in err[0] and "bad ns" in err[1] and "do not fit" in err[2]
