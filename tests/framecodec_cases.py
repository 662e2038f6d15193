"""The messages whose bytes tests/fixtures/framecodec_golden.hex holds, by name.

Built only from the frames' constructors and the codec's public encoders, so the same file
written the same way by any version of the codec gives the same bytes: the fixture was
written by the msgpack-python codec that came before msgspec, and the test checks that
today's codec writes and reads exactly those bytes (old and new peers interoperate).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from dsa.protocol import framecodec as fc
from dsa.protocol.frames import CarrierEstimate, Command, ObjectKind, Packet, Sighting, Telemetry, TickFrame

FRAME = TickFrame(3, 10, 10 / 60, 1 / 60, (0.1, -0.2), (Sighting(ObjectKind.ROBOT, 2, (0.3, 0.1)),),
                  (Packet(1, 3, b"\x01\x02"),))
FRAME_EMPTY = TickFrame(0, 0, 0.0, 1 / 60, (0.0, -0.0))
FRAME_CONTACT = TickFrame(5, 11, 11 / 60, 1 / 60, (0.0, 0.1), (), (), (0.6, -0.8))
FRAME_FULL = TickFrame(0xFFFF, 2**40, 1e9, 0.0, (-1e300, 5e-324),
                       (Sighting(ObjectKind.ROBOT, 0, (0.25, -0.5)), Sighting(ObjectKind.CARRIER, 4, (1.5, 2.5))),
                       (Packet(7, 0xFFFF, bytes(range(256)) * 2), Packet(0, 0xFFFF, b"")))
CMD = Command(3, 10, (0.5, 0.0), (Packet(3, 1, b"abc"),),
              Telemetry((0.1, 0.2), 0.5, False, 1, None, 0, 0, 1, 1, "walk"))
TELEMETRY_FULL = Telemetry((math.nan, -math.inf), math.inf, True, 6, 37.25, 2**62, 123, 10, 41, "x" * 200, 9,
                           (CarrierEstimate(0, (0.5, -0.5), 0.03, 12.0),
                            CarrierEstimate(4, (math.nan, 1.0), -math.inf, 0.0)))
CMD_FULL = Command(0xFFFF, 2**40, (-0.5, 1e-300), (Packet(0xFFFF, 0, b"\x00" * 40), Packet(1, 2, b"z")),
                   TELEMETRY_FULL)
CMD_BARE = Command(1, 5, (0.5, -0.25))
CMD_NUMPY = Command(2, 9, (np.float32(0.1), np.float64(-0.3)), (),
                    Telemetry((np.float32(0.1), np.float32(-2.5)), np.float32(0.3), np.bool_(True), np.int64(3),
                              None, np.int64(10), 0, 5, 6, "seek"))
CONFIG = {"seed": 3, "robot_ids": [0, 1, 2], "firmware": {"n_robots": 10, "t_message": 0.1, "eager": False,
                                                          "shapes": [["circle", [["k", 3]]]], "extra": {}}}

CASES: dict[str, Callable[[], bytes]] = {
    "tick": lambda: fc.encode_tick(FRAME),
    "tick_empty": lambda: fc.encode_tick(FRAME_EMPTY),
    "tick_full": lambda: fc.encode_tick(FRAME_FULL),
    "tick_contact": lambda: fc.encode_tick(FRAME_CONTACT),
    "command": lambda: fc.encode_command(CMD),
    "command_full": lambda: fc.encode_command(CMD_FULL, 7),
    "command_bare": lambda: fc.encode_command(CMD_BARE, 2**40),
    "command_numpy": lambda: fc.encode_command(CMD_NUMPY, 1),
    "control_end": lambda: fc.encode_control(fc.Control(fc.CONTROL_END, "done")),
    "control_end_bare": lambda: fc.encode_control(fc.Control(fc.CONTROL_END)),
    "config": lambda: fc.encode_config(CONFIG),
    "tick_batch": lambda: fc.encode_tick_batch([FRAME, FRAME_EMPTY, FRAME_FULL]),
    "tick_batch_empty": lambda: fc.encode_tick_batch([]),
    "command_batch": lambda: fc.encode_command_batch([CMD, CMD_FULL, CMD_BARE], 3),
}


def write(path: str) -> None:
    """Write the fixture: one `name hex` line per case."""
    with open(path, "w") as f:
        f.writelines(f"{name} {make().hex()}\n" for name, make in CASES.items())


if __name__ == "__main__":
    import sys

    write(sys.argv[1])
