"""The hostile burst of issue #14, item 5: a client on the router of a lockstep `dsa run`
floods every key it hears for the first seconds (random bytes, truncated and bit-flipped
copies, replays, empty and 70 kB payloads, well-encoded unsealed frames with a far-future
tick); the same run without the burst and `dsa sim` beside it.

    python bench/hostile.py                    # 6 robots, 4 m arena, 90 s, seed 4, 8 s burst

Prints one JSON object: t_conv, final r_error, frozen robots, what was dropped, and whether
the attacked run equals `dsa sim` field by field (the default command timeout, 5 s, is kept).
The hostile client is tests/test_zenoh_hostile.py's.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from dsa.protocol import keys
from dsa.shells import session as zs
from tests.test_zenoh_hostile import Hostile
from tests.zenoh_helpers import comparable


def _run(args: list[str], burst: float) -> tuple[dict, int]:
    ep = zs.endpoint(port=zs.free_port())
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    p = subprocess.Popen([sys.executable, "-m", "dsa.cli", "run", "--zenoh-listen", ep, "--json", "--no-progress",
                          "--viewer", "none", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=ROOT,
                         env=env, stdin=subprocess.DEVNULL, start_new_session=True)
    sent = 0
    if burst > 0:
        time.sleep(2.0)
        bad = Hostile(ep, keys.DEFAULT_SWARM)  # after the run's processes are spawned
        try:
            deadline = time.monotonic() + 300
            while len(bad.heard) < 8 and p.poll() is None and time.monotonic() < deadline:
                time.sleep(0.01)
            bad.flood(burst, threading.Event())
            sent = bad.sent
        finally:
            bad.close()
    out, err = p.communicate(timeout=3600)
    if p.returncode != 0:
        raise SystemExit(f"dsa run failed ({p.returncode}): {err.decode()[-400:]}")
    return json.loads(out), sent


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robots", type=int, default=6)
    ap.add_argument("--arena", type=float, default=4.0)
    ap.add_argument("--duration", type=float, default=90.0)
    ap.add_argument("--seed", type=int, default=4)
    ap.add_argument("--burst", type=float, default=8.0, help="wall seconds of flooding from the first real traffic")
    a = ap.parse_args(argv)
    args = ["--robots", str(a.robots), "--arena", str(a.arena), "--duration", str(a.duration), "--seed", str(a.seed)]
    sim = json.loads(subprocess.run([sys.executable, "-m", "dsa.cli", "sim", "--json", *args], capture_output=True,
                                    text=True, cwd=ROOT, check=True).stdout)
    out: dict = {"settings": args, "sim": {"t_conv_s": sim["t_conv_s"], "r_error_m": sim["r_error_m"]}}
    for name, burst in (("quiet", 0.0), ("attacked", a.burst)):
        r, sent = _run(args, burst)
        z = r["zenoh"]
        out[name] = {"t_conv_s": r["t_conv_s"], "r_error_m": r["r_error_m"], "samples_sent_by_attacker": sent,
                     "dropped_by_world": z["garbage_dropped_by_world"], "unsealed_dropped": z["unsealed_dropped"],
                     "dropped_by_agents": z["garbage_dropped_by_agents"], "cmd_timeouts": z["cmd_timeouts"],
                     "frozen": [f["id"] for f in r["faults"]["frozen"]],
                     "recovered": [e["id"] for e in r["faults"]["recovered"]],
                     "equals_sim": comparable(r) == comparable(sim)}
        print(f"hostile bench: {name}: {out[name]}", file=sys.stderr, flush=True)
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
