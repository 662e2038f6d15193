"""Who each robot of a Swarm has met, as bits: robot j is bit j of its row.

Why: Firmware.step keeps a robot's met set as a Python set (its size decides t_met_half,
the convergence proxy's clock), and the batched step updated a thousand of them a tick, one
Python call each. As bits the update is one kernel call (agent/tick_kernels.py `meet`);
the sets are written back into the robots' Firmware objects when asked (Swarm.sync).

Rules:
1. The bits hold ids 0..wire.MAX_ID, the ids the wire carries, and grow to the largest seen
   (a swarm of n robots needs n bits a robot). An id past them (negative, or over
   wire.MAX_ID: no world or wire makes one, a test or a buggy shell may) is refused by
   `room`: the Swarm then writes the sets back and keeps them per robot from that tick on.
2. Row order is the Swarm's; the sets come out as Python ints.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from dsa.protocol import wire

_MAX_WORDS = wire.MAX_ID // 64 + 1


class MetBits:
    """The met sets of `n` robots, as an (n, words) uint64 array (`bits`)."""

    def __init__(self, n: int) -> None:
        self.bits = np.zeros((n, 0), np.uint64)

    def room(self, low: int, top: int) -> bool:
        """Make room for ids low..top; False for an id the bits cannot hold (rule 1)."""
        if low < 0 or top > wire.MAX_ID:
            return False
        have = self.bits.shape[1]
        if top >= 64 * have:
            grown = np.zeros((self.bits.shape[0], min(max(top // 64 + 1, 2 * have), _MAX_WORDS)), np.uint64)
            grown[:, :have] = self.bits
            self.bits = grown
        return True

    def add(self, row: int, ids: Iterable[int]) -> None:
        """Robots `ids` into row `row`'s set (room made for them)."""
        for j in ids:
            self.bits[row, j >> 6] |= np.uint64(1 << (j & 63))

    def sets(self) -> list[set[int]]:
        """Each row's set of ids (bit j of a row's little-endian words is robot j)."""
        return [set(np.flatnonzero(np.unpackbits(words.astype("<u8").view(np.uint8), bitorder="little")).tolist())
                for words in self.bits]
