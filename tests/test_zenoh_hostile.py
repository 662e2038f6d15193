"""A hostile client on the router of a lockstep `dsa run`: it floods every key it hears with
random bytes, truncated and bit-flipped copies, replays of real payloads, empty and 70 kB
payloads, and well-encoded but unsealed frames with a far-future tick. None of it is applied:
the run ends exactly as `dsa sim` with the same seed, with no robot frozen."""

from __future__ import annotations

import random
import threading
import time

import pytest

from dsa.protocol import framecodec as fc
from dsa.protocol import keys
from dsa.protocol.frames import Command, TickFrame
from dsa.shells import session as zs
from tests.zenoh_helpers import comparable, endpoint, sim_json, wait_for

pytestmark = pytest.mark.e2e


class Hostile:
    """Hears everything of a swarm and throws garbage back at every key it heard."""

    def __init__(self, ep: str, swarm: str, seed: int = 0) -> None:
        self.rnd = random.Random(seed)
        self.swarm = swarm
        self.heard: dict[str, list[bytes]] = {}
        self.lock = threading.Lock()
        self.s = zs.open_session(zs.client_settings([ep]))
        self.sub = self.s.declare_subscriber(keys.all_keys(swarm), zs.direct_callback(self._on))
        self.sent = 0

    def _on(self, sample) -> None:
        key, data = zs.key_of(sample), zs.payload_bytes(sample)
        with self.lock:
            box = self.heard.setdefault(key, [])
            if len(box) < 64:
                box.append(data)
            else:
                box[self.rnd.randrange(64)] = data

    def _variants(self, key: str, data: bytes) -> list[bytes]:
        r = self.rnd
        flipped = bytearray(data)
        if flipped:
            for _ in range(r.randint(1, 3)):
                flipped[r.randrange(len(flipped))] ^= 1 << r.randrange(8)
        out = [bytes(r.randrange(256) for _ in range(r.randint(1, 300))), data[: r.randrange(len(data) + 1)],
               bytes(flipped), data, b"", bytes(70_000)]
        # well-encoded frames a forger could make without the secret: a far-future tick
        # (before the seal, an agent took it and then dropped every real frame as old)
        try:
            kind, rid = keys.parse(self.swarm, key)
        except ValueError:
            kind, rid = "", None
        if kind == "tick":
            out.append(fc.encode_tick(TickFrame(rid, 10**6 + r.randrange(1000), 0.0, 1 / 60, (0.0, 0.0))))
        elif kind == "cmd":
            out.append(fc.encode_command(Command(rid, r.randrange(5000), (0.2, 0.2))))
        return out

    def flood(self, seconds: float, stop: threading.Event) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end and not stop.is_set() and self.sent < 200_000:
            with self.lock:
                items = [(k, v[self.rnd.randrange(len(v))]) for k, v in self.heard.items() if v]
            for key, data in items:
                for bad in self._variants(key, data):
                    self.s.put(key, bad)
                    self.sent += 1
            time.sleep(0.005)

    def close(self) -> None:
        zs.close(self.s)


def test_hostile_burst_is_dropped_and_lockstep_result_is_unchanged(procs, tmp_path):
    ep = endpoint()
    args = ["--robots", "4", "--arena", "3", "--duration", "20", "--seed", "4"]
    run = procs.start(["-m", "dsa.cli", "run", "--zenoh-listen", ep, "--json", "--cmd-timeout", "120",
                       "--no-progress", *args], tmp_path, "run")
    wait_for(lambda: "world: starting" in run.stderr() or run.p.poll() is not None, 240, "the run to start")
    bad = Hostile(ep, keys.DEFAULT_SWARM)  # opened after every process of the test is spawned
    stop = threading.Event()
    try:
        wait_for(lambda: len(bad.heard) >= 8 or run.p.poll() is not None, 60, "real traffic to copy")
        bad.flood(8.0, stop)
    finally:
        stop.set()
        bad.close()
    assert run.wait(timeout=600) == 0, run.stderr()
    r = run.json()
    z = r["zenoh"]
    print(f"hostile client sent {bad.sent} samples; world dropped {z['garbage_dropped_by_world']} "
          f"({z['unsealed_dropped']} unsealed), agents {z['garbage_dropped_by_agents']}")
    assert bad.sent > 1000
    assert z["sealed"] and z["authenticated"]
    assert z["unsealed_dropped"] > 0 and z["garbage_dropped_by_agents"] > 0
    assert r["faults"]["frozen"] == [] and r["dead"] == []
    assert z["cmd_timeouts"] == 0
    assert comparable(r) == comparable(sim_json(*args)), "the hostile burst changed the lockstep result"
