"""Cost of building one frame: `@dataclass(frozen=True, slots=True)` against the msgspec Struct.

Why: the in-process runner builds a TickFrame, a Command and a Telemetry for every robot on
every tick, and the sightings, so the constructor's cost is paid ~40 times a tick. A
frozen dataclass's generated `__init__` stores each field through `object.__setattr__`;
a frozen msgspec Struct (protocol/frames.py) is built by one C call. This prints both on
the same fields and arguments, and checks that the two hold the same values.

    python bench/records.py          # median of 5 repeats of 200k calls, per call [ns]
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import timeit

import msgspec

from dsa.protocol.frames import Command, ObjectKind, Sighting, Telemetry, TickFrame


def plain_frozen_twin(cls: type) -> type:
    """The same fields and defaults as a standard frozen, slotted dataclass."""
    spec = [(f.name, f.type, dataclasses.field(default=f.default)) if f.required is False
            else (f.name, f.type) for f in msgspec.structs.fields(cls)]
    return dataclasses.make_dataclass(cls.__name__, spec, frozen=True, slots=True)


CASES = {
    TickFrame: (1, 2, 0.1, 1 / 60, (0.1, 0.2), (), ()),
    Sighting: (ObjectKind.ROBOT, 3, (0.1, 0.2)),
    Command: (1, 2, (0.1, 0.2), (), None),
    Telemetry: ((1.0, 2.0), 0.1, False, 3, None, 100, 3, 4, 5, "walk", 0, ()),
}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--number", type=int, default=200_000)
    ap.add_argument("--repeat", type=int, default=5)
    a = ap.parse_args(argv)
    print(f"{'frame':10s} {'fields':>6s} {'frozen dataclass':>17s} {'Struct':>9s} {'ratio':>6s}")
    for cls, args in CASES.items():
        twin = plain_frozen_twin(cls)
        assert dataclasses.astuple(twin(*args)) == msgspec.structs.astuple(cls(*args))
        ns = []
        for c in (twin, cls):
            times = timeit.repeat(lambda c=c, args=args: c(*args), number=a.number, repeat=a.repeat)
            ns.append(statistics.median(times) / a.number * 1e9)
        print(f"{cls.__name__:10s} {len(args):6d} {ns[0]:14.0f} ns {ns[1]:6.0f} ns {ns[0] / ns[1]:5.1f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
