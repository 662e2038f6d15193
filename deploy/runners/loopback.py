"""A null world for firmware tests and benchmarks: robots at scripted positions, a perfect range-free radio.

Style: crazyswarm2's backend/none.py, h11's ConnectionPair. No physics, no noise unless the
test adds it: a test states the geometry and who sees whom, and routes packets between real
Firmware instances exactly as the world's radio would (delivered the next tick).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from dsa.agent.firmware import Firmware
from dsa.agent.firmware_params import FirmwareParams
from dsa.protocol.frames import Command, ObjectKind, Packet, Sighting, TickFrame

HZ = 60


@dataclass
class Loopback:
    positions: dict[int, tuple[float, float]]
    """Fixed ground-truth positions [m]."""
    sees: dict[int, tuple[int, ...]]
    """Robot -> robots it senses on timestep boundary ticks (so: its outward factors). On the
    other ticks every robot senses the symmetric closure (range is symmetric in the world),
    so both ends of a factor can ask each other."""
    params: FirmwareParams
    seed: int = 0
    z_noise: dict[tuple[int, int], tuple[float, float]] = field(default_factory=dict)
    """Offset added to i's sighting of j, to make the graph's measurements inconsistent."""

    def __post_init__(self) -> None:
        self.fw = {i: Firmware(i, self.seed, self.params) for i in self.positions}
        self.tick = 0
        self.inbox: dict[int, list[Packet]] = {i: [] for i in self.positions}
        self.bytes = 0
        self.last: dict[int, Command] = {}

    def talk_ok(self, a: int, b: int) -> bool:
        return b in self.sees.get(a, ()) or a in self.sees.get(b, ())

    def _sensed(self, i: int, boundary: bool) -> tuple[int, ...]:
        if boundary:
            return tuple(self.sees.get(i, ()))
        return tuple(j for j in sorted(self.positions) if j != i and self.talk_ok(i, j))

    def step(self) -> None:
        t = self.tick / HZ
        tn = self.params.t_node
        boundary = self.tick == 0 or int(t / tn + 1e-9) != int((self.tick - 1) / HZ / tn + 1e-9)
        outbox: dict[int, list[Packet]] = {i: [] for i in self.positions}
        for i, fw in self.fw.items():
            px, py = self.positions[i]
            sightings = []
            for j in self._sensed(i, boundary):
                qx, qy = self.positions[j]
                nx, ny = self.z_noise.get((i, j), (0.0, 0.0))
                sightings.append(Sighting(ObjectKind.ROBOT, j, (qx - px + nx, qy - py + ny)))
            frame = TickFrame(i, self.tick, t, 1.0 / HZ, (0.0, 0.0), tuple(sightings), tuple(self.inbox[i]))
            cmd = fw.step(frame)
            self.last[i] = cmd
            for pkt in cmd.tx:
                if self.talk_ok(i, pkt.dst):
                    self.bytes += len(pkt.payload)
                    outbox[pkt.dst].append(Packet(i, pkt.dst, pkt.payload))
        self.inbox = outbox
        self.tick += 1

    def run(self, seconds: float) -> None:
        for _ in range(round(seconds * HZ)):
            self.step()
