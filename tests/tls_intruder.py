"""A robot's certificate turned against the swarm, for tests/test_zenoh_tls.py.

Connects with robot ``--as`` N's certificate (or with none, or over plain TCP) and tries,
for ``--seconds``, everything the access control must refuse: robot ``--target``'s command
key with well-formed Commands (the most convincing forgery: a valid frame, the right robot
id, the current tick), a tick frame to that robot, the "end" control message, robot
``--target``'s liveliness token (joining as it), reading its ticks, and reading the whole
swarm. It also does one thing it may: fetch the run config. Prints ``{"phase": "ready"}``
after the first round of attempts and, at the end, one JSON object with what it got.

    python -m tests.tls_intruder --tls DIR --as 2 --target 3 --connect tls/10.77.1.1:7447
"""

from __future__ import annotations

import argparse
import json
import sys
import time

from dsa.protocol import acl, framecodec, keys
from dsa.protocol.frames import Command, TickFrame
from dsa.shells import session as zs


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tls", help="certificate directory (robot-<as>.pem/.key, ca.pem)")
    ap.add_argument("--as", dest="as_id", type=int, default=None, help="use robot N's certificate")
    ap.add_argument("--no-cert", action="store_true", help="TLS with the CA but no client certificate")
    ap.add_argument("--target", type=int, default=3)
    ap.add_argument("--connect", required=True)
    ap.add_argument("--swarm", default=keys.DEFAULT_SWARM)
    ap.add_argument("--seconds", type=float, default=3.0)
    ap.add_argument("--open-timeout-ms", type=int, default=3000)
    a = ap.parse_args(argv)
    s, n = a.swarm, a.target
    extra: dict[str, object] = {}
    tls = None
    if a.no_cert:
        extra = {"transport/link/tls": {"root_ca_certificate": f"{a.tls}/ca.pem"}}
    elif a.tls:
        tls = zs.TLSSettings.from_dir(a.tls, acl.robot_name(a.as_id))
    settings = zs.SessionSettings(mode="client", connect=(a.connect,), connect_timeout_ms=a.open_timeout_ms,
                                  tls=tls, extra=extra)
    out: dict[str, object] = {"opened": False}
    try:
        session = zs.open_session(settings)
    except zs.ZError as exc:
        out["error"] = str(exc).split(" at ")[0]
        print(json.dumps(out), flush=True)
        return 0
    got = {"tick": 0, "all": 0, "config": 0}
    keep = []
    try:
        out["opened"] = True

        def count(what: str):
            def fn(sample: zs.Sample) -> None:
                got[what] += 1
            return zs.direct_callback(fn)

        keep.append(session.declare_subscriber(keys.tick(s, n), count("tick"), allowed_origin=zs.Locality.REMOTE))
        keep.append(session.declare_subscriber(keys.all_keys(s), count("all"), allowed_origin=zs.Locality.REMOTE))
        cmd_pub = session.declare_publisher(keys.cmd(s, n), express=True)
        tick_pub = session.declare_publisher(keys.tick(s, n), express=True)
        ctl_pub = session.declare_publisher(keys.control(s), express=True)
        keep += [cmd_pub, tick_pub, ctl_pub]
        keep.append(session.liveliness().declare_token(keys.alive(s, n)))
        sent = 0
        deadline = time.monotonic() + a.seconds
        k = 0
        while True:
            cmd_pub.put(framecodec.encode_command(Command(robot_id=n, tick=k, cmd_vel=(1.0, 0.0))))
            tick_pub.put(framecodec.encode_tick(TickFrame(robot_id=n, tick=k, t=k / 60, dt=1 / 60,
                                                          v_sense=(0.0, 0.0))))
            ctl_pub.put(framecodec.encode_control(framecodec.Control(framecodec.CONTROL_END, "forged")))
            sent += 1
            if k == 0:
                for reply in session.get(keys.config(s), timeout=2.0):
                    if reply.ok is not None:
                        got["config"] += 1
                print(json.dumps({"phase": "ready"}), flush=True)
            k += 1
            if time.monotonic() > deadline:
                break
            time.sleep(0.05)
        time.sleep(0.5)
        out.update({"rounds": sent, "received_ticks": got["tick"], "received_any": got["all"],
                    "config_replies": got["config"]})
    finally:
        keep.clear()
        zs.close(session)
    print(json.dumps(out), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
